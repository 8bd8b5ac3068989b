"""Singularity-robust task-priority inverse kinematics (eqs. 4-8) for one planar node.

Composition.  Eq. (8) reads v = v1 + N1 [v2 + N2 (v3 + ...)] with v_i = J_i^# rate_i computed
as if task i acted alone (eq. 7).  Taken literally with three or more levels, N2 = I - J2^# J2
lets level 3 disturb level 2 whenever J1 and J2 are not orthogonal.  We keep eq. (8)'s
structure, and its singularity robustness (each v_i inverts only its own J_i, never a projected
J_i N_{i-1}, so conflicting tasks create no algorithmic singularity), but project each level onto
the null space of the *stacked* Jacobian of all levels above it:

    v = v1 + N_1 v2 + N_12 v3 + N_123 v4 + ...,   N_1..k = I - J_A^+ J_A,  J_A = [J1; ...; Jk]

which equals eq. (8) when consecutive tasks are orthogonal or there are only two levels, and
guarantees that no level changes the velocity along any level above it.  The projectors are
exact (orthonormal basis of the stacked rows); only the per-level inverses are damped, and
only near their own singularity (Nakamura/Chiaverini variable damping), because a damped
projector leaks lower-priority motion into higher tasks.

Activation.  A band task joins the active set, in priority order, when the velocity computed
without it would move sigma toward a bound faster than its CLIK rate (predictive activation,
counting the neighbour's last heard velocity too), so a bound is approached geometrically and
never overshot in discrete time, and a node is never held against an obstacle it is already
leaving.  Then an active task that the motion without it keeps inside its band leaves the
active set (set-based tasks are inequalities: held at its bound as an equality, it would also
forbid moving deeper into the band), at most once per task and step, and comes back if the
tasks activated after it would push it out; so the loop ends after at most 3 x (number of
band tasks) re-solves.

Speed.  A re-solve after a task of level L joins starts at level L: the levels above it have
the same rows, so the velocity and basis they left are taken from the previous composition
instead of being recomputed, and each level's own inverse is kept while its rows are.  Rows
are plain (jx, jy, rate) tuples (`Row` is one, named).  Both only skip work: every float is
computed by the same operations in the same order as in the straightforward form (recompose
everything), which tests/test_srtp_reference.py keeps and compares with exactly.  A level of
one row, or of two well-conditioned rows, is inverted in closed form (damped_solve): the same
value as the eigen form, rounded differently in the last bits.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from itertools import compress
from typing import NamedTuple

from manet_mesh.control.tasks import ACTIVATION_TOL, DistanceTask, Task, Vec

SINGULAR_EPS = 0.1  # singular value below which a level's inverse is damped [1]
DAMPING_MAX = 0.1  # damping at a fully singular level, lambda_max [1]
RANK_TOL = 0.05  # sin(angle) under which a row adds no new constrained direction [1]

RowT = tuple[float, float, float]  # (jx, jy, rate): a Row, or the same unnamed
Basis = tuple[Vec, ...]  # orthonormal directions constrained by the levels above, at most 2
State = tuple[float, float, Basis]  # (vx, vy, basis) that the levels above a level left


_EPS_SQ = SINGULAR_EPS**2
_AT_REST: State = (0.0, 0.0, ())  # no velocity, nothing constrained yet
_LAMBDA_SQ = DAMPING_MAX**2


def damped_solve(rows: Sequence[RowT]) -> Vec:
    """v = J^# rate for the stacked rows of one level, damped only near singularity.

    Works on the 2x2 normal matrix J^T J in closed form: eigen-directions e_i with eigenvalue
    s_i^2, v = sum_i e_i e_i^T J^T rate / (s_i^2 + lambda_i^2).  Most levels hold one row or
    two independent ones, which have shorter exact forms (same value, last bits apart).
    """
    if len(rows) == 1:  # J^T J has s^2 = |J|^2 along J and 0 across: v = J rate / (s^2 + l^2)
        ((jx, jy, rate),) = rows
        s_sq = jx * jx + jy * jy
        den = s_sq + (_LAMBDA_SQ * (1.0 - s_sq / _EPS_SQ) if s_sq < _EPS_SQ else 0.0)
        if den <= 1e-300:
            return 0.0, 0.0
        k = rate / den
        return k * jx, k * jy
    if len(rows) == 2:  # J square: its inverse, unless a singular value may be < SINGULAR_EPS
        (ax, ay, r1), (bx, by, r2) = rows
        det = ax * by - ay * bx
        # s_min = |det| / s_max >= |det| / ||J||_F, so this proves s_min > SINGULAR_EPS
        if det * det > _EPS_SQ * (ax * ax + ay * ay + bx * bx + by * by):
            return (by * r1 - ay * r2) / det, (ax * r2 - bx * r1) / det
    a = b = c = gx = gy = 0.0
    for jx, jy, rate in rows:
        a += jx * jx
        b += jx * jy
        c += jy * jy
        gx += jx * rate
        gy += jy * rate
    half_tr = 0.5 * (a + c)
    disc = math.hypot(0.5 * (a - c), b)
    l1, l2 = half_tr + disc, max(half_tr - disc, 0.0)
    # Eigenvector of l1 from the row of (M - l1 I) without cancellation: l1 - c >= disc when
    # a >= c, l1 - a >= disc otherwise (a naive (l1 - c, b) loses every digit when b ~ 0).
    ex, ey = (l1 - c, b) if a >= c else (b, l1 - a)
    norm = math.hypot(ex, ey)
    if norm > 0.0:
        ex, ey = ex / norm, ey / norm
    else:  # isotropic (or zero) normal matrix: any orthonormal basis
        ex, ey = 1.0, 0.0
    # v = sum over the two eigen-directions (ex, ey) and (-ey, ex), written out twice: the
    # damping lambda^2 (1 - s^2 / eps^2) applies below SINGULAR_EPS only
    vx = vy = 0.0
    s = math.sqrt(l1)
    den = l1 + (DAMPING_MAX**2 * (1.0 - (s / SINGULAR_EPS) ** 2) if s < SINGULAR_EPS else 0.0)
    if den > 1e-300:
        k = (ex * gx + ey * gy) / den
        vx += k * ex
        vy += k * ey
    ux, uy = -ey, ex
    s = math.sqrt(l2)
    den = l2 + (DAMPING_MAX**2 * (1.0 - (s / SINGULAR_EPS) ** 2) if s < SINGULAR_EPS else 0.0)
    if den > 1e-300:
        k = (ux * gx + uy * gy) / den
        vx += k * ux
        vy += k * uy
    return vx, vy


def _compose_from(levels: Sequence[Sequence[RowT]], start: int, state: State,
                  before: list[State], solved: list[Vec | None]) -> Vec:
    """compose() of levels[start:], resumed from the state the levels above `start` left.

    `before[l]` is set to the state before each level l >= start: what a later re-solve
    that changes only level l and below resumes from.  `solved[l]` caches level l's own
    damped_solve, which does not depend on the levels above (None: not solved yet).
    A level acts only while the basis holds fewer than two directions, so the projections
    below are written out for none or one (the same operations as a loop over the basis).
    """
    vx, vy, basis = state
    n = len(levels)
    for li in range(start, n):
        before[li] = (vx, vy, basis)
        rows = levels[li]
        if not rows:
            continue
        if len(basis) >= 2:  # the plane is fully constrained: lower levels cannot act
            before[li + 1:] = [(vx, vy, basis)] * (n - li - 1)
            break
        own = solved[li]
        if own is None:
            own = solved[li] = damped_solve(rows)
        lx, ly = own
        if basis:  # N_1..k-1: remove what the levels above constrain
            ((ux, uy),) = basis
            d = ux * lx + uy * ly
            lx -= d * ux
            ly -= d * uy
        vx += lx
        vy += ly
        for jx, jy, _ in rows:  # extend the orthonormal basis (Gram-Schmidt)
            if not basis:
                norm = math.hypot(jx, jy)
                if norm > RANK_TOL * norm:  # any row but a zero one
                    basis = ((jx / norm, jy / norm),)
                continue
            ((ux, uy),) = basis
            d = ux * jx + uy * jy
            rx = jx - d * ux
            ry = jy - d * uy
            norm = math.hypot(rx, ry)
            if norm > RANK_TOL * math.hypot(jx, jy):  # sin(angle to the span) > RANK_TOL
                basis = (basis[0], (rx / norm, ry / norm))
                break
    return vx, vy


def compose(levels: Sequence[Sequence[RowT]]) -> Vec:
    """SRTP composition of prioritised levels (highest first), see the module docstring."""
    n = len(levels)
    return _compose_from(levels, 0, _AT_REST, [_AT_REST] * n, [None] * n)


def saturate(v: Vec, v_max: float) -> Vec:
    """Scale v down to at most v_max [m/s], keeping its direction."""
    speed = math.hypot(v[0], v[1])
    if speed <= v_max or speed == 0.0:
        return v
    k = v_max / speed
    return v[0] * k, v[1] * k


class Solution(NamedTuple):
    """A node's commanded velocity for one step and why."""

    v: Vec  # saturated command [m/s]
    v_raw: Vec  # before saturation [m/s]
    active: tuple[str, ...]  # names of the tasks that constrained it, by priority


