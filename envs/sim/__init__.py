"""The built-in F1TENTH simulator: single-track Pacejka dynamics, actuators, sensors."""
from envs.sim.car import SimCar, SimEffects
from envs.sim.lidar import Lidar, LidarConfig
from envs.sim.vehicle import Pacejka, TireParams, VehicleParams, load_tires

__all__ = ["SimCar", "SimEffects", "Lidar", "LidarConfig", "Pacejka", "TireParams", "VehicleParams", "load_tires"]
