"""Task functions: Jacobians vs finite differences, coincident points, band activation."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from manet_mesh.control.tasks import DistanceTask, PositionTask

coord = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)
gain = st.floats(min_value=0.05, max_value=3.0)
H = 1e-5  # finite-difference step [m]


def central_gradient(
    f: Callable[[tuple[float, float]], float], p: tuple[float, float]
) -> tuple[float, float]:
    x, y = p
    return ((f((x + H, y)) - f((x - H, y))) / (2 * H), (f((x, y + H)) - f((x, y - H))) / (2 * H))


# -- Jacobians -----------------------------------------------------------------------------


@given(point, point)
def test_distance_jacobian_matches_central_differences(p: tuple, q: tuple) -> None:
    assume(math.dist(p, q) > 1e-2)  # away from the singular point p == q
    task = DistanceTask("d", q, 0.0, math.inf, 0.5)
    jx, jy = task.jacobian(p)
    gx, gy = central_gradient(task.value, p)
    # central difference error ~ H^2 |f'''| ~ H^2 / r^2 plus rounding ~ eps |p| / H
    tol = 1e-6 + H**2 / math.dist(p, q) ** 2
    assert jx == pytest.approx(gx, abs=tol)
    assert jy == pytest.approx(gy, abs=tol)
    assert math.hypot(jx, jy) == pytest.approx(1.0, abs=1e-12)
    # and it points away from q
    assert jx * (p[0] - q[0]) + jy * (p[1] - q[1]) > 0


@given(point, point, gain)
def test_position_rows_are_identity_with_clik_rate(p: tuple, goal: tuple, k: float) -> None:
    task = PositionTask("goal", goal, k)
    rx, ry = task.rows(p)
    assert (rx.jx, rx.jy, ry.jx, ry.jy) == (1.0, 0.0, 0.0, 1.0)
    assert rx.rate == pytest.approx(k * (goal[0] - p[0]))
    assert ry.rate == pytest.approx(k * (goal[1] - p[1]))
    # sigma = p: the identity is also its finite-difference Jacobian
    gx = central_gradient(lambda z: task.value(z)[0], p)
    gy = central_gradient(lambda z: task.value(z)[1], p)
    assert gx == pytest.approx((1.0, 0.0), abs=1e-6)
    assert gy == pytest.approx((0.0, 1.0), abs=1e-6)


@given(point, point, gain, st.floats(0.0, 50.0), st.tuples(coord, coord))
def test_distance_row_is_clik_rate_with_feed_forward(
    p: tuple, q: tuple, k: float, target: float, q_rate: tuple
) -> None:
    """Eq. (4): J v = Lambda (sigma_d - sigma) + J q_dot (the bound moves with q)."""
    assume(math.dist(p, q) > 1e-6)
    task = DistanceTask("d", q, 0.0, math.inf, k, q_rate=q_rate)
    (row,) = task.rows(p, target)
    jx, jy = task.jacobian(p)
    assert (row.jx, row.jy) == (jx, jy)
    ff = jx * q_rate[0] + jy * q_rate[1]
    assert task.relative_rate(p) == pytest.approx(-ff)
    assert row.rate == pytest.approx(k * (target - task.value(p)) + ff, abs=1e-9)


# -- coincident points ---------------------------------------------------------------------


@pytest.mark.parametrize("fallback", [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.6, -0.8)])
def test_coincident_points_use_the_finite_unit_fallback(fallback: tuple) -> None:
    q = (3.0, -4.0)
    task = DistanceTask("d", q, 6.0, math.inf, 0.5, fallback)
    for p in (q, (3.0 + 1e-12, -4.0), (3.0, -4.0 - 5e-10)):
        j = task.jacobian(p)
        assert j == fallback
        assert all(math.isfinite(c) for c in j)
        assert math.hypot(*j) == pytest.approx(1.0)
        (row,) = task.rows(p, 6.0)
        assert math.isfinite(row.rate)
        assert row.rate == pytest.approx(0.5 * 6.0, abs=1e-9)  # push out to lo
    assert task.value(q) == 0.0


# -- needed_bound (set-based activation, eqs. 15-16) ---------------------------------------

LO, HI, K = 6.0, 16.0, 0.5


def band() -> DistanceTask:
    return DistanceTask("band", (0.0, 0.0), LO, HI, K)


@pytest.mark.parametrize("dsigma", [0.0, -1.0, 1.0, -K * (10.0 - LO), K * (HI - 10.0)])
def test_inside_band_slow_motion_needs_no_bound(dsigma: float) -> None:
    # margins at sigma = 10: 4 m to lo, 6 m to hi; allowed approach rates 2 and 3 m/s
    assert band().needed_bound(10.0, dsigma) is None


def test_fast_approach_activates_that_bound() -> None:
    sigma = 10.0
    assert band().needed_bound(sigma, -K * (sigma - LO) - 1e-6) == LO
    assert band().needed_bound(sigma, -5.0) == LO
    assert band().needed_bound(sigma, K * (HI - sigma) + 1e-6) == HI
    assert band().needed_bound(sigma, 5.0) == HI


@pytest.mark.parametrize("sigma", [LO - 1e-15, LO, LO + 1e-15, HI - 1e-15, HI, HI + 1e-15])
def test_at_rest_on_a_bound_up_to_rounding_needs_no_bound(sigma: float) -> None:
    # a node that converged onto its bound must not be held there by a zero-rate row (that
    # row would also forbid leaving the bound: the lock against a wall of issue 12)
    assert band().needed_bound(sigma, 0.0) is None


def test_violated_lower_bound() -> None:
    sigma = 4.0  # 2 m inside d_min: must recede at >= K * 2 = 1 m/s
    assert band().needed_bound(sigma, 1.5) is None  # already receding fast enough
    assert band().needed_bound(sigma, 1.0) is None  # exactly fast enough
    assert band().needed_bound(sigma, 0.5) == LO  # receding, too slowly
    assert band().needed_bound(sigma, 0.0) == LO  # not receding
    assert band().needed_bound(sigma, -1.0) == LO  # approaching further


def test_violated_upper_bound() -> None:
    sigma = 20.0  # 4 m beyond d_max: must come back at >= 2 m/s
    assert band().needed_bound(sigma, -3.0) is None
    assert band().needed_bound(sigma, -1.0) == HI
    assert band().needed_bound(sigma, 0.0) == HI
    assert band().needed_bound(sigma, 1.0) == HI


@given(st.floats(0.0, 1e3), st.floats(-1e3, 1e3))
def test_open_band_never_activates(sigma: float, dsigma: float) -> None:
    assert DistanceTask("free", (0.0, 0.0), 0.0, math.inf, K).needed_bound(sigma, dsigma) is None


@given(st.floats(0.0, 100.0), st.floats(-100.0, 100.0))
def test_needed_bound_is_the_barrier_condition(sigma: float, dsigma: float) -> None:
    """None exactly when one step of the discrete CLIK keeps the margin shrinking no faster
    than the factor (1 - Lambda T) (for each finite bound)."""
    got = band().needed_bound(sigma, dsigma)
    lo_ok = dsigma >= K * (LO - sigma)
    hi_ok = dsigma <= K * (HI - sigma)
    if lo_ok and hi_ok:
        assert got is None
    elif not lo_ok:
        assert got == LO
    else:
        assert got == HI


@given(point, point, gain, st.sampled_from([0.0, 6.0]), st.sampled_from([math.inf, 16.0]),
       st.tuples(coord, coord))
def test_band_terms_are_the_methods_floats(p: tuple, q: tuple, k: float, lo: float, hi: float,
                                          q_rate: tuple) -> None:
    """srtp.solve reads a band task through band_terms: exactly what the methods give."""
    task = DistanceTask("d", q, lo, hi, k, (0.6, -0.8), q_rate)
    assert task.band_terms(p) == (*task.jacobian(p), task.relative_rate(p),
                                  *task.allowed_rates(task.value(p)))
    assert task.band_terms(q)[:2] == (0.6, -0.8)
