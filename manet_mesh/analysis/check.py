"""Re-derive the paper's guarantees from the positions in a run log alone.

The controller's own bookkeeping (active tasks) is not trusted here: every geometric check
recomputes geometry from /scenario and the /nodes/*/state positions, so a bug in the
controller cannot hide a violation.  What is checked, per sample:

- bridge: eq. (13), base and agent reach each other over the radio graph G (eq. 11);
- d_min: every antenna keeps d_min from every other body and from every wall;
- clearance: the agent keeps its clearance from walls (informational for a human agent);
- speed: |p[k+1] - p[k]| / T and the commanded |v| stay within v_max;
- walls: no straight motion step touches a wall;
- goals: goals and via points are reached in order (informational for a human agent);
- chain epochs: /chain epochs strictly increase, and in a swarm run every node's own log
  follows the same chain per epoch with epochs only increasing (analysis/chains.py).

A node without state at a sample is absent there (cannot relay, cannot collide); a sample
without base or agent cannot be verified and fails the bridge check.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manet_mesh.analysis.chains import MAX_LISTED, chain_agreement
from manet_mesh.analysis.recovery import (
    FaultTimeline,
    fault_timeline,
    format_recovery,
    recovery_report,
)
from manet_mesh.analysis.series import (
    antenna_columns,
    antennas_reach_base,
    body_distances,
    bridge_series,
    chain_link_lengths,
    reach_series,
    silent_antennas,
    step_speeds,
    wall_distances,
    walls,
)
from manet_mesh.analysis.slack import SLACK_M, STALL_S, slack_waits
from manet_mesh.events import EventKind
from manet_mesh.geometry import moves_cross_segments, segments_cross
from manet_mesh.runlog.reader import RunData, read_run

# The series used to live here; they are re-exported for the callers that import them from
# check (runner, benchmarks, users' scripts).
__all__ = [
    "Check", "CheckReport", "antenna_columns", "antennas_reach_base", "body_distances",
    "bridge_series", "chain_link_lengths", "check_run", "main_check", "reach_series",
    "run_outcomes", "silent_antennas", "step_speeds", "wall_distances", "walls",
]

FloatArray = NDArray[np.float64]
SPEED_SLACK = 1e-6  # relative; float noise of p += v T, not a real allowance
TOLERANCE = 0.5  # [m] below d_min and the agent clearance that a run may dip (check_run)
VIA_TOLERANCE = 2.0  # [m] default via tolerance, used as max(goal_tolerance, this)


# -- the report ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Check:
    """One guarantee: did it hold, and the worst value and when (in `detail`)."""

    name: str
    passed: bool
    detail: str
    informational: bool = False  # reported, but does not decide CheckReport.ok
    worst: float | None = None
    t_worst: float | None = None  # [s]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CheckReport:
    run: str
    samples: int
    truncated: bool
    checks: list[Check]
    outcomes: dict[str, Any] = field(default_factory=dict)  # see run_outcomes
    recovery: dict[str, Any] = field(default_factory=dict)  # see analysis/recovery.py

    @property
    def ok(self) -> bool:
        return all(c.passed for c in self.checks if not c.informational)

    def get(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(f"no check named {name!r} (checks: {[c.name for c in self.checks]})")

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "samples": self.samples,
            "truncated": self.truncated,
            "ok": self.ok,
            "checks": [asdict(c) for c in self.checks],
            "outcomes": dict(self.outcomes),
            "recovery": dict(self.recovery),
        }

    def format(self) -> str:
        lines = [
            f"run: {self.run} ({self.samples} samples{', TRUNCATED' if self.truncated else ''})"
        ]
        width = max((len(c.name) for c in self.checks), default=0)
        for c in self.checks:
            tag = (
                ("info" if c.passed else "INFO")
                if c.informational
                else ("pass" if c.passed else "FAIL")
            )
            lines.append(f"  {tag}  {c.name:<{width}}  {c.detail}")
        hard = [c for c in self.checks if not c.informational]
        failed = [c.name for c in hard if not c.passed]
        verdict = "OK" if self.ok else f"FAILED ({', '.join(failed)})"
        if self.outcomes:
            o = self.outcomes
            goal = "not reached" if o["goal_time_s"] is None else f"{o['goal_time_s']:.1f} s"
            near = ("-" if o["min_body_distance_m"] is None
                    else f"{o['min_body_distance_m']:.2f} m")
            lines.append(f"  outcome: success {o['success']}, last goal {goal}, bridge held at "
                         f"{o['bridge_fraction']:.1%} of samples, closest antenna-body "
                         f"{near}, {o['epochs']} chain epochs")
        lines += format_recovery(self.recovery)
        lines.append(f"{verdict}: {len(hard) - len(failed)}/{len(hard)} checks passed")
        return "\n".join(lines)


def _at(run: RunData, k: int) -> str:
    return f"t={run.t[k]:.2f} s"


def _check_complete(run: RunData) -> Check:
    if run.truncated:
        return Check("log complete", False, "file was truncated; checks cover the prefix only")
    return Check("log complete", True, "finished file")


def _check_antenna_chain(run: RunData) -> Check:
    name = "antennas reach the base"
    ok = antennas_reach_base(run)
    silent = int((silent_antennas(run) > 0).sum())
    note = (f" ({silent} samples leave out an antenna that was no longer reporting)"
            if silent else "")
    if ok.all():
        return Check(name, True, f"every antenna connected to the base at all {ok.size} "
                                 f"samples{note}")
    first = int(np.argmax(~ok))
    return Check(name, False, f"an antenna was cut off from the base at {int((~ok).sum())} "
                              f"samples, first at {_at(run, first)}", t_worst=float(run.t[first]))


def _check_bridge(run: RunData, human: bool = False) -> Check:
    check = _check_bridge_strict(run)
    if human and not check.passed:  # a human walks where it likes; the antennas cannot stop it
        return Check(check.name, False, check.detail + " (human agent: informational)",
                     informational=True, worst=check.worst, t_worst=check.t_worst)
    return check


def _check_bridge_strict(run: RunData) -> Check:
    s = run.pos.shape[0]
    ends_known = np.isfinite(run.pos[:, [0, -1], :]).all(axis=(1, 2))
    bad = ~bridge_series(run) | ~ends_known
    if s == 0:
        return Check("bridge (eq. 13)", False, "no samples")
    if not bad.any():
        return Check("bridge (eq. 13)", True, f"held at all {s} samples", worst=0.0)
    first = int(np.argmax(bad))
    dt = float(run.scenario["T"])
    run_len, longest = 0, 0
    for b in bad:
        run_len = run_len + 1 if b else 0
        longest = max(longest, run_len)
    unknown = int((~ends_known).sum())
    note = f" ({unknown} without base/agent state)" if unknown else ""
    detail = (
        f"broken at {int(bad.sum())} of {s} samples{note}, first at {_at(run, first)}, "
        f"longest outage {longest} samples (~{longest * dt:.2f} s)"
    )
    return Check(
        "bridge (eq. 13)", False, detail, worst=float(bad.sum()), t_worst=float(run.t[first])
    )


def _min_check(
    run: RunData, name: str, dist: FloatArray, limit: FloatArray, who: list[str], info: bool
) -> Check:
    """dist (S, C) must stay >= limit (C,); report the worst margin, its node and time."""
    if dist.size == 0 or not np.isfinite(dist).any():
        return Check(name, True, "nothing to measure", informational=info)
    margin = np.where(np.isnan(dist), np.inf, dist - limit[None, :])
    k, c = np.unravel_index(int(np.argmin(margin)), margin.shape)
    value = float(dist[k, c])
    passed = bool(margin[k, c] >= 0.0)
    detail = f"min {value:.2f} m ({who[c]}, {_at(run, int(k))}), limit {limit[c]:.2f} m"
    return Check(name, passed, detail, informational=info, worst=value, t_worst=float(run.t[k]))


def _check_bodies(run: RunData, tol: float) -> Check:
    name = "antenna-body >= d_min"
    ant = antenna_columns(run)
    if len(ant) == 0 or run.pos.shape[0] == 0:
        return Check(name, True, "no antennas")
    d = body_distances(run)[:, ant, :]  # (S, A, N)
    limit = run.node_param("d_min")[ant] - tol  # (A,)
    margin = np.where(np.isnan(d), np.inf, d - limit[None, :, None])
    k, a, j = (int(i) for i in np.unravel_index(int(np.argmin(margin)), margin.shape))
    if not np.isfinite(margin[k, a, j]):
        return Check(name, True, "never two bodies at once")
    value = float(d[k, a, j])
    who = f"{run.names[ant[a]]} to {run.names[j]}"
    detail = f"min {value:.2f} m ({who}, {_at(run, k)}), limit {limit[a]:.2f} m"
    return Check(name, bool(margin[k, a, j] >= 0), detail, worst=value, t_worst=float(run.t[k]))


def _check_walls(run: RunData, tol: float, human: bool) -> list[Check]:
    ant = antenna_columns(run)
    agent = np.array([len(run.names) - 1], dtype=np.intp)
    clearance = float(run.scenario["agent"]["clearance"])
    if walls(run).shape[0] == 0:
        return [
            Check("antenna-wall >= d_min", True, "no walls"),
            Check("agent-wall >= clearance", True, "no walls", informational=human),
        ]
    return [
        _min_check(
            run,
            "antenna-wall >= d_min",
            wall_distances(run, ant),
            run.node_param("d_min")[ant] - tol,
            [run.names[a] for a in ant],
            False,
        ),
        _min_check(
            run,
            "agent-wall >= clearance",
            wall_distances(run, agent),
            np.array([clearance - tol]),
            ["agent"],
            human,
        ),
    ]


def _max_check(run: RunData, name: str, value: FloatArray, t: FloatArray) -> Check:
    """value (K, N) [m/s] must stay <= v_max (1 + slack); report the worst excess."""
    v_max = run.node_param("v_max")
    limit = v_max * (1.0 + SPEED_SLACK)
    if value.size == 0 or not np.isfinite(value).any():
        return Check(name, True, "nothing to measure")
    excess = np.where(np.isnan(value), -np.inf, value - limit[None, :])
    k, n = (int(i) for i in np.unravel_index(int(np.argmax(excess)), excess.shape))
    worst = float(value[k, n])
    detail = f"max {worst:.3f} m/s ({run.names[n]}, t={t[k]:.2f} s), v_max {v_max[n]:.3f} m/s"
    return Check(name, bool(excess[k, n] <= 0), detail, worst=worst, t_worst=float(t[k]))


def _check_speeds(run: RunData) -> list[Check]:
    speed, t0 = step_speeds(run)
    commanded = np.hypot(run.vel[..., 0], run.vel[..., 1])
    return [
        _max_check(run, "speed |dp|/T <= v_max", speed, t0),
        _max_check(run, "commanded |v| <= v_max", commanded, run.t),
    ]


def _check_crossings(run: RunData) -> Check:
    name = "no move crosses a wall"
    segs = walls(run)
    s, n = run.pos.shape[0], run.pos.shape[1]
    if segs.shape[0] == 0 or s < 2:
        return Check(name, True, "no walls" if segs.shape[0] == 0 else "fewer than 2 samples")
    starts, ends = run.pos[:-1].reshape(-1, 2), run.pos[1:].reshape(-1, 2)
    hits = moves_cross_segments(starts, ends, segs)
    # Confirm candidates with the exact scalar predicate: the vectorised collinear test uses
    # an absolute threshold, so a ~1e-15 m "move" of a resting node can match a far wall.
    for m, w in np.argwhere(hits):
        (ax, ay), (bx, by), (cx, cy, dx, dy) = starts[m], ends[m], segs[w]
        move = (float(ax), float(ay), float(bx), float(by))
        hits[m, w] = segments_cross(move, (float(cx), float(cy), float(dx), float(dy)))
    hit_moves = hits.any(axis=1).reshape(s - 1, n)
    if not hit_moves.any():
        return Check(name, True, f"{(s - 1) * n} moves, none touches any of {len(segs)} walls")
    k, node = (int(i) for i in np.argwhere(hit_moves)[0])
    wall = int(np.argmax(hits[k * n + node]))
    detail = (
        f"{int(hit_moves.sum())} moves cross walls; first {run.names[node]} "
        f"{_at(run, k)}->{run.t[k + 1]:.2f} s through wall {wall} {segs[wall].tolist()}"
    )
    return Check(name, False, detail, worst=float(hit_moves.sum()), t_worst=float(run.t[k]))


def _check_goals(run: RunData, human: bool) -> Check:
    name = "goals reached in order"
    agent = run.scenario["agent"]
    goals = agent["goals"]
    if not goals:
        return Check(name, True, "no goals", informational=human)
    tol_goal = float(agent["goal_tolerance"])
    # A via point only needs passing near; an optional agent.via_tolerance overrides.
    tol_via = float(agent.get("via_tolerance", max(tol_goal, VIA_TOLERANCE)))
    path = run.pos[:, -1, :]
    dist = np.full((path.shape[0], len(goals)), np.inf)
    for g, goal in enumerate(goals):
        d = np.hypot(path[:, 0] - goal["pos"][0], path[:, 1] - goal["pos"][1])
        dist[:, g] = np.where(np.isnan(d), np.inf, d)
    reached: list[dict[str, Any]] = []
    k = 0
    for g, goal in enumerate(goals):
        tol = tol_goal if goal["kind"] == "goal" else tol_via
        hit = np.nonzero(dist[k:, g] <= tol)[0]
        if hit.size == 0:
            rest = dist[k:, g]
            near = ""
            if rest.size and np.isfinite(rest).any():
                j = k + int(np.argmin(rest))
                near = f"; closest {dist[j, g]:.2f} m at {_at(run, j)}"
            done = ", ".join(f"{r['kind']} {r['index']} at t={r['t']:.2f} s" for r in reached)
            detail = (
                f"{len(reached)} of {len(goals)} reached ({done or 'none'}); "
                f"{goal['kind']} {g} at {list(goal['pos'])} not within {tol:.2f} m{near}"
            )
            extra = {"reached": reached}
            return Check(
                name, False, detail, informational=human, worst=float(len(reached)), extra=extra
            )
        k += int(hit[0])
        reached.append({"index": g, "kind": goal["kind"], "t": float(run.t[k])})
    done = ", ".join(f"{r['kind']} {r['index']} at t={r['t']:.2f} s" for r in reached)
    return Check(
        name,
        True,
        f"all {len(goals)} reached: {done}",
        informational=human,
        worst=float(len(reached)),
        t_worst=reached[-1]["t"],
        extra={"reached": reached},
    )


def _check_slack_waits(run: RunData, timeline: FaultTimeline, human: bool) -> Check:
    """Issue 12: the robot must not stall while the chain in force has length to give
    (analysis/slack.py); judged outside fault windows, where a wait may be the fault's."""
    name = "robot stalled with spare chain"
    if human:
        return Check(name, True, "human agent: not judged", informational=True)
    judged = timeline.judged(run.t) if timeline.windows else None
    waits = slack_waits(run, judged)
    extra = {"intervals": [w.to_dict() for w in waits], "slack_m": SLACK_M,
             "stall_s": STALL_S}
    if not waits:
        return Check(name, True, f"no wait with more than {SLACK_M:g} m of chain slack",
                     worst=0.0, extra=extra)
    longest = max(waits, key=lambda w: w.duration)
    stalled = longest.duration > STALL_S
    detail = (f"{len(waits)} wait(s) with more than {SLACK_M:g} m of chain slack, longest "
              f"{longest.describe()}" + (f"; longer than {STALL_S:g} s" if stalled else ""))
    return Check(name, not stalled, detail, worst=longest.duration, t_worst=longest.start,
                 extra=extra)


