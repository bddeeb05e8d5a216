"""pipeline.headroom: the lap time the grip margin leaves on a track, the bound of the speed-profile gain."""
from __future__ import annotations

import numpy as np
import pytest

from envs.tracks.raceline import VelocityLimits, generate_raceline
from envs.tracks.track import Track
from pipeline.headroom import headroom


def circle(radius: float) -> Track:
    a = np.linspace(0.0, 2 * np.pi, int(2 * np.pi * radius / 0.2), endpoint=False)
    table = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, 1.0), np.full_like(a, 1.0)])
    return Track("circle", table, generate_raceline(table, VelocityLimits(a_lat_max=6.0)))


def test_corner_limited_lap_gains_the_square_root_of_the_margin_and_a_top_speed_lap_nothing():
    tight = headroom(circle(5.0), a_lat_max=6.0, margin=0.85, v_max=10.0)  # 5.7 m radius: 5.4 m/s, below v_max
    assert tight["gain"] == pytest.approx(np.sqrt(0.85) - 1.0, abs=2e-3) and tight["top_speed_share"] == 0.0
    wide = headroom(circle(40.0), a_lat_max=6.0, margin=0.85, v_max=10.0)  # 15 m/s on the circle: at v_max
    assert wide["gain"] == pytest.approx(0.0, abs=1e-6) and wide["top_speed_share"] == pytest.approx(1.0)
