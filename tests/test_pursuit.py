"""Pure Pursuit and MAP steering: the look-ahead geometry's corner cases and a wrong-way start."""
from __future__ import annotations

import math

import pytest

from controllers import make_controller
from controllers.base import MAX_STEER
from envs.car import CarState
from envs.sim import VehicleParams

VEH = VehicleParams()


def on_line_facing(track, s: float, turn: float, v: float) -> CarState:
    """A car on the raceline at ``s``, its heading ``turn`` rad from the raceline's, driving at ``v``."""
    x, y, heading, _ = track.raceline.curve.at(s)
    return CarState(0.0, x, y, heading + turn, v, 0.0, 0.0)


def settled_steer(controller, st: CarState) -> float:
    """The steering command once the 40 Hz rate limit has caught up."""
    for _ in range(5):
        steer, _ = controller(st, None)
    return steer


@pytest.mark.parametrize("name", ["pp", "map"])
def test_a_lookahead_point_behind_the_car_asks_for_the_tightest_turn_towards_it(c_track, name):
    """Facing the wrong way (a spun car), sin(eta) is near 0: the plain laws would drive straight
    on, away from the line. The car must turn towards the point as tightly as its steering law
    turns for a point abeam at the minimum look-ahead distance (PP: full lock; MAP: the grip limit)."""
    ctrl = make_controller({"name": name}, c_track, VEH, "turbo")
    st = on_line_facing(c_track, 20.0, math.pi - 0.1, 2.0)  # the look-ahead point behind, to the right
    behind = settled_steer(ctrl, st)
    tightest = max(ctrl.steering(-math.pi / 2, ctrl.p.lookahead_min, st.v_x), -MAX_STEER)
    assert behind == pytest.approx(tightest) and behind < -0.3
    ctrl.reset()
    left = settled_steer(ctrl, on_line_facing(c_track, 20.0, -(math.pi - 0.5), 2.0))  # behind, to the left
    assert left > 0.3
    ctrl.reset()
    assert abs(settled_steer(ctrl, on_line_facing(c_track, 20.0, 0.0, 2.0))) < 0.15  # on the line: the curve alone