def solve(levels: Sequence[Sequence[Task]], p: Vec, v_max: float) -> Solution:
    """CLIK step (eq. 4) over prioritised task levels with set-based activation."""
    # Everything that depends only on p is computed once: Jacobians, values, the rows of
    # always-on tasks, and each band task's rates at either bound.
    n = len(levels)
    fixed: list[list[RowT]] = []  # per level: rows of the non-band tasks
    band: list[Band] = []  # band tasks by priority: (task index, level, band_terms)
    names: list[str] = []  # of every task by priority
    kept: list[bool] = []  # ... and whether it is in the solution (a band task: once active)
    always = False  # any non-band task at all
    for li, level in enumerate(levels):
        rows: list[RowT] = []
        for task in level:
            names.append(task.name)
            if isinstance(task, DistanceTask):
                band.append((len(kept), li, task.band_terms(p)))
                kept.append(False)
            else:
                rows.extend(task.rows(p))
                kept.append(True)
                always = True
        fixed.append(rows)
    before: list[State] = [_AT_REST] * n
    solved: list[Vec | None] = [None] * n
    vx, vy = _compose_from(fixed, 0, _AT_REST, before, solved) if always else (0.0, 0.0)
    # Most steps of most nodes activate nothing: no band task needs its bound
    for _, _, (jx, jy, rel, lo_rate, hi_rate) in band:
        dsigma = jx * vx + jy * vy + rel
        if dsigma < lo_rate - ACTIVATION_TOL or dsigma > hi_rate + ACTIVATION_TOL:
            vx, vy = _with_active_set(fixed, band, kept, before, solved, vx, vy)
            break
    v = (vx, vy)
    return Solution(saturate(v, v_max), v, tuple(compress(names, kept)))


