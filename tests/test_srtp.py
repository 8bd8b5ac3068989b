"""SRTP inverse kinematics: damped inverse, prioritised composition (eq. 8), activation."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from manet_mesh.control import srtp
from manet_mesh.control.srtp import compose, damped_solve, saturate, solve
from manet_mesh.control.tasks import DistanceTask, PositionTask, Row

FloatArray = NDArray[np.float64]

comp = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False)
rate = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False, allow_infinity=False)
row = st.builds(Row, comp, comp, rate)


def as_arrays(rows: Sequence[Row]) -> tuple[FloatArray, FloatArray]:
    return (
        np.array([[r.jx, r.jy] for r in rows], dtype=np.float64).reshape(-1, 2),
        np.array([r.rate for r in rows], dtype=np.float64),
    )


def eq8_reference(levels: Sequence[tuple[FloatArray, FloatArray]]) -> FloatArray:
    """Eq. (8) taken literally, for any number of dof and levels (exact pseudoinverses):

    v = v_1 + N_1 [v_2 + N_2 [v_3 + ...]],  v_i = J_i^+ rate_i,  N_i = I - J_i^+ J_i.
    """
    n = levels[0][0].shape[1]
    acc = np.zeros(n)
    for J, r in reversed(levels):
        pinv = np.linalg.pinv(J)
        acc = pinv @ r + (np.eye(n) - pinv @ J) @ acc
    return acc


def gain_bound() -> float:
    """Sound bound on ||damped_solve(rows)|| / ||rate||_2 derived from srtp's constants.

    Along a singular direction with singular value s, the code's gain is
    f(s) = s / (s^2 + damp(s)) with damp(s) = lambda^2 (1 - s^2/eps^2) for s < eps, else 0.
    For s >= eps, f <= 1/eps.  For s < eps the denominator is s^2 (1 - lambda^2/eps^2) +
    lambda^2: if lambda >= eps it is >= eps^2 and f <= s/eps^2 < 1/eps; otherwise AM-GM gives
    f <= 1 / (2 lambda sqrt(1 - lambda^2/eps^2)).  ||v||^2 = sum_i f(s_i)^2 (u_i . rate)^2.
    """
    eps, lam = srtp.SINGULAR_EPS, srtp.DAMPING_MAX
    f = 1.0 / eps
    if lam < eps:
        f = max(f, 1.0 / (2.0 * lam * math.sqrt(1.0 - lam**2 / eps**2)))
    return f


# -- damped_solve --------------------------------------------------------------------------


@given(st.lists(row, min_size=1, max_size=3))
@example(rows=[Row(1.0, 0.0, 2.0)])
@example(rows=[Row(1e-9, 1.0, 1.0)])  # a unit row tilted 1e-9 rad off the y axis
@example(rows=[Row(0.6, -0.8, 1.0), Row(-0.6000000000000031, -0.7999999999999977, -0.5)])
def test_damped_solve_is_pinv_when_well_conditioned(rows: list[Row]) -> None:
    J, r = as_arrays(rows)
    sv = np.linalg.svd(J, compute_uv=False)
    rank = len(rows) if len(rows) < 2 else 2
    # every singular value that exists is away from the damping zone (s < SINGULAR_EPS)
    assume(sv[:rank].min() > 1.01 * srtp.SINGULAR_EPS)
    expected = np.linalg.pinv(J) @ r
    got = np.array(damped_solve(rows))
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-9), (got, expected)


MIRROR_CASES = [
    # node at (0, 0), two neighbours mirror-symmetric above it, one off by float jitter:
    # rows are the distance Jacobians (unit vectors away from each neighbour)
    ((-3.0, 4.0), (3.0 + 2.4e-14, 4.0)),
    ((-2.0, 5.0), (2.0 + 1.6e-14, 5.0)),
    ((-3.0, 8.0), (3.0 + 4.4e-14, 8.0)),
]


@pytest.mark.parametrize(("q1", "q2"), MIRROR_CASES)
def test_damped_solve_is_pinv_for_mirror_symmetric_rows(q1: tuple, q2: tuple) -> None:
    """Two unit rows mirrored about the y axis: J^T J is diagonal up to ~1e-15 off-diagonal
    with a < c, a perfectly well-conditioned J (singular values ~0.5 and ~1.3)."""
    p = (0.0, 0.0)
    t1 = DistanceTask("n1", q1, 0.0, 16.0, 0.5)
    t2 = DistanceTask("n2", q2, 0.0, 16.0, 0.5)
    rows = [Row(*t1.jacobian(p), 1.0), Row(*t2.jacobian(p), -0.5)]
    J, r = as_arrays(rows)
    assert np.linalg.svd(J, compute_uv=False).min() > 0.4
    got = np.array(damped_solve(rows))
    assert np.allclose(J @ got, r, atol=1e-9), f"J v = {J @ got}, wanted {r}"
    assert np.allclose(got, np.linalg.pinv(J) @ r, atol=1e-9)


def _near_singular_rows(draw: st.DrawFn) -> list[Row]:
    kind = draw(st.sampled_from(["rank1", "tiny", "zero", "antiparallel"]))
    n = draw(st.integers(1, 3))
    ux, uy = draw(comp), draw(comp)
    rates = [draw(rate) for _ in range(n)]
    if kind == "zero":
        return [Row(0.0, 0.0, rt) for rt in rates]
    if kind == "antiparallel":
        return [Row(ux, uy, rates[0]), Row(-ux, -uy, rates[-1])]
    if kind == "tiny":  # every row small: the whole level is near singular
        scale = draw(st.sampled_from([1e-1, 1e-2, 1e-4, 1e-8, 1e-12, 1e-300]))
        return [Row(draw(comp) * scale, draw(comp) * scale, rt) for rt in rates]
    eps = draw(st.sampled_from([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3, 1e-2]))
    out = []
    for rt in rates:
        c = draw(st.floats(-3.0, 3.0))
        out.append(Row(c * ux + eps * draw(comp), c * uy + eps * draw(comp), rt))
    return out


near_singular_rows = st.composite(_near_singular_rows)()


@given(near_singular_rows)
def test_damped_solve_near_singular_is_finite_and_bounded(rows: list[Row]) -> None:
    _, r = as_arrays(rows)
    vx, vy = damped_solve(rows)
    assert math.isfinite(vx) and math.isfinite(vy)
    assert math.hypot(vx, vy) <= gain_bound() * float(np.linalg.norm(r)) * (1 + 1e-9) + 1e-12


def test_damped_solve_degenerate_cases() -> None:
    assert damped_solve([]) == (0.0, 0.0)
    assert damped_solve([Row(0.0, 0.0, 3.0)]) == (0.0, 0.0)
    # two antiparallel rows asking for the same rate conflict exactly: least squares is 0
    assert damped_solve([Row(1.0, 0.0, 2.0), Row(-1.0, 0.0, 2.0)]) == pytest.approx((0.0, 0.0))
    # a fully singular 1-row level is damped, not inverted: lambda_max^2 in the denominator
    s = 0.05
    v = damped_solve([Row(s, 0.0, 1.0)])
    assert v[1] == pytest.approx(0.0, abs=1e-15)
    assert v[0] == pytest.approx(
        s / (s**2 + srtp.DAMPING_MAX**2 * (1 - (s / srtp.SINGULAR_EPS) ** 2))
    )


# -- compose: null-space property ----------------------------------------------------------

ANGLES = [k * math.pi / 4 for k in range(8)]  # repeats make parallel rows likely


@st.composite
def level_rows(draw: st.DrawFn) -> list[Row]:
    out = []
    for _ in range(draw(st.integers(0, 3))):
        if draw(st.booleans()):
            a = draw(st.sampled_from(ANGLES))
            s = draw(st.sampled_from([-2.0, -1.0, 0.5, 1.0, 3.0]))
            out.append(Row(s * math.cos(a), s * math.sin(a), draw(rate)))
        else:
            out.append(draw(row))
    return out


def _clean_span(rows: Sequence[Row]) -> bool:
    """Stacked rows that span their directions unambiguously for srtp's rank test.

    compose() adds a row's direction to the constrained set when its residual against the
    directions above exceeds RANK_TOL * max(1, |row|), so rows at a tiny angle are merged on
    purpose (an ill-conditioned stack).  Well conditioned here: every nonzero row is clearly
    longer than RANK_TOL, and any two are either parallel (to rounding) or at an angle whose
    sine is at least twice the merge threshold.
    """
    tol = srtp.RANK_TOL
    vecs = [np.array([r.jx, r.jy]) for r in rows if (r.jx, r.jy) != (0.0, 0.0)]
    norms = [float(np.linalg.norm(u)) for u in vecs]
    if any(n <= 2 * tol for n in norms):
        return False
    for (a, na), (b, nb) in itertools.combinations(zip(vecs, norms, strict=True), 2):
        sine = abs(float(a[0] * b[1] - a[1] * b[0])) / (na * nb)
        if 1e-12 <= sine <= 2 * tol / min(1.0, na, nb):
            return False
    return True


@settings(max_examples=400)
@given(st.lists(level_rows(), min_size=3, max_size=5), st.integers(1, 4), level_rows())
@example(  # literal eq. (8) fails this one: N1 N2 v3 has a component along J2
    levels=[[Row(1.0, 0.0, 1.0)], [Row(1.0, 1.0, 1.0)], [Row(0.0, 1.0, 3.0)]],
    which=2,
    replacement=[Row(0.0, 1.0, -3.0)],
)
@example(  # level 2 parallel to level 1: the plane is still open for level 3 and below
    levels=[
        [Row(1.0, 1.0, 1.0)],
        [Row(-2.0, -2.0, 4.0)],
        [Row(1.0, 0.0, 2.0)],
        [Row(0.0, 1.0, 1.0)],
    ],
    which=2,
    replacement=[Row(0.6, 0.8, -5.0)],
)
def test_lower_levels_never_disturb_higher_ones(
    levels: list[list[Row]], which: int, replacement: list[Row]
) -> None:
    changed = 1 + (which - 1) % (len(levels) - 1)  # any level below the first
    other = [*levels[:changed], replacement, *levels[changed + 1 :]]
    v = np.array(compose(levels))
    w = np.array(compose(other))
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(w))
    scale = max(1.0, float(np.abs(v).max()), float(np.abs(w).max()))
    stacked: list[Row] = []
    for k in range(changed):
        stacked.extend(levels[k])
        if not levels[k] or not _clean_span(stacked):
            continue
        J, _ = as_arrays(levels[k])
        assert np.allclose(J @ v, J @ w, atol=1e-9 * scale), (k, J @ v, J @ w)


def test_three_levels_level_two_kept_when_level_one_is_parallel() -> None:
    """Level 2 parallel to level 1 adds no constraint; level 3 then acts only orthogonally."""
    levels = [
        [Row(1.0, 1.0, 1.0)],
        [Row(2.0, 2.0, 5.0)],
        [Row(1.0, 0.0, 3.0)],
        [Row(0.0, 1.0, -7.0)],
    ]
    v = np.array(compose(levels))
    assert v @ [1.0, 1.0] == pytest.approx(1.0)  # level 1 exact
    assert v @ [1.0, -1.0] == pytest.approx(3.0)  # level 3: along (1, -1) its pinv part
    # level 4 is in the null space of nothing: the plane is full after level 3
    assert compose(levels[:3]) == pytest.approx(tuple(v))


def test_compose_skips_empty_levels_and_fills_the_plane() -> None:
    v = compose([[], [Row(1.0, 0.0, 2.0)], [], [Row(0.0, 1.0, -1.0)], [Row(1.0, 1.0, 99.0)]])
    assert v == pytest.approx((2.0, -1.0))
    assert compose([]) == (0.0, 0.0)
    assert compose([[], []]) == (0.0, 0.0)


# -- compose vs literal eq. (8) ------------------------------------------------------------


@given(st.floats(0.0, 2 * math.pi), st.floats(0.2, 3.0), st.floats(0.2, 3.0), rate, rate)
def test_two_orthogonal_rows_equal_literal_eq8(
    theta: float, s1: float, s2: float, r1: float, r2: float
) -> None:
    j1 = np.array([math.cos(theta), math.sin(theta)]) * s1
    j2 = np.array([-math.sin(theta), math.cos(theta)]) * s2
    v1 = j1 * r1 / (j1 @ j1)  # J1^+ rate1
    v2 = j2 * r2 / (j2 @ j2)
    n1 = np.eye(2) - np.outer(j1, j1) / (j1 @ j1)
    literal = v1 + n1 @ v2
    got = compose([[Row(*j1, r1)], [Row(*j2, r2)]])
    assert np.allclose(got, literal, atol=1e-9)
    assert np.allclose(
        got, eq8_reference([(j1[None], np.array([r1])), (j2[None], np.array([r2]))]), atol=1e-9
    )


@given(st.lists(row, min_size=1, max_size=2), st.lists(row, min_size=1, max_size=3))
@example(top=[Row(1.0, 1.0, 1.0)], low=[Row(1.0, -2.0, 3.0)])
@example(top=[Row(0.0, 1.0, 0.0)], low=[Row(1.0840121487705088e-07, 1.0, 1.0)])
def test_compose_equals_reference_eq8_for_two_levels(top: list[Row], low: list[Row]) -> None:
    J1, r1 = as_arrays(top)
    J2, r2 = as_arrays(low)
    for J in (J1, J2):  # outside the damping zone, the two are the same formula
        sv = np.linalg.svd(J, compute_uv=False)
        assume(sv[: min(J.shape)].min() > 1.01 * srtp.SINGULAR_EPS)
    assume(_clean_span(top))  # and N1 is the exact projector of J1
    expected = eq8_reference([(J1, r1), (J2, r2)])
    assert np.allclose(compose([top, low]), expected, rtol=1e-8, atol=1e-8)


def test_reference_eq8_equals_compose_for_three_consecutively_orthogonal_levels() -> None:
    levels = [[Row(1.0, 0.0, 1.0)], [Row(0.0, 2.0, -1.0)], [Row(1.0, 1.0, 4.0)]]
    ref = eq8_reference([as_arrays(lv) for lv in levels])
    assert np.allclose(compose(levels), ref)


def test_reference_eq8_literal_lets_level_three_disturb_level_two() -> None:
    """Why the code uses augmented projectors: in 3 dof, literal eq. (8) with
    non-orthogonal J1, J2 changes J2 v when only level 3 changes (the reference is right,
    eq. (8) itself is not strictly prioritised beyond two levels)."""
    J1 = np.array([[1.0, 0.0, 0.0]])
    J2 = np.array([[1.0, 1.0, 0.0]])
    r1, r2 = np.array([1.0]), np.array([2.0])
    a = eq8_reference([(J1, r1), (J2, r2), (np.array([[0.0, 1.0, 0.0]]), np.array([0.0]))])
    b = eq8_reference([(J1, r1), (J2, r2), (np.array([[0.0, 1.0, 0.0]]), np.array([5.0]))])
    assert (J1 @ a)[0] == pytest.approx((J1 @ b)[0])  # level 1 is protected
    assert (J2 @ a)[0] != pytest.approx((J2 @ b)[0])  # level 2 is not


# -- saturate ------------------------------------------------------------------------------


@given(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), st.floats(1e-3, 10.0))
def test_saturate_caps_norm_and_keeps_direction(v: tuple, v_max: float) -> None:
    out = saturate(v, v_max)
    speed = math.hypot(*v)
    assert math.hypot(*out) <= v_max * (1 + 1e-12) or out == v
    if speed <= v_max:
        assert out == v
    else:
        assert math.hypot(*out) == pytest.approx(v_max)
        # same direction: parallel and not reversed
        assert out[0] * v[1] - out[1] * v[0] == pytest.approx(0.0, abs=1e-9 * speed)
        assert out[0] * v[0] + out[1] * v[1] > 0
    assert saturate((0.0, 0.0), 0.0) == (0.0, 0.0)


# -- solve: activation and barrier semantics -----------------------------------------------

K = 0.5  # CLIK gain [1/s]


def test_violated_comfort_zone_pulls_back_with_clik_rate() -> None:
    keep = DistanceTask("keep-prev", (0.0, 0.0), 0.0, 16.0, K)
    goal = PositionTask("goal", (40.0, 3.0), K)
    sol = solve([[keep], [goal]], (20.0, 0.0), v_max=10.0)
    assert sol.active == ("keep-prev", "goal")
    assert sol.v_raw[0] == pytest.approx(K * (16.0 - 20.0))  # back toward the neighbour
    assert sol.v_raw[1] == pytest.approx(K * 3.0)  # the goal keeps the orthogonal part
    # saturation only scales
    slow = solve([[keep], [goal]], (20.0, 0.0), v_max=1.0)
    assert math.hypot(*slow.v) == pytest.approx(1.0)
    assert slow.v_raw == sol.v_raw


def test_inside_comfort_zone_task_stays_off() -> None:
    keep = DistanceTask("keep-prev", (0.0, 0.0), 0.0, 16.0, K)
    goal = PositionTask("goal", (11.0, 0.0), K)  # moving out at 0.5 m/s, 6 m of margin
    sol = solve([[keep], [goal]], (10.0, 0.0), v_max=10.0)
    assert sol.active == ("goal",)
    assert sol.v_raw == pytest.approx((0.5, 0.0))


def _obstacle(q: tuple = (0.0, 0.0), lo: float = 10.0) -> DistanceTask:
    return DistanceTask("avoid-wall-0", q, lo, math.inf, K)


def test_obstacle_off_when_moving_away_or_slowly() -> None:
    p = (12.0, 0.0)
    away = solve([[_obstacle()], [PositionTask("goal", (30.0, 0.0), K)]], p, 10.0)
    assert away.active == ("goal",)
    # toward it at 0.5 m/s while the allowed approach rate is K * (12 - 10) = 1 m/s
    slow = solve([[_obstacle()], [PositionTask("goal", (11.0, 0.0), K)]], p, 10.0)
    assert slow.active == ("goal",)
    assert slow.v_raw == pytest.approx((-0.5, 0.0))


def test_obstacle_limits_a_fast_approach_to_the_clik_rate() -> None:
    p = (12.0, 0.0)
    sol = solve([[_obstacle()], [PositionTask("goal", (-30.0, 8.0), K)]], p, 10.0)
    assert sol.active == ("avoid-wall-0", "goal")
    assert sol.v_raw[0] == pytest.approx(K * (10.0 - 12.0))  # approach at exactly 1 m/s
    assert sol.v_raw[1] == pytest.approx(K * 8.0)  # sliding along is untouched


@given(st.floats(-40.0, 40.0), st.floats(-40.0, 40.0), st.floats(0.05, 1.0), st.floats(0.2, 3.0))
def test_barrier_never_crossed_in_discrete_time(
    gx: float, gy: float, T: float, v_max: float
) -> None:
    """Closed loop p += T v toward a goal behind a point obstacle: sigma never drops below lo
    (gain * T < 1, as the scenario loader enforces)."""
    assume(K * T < 1.0)
    lo = 5.0
    p = (12.0, 0.3)
    for _ in range(150):
        sol = solve([[_obstacle(lo=lo)], [PositionTask("goal", (gx, gy), K)]], p, v_max)
        p = (p[0] + T * sol.v[0], p[1] + T * sol.v[1])
        assert math.hypot(*p) >= lo - 1e-9


def test_obstacle_and_comfort_in_priority_order_report_active_names() -> None:
    p = (0.0, 0.0)
    wall = DistanceTask("avoid-wall-0", (0.0, -9.0), 10.0, math.inf, K)  # 1 m inside
    keep = DistanceTask("keep-prev", (0.0, 20.0), 0.0, 16.0, K)  # 4 m too far
    far = DistanceTask("avoid-3", (50.0, 50.0), 6.0, math.inf, K)  # irrelevant
    hold = PositionTask("goal", p, K)  # always active, asks for no motion
    sol = solve([[wall, far], [keep], [hold]], p, 10.0)
    # both push +y: held at its rate, the wall would slow keep-prev's 2 m/s to 0.5 m/s, and
    # keep-prev alone recedes from the wall faster than the wall asks: the wall is let go
    # (set-based tasks are inequalities), keep-prev governs y
    assert sol.active == ("keep-prev", "goal")
    assert sol.v_raw == pytest.approx((0.0, K * 4.0))
    # the wall on the other side: the two conflict, the wall wins, keep-prev is projected out
    wall = DistanceTask("avoid-wall-0", (0.0, 9.0), 10.0, math.inf, K)  # 1 m inside
    sol = solve([[wall, far], [keep], [hold]], p, 10.0)
    assert sol.active == ("avoid-wall-0", "keep-prev", "goal")
    assert sol.v_raw == pytest.approx((0.0, -0.5))


def test_a_task_held_at_its_bound_lets_go_when_a_lower_task_moves_deeper_into_its_band(
) -> None:
    """two-walls seed 2 (issue 12): a spare 15.504 m from its base-side neighbour, its
    keep-prev (<= 15.5) held it *at* 15.5 (rate -0.002 m/s) while its advance toward the same
    neighbour asked for -3.25 m/s: held as an equality, the bound forbade going deeper."""
    p = (0.0, 0.0)
    prev = (15.504, 0.0)
    keep = DistanceTask("keep-prev", prev, 0.0, 15.5, K)
    advance = DistanceTask("advance", prev, 0.0, 9.0, K)
    sol = solve([[keep], [advance]], p, 10.0)
    assert sol.active == ("advance",)
    assert sol.v_raw[0] == pytest.approx(K * (15.504 - 9.0))


@pytest.mark.parametrize(
    ("fallbacks", "expected"),
    [
        (((1.0, 0.0),), (K * 6.0, 0.0)),  # separates along the fallback at the CLIK rate K d_min
        (((1.0, 0.0), (-1.0, 0.0)), (0.0, 0.0)),  # exactly conflicting: least squares, no NaN
        (((0.0, 1.0), (1.0, 0.0)), (K * 6.0, K * 6.0)),
    ],
)
def test_coincident_obstacles_give_finite_output(fallbacks: tuple, expected: tuple) -> None:
    p = (3.0, 4.0)
    tasks = [DistanceTask(f"avoid-{i}", p, 6.0, math.inf, K, f) for i, f in enumerate(fallbacks)]
    for goal in (p, (-20.0, -30.0)):  # idle, or heading against every fallback direction
        sol = solve([tasks, [PositionTask("goal", goal, K)]], p, 1.5)
        assert all(math.isfinite(c) for c in (*sol.v, *sol.v_raw))
        assert math.hypot(*sol.v) <= 1.5 + 1e-12
        assert sol.active == (*(t.name for t in tasks), "goal")
        if goal == p:
            assert sol.v_raw == pytest.approx(expected)


def test_coincident_obstacle_stays_off_when_already_leaving_fast_enough() -> None:
    p = (3.0, 4.0)
    avoid = DistanceTask("avoid-0", p, 6.0, math.inf, K, (1.0, 0.0))
    sol = solve([[avoid], [PositionTask("goal", (10.0, 10.0), K)]], p, 1.5)
    assert sol.active == ("goal",)  # goal gives dsigma = 3.5 m/s >= K * 6 along the fallback
    assert sol.v_raw == pytest.approx((3.5, 3.0))


def test_feed_forward_escapes_an_approaching_body() -> None:
    """A body heading at us (q_rate) makes the idle node move away before the bound."""
    body = DistanceTask("avoid-2", (10.0, 0.0), 6.0, math.inf, K, (1.0, 0.0), (-3.0, 0.0))
    sol = solve([[body]], (0.0, 0.0), 10.0)
    # sigma = 10, allowed approach K * (6 - 10) = -2 m/s; the body alone gives -3 m/s
    assert sol.active == ("avoid-2",)
    jx = -1.0  # unit vector from the body to us
    dsigma = jx * sol.v_raw[0] + body.relative_rate((0.0, 0.0))
    assert dsigma == pytest.approx(K * (6.0 - 10.0))
