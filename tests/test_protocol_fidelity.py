"""The paper's protocol: the heading filter widens only after a successful lap, and a deployment
measures the policy alone (curricula frozen, a heading-filter stop voids its lap and is counted)."""
from __future__ import annotations

import csv
import math
from types import SimpleNamespace

import numpy as np
import pytest

from envs.laps import Lap
from pipeline.runs.protocol import deploy_policy, deployment_metrics, write_laps_csv
from rl_env.env import Curricula
from rl_env.factory import default_config, make_rl_env

EPS = 0.05
PSI0 = math.pi / 6


def lap(violations: int = 0, filter_stops: int = 0, agent: int | None = None) -> SimpleNamespace:
    """A tick that completes a lap with the given faults; ``agent`` of the ``violations`` were the agent's
    (default: all), the others its recoveries'."""
    agent = violations if agent is None else agent
    return SimpleNamespace(lap=Lap(0, 0.0, 10.0, 0.0, violations, 8.0, False, filter_stops, agent),
                           state=SimpleNamespace(t=10.0))


@pytest.fixture(scope="module")
def env():
    return make_rl_env(default_config(["controller=pp"]), seed=0)


def test_the_heading_filter_widens_only_after_a_successful_lap(env, tmp_path):
    env.curricula = Curricula(PSI0, 1.0)
    # clean, violation, filter stop, clean, clean: +eps only for the clean ones
    expected = [PSI0 + EPS, PSI0 + EPS, PSI0 + EPS, PSI0 + 2 * EPS, PSI0 + 3 * EPS]
    for tick, want in zip([lap(), lap(violations=1), lap(filter_stops=1), lap(), lap()], expected):
        env._on_lap(tick)
        assert env.curricula.psi_filter == pytest.approx(want)
    for _ in range(40):  # bounded by the paper's pi/2
        env._on_lap(lap())
    assert env.curricula.psi_filter == pytest.approx(math.pi / 2)


def test_the_e2e_speed_curriculum_counts_laps_without_a_boundary_violation():
    """The paper: alpha rises "as soon as the agent completes three consecutive laps without track-boundary
    violation"; a heading-filter stop does not break the streak (psi_filter's rule is stricter, above)."""
    e2e = make_rl_env(default_config(["controller=none"]), seed=0)
    e2e.curricula = Curricula(PSI0, 1.0)
    for tick in [lap(), lap(), lap(violations=1), lap(filter_stops=1), lap(filter_stops=2)]:  # the violation breaks it
        e2e._on_lap(tick)
    assert e2e.curricula.alpha == 1.0 and e2e.curricula.clean_streak == 2
    assert e2e.curricula.psi_filter == pytest.approx(PSI0 + 2 * EPS)  # widened by the two successful laps only
    e2e._on_lap(lap(filter_stops=1))
    assert e2e.curricula.alpha == 1.5 and e2e.curricula.clean_streak == 0
    # the recovery controller clipping a boundary while the agent is switched off is not the agent's violation
    for tick in [lap(violations=1, filter_stops=1, agent=0), lap(violations=2, filter_stops=2, agent=0), lap()]:
        e2e._on_lap(tick)
    assert e2e.curricula.alpha == 2.0 and e2e.curricula.psi_filter == pytest.approx(PSI0 + 3 * EPS)


def test_a_deployment_freezes_the_curricula_and_counts_filter_stops(tmp_path):
    """A heading filter narrower than the base controller's own heading errors: the deployment stops the
    agent on every lap; each of those laps is void (not clean), n_filter counts the stops, and the
    curricula stay where training left them."""
    frozen = make_rl_env(default_config(["controller=pp"]), seed=0, curricula=Curricula(0.01, 1.0), frozen=True)
    trace, metrics = deploy_policy(frozen, lambda obs: np.zeros(2, np.float32), clean_laps=1, max_laps=2, max_time=120)
    flying = [x for x in trace.laps if not x.standing_start]
    assert len(flying) == 2 and all(x.filter_stops > 0 and not x.clean for x in flying)
    assert metrics["n_filter"] == sum(x.filter_stops for x in flying) and metrics["laps_clean"] == 0
    assert not metrics["complete"]
    assert frozen.curricula.psi_filter == 0.01 and frozen.curricula.laps == 0
    write_laps_csv(tmp_path / "laps.csv", trace)
    rows = list(csv.DictReader(open(tmp_path / "laps.csv")))
    assert [int(r["filter_stops"]) for r in rows if r["standing_start"] == "0"] == [x.filter_stops for x in flying]


def test_metrics_count_filter_stops_up_to_the_last_clean_lap():
    laps = [Lap(0, 0, 1, 0, 0, 8, True), Lap(1, 1, 2, 0, 0, 8, False, 2), Lap(2, 2, 3, 0, 0, 8, False),
            Lap(3, 3, 4, 0, 1, 8, False), Lap(4, 4, 5, 0, 0, 8, False), Lap(5, 5, 6, 0, 0, 8, False, 1)]
    m = deployment_metrics(laps, clean_target=2)
    assert (m["n_filter"], m["n_bound"], m["n_laps"], m["laps_clean"]) == (2, 1, 4, 2)
