"""Task-policy helpers that are pure functions of what a node heard."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from manet_mesh.control.policy import Heard, Tuning, predicted

coord = st.floats(-100.0, 100.0)
speed = st.floats(-1.0, 1.0)


@given(coord, coord, speed, speed, st.floats(0.0, 50.0))
def test_a_pose_of_age_zero_is_used_as_heard(x: float, y: float, vx: float, vy: float,
                                              t: float) -> None:
    known = {3: Heard((x, y), (vx, vy), t, True)}
    assert predicted(known, t, 1.0) == known


def test_an_old_pose_is_dead_reckoned_with_its_velocity() -> None:
    known = {1: Heard((10.0, 0.0), (1.0, -0.5), 4.0), 2: Heard((0.0, 0.0), (0.0, 0.0), 4.3)}
    got = predicted(known, 4.35, 1.0)
    assert got[1].pos == pytest.approx((10.35, -0.175))
    assert got[1].t == 4.0 and got[1].vel == (1.0, -0.5)  # the age itself is still known
    assert got[2].pos == pytest.approx((0.0, 0.0))


def test_dead_reckoning_stops_at_the_horizon() -> None:
    known = {1: Heard((0.0, 0.0), (1.0, 0.0), 0.0)}
    assert predicted(known, 5.0, 1.0)[1].pos == pytest.approx((1.0, 0.0))


def test_the_literal_paper_uses_poses_as_heard() -> None:
    known = {1: Heard((0.0, 0.0), (1.0, 0.0), 0.0)}
    assert predicted(known, 0.5, Tuning.literal().predict_horizon) == known