def _check_chains(run: RunData) -> Check:
    """/chain epochs strictly increase; in a swarm run, every node log agrees per epoch."""
    name = "chain epochs"
    epochs = [int(c["epoch"]) for c in run.chains]
    back = [(a, b) for a, b in itertools.pairwise(epochs) if b <= a]
    if back:
        return Check(name, False, f"/chain epoch {back[0][1]} follows {back[0][0]} "
                                  f"({len(back)} times)")
    nodes = run.path.parent / "nodes" if run.path is not None else None
    if nodes is None or not nodes.is_dir():
        return Check(name, True, f"{len(epochs)} epochs, strictly increasing (no node logs "
                                 f"beside the run log to compare)")
    agree = chain_agreement(nodes, run.metadata.get("run_id"))
    bad = agree.regressions + agree.conflicts
    if bad:
        shown = "; ".join(bad[:MAX_LISTED])
        return Check(name, False, f"{len(agree.regressions)} epoch regressions and "
                                  f"{len(agree.conflicts)} conflicting chains in the node logs: "
                                  f"{shown}", extra={"violations": bad})
    return Check(name, True, f"{len(epochs)} epochs, strictly increasing; {agree.logs} node "
                             f"logs agree on the chain of each of their {agree.epochs} epochs")


def _events_info(run: RunData) -> Check:
    """Counts per kind; kinds outside the registry (a newer writer's) are named as such."""
    counts: dict[str, int] = {}
    for e in run.events:
        counts[str(e.get("kind"))] = counts.get(str(e.get("kind")), 0) + 1
    text = ", ".join(f"{k} x{v}" for k, v in sorted(counts.items())) or "none"
    unknown = sorted(k for k in counts if k not in set(EventKind))
    if unknown:
        text += f" (not in this version's registry: {', '.join(unknown)})"
    return Check("events", True, text, informational=True,
                 extra={"counts": counts, "unknown_kinds": unknown})


