"""The base controllers hold on circuits they were not tuned on: PP, MAP and FTG with their committed
parameters drive clean flying laps (the protocol's and the tuning's laps; the standing-start lap is not one) on
generated circuits of 45-400 m (seeds outside the tuning set of ``pipeline.tune --generated``), at nominal grip and
at -10 % grip (the controller keeps its nominal model)."""
from __future__ import annotations

import dataclasses
import functools

import pytest

from controllers import make_controller
from envs.sim import SimCar, SimEffects, VehicleParams, load_tires
from envs.world import make_track
from pipeline.runs.protocol import drive
from rl_env.factory import generated_track, group_config

VEH = VehicleParams()
TURBO = load_tires("turbo")
CIRCUITS = ["21:45", "22:150", "23:400"]


@functools.cache
def circuit(spec: str):
    return make_track(generated_track(spec), TURBO)


@pytest.mark.slow
@pytest.mark.parametrize("mu_scale", [1.0, 0.9])
@pytest.mark.parametrize("spec", CIRCUITS)
@pytest.mark.parametrize("name", ["pp", "map", "ftg"])
def test_base_controllers_drive_clean_laps_on_unseen_circuits(name, spec, mu_scale):
    track = circuit(spec)
    ctrl = make_controller(group_config("controller", name), track, VEH, "turbo")
    car = SimCar(track, VEH, dataclasses.replace(TURBO, mu=TURBO.mu * mu_scale), SimEffects(), seed=0)
    trace = drive(car, ctrl, track, until=lambda laps: len(laps) >= 4, max_time=4 * track.length)
    flying = [lap for lap in trace.laps if not lap.standing_start]
    assert len(flying) == 3, f"{name} drove {len(flying)} flying laps in {4 * track.length:.0f} s"
    assert [lap.violations for lap in flying] == [0, 0, 0]
