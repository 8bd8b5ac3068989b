"""Planar geometry: closest points, distances, segment crossings (scalar vs vectorised)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from manet_mesh.geometry import (
    as_segment_array,
    closest_point_on_segment,
    moves_cross_segments,
    point_segment_distances,
    segments_cross,
)

coord = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
segment = st.tuples(coord, coord, coord, coord)
grid = st.integers(min_value=-4, max_value=4)  # small integers: exact arithmetic, many
grid_segment = st.tuples(grid, grid, grid, grid)  # collinear/touching/degenerate cases


def _orient(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _cross_via_moves(p: tuple[float, ...], q: tuple[float, ...]) -> bool:
    hit = moves_cross_segments(np.array([p[:2]]), np.array([p[2:]]), np.array([q]))
    assert hit.shape == (1, 1)
    return bool(hit[0, 0])


# -- closest point / distances -------------------------------------------------------------


@given(coord, coord, segment)
def test_closest_point_matches_brute_force_sampling(px: float, py: float, seg: tuple) -> None:
    ax, ay, bx, by = seg
    cx, cy, d = closest_point_on_segment(px, py, seg)
    s = np.linspace(0.0, 1.0, 20001)
    xs, ys = ax + s * (bx - ax), ay + s * (by - ay)
    brute = float(np.min(np.hypot(xs - px, ys - py)))
    step = math.hypot(bx - ax, by - ay) / 20000
    # The exact minimum is below every sample, and within one sample step of the best one.
    assert d <= brute + 1e-9
    assert d >= brute - step - 1e-9
    # The returned point is on the segment and the distance is the distance to it.
    assert d == pytest.approx(math.hypot(px - cx, py - cy), abs=1e-12)
    assert abs(_orient((ax, ay), (bx, by), (cx, cy))) <= 1e-7 * (1 + abs(ax) + abs(bx)) ** 2
    assert min(ax, bx) - 1e-9 <= cx <= max(ax, bx) + 1e-9
    assert min(ay, by) - 1e-9 <= cy <= max(ay, by) + 1e-9


def test_closest_point_cases() -> None:
    seg = (0.0, 0.0, 10.0, 0.0)
    assert closest_point_on_segment(5.0, 3.0, seg) == pytest.approx((5.0, 0.0, 3.0))
    assert closest_point_on_segment(-3.0, 4.0, seg) == pytest.approx((0.0, 0.0, 5.0))  # clamp a
    assert closest_point_on_segment(13.0, -4.0, seg) == pytest.approx((10.0, 0.0, 5.0))  # b
    assert closest_point_on_segment(7.0, 0.0, seg) == pytest.approx((7.0, 0.0, 0.0))  # on it
    # A degenerate (zero-length) segment is its point.
    assert closest_point_on_segment(4.0, 5.0, (1.0, 1.0, 1.0, 1.0)) == pytest.approx(
        (1.0, 1.0, 5.0)
    )


@given(
    st.lists(st.tuples(coord, coord), min_size=1, max_size=6),
    st.lists(segment, min_size=0, max_size=5),
)
def test_vectorised_distances_match_scalar(points: list, segs: list) -> None:
    d = point_segment_distances(np.array(points), as_segment_array(segs))
    assert d.shape == (len(points), len(segs))
    for i, (px, py) in enumerate(points):
        for j, seg in enumerate(segs):
            assert d[i, j] == pytest.approx(
                closest_point_on_segment(px, py, seg)[2], rel=1e-9, abs=1e-9
            )


def test_distances_shapes_and_single_point() -> None:
    walls = as_segment_array([(0.0, 0.0, 10.0, 0.0), (0.0, 5.0, 0.0, 5.0)])
    assert as_segment_array([]).shape == (0, 4)
    assert point_segment_distances(np.zeros((3, 2)), as_segment_array([])).shape == (3, 0)
    d = point_segment_distances(np.array([3.0, 4.0]), walls)  # one point, flat
    assert d.shape == (1, 2)
    assert d[0] == pytest.approx([4.0, math.hypot(3.0, 1.0)])


# -- segments_cross ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("p", "q", "expected"),
    [
        ((0, 0, 10, 10), (0, 10, 10, 0), True),  # proper crossing (an X)
        ((0, 0, 10, 0), (5, 0, 5, 5), True),  # T: q's endpoint on p's interior
        ((0, 0, 10, 0), (10, 0, 15, 5), True),  # endpoints touch
        ((0, 0, 10, 0), (5, 1, 5, 5), False),  # T that stops short
        ((0, 0, 10, 0), (0, 1, 10, 1), False),  # parallel, apart
        ((0, 0, 10, 0), (5, 0, 15, 0), True),  # collinear, overlapping
        ((0, 0, 10, 0), (2, 0, 3, 0), True),  # collinear, contained
        ((0, 0, 10, 0), (11, 0, 15, 0), False),  # collinear, disjoint
        ((3, 3, 3, 0), (3, -4, 3, 0), True),  # collinear, end to end (found by hypothesis)
        ((0, 0, 10, 10), (11, 11, 12, 12), False),  # collinear diagonal, disjoint
        ((0, 0, 1, 1), (3, 0, 0, 3), False),  # would cross only if p were longer
        ((5, 0, 5, 0), (0, 0, 10, 0), True),  # a point on the segment
        ((5, 1, 5, 1), (0, 0, 10, 0), False),  # a point off it
    ],
)
def test_segments_cross_known_cases(p: tuple, q: tuple, expected: bool) -> None:
    p, q = tuple(map(float, p)), tuple(map(float, q))
    assert segments_cross(p, q) is expected
    assert segments_cross(q, p) is expected  # symmetric
    # reversing either segment's direction changes nothing
    assert segments_cross((p[2], p[3], p[0], p[1]), q) is expected
    assert _cross_via_moves(p, q) is expected


# -- moves_cross_segments vs segments_cross ------------------------------------------------


@given(grid_segment, grid_segment)
def test_moves_cross_agrees_with_segments_cross_on_grid(p: tuple, q: tuple) -> None:
    """Small integer coordinates: exact, and rich in collinear/touching/degenerate cases."""
    p, q = tuple(map(float, p)), tuple(map(float, q))
    assert _cross_via_moves(p, q) == segments_cross(p, q)


@given(segment, segment)
def test_moves_cross_agrees_with_segments_cross_generic(p: tuple, q: tuple) -> None:
    a, b, c, d = p[:2], p[2:], q[:2], q[2:]
    scale = 1.0 + max(map(abs, (*p, *q)))
    # Keep away from the measure-zero near-touching configurations where the two formulas
    # may legitimately round differently; exact degenerate cases are the grid test's job.
    assume(
        min(
            abs(_orient(a, b, c)),
            abs(_orient(a, b, d)),
            abs(_orient(c, d, a)),
            abs(_orient(c, d, b)),
        )
        > 1e-6 * scale**2
    )
    assert _cross_via_moves(p, q) == segments_cross(p, q)


def test_moves_cross_batch_shape_and_entries() -> None:
    starts = np.array([[0.0, -1.0], [20.0, -1.0], [5.0, 5.0]])
    ends = np.array([[0.0, 1.0], [20.0, 1.0], [5.0, 5.0]])
    walls = as_segment_array([(-5.0, 0.0, 5.0, 0.0), (15.0, 0.0, 25.0, 0.0)])
    hits = moves_cross_segments(starts, ends, walls)
    assert hits.shape == (3, 2)
    assert hits.tolist() == [[True, False], [False, True], [False, False]]


# -- tiny moves: jitter is not a crossing --------------------------------------------------

tiny_len = st.sampled_from([0.0, 1e-300, 1e-200, 1e-17, 1e-15, 1e-13, 1e-12, 1e-9, 1e-6])


@given(coord, coord, st.floats(0.0, 2 * math.pi), tiny_len, segment)
def test_tiny_move_far_from_wall_is_not_a_crossing(
    x: float, y: float, angle: float, length: float, wall: tuple
) -> None:
    assume(closest_point_on_segment(x, y, wall)[2] >= 1e-3)
    end = (x + length * math.cos(angle), y + length * math.sin(angle))
    assert not _cross_via_moves((x, y, *end), wall)


@pytest.mark.parametrize("jitter", [0.0, 1e-17, 1e-16, 1e-15, 1e-14, 1e-13, 1e-12])
@pytest.mark.parametrize("slope", [0.0, 1e-3, 0.05, -0.04])
def test_resting_node_jitter_beside_far_parallel_wall(jitter: float, slope: float) -> None:
    """Regression: a node resting beside a wall (here 50 m off it, level with its middle),
    jittering by ~1e-15 m almost along the wall, used to be flagged as crossing it."""
    start = np.array([[3.0, 7.0]])
    end = start + jitter * np.array([[1.0, slope]])
    walls = as_segment_array([(-10.0, 57.0, 10.0, 57.0), (-10.0, -43.0, 10.0, -42.0)])
    assert not moves_cross_segments(start, end, walls).any()


def test_zero_move_on_the_wall_touches_it() -> None:
    """Consistent with segments_cross (closed segments): a node sitting on a wall touches it."""
    walls = as_segment_array([(0.0, 0.0, 10.0, 0.0)])
    on = np.array([[4.0, 0.0]])
    off = np.array([[4.0, 0.5]])
    assert moves_cross_segments(on, on, walls)[0, 0]
    assert not moves_cross_segments(off, off, walls)[0, 0]
    assert segments_cross((4.0, 0.0, 4.0, 0.0), (0.0, 0.0, 10.0, 0.0))
