"""Environments: the Car port, the simulator, tracks, and gymnasium envs."""
import gymnasium as gym

if "f1tenth/Drive-v0" not in gym.registry:
    gym.register(id="f1tenth/Drive-v0", entry_point="envs.driving_env:DrivingEnv", max_episode_steps=40 * 300)
