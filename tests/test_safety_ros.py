"""The model-based safety filter (``safety=model``, rl_env/safety.py) on the ROS car (``env=ros``), over real
rclpy/DDS in the loopback-only namespace against the simulator node: from the odometry's state estimate and
the track files alone it replaces a residual that would drive off the track, logs a ``safety`` event, stores
the executed action (``safety.action=executed``), and the car stays inside; its pose handling uses the ROS car's ``rear_axle_offset``."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from tests.rosutil import ros  # noqa: F401  (the ros fixture)

pytestmark = pytest.mark.slow

DOMAIN = 61  # test_ros_car 21-22, test_ros_sim 31-33, test_ros_run 41, test_ros_faults 51-53
# full-right steering residual and the maximum speed residual: from the start line of the C-track this heads
# for the outer (right) wall of the first left-hand corner (full left stays inside there: the heading filter
# ends the episode first, with no intervention)
UNSAFE = np.array([-1.0, 1.0], np.float32)
UNSAFE_STEPS = 25
# conf/safety/model.yaml, but a margin of 0.2 m: over ROS on a loaded test machine a command reaches the simulator
# node up to tens of ms later than the 20 ms the model assumes, and the margin has to cover that (as on a car: its
# latency); with 0.1 m the car left the track in about 1 of 5 runs beside a sweep (2 runs on the 2 cores)


def test_the_model_filter_keeps_the_ros_car_on_the_track(ros, tmp_path):  # noqa: F811
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from benchmarks.ros_roundtrip import start_sim_node, stop_sim_node
    from envs.ros.car import RosCar
    from envs.world import make_vehicle
    from rl_env.factory import CONF_DIR, make_rl_env

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("ros_run", overrides=[f"env.ros.domain_id={DOMAIN}", "env.ros.wait_for_data_s=60",
                                            "env.ros.stale_odom_s=0.3",  # tolerant of a loaded machine
                                            "controller=map", "safety=model", "safety.margin=0.2",
                                            "safety.action=executed",  # what the car did reaches the buffer
                                            "safety.budget_ms=50"])  # no timeout on a loaded test machine
    cfg = OmegaConf.to_container(cfg, resolve=True)
    vehicle = make_vehicle(cfg["env"])
    sim = start_sim_node(domain_id=DOMAIN)
    env = None
    try:
        env = make_rl_env(cfg, seed=0, events=tmp_path / "events.csv")
        assert isinstance(env.car, RosCar) and env.safety is not None
        # the odometry pose is the sim's CG (env.ros.rear_axle_offset null: l_r); the filter's model pose is
        # l_r - rear_axle_offset ahead of it
        assert env.car.rear_axle_offset == pytest.approx(vehicle.l_r)
        assert env.safety.cg_ahead == pytest.approx(vehicle.l_r - env.car.rear_axle_offset)
        env.reset()
        st = env.car.state()  # the filter's rear axle (its model CG, l_r behind) is the one the violation check uses
        c, s = np.cos(st.yaw), np.sin(st.yaw)
        rear = (st.x + (env.safety.cg_ahead - env.safety.l_r) * c, st.y + (env.safety.cg_ahead - env.safety.l_r) * s)
        assert rear == pytest.approx(env.car.rear_axle(st))
        zero = np.zeros(2, np.float32)
        for _ in range(3):  # a safe action passes unchanged
            _, _, terminated, truncated, info = env.step(zero)
            assert not (terminated or truncated or info["car_fault"]), info
            assert not info["safety"]
            np.testing.assert_array_equal(info["stored_action"], zero)
        assert env.safety.interventions == 0

        intervened = []
        for _ in range(UNSAFE_STEPS):
            _, _, terminated, truncated, info = env.step(UNSAFE)
            assert not info["violation"], "the car left the track under the safety filter"
            assert not info["car_fault"], info
            if info["safety"]:
                intervened.append(np.array(info["stored_action"]))
            else:
                np.testing.assert_array_equal(info["stored_action"], UNSAFE)
            if terminated or truncated:  # the heading filter may stop the agent; never a violation
                break
        assert intervened, "the filter never intervened on a residual that drives off the track"
        assert env.safety.interventions == len(intervened) and env.safety.timeouts == 0 and env.safety.errors == 0
        assert all(not np.allclose(a, UNSAFE) for a in intervened)  # the executed action is stored (action: executed)

        rows = list(csv.DictReader(open(tmp_path / "events.csv")))
        safety = [r for r in rows if r["event"] == "safety"]
        assert len(safety) == len(intervened), rows
        assert all(r["change_steer"] != "" and r["change_speed"] != "" for r in safety)
        assert any(float(r["change_steer"]) > 0.0 or float(r["change_speed"]) > 0.0 for r in safety)
        assert not any(r["event"] == "violation" for r in rows), rows
    finally:
        if env is not None:
            env.car.close()
        stop_sim_node(sim)