Band = tuple[int, int, tuple[float, float, float, float, float]]


def _with_active_set(fixed: list[list[RowT]], band: list[Band], kept: list[bool],
                     before: list[State], solved: list[Vec | None],
                     vx: float, vy: float) -> Vec:
    """solve()'s activation loop, once a band task needs its bound; sets `kept`.

    A release trial of the task activated last, with nothing let go since, is known without
    composing: the motion without it is the one that activated it, so it stays held (the
    trial's test is the exact negation of activation's, on the same floats).
    """
    pending = list(band)  # band tasks not active (yet), by priority
    terms: dict[int, Band] = {}  # held task -> its band entry
    per_level: list[list[RowT]] = list(fixed)  # fixed rows, then the held ones by priority
    held: dict[int, list[int]] = {}  # level -> task indices of its held rows
    last: int | None = None  # the task activated last, if nothing was let go since
    released: set[int] = set()
    skip: set[int] = released
    while True:
        # grow: activate the first band task that needs its bound, re-solve, repeat
        while pending:
            for k, entry in enumerate(pending):
                ti, li, (jx, jy, rel, lo_rate, hi_rate) = entry
                if ti in skip:
                    continue
                dsigma = jx * vx + jy * vy + rel  # what the motion without it would do
                if dsigma < lo_rate - ACTIVATION_TOL:
                    rate = lo_rate - rel  # Lambda (lo - sigma) + sigma_d_dot
                elif dsigma > hi_rate + ACTIVATION_TOL:
                    rate = hi_rate - rel
                else:
                    continue
                del pending[k]
                kept[ti] = True
                terms[ti] = entry
                last = ti
                order = held.get(li)
                if order is None:
                    held[li] = [ti]
                    per_level[li] = [*fixed[li], (jx, jy, rate)]
                else:
                    at = bisect.bisect(order, ti)
                    order.insert(at, ti)
                    per_level[li].insert(len(fixed[li]) + at, (jx, jy, rate))
                solved[li] = None
                vx, vy = _compose_from(per_level, li, before[li], before, solved)
                break
            else:
                break  # nothing newly active
        if skip is not released:  # the last grow, with every task allowed back: done
            return vx, vy
        # An active band task holds sigma *at* its bound (an equality row), which also
        # forbids moving deeper into the band.  When the motion without it keeps the band
        # anyway (a lower task pulls the node away from the bound), it leaves the active set:
        # set-based tasks are inequalities (Moe et al. 2016).  Each task leaves at most once
        # per step, and one that the tasks activated after it would push out of its band
        # comes back (last grow).
        for ti in sorted(terms):
            if ti in released or ti == last:
                continue
            entry = terms[ti]
            _, li, (jx, jy, rel, lo_rate, hi_rate) = entry
            at = len(fixed[li]) + held[li].index(ti)
            rows = per_level[li][:at] + per_level[li][at + 1:]
            trial_before, trial_solved = list(before), list(solved)
            trial_solved[li] = None
            wx, wy = _compose_from([*per_level[:li], rows, *per_level[li + 1:]], li,
                                   before[li], trial_before, trial_solved)
            dsigma = jx * wx + jy * wy + rel
            if lo_rate - ACTIVATION_TOL <= dsigma <= hi_rate + ACTIVATION_TOL:
                held[li].remove(ti)
                if not held[li]:
                    del held[li]
                per_level[li] = rows
                kept[ti] = False
                del terms[ti]
                bisect.insort(pending, entry)
                released.add(ti)
                last = None
                # the trial is the composition now in force: keep its states
                before[:], solved[:] = trial_before, trial_solved
                vx, vy = wx, wy
                break
        else:  # nothing to let go: a last grow if anything was let go before
            if not released:
                return vx, vy
            skip = set()
