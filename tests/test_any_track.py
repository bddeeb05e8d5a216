"""The base controllers hold on circuits they were not tuned on: PP, MAP and FTG with their committed
parameters drive clean flying laps (the protocol's and the tuning's laps; the standing-start lap is not one) on
generated circuits of 45-400 m (seeds outside the tuning set of ``pipeline.tune --generated``), at nominal grip and
at -10 % grip (the controller keeps its nominal model; there, one lap lost to a spin at the grip limit is
allowed if the laps after it are clean)."""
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
    violations = [lap.violations for lap in flying]
    if mu_scale == 1.0:
        assert violations == [0, 0, 0]
    else:
        # At -10 % grip the plan runs at 94 % of the grip: a spin at corner entry under braking can happen
        # (MAP, 22:150: 1 of 10 simulator seeds, and which one depends on the machine's floating point).
        # What the protocol needs: at most one lap lost to it, and clean laps after it (the car recovers).
        assert sum(v > 0 for v in violations) <= 1 and violations[-1] == 0, violations


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["24:40", "25:60"])
def test_map_drives_clean_laps_on_tight_cornered_circuits(spec):
    """corners=tight (pretrain.tracks.corners): the pretraining's base controller holds on lab-track corners."""
    track = make_track(generated_track(spec, width_scale=0.75, corners="tight"), TURBO)
    ctrl = make_controller(group_config("controller", "map"), track, VEH, "turbo")
    car = SimCar(track, VEH, TURBO, SimEffects(), seed=0)
    trace = drive(car, ctrl, track, until=lambda laps: len(laps) >= 4, max_time=4 * track.length)
    assert [lap.violations for lap in trace.laps if not lap.standing_start] == [0, 0, 0]
