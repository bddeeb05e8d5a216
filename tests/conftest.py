"""Shared fixtures: built-in tracks and tires are loaded once per session."""
from __future__ import annotations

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


def pytest_terminal_summary(terminalreporter, config):
    """The fault-injection test's kills, listed in the output of every run that ran it."""
    log = getattr(config, "fault_injection_log", None)
    if log:
        terminalreporter.section("fault injection: kills and resumes (tests/test_crash_resume.py)")
        for line in log:
            terminalreporter.write_line(line)
