"""srtp.solve against its straightforward form, and the closed-form level inverses.

solve() skips work (a re-solve resumes at the level of the task that joined, each level's own
inverse is kept, rows are plain tuples) but must compute the very same floats as the plain
algorithm of the module docstring: activate the first band task that needs its bound,
recompose every level from scratch, repeat; then let go of the first held task that the motion
without it keeps inside its band, grow again, repeat; a last grow brings back any let-go task
the later ones push out.  That plain form is kept here, built from the task
methods and the public compose(), and the two must agree exactly on random task sets: when
the controller is changed on purpose, this reference changes with it, no golden file rots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hypothesis import example, given, settings
from hypothesis import strategies as st

from manet_mesh.control.srtp import Solution, compose, damped_solve, saturate, solve
from manet_mesh.control.tasks import DistanceTask, PositionTask, Row, Task, Vec


def reference_solve(levels: Sequence[Sequence[Task]], p: Vec, v_max: float) -> Solution:
    """solve() written plainly: every re-solve recomposes all levels."""
    fixed: list[list[Row]] = []
    band: list[tuple[int, DistanceTask]] = []
    for li, level in enumerate(levels):
        rows: list[Row] = []
        for task in level:
            if isinstance(task, DistanceTask):
                band.append((li, task))
            else:
                rows.extend(task.rows(p))
        fixed.append(rows)
    active: dict[int, Row] = {}

    def compose_with(chosen: dict[int, Row]) -> Vec:
        per_level = [list(rows) for rows in fixed]
        for bi in sorted(chosen):
            per_level[band[bi][0]].append(chosen[bi])
        return compose(per_level)

    def needed(bi: int, v: Vec) -> float | None:
        task = band[bi][1]
        jx, jy = task.jacobian(p)
        return task.needed_bound(task.value(p), jx * v[0] + jy * v[1] + task.relative_rate(p))

    def grow(v: Vec, skip: set[int]) -> Vec:
        for _ in range(len(band)):
            for bi, (_, task) in enumerate(band):  # highest priority first
                if bi in active or bi in skip:
                    continue
                bound = needed(bi, v)
                if bound is not None:
                    jx, jy = task.jacobian(p)
                    active[bi] = Row(jx, jy, task.gain * (bound - task.value(p))
                                     - task.relative_rate(p))
                    break
            else:
                return v
            v = compose_with(active)
        return v

    released: set[int] = set()
    v = grow(compose_with(active), released)
    for _ in range(len(band)):  # let go of a held task the motion without it keeps in band
        for bi in sorted(active):
            if bi in released:
                continue
            v_without = compose_with({k: r for k, r in active.items() if k != bi})
            if needed(bi, v_without) is None:
                del active[bi]
                released.add(bi)
                v = grow(v_without, released)
                break
        else:
            break
    if released:
        v = grow(v, set())
    on = {id(band[bi][1]) for bi in active}
    names = tuple(t.name for level in levels for t in level
                  if not isinstance(t, DistanceTask) or id(t) in on)
    return Solution(saturate(v, v_max), v, names)


coord = st.floats(-30.0, 30.0)
point = st.tuples(coord, coord)
small = st.floats(-2.0, 2.0)
unit = st.sampled_from([(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.6, -0.8)])


@st.composite
def distance_task(draw: st.DrawFn, p: Vec) -> DistanceTask:
    # q near p, sometimes on it (the fallback direction); bands from a wall's [lo, inf) to a
    # link's [0, hi] and a two-sided one, reached or not
    q = draw(st.one_of(st.just(p), point, st.tuples(st.floats(p[0] - 8, p[0] + 8),
                                                      st.floats(p[1] - 8, p[1] + 8))))
    lo = draw(st.sampled_from([0.0, 2.0, 6.0, 10.8]))
    hi = draw(st.sampled_from([math.inf, 8.0, 15.5, 40.0]))
    return DistanceTask(f"d{draw(st.integers(0, 99))}", q, lo, hi,
                        draw(st.sampled_from([0.5, 1.0, 2.0])), draw(unit),
                        draw(st.one_of(st.just((0.0, 0.0)), st.tuples(small, small))))


@st.composite
def task_levels(draw: st.DrawFn) -> tuple[list[list[Task]], Vec]:
    p = draw(point)
    levels: list[list[Task]] = []
    for _ in range(draw(st.integers(1, 5))):
        level: list[Task] = []
        for _ in range(draw(st.integers(0, 4))):
            if draw(st.integers(0, 5)) == 0:
                level.append(PositionTask("goal", draw(point), 0.5))
            else:
                level.append(draw(distance_task(p)))
        levels.append(level)
    return levels, p


@settings(max_examples=600)
@given(task_levels(), st.sampled_from([0.5, 1.5, 100.0]))
@example(  # two walls and a link at the same level, activated out of order
    ([[DistanceTask("w0", (0.0, -9.0), 10.0, math.inf, 0.5),
       DistanceTask("w1", (-9.5, 0.0), 10.0, math.inf, 0.5),
       DistanceTask("k", (20.0, 20.0), 0.0, 16.0, 0.5)],
      [PositionTask("goal", (-30.0, -30.0), 0.5)]], (0.0, 0.0)),
    1.5,
)
def test_solve_equals_its_straightforward_form(case: tuple[list[list[Task]], Vec],
                                               v_max: float) -> None:
    levels, p = case
    assert solve(levels, p, v_max) == reference_solve(levels, p, v_max)


def eigen_form(rows: Sequence[tuple[float, float, float]]) -> Vec:
    """damped_solve's general (eigen-decomposition) path for the same J^T J and J^T rate:
    a zero row adds nothing to either, and three rows take no closed-form shortcut."""
    return damped_solve([*rows, (0.0, 0.0, 0.0)])


comp = st.floats(-3.0, 3.0)
rate = st.floats(-5.0, 5.0)
row = st.tuples(comp, comp, rate)


@given(st.one_of(row, st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), rate)))
def test_one_row_closed_form_is_the_eigen_form(r: tuple[float, float, float]) -> None:
    got, ref = damped_solve([r]), eigen_form([r])
    scale = max(1.0, abs(r[2]) * 1e2)  # the gain is at most 1 / (2 lambda) = 5 (test_srtp)
    assert math.isclose(got[0], ref[0], rel_tol=1e-9, abs_tol=1e-12 * scale), (got, ref)
    assert math.isclose(got[1], ref[1], rel_tol=1e-9, abs_tol=1e-12 * scale), (got, ref)


@given(row, row)
@example((1.0, 0.0, 0.3), (0.0, 1.0, -0.2))
@example((0.1, 0.0, 1.0), (0.0, 0.1, 1.0))  # singular values at SINGULAR_EPS exactly
def test_two_row_closed_form_is_the_eigen_form(r1: tuple[float, float, float],
                                               r2: tuple[float, float, float]) -> None:
    got, ref = damped_solve([r1, r2]), eigen_form([r1, r2])
    scale = max(1.0, abs(ref[0]), abs(ref[1]))
    assert math.isclose(got[0], ref[0], rel_tol=1e-7, abs_tol=1e-9 * scale), (got, ref)
    assert math.isclose(got[1], ref[1], rel_tol=1e-7, abs_tol=1e-9 * scale), (got, ref)
