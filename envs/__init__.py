"""Environments: the Car port, the simulator, tracks, and gymnasium envs."""