def check_run(run_dir: Path | str | RunData, *, tolerance: float = TOLERANCE,
              grace: float | None = None) -> CheckReport:
    """Check a run (its directory, its .mcap, or an already read RunData).

    `tolerance` [m] is subtracted from d_min and the agent clearance: the paper's set-based
    tasks activate at the limit, so a discrete-time run may dip below it by about v_max T.
    `grace` [s] after each fault window (default: recovery.grace_s of the run).
    """
    run = run_dir if isinstance(run_dir, RunData) else read_run(run_dir)
    human = run.scenario["agent"]["kind"] == "human"
    timeline = fault_timeline(run, grace=grace)
    checks = [
        _check_complete(run),
        *_windowed(run, timeline, "bridge (eq. 13)", lambda r: _check_bridge(r, human)),
        *_windowed(run, timeline, "antennas reach the base", _check_antenna_chain),
        *_windowed(run, timeline, "antenna-body >= d_min", lambda r: _check_bodies(r, tolerance)),
        *_check_walls(run, tolerance, human),
        *_check_speeds(run),
        _check_crossings(run),
        _check_goals(run, human),
        _check_slack_waits(run, timeline, human),
        _check_chains(run),
        _events_info(run),
    ]
    where = str(run.path) if run.path is not None else "<memory>"
    return CheckReport(
        run=where, samples=int(run.pos.shape[0]), truncated=run.truncated, checks=checks,
        outcomes=run_outcomes(run, checks), recovery=recovery_report(run, timeline),
    )


