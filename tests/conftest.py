"""Shared fixtures (built-in tracks and tires, loaded once per session) and how the suite runs on pytest-xdist
workers: the ROS tests on one worker, the `alone` tests with nothing beside them, the fault-injection log in the summary."""
from __future__ import annotations

import fcntl

import pytest

from envs.sim import load_tires
from envs.tracks import load_track


@pytest.fixture(scope="session")
def turbo():
    return load_tires("turbo")


@pytest.fixture(scope="session")
def c_track(turbo):
    return load_track("c_track", tires=turbo)



@pytest.fixture(scope="session")
def y_track(turbo):
    return load_track("y_track", tires=turbo)


ROS_FILES = ("test_ros_", "test_safety_ros")  # the tests that start DDS participants (rclpy)


def pytest_collection_modifyitems(items):
    """Under pytest-xdist (``-n``), the ROS tests run one after another on one worker: each starts DDS
    participants on its own domain, but two at a time on 2 cores would miss their wall-clock deadlines."""
    for item in items:
        if item.path.name.startswith(ROS_FILES):
            item.add_marker(pytest.mark.xdist_group("ros"))


@pytest.fixture(autouse=True)
def _alone_if_marked(request, tmp_path_factory):
    """Under pytest-xdist, a test marked ``alone`` (tight wall-clock deadlines or rates) runs with no
    test on another worker beside it. A turnstile of two file locks in the session's shared temp directory: the
    marked test holds the turnstile, so no test starts, and waits for the running ones to finish."""
    if not hasattr(request.config, "workerinput"):  # not an xdist worker: nothing runs beside any test
        yield
        return
    root = tmp_path_factory.getbasetemp().parent  # shared by the workers of one session
    with open(root / "turnstile.lock", "a") as turnstile, open(root / "running.lock", "a") as running:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        if request.node.get_closest_marker("alone"):
            fcntl.flock(running, fcntl.LOCK_EX)
            yield
        else:
            fcntl.flock(running, fcntl.LOCK_SH)
            fcntl.flock(turnstile, fcntl.LOCK_UN)
            yield
    # closing the files released both locks


def pytest_terminal_summary(terminalreporter, config):
    """The fault-injection test's kills, listed in the output of every run that ran it (the test
    records them as a user property, which pytest-xdist carries from its worker to this process)."""
    for report in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get("failed", []):
        log = dict(getattr(report, "user_properties", [])).get("fault_injection_log")
        if report.when == "call" and log:
            terminalreporter.section("fault injection: kills and resumes (tests/test_crash_resume.py)")
            for line in log:
                terminalreporter.write_line(line)
