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
leaving.  The active set only grows within a step, so the loop ends after at most (number of
band tasks) re-solves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from manet_mesh.control.tasks import DistanceTask, Row, Task, Vec

SINGULAR_EPS = 0.1  # singular value below which a level's inverse is damped [1]
DAMPING_MAX = 0.1  # damping at a fully singular level, lambda_max [1]
RANK_TOL = 0.05  # sin(angle) under which a row adds no new constrained direction [1]


def damped_solve(rows: Sequence[Row]) -> Vec:
    """v = J^# rate for the stacked rows of one level, damped only near singularity.

    Works on the 2x2 normal matrix J^T J in closed form: eigen-directions e_i with eigenvalue
    s_i^2, v = sum_i e_i e_i^T J^T rate / (s_i^2 + lambda_i^2).
    """
    a = b = c = gx = gy = 0.0
    for r in rows:
        a += r.jx * r.jx
        b += r.jx * r.jy
        c += r.jy * r.jy
        gx += r.jx * r.rate
        gy += r.jy * r.rate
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
    vx = vy = 0.0
    for lam_sq, ux, uy in ((l1, ex, ey), (l2, -ey, ex)):
        s = math.sqrt(lam_sq)
        damp = DAMPING_MAX**2 * (1.0 - (s / SINGULAR_EPS) ** 2) if s < SINGULAR_EPS else 0.0
        den = lam_sq + damp
        if den <= 1e-300:
            continue
        k = (ux * gx + uy * gy) / den
        vx += k * ux
        vy += k * uy
    return vx, vy


def _project_out(basis: Sequence[Vec], x: float, y: float) -> Vec:
    for ux, uy in basis:
        d = ux * x + uy * y
        x -= d * ux
        y -= d * uy
    return x, y


def compose(levels: Sequence[Sequence[Row]]) -> Vec:
    """SRTP composition of prioritised levels (highest first), see the module docstring."""
    basis: list[Vec] = []  # orthonormal rows of all levels above [1]
    vx = vy = 0.0
    for rows in levels:
        if not rows:
            continue
        if len(basis) >= 2:
            break  # the plane is fully constrained: lower levels cannot act
        lx, ly = damped_solve(rows)
        lx, ly = _project_out(basis, lx, ly)
        vx += lx
        vy += ly
        for r in rows:
            rx, ry = _project_out(basis, r.jx, r.jy)
            n = math.hypot(rx, ry)
            if n > RANK_TOL * math.hypot(r.jx, r.jy):  # sin(angle to the span) > RANK_TOL
                basis.append((rx / n, ry / n))
            if len(basis) >= 2:
                break
    return vx, vy


def saturate(v: Vec, v_max: float) -> Vec:
    """Scale v down to at most v_max [m/s], keeping its direction."""
    speed = math.hypot(v[0], v[1])
    if speed <= v_max or speed == 0.0:
        return v
    k = v_max / speed
    return v[0] * k, v[1] * k


@dataclass(frozen=True, slots=True)
class Solution:
    """A node's commanded velocity for one step and why."""

    v: Vec  # saturated command [m/s]
    v_raw: Vec  # before saturation [m/s]
    active: tuple[str, ...]  # names of the tasks that constrained it, by priority


def solve(levels: Sequence[Sequence[Task]], p: Vec, v_max: float) -> Solution:
    """CLIK step (eq. 4) over prioritised task levels with set-based activation."""
    # Everything that depends only on p is computed once: Jacobians, values, the rows of
    # always-on tasks, and each band task's rows for whichever bound it may be held at.
    fixed: list[list[Row]] = []  # per level: rows of the non-band tasks
    band: list[tuple[int, DistanceTask, float, float, float, float]] = []  # level, task, ...
    for li, level in enumerate(levels):
        rows: list[Row] = []
        for task in level:
            if isinstance(task, DistanceTask):
                jx, jy = task.jacobian(p)
                band.append((li, task, task.value(p), jx, jy, task.relative_rate(p)))
            else:
                rows.extend(task.rows(p))
        fixed.append(rows)
    active: dict[int, Row] = {}  # index into band -> its row at the held bound

    def compose_with(chosen: dict[int, Row]) -> Vec:
        if not chosen:
            return compose(fixed)
        per_level = [list(rows) for rows in fixed]
        for bi in sorted(chosen):
            per_level[band[bi][0]].append(chosen[bi])
        return compose(per_level)

    def needed(bi: int, v: Vec) -> float | None:
        _, task, sigma, jx, jy, rel = band[bi]
        return task.needed_bound(sigma, jx * v[0] + jy * v[1] + rel)

    def grow(v: Vec, keep_off: set[int]) -> Vec:
        for _ in range(len(band)):
            for bi in range(len(band)):  # highest priority first
                if bi in active or bi in keep_off:
                    continue
                bound = needed(bi, v)
                if bound is not None:
                    _, task, sigma, jx, jy, rel = band[bi]
                    active[bi] = Row(jx, jy, task.gain * (bound - sigma) - rel)
                    break
            else:
                return v
            v = compose_with(active)
        return v

    v = grow(compose_with(active), set())
    # An active band task holds sigma *at* its bound (an equality row), which also forbids
    # moving deeper into the band.  When the motion without it keeps the band anyway (a
    # lower task pulls the node away from the bound), it leaves the active set: set-based
    # tasks are inequalities (Moe et al. 2016).  Each task leaves at most once per step, and
    # one that the tasks activated after it would push out of its band comes back (last grow).
    released: set[int] = set()
    for _ in range(len(band)):
        for bi in sorted(active):
            if bi in released:
                continue
            trial = {k: r for k, r in active.items() if k != bi}
            v_without = compose_with(trial)
            if needed(bi, v_without) is None:
                del active[bi]
                released.add(bi)
                v = grow(v_without, released)
                break
        else:
            break
    if released:
        v = grow(v, set())
    names = {id(band[bi][1]) for bi in active}
    out = tuple(t.name for level in levels for t in level
                if not isinstance(t, DistanceTask) or id(t) in names)
    return Solution(saturate(v, v_max), v, out)
