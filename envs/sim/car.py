"""The simulated car: the ``Car`` port over the single-track model, with the sim-to-real effects
of a real F1TENTH car (actuation delay, servo lag, state-estimate noise, LiDAR noise)."""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from envs.car import Car, CarState, Scan
from envs.sim import dynamics as dyn
from envs.sim.lidar import Lidar, LidarConfig, seed_noise
from envs.sim.vehicle import TireParams, VehicleParams, load_tires, param_vector
from envs.tracks.track import Track


@dataclass(frozen=True)
class SimEffects:
    """Sim-to-real effects; all on by default with values typical of a real 1:10 car."""

    actuation_delay: float = 0.02  # s, command to actuator (both steering and speed)
    noise_pos: float = 0.01  # m, std of the estimated x, y
    noise_yaw: float = 0.005  # rad
    noise_v_x: float = 0.03  # m/s
    noise_v_y: float = 0.02  # m/s
    noise_yaw_rate: float = 0.03  # rad/s
    mu_scale: float = 1.0  # grip of the floor against the tires' mu: what planning and controllers do not know
    randomize_mu: float = 0.0  # per-episode relative half-range of mu (e.g. 0.05 = +-5 %)
    randomize_delay: float = 0.0  # per-episode half-range of the delay [s]

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None) -> "SimEffects":
        return cls(**dict(m or {}))

    @classmethod
    def none(cls) -> "SimEffects":
        """An ideal car: no delay, no noise (for physics tests)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class SimCar(Car):
    """Simulated car on a track. ``advance_to`` integrates physics at a fixed step ``dt``."""

    can_teleport = True  # seed, reset and place: the simulator's stand-in for a person carrying the car

    def __init__(self, track: Track, vehicle: VehicleParams = VehicleParams(), tires: TireParams | None = None,
                 effects: SimEffects = SimEffects(), lidar: LidarConfig | None = LidarConfig(), dt: float = 0.005,
                 seed: int = 0, realtime: bool = False):
        self.track = track
        self.vehicle = vehicle
        self.tires = tires or load_tires("turbo")
        self.effects = effects
        self.dt = dt
        self.rear_axle_offset = vehicle.l_r
        self.realtime = realtime  # advance_to also waits for the wall clock, as a real car does
        self._wall0 = time.monotonic()
        self.lidar = Lidar(track.walls(lidar.wall_offset), lidar) if lidar is not None else None
        self.seed(seed)
        self._scan_buf = np.empty(lidar.n_beams) if lidar is not None else None
        self.reset()

    # --- simulator-only API -------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        """Seed the estimate noise and randomisation, and the LiDAR noise (numba's RNG is process-wide)."""
        self.rng = np.random.default_rng(seed)
        seed_noise(seed)

    def reset(self, pose: tuple[float, float, float] | None = None, speed: float = 0.0) -> None:
        """Place the car (default: on the raceline at s = 0), draw the per-episode randomisation."""
        x, y, yaw = pose if pose is not None else self.track.start_pose
        self.x = dyn.new_state(x, y, yaw, speed)
        e = self.effects
        mu_scale = e.mu_scale * (1.0 + (self.rng.uniform(-e.randomize_mu, e.randomize_mu) if e.randomize_mu else 0.0))
        self.params = param_vector(self.vehicle, self.tires, mu_scale)
        delay = e.actuation_delay + (self.rng.uniform(-e.randomize_delay, e.randomize_delay) if e.randomize_delay else 0.0)
        self.delay_steps = max(int(round(max(delay, 0.0) / self.dt)), 0)
        self.k = 0
        self.t0 = 0.0
        self._cmd = (0.0, speed)  # command acting on the actuators now
        self._pending: deque[tuple[int, float, float]] = deque()
        self._estimate: CarState | None = None
        self._scan: Scan | None = None

    def place(self, pose: tuple[float, float, float], speed: float = 0.0) -> None:
        """Put the car at a pose (the simulator's stand-in for a person carrying it back); time goes on."""
        self.x = dyn.new_state(*pose, speed)
        self._cmd = (0.0, speed)
        self._pending.clear()
        self._estimate = None
        self._scan = None

    def truth(self) -> CarState:
        x = self.x
        return CarState(self.now(), x[dyn.X], x[dyn.Y], x[dyn.PSI], x[dyn.VX], x[dyn.VY], x[dyn.R])

    @property
    def steering_angle(self) -> float:
        return float(self.x[dyn.DELTA])

    # --- Car port -----------------------------------------------------------------------------
    def now(self) -> float:
        return self.k * self.dt

    def state(self) -> CarState:
        if self._estimate is None or self._estimate.t != self.now():
            e, x, n = self.effects, self.x, self.rng.standard_normal(6)
            self._estimate = CarState(
                self.now(),
                x[dyn.X] + e.noise_pos * n[0], x[dyn.Y] + e.noise_pos * n[1], x[dyn.PSI] + e.noise_yaw * n[2],
                x[dyn.VX] + e.noise_v_x * n[3], x[dyn.VY] + e.noise_v_y * n[4], x[dyn.R] + e.noise_yaw_rate * n[5],
            )
        return self._estimate

    def scan(self) -> Scan | None:
        if self.lidar is None:
            return None
        if self._scan is None or self._scan.t != self.now():
            x = self.x
            ranges = self.lidar.scan(x[dyn.X], x[dyn.Y], x[dyn.PSI], self._scan_buf).copy()
            cfg = self.lidar.cfg
            self._scan = Scan(self.now(), ranges, cfg.angle_min, cfg.angle_increment)
        return self._scan

    def send(self, steer: float, speed: float) -> None:
        if not (math.isfinite(steer) and math.isfinite(speed)):
            raise ValueError(f"non-finite command: steer={steer}, speed={speed}")
        v = self.vehicle
        cmd = (min(max(steer, -v.max_steer), v.max_steer), min(max(speed, -v.v_max), v.v_max))
        if self.delay_steps == 0:
            self._cmd = cmd
        else:
            self._pending.append((self.k + self.delay_steps, *cmd))

    def advance_to(self, t: float) -> None:
        if self.realtime:
            wait = self._wall0 + t - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        k_end = int(round(t / self.dt))
        while self.k < k_end:
            while self._pending and self._pending[0][0] <= self.k:
                _, *cmd = self._pending.popleft()
                self._cmd = tuple(cmd)
            k_next = min(k_end, self._pending[0][0]) if self._pending else k_end
            dyn.integrate(self.x, self._cmd[0], self._cmd[1], self.params, self.dt, k_next - self.k)
            self.k = k_next
        if not np.all(np.isfinite(self.x)):
            raise FloatingPointError(f"simulator state became non-finite at t={self.now():.3f}: {self.x}")
