"""A plain gymnasium driving environment over the ``Car`` port (simulator): absolute commands at 40 Hz.

Registered as ``f1tenth/Drive-v0``. The residual-RL environment with the paper's observation,
reward and state machine builds on the same pieces (``envs.rl_env``).
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from envs.monitor import RaceMonitor
from envs.sim import LidarConfig, SimCar, SimEffects, VehicleParams, load_tires
from envs.tracks import load_track


class DrivingEnv(gym.Env):
    """Observation: state estimate (v_x, v_y, yaw rate, s, d, delta_psi) and the LiDAR scan.
    Action: (steering angle, speed). Reward: progress along the raceline [m].
    Terminates on a boundary violation (rear axle outside the track)."""

    metadata = {"render_modes": []}

    def __init__(self, track: str = "c_track", tires: str = "turbo", control_rate: float = 40.0,
                 effects: dict[str, Any] | None = None, lidar: bool = True):
        self.tires = load_tires(tires)
        self.track = load_track(track, tires=self.tires)
        self.vehicle = VehicleParams()
        self.car = SimCar(self.track, self.vehicle, self.tires, SimEffects(**(effects or {})),
                          LidarConfig() if lidar else None)
        self.dt = 1.0 / control_rate
        v = self.vehicle
        self.action_space = gym.spaces.Box(np.array([-v.max_steer, 0.0], np.float32),
                                           np.array([v.max_steer, v.v_max], np.float32))
        spaces = {"state": gym.spaces.Box(-np.inf, np.inf, (6,), np.float64)}
        if lidar:
            cfg = self.car.lidar.cfg
            spaces["scan"] = gym.spaces.Box(0.0, cfg.max_range, (cfg.n_beams,), np.float64)
        self.observation_space = gym.spaces.Dict(spaces)

    def _obs(self, tick) -> dict[str, np.ndarray]:
        st = tick.state
        obs = {"state": np.array([st.v_x, st.v_y, st.yaw_rate, tick.s, tick.d, tick.dpsi])}
        if "scan" in self.observation_space.spaces:
            obs["scan"] = self.car.scan().ranges
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.car.seed(seed)
        self.car.reset()
        self.monitor = RaceMonitor(self.car, self.track)
        tick = self.monitor.update()
        self._s = tick.s
        return self._obs(tick), {}

    def step(self, action):
        steer, speed = np.clip(np.asarray(action, dtype=float), self.action_space.low, self.action_space.high)
        self.car.send(float(steer), float(speed))
        self.car.advance_to(self.car.now() + self.dt)
        tick = self.monitor.update()
        progress = (tick.s - self._s + 0.5 * self.track.length) % self.track.length - 0.5 * self.track.length
        self._s = tick.s
        info = {"lap": tick.lap.as_row() if tick.lap else None, "t": tick.state.t}
        return self._obs(tick), float(progress), not tick.inside, False, info
