"""The ROS car's safety rules over real rclpy/DDS, against a fake state estimator (no simulator):
clipping, NaN and stale odometry, the command watchdog, the final stop on close and on SIGTERM."""
from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import pytest

from envs.car import CarFault
from tests.rosutil import DriveRecorder, FakeEstimator, ros, wait_until  # noqa: F401  (the ros fixture)

DOMAIN = 21


@pytest.fixture(scope="module")
def setup(ros):  # noqa: F811
    from envs.ros.car import RosCar
    from envs.ros.config import RosConfig
    from envs.sim import VehicleParams

    estimator = FakeEstimator(DOMAIN)
    recorder = DriveRecorder(DOMAIN)
    car = RosCar(RosConfig(domain_id=DOMAIN, wait_for_scan=False, wait_for_data_s=30.0), VehicleParams())
    yield car, estimator, recorder
    car.close()
    recorder.close()
    estimator.close()


def _healthy(car, estimator):
    estimator.paused = estimator.nan = False
    car.wait_ready()


def test_commands_are_clipped_to_the_actuator_limits(setup):
    car, estimator, recorder = setup
    _healthy(car, estimator)
    t0 = time.monotonic()
    car.send(5.0, 99.0)
    car.send(-5.0, -99.0)
    got = wait_until(lambda: len(recorder.since(t0)) >= 2 and recorder.since(t0), 5.0, "two commands")
    v = car.vehicle
    assert [(c[1], c[2]) for c in got[:2]] == [pytest.approx((v.max_steer, v.v_max)),
                                               pytest.approx((-v.max_steer, -v.v_max))]
    with pytest.raises(ValueError, match="non-finite command"):
        car.send(float("nan"), 1.0)
    assert wait_until(lambda: recorder.first_stop_after(t0), 2.0, "a stop after the NaN command")


def test_nan_odometry_stops_the_car_and_faults_until_ready(setup):
    car, estimator, recorder = setup
    _healthy(car, estimator)
    car.send(0.1, 2.0)
    t0 = time.monotonic()
    estimator.nan = True
    t_stop = wait_until(lambda: recorder.first_stop_after(t0), 2.0, "a stop after NaN odometry")
    assert t_stop - t0 < 0.1, f"stop {1e3 * (t_stop - t0):.0f} ms after the NaN odometry"
    with pytest.raises(CarFault, match="non-finite odometry"):
        car.state()
    estimator.nan = False
    time.sleep(0.05)
    with pytest.raises(CarFault):  # the fault holds until wait_ready() saw good odometry again
        car.send(0.1, 2.0)
    car.wait_ready()
    assert car.state().x == 0.0 and car.fault is None
    car.send(0.1, 2.0)


def test_stale_odometry_stops_the_car_within_the_limit(setup):
    car, estimator, recorder = setup
    limit = car.cfg.stale_odom_s
    for _ in range(3):  # a stall of this shared machine just before the pause trips the car early: retry
        _healthy(car, estimator)
        estimator.paused = True
        t0 = time.monotonic()
        with pytest.raises(CarFault, match="ms old"):
            for _ in range(40):  # the control loop keeps sending while the estimator stalls
                car.send(0.1, 2.0)
                time.sleep(0.025)
        t_stop = wait_until(lambda: recorder.first_stop_after(t0), 2.0, "a stop after stale odometry")
        late = t_stop - estimator.last_publish
        if late > limit - 0.02:
            break
    assert limit - 0.02 < late < limit + 0.08, f"stop {1e3 * late:.0f} ms after the last odometry"
    with pytest.raises(CarFault, match="ms old"):
        car.state()
    time.sleep(0.1)
    assert all((s, v) == (0.0, 0.0) for _, s, v in recorder.since(t_stop)), "commands went out during the fault"


def test_no_commands_from_the_control_loop_stop_the_car(setup):
    car, estimator, recorder = setup
    for _ in range(3):  # a stall of this shared machine can stop the car for stale odometry first: retry
        _healthy(car, estimator)
        car.send(0.1, 2.0)
        t0 = time.monotonic()
        t_stop = wait_until(lambda: recorder.first_stop_after(t0), 2.0, "a stop after the command timeout")
        if car.fault is None:
            break
    assert car.fault is None
    assert car.cfg.command_timeout_s - 0.01 < t_stop - t0 < car.cfg.command_timeout_s + 0.08


def test_sigterm_leaves_a_stop_as_the_last_command(setup, tmp_path):
    """A driving process killed with SIGTERM (as a supervisor does) publishes a stop on its way out."""
    _, estimator, recorder = setup
    estimator.paused = estimator.nan = False
    script = tmp_path / "drive.py"
    script.write_text(textwrap.dedent(f"""
        import time
        from envs.car import CarFault
        from envs.ros.car import RosCar
        from envs.ros.config import RosConfig
        car = RosCar(RosConfig(node_name="sigterm_car", domain_id={DOMAIN}, wait_for_scan=False, wait_for_data_s=30))
        print("driving", flush=True)
        while True:
            try:
                car.send(0.2, 3.0)
            except CarFault:  # a loaded machine can stall the estimator: wait for it as a driver loop does
                car.wait_ready()
            time.sleep(0.025)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout.readline().strip() == "driving", proc.stdout.read()
        t0 = time.monotonic()
        wait_until(lambda: any(c[2] == 3.0 for c in recorder.since(t0)), 10.0, "the process's commands")
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 128 + signal.SIGTERM
    finally:
        proc.kill()
    wait_until(lambda: recorder.first_stop_after(t_term), 2.0, "the final stop")
    time.sleep(0.2)
    last = recorder.since(t0)[-1]
    assert (last[1], last[2]) == (0.0, 0.0)


def test_close_publishes_a_final_stop(ros):  # noqa: F811
    from envs.ros.car import RosCar
    from envs.ros.config import RosConfig

    domain = DOMAIN + 1
    estimator, recorder = FakeEstimator(domain), DriveRecorder(domain)
    try:
        car = RosCar(RosConfig(domain_id=domain, wait_for_scan=False, wait_for_data_s=30.0))
        car.send(0.3, 4.0)
        car.close()
        car.close()  # idempotent
        wait_until(lambda: len(recorder.commands) >= 2, 5.0, "two commands")
        time.sleep(0.2)
        assert [(s, v) for _, s, v in recorder.commands] == [pytest.approx((0.3, 4.0)), (0.0, 0.0)]
    finally:
        recorder.close()
        estimator.close()