def _subset(run: RunData, rows: NDArray[np.bool_]) -> RunData:
    """The run at the chosen samples only (for the checks judged per sample)."""
    steps = run.steps[rows] if run.steps.shape[0] == run.t.shape[0] else run.steps
    return replace(run, t=run.t[rows], pos=run.pos[rows], vel=run.vel[rows], steps=steps)


def _windowed(run: RunData, timeline: FaultTimeline, name: str,
              judge: Callable[[RunData], Check]) -> list[Check]:
    """A per-sample guarantee judged outside the fault windows (and the grace after each),
    plus an informational row for the samples inside them.  Without faults: `judge(run)`,
    unchanged."""
    if not timeline.windows:
        return [judge(run)]
    judged = timeline.judged(run.t)
    where = f"fault windows ({timeline.labels()}; {timeline.grace_s:.1f} s grace after each)"
    if judged.any():
        outside = judge(_subset(run, judged))
    else:
        outside = Check(name, True, "no sample outside the fault windows")
    if not (~judged).any():
        return [replace(outside, detail=f"outside {where}: {outside.detail}; no sample "
                                        "inside them")]
    inside = judge(_subset(run, ~judged))
    if inside.passed:
        short = "held" if name.startswith("bridge") else "passed"
    elif name.startswith("bridge"):
        broken = inside.worst or 0.0  # the bridge check's worst: samples broken
        short = f"broken {broken * float(run.scenario['T']):.1f} s ({broken:.0f} samples)"
    else:
        short = "violated, see below"
    main = replace(outside, detail=f"outside fault windows: {outside.detail}; inside "
                                   f"({timeline.labels()}): {short}",
                   extra={**outside.extra, "grace_s": timeline.grace_s,
                          "judged_samples": int(judged.sum()),
                          "inside_samples": int((~judged).sum()),
                          "inside_passed": inside.passed})
    info = Check(f"{name}, inside fault windows", inside.passed, f"{where}: {inside.detail}",
                 informational=True, worst=inside.worst, t_worst=inside.t_worst)
    return [main, info]


def run_outcomes(run: RunData, checks: list[Check]) -> dict[str, Any]:
    """The figures a study tabulates per run, derived here so that `check` and the study's
    runs.csv can never disagree:
    - success: every goal reached in order and the bridge (eq. 13) held at every sample (the
      sweep's criterion; for a human agent too, although its checks are informational);
    - goal_time_s: sim time the last goal was reached [s], None unless every goal was;
    - bridge_fraction: share of samples at which the bridge held (a sample without base or
      agent state counts as broken, as in the bridge check);
    - min_body_distance_m: closest approach of an antenna to any other body [m] (None: never
      two bodies at once);
    - epochs: distinct /chain epochs in force during the run;
    - slack_wait_s: the longest wait with more than 3 m of chain slack [s] (analysis/slack.py;
      0 for none or a human agent)."""
    by_name = {c.name: c for c in checks}
    goals = by_name["goals reached in order"]
    s = run.pos.shape[0]
    held = bridge_series(run) & np.isfinite(run.pos[:, [0, -1], :]).all(axis=(1, 2))
    reached = goals.extra.get("reached", [])
    goal_time = (float(reached[-1]["t"]) if goals.passed and reached else None)
    ant = antenna_columns(run)
    closest = None
    if len(ant) and s:
        d = body_distances(run)[:, ant, :]
        finite = d[np.isfinite(d)]
        closest = float(finite.min()) if finite.size else None
    return {
        "success": bool(goals.passed and s > 0 and held.all()),
        "goal_time_s": goal_time,
        "bridge_fraction": float(held.mean()) if s else 0.0,
        "min_body_distance_m": closest,
        "epochs": len({int(c["epoch"]) for c in run.chains}),
        "slack_wait_s": float(by_name["robot stalled with spare chain"].worst or 0.0),
    }


def main_check(run_dir: Path | str) -> int:
    """CLI entry: print the report; 0 when every (non-informational) check passes, else 1."""
    try:
        report = check_run(run_dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"check: {exc}", file=sys.stderr)
        return 1
    print(report.format())
    return 0 if report.ok else 1
