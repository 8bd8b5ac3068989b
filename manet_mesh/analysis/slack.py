"""Waits with slack: the robot stood still while the chain still had length to give.

A robot that waits with its chain taut (every link at its comfort limit d_max) waits for a
reason: the chain cannot reach further, and the paper asks it to wait.  A robot that waits
while links of the chain in force are well short of d_max is stalled by the controller, not
by the geometry (issue 12: on a U-shaped corridor four links around the bend sat at 12-14 m
against 16 m while the robot waited 5 m short of its goal, to the end of the run).  This
module finds those intervals in a run's log so that `check` can fail them and a study can
count them.

Definitions (all from the merged log; nothing from the controller's tuning):
- *waiting*: between the agent's `agent_waiting` and its next `agent_resumed` (or the end),
  or without net progress (less than `STILL_SPEED` x the span) over a span longer than
  `STILL_S`, before its last goal;
- a link's *slack*: d_max of its tighter end, minus `TAUT_M`, minus its length, at least 0
  (a link within `TAUT_M` of d_max is taut: the controller holds links a little inside the
  limit, and that is not spare length); in a `--los` run, a link whose line a wall crosses
  has the range los_factor x r_max, so its limit is los_factor x d_max (less `TAUT_M`):
  a link held short by the wall is not spare length either;
- the chain's *slack*: the sum over the links of the chain in force at that sample, the
  agent link included;
- a *wait with slack*: a maximal interval of waiting samples, judged outside fault windows,
  at which the chain's slack exceeds `SLACK_M`.  One longer than `STALL_S` fails `check`
  ("robot stalled with spare chain").
A human agent is never judged (it does not wait for the chain; issue 12 asks this of robots).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manet_mesh.analysis.series import chain_links, chain_rows, link_length, los_walls
from manet_mesh.network.radio import line_cut
from manet_mesh.runlog.reader import RunData

SLACK_M = 3.0  # [m] chain slack above which a wait is "with spare chain"
STALL_S = 10.0  # [s] a wait with slack longer than this fails check
STILL_S = 5.0  # [s] standing still this long before the last goal counts as waiting
STILL_SPEED = 0.05  # [m/s] slower than this is standing still (node.WAIT_SPEED)
TAUT_M = 0.5  # [m] a link this close to its d_max is taut, not slack

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SlackWait:
    start: float  # [s] first sample of the interval
    end: float  # [s] last sample
    slack_max_m: float  # [m] the chain's largest slack in it
    t_max: float  # [s] when
    links: tuple[tuple[str, float], ...]  # (link, slack [m]) at t_max, largest first, > 0.1 m

    @property
    def duration(self) -> float:
        return self.end - self.start

    def describe(self) -> str:
        held = ", ".join(f"{name} {s:.1f} m" for name, s in self.links[:4]) or "-"
        return (f"{self.start:.1f}-{self.end:.1f} s ({self.duration:.1f} s), slack up to "
                f"{self.slack_max_m:.1f} m at {self.t_max:.1f} s ({held})")

    def to_dict(self) -> dict[str, Any]:
        return {"start_s": self.start, "end_s": self.end, "duration_s": self.duration,
                "slack_max_m": self.slack_max_m, "t_max_s": self.t_max,
                "links": [{"link": n, "slack_m": s} for n, s in self.links]}


def chain_slack(run: RunData) -> tuple[FloatArray, list[dict[str, float]]]:
    """(S,) the chain's slack [m] at each sample (NaN: no chain in force, or an end absent)
    and, per sample, each link's slack by name ("base - antenna-7")."""
    s = run.pos.shape[0]
    total = np.full(s, np.nan)
    per: list[dict[str, float]] = [{} for _ in range(s)]
    d_max = dict(zip(run.names, run.node_param("d_max"), strict=True))
    segs, factor = los_walls(run)
    for chain, rows in chain_rows(run):
        pairs = chain_links(chain)
        if not pairs:
            continue
        acc = np.zeros(rows.shape[0])
        ok = np.ones(rows.shape[0], dtype=bool)
        for a, b in pairs:
            d = link_length(run, a, b, rows)
            if d is None:
                ok[:] = False
                continue
            full = min(d_max[a], d_max[b])
            limit = np.full(d.shape, full - TAUT_M)
            if segs is not None:  # `--los`: a wall across the line cuts the range, and the
                ia, ib = run.index(a), run.index(b)  # comfort limit scales with it
                for k in np.nonzero(np.isfinite(d) & (d < full - TAUT_M))[0]:  # else no slack
                    row = rows[k]
                    if line_cut(run.pos[row, ia], run.pos[row, ib], segs):
                        limit[k] = factor * full - TAUT_M
            slack = np.maximum(0.0, limit - d)
            ok &= np.isfinite(d)
            acc += np.where(np.isfinite(slack), slack, 0.0)
            for i, r in enumerate(rows):
                if np.isfinite(slack[i]) and slack[i] > 0.1:
                    per[int(r)][f"{a} - {b}"] = float(slack[i])
        total[rows] = np.where(ok, acc, np.nan)
    return total, per


def waiting_mask(run: RunData) -> NDArray[np.bool_]:
    """(S,) True where the robot waits (module docstring); all False for a human agent."""
    s = run.pos.shape[0]
    out = np.zeros(s, dtype=bool)
    if s == 0 or run.scenario["agent"]["kind"] == "human":
        return out
    agent = run.names[-1]
    waiting_since: float | None = None
    for e in sorted((e for e in run.events if e.get("node") == agent),
                    key=lambda e: float(e["t"])):
        if e["kind"] == "agent_waiting" and waiting_since is None:
            waiting_since = float(e["t"])
        elif e["kind"] == "agent_resumed" and waiting_since is not None:
            out |= (run.t >= waiting_since - 1e-9) & (run.t < float(e["t"]) - 1e-9)
            waiting_since = None
    if waiting_since is not None:
        out |= run.t >= waiting_since - 1e-9
    out |= _still(run)
    return out & (run.t < _last_goal_time(run))


def _still(run: RunData) -> NDArray[np.bool_]:
    """Samples inside a span longer than STILL_S over which the robot made no net progress
    (moved less than STILL_SPEED x the span).  Net, not per step: a robot dithering in
    place at 0.1 m/s between its goal and its comfort limit has not moved either (room-door
    seed 402: 140 s of it, never slow enough for a per-step test)."""
    path = run.pos[:, -1, :]
    t = run.t
    s = path.shape[0]
    still = np.zeros(s, dtype=bool)
    if s < 2:
        return still
    ends = np.searchsorted(t, t + STILL_S, side="left")  # first sample STILL_S later
    for i in np.nonzero(ends < s)[0]:
        j = int(ends[i])
        span = t[j] - t[i]
        if span > STILL_S and math.dist(path[i], path[j]) <= STILL_SPEED * span:
            still[i:j + 1] = True
    return still


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) index of every maximal run of True in `mask`."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _last_goal_time(run: RunData) -> float:
    """When the agent reached its last goal [s] (inf: never; nothing after it is a wait)."""
    goals = run.scenario["agent"]["goals"]
    reached = [e for e in run.events if e.get("kind") in ("goal_reached", "via_reached")]
    if not goals:
        return -np.inf
    last = len(goals) - 1
    done = [float(e["t"]) for e in reached
            if int((e.get("fields") or {}).get("index", -1)) == last]
    return min(done) if done else np.inf


def slack_waits(run: RunData, judged: NDArray[np.bool_] | None = None) -> list[SlackWait]:
    """Every wait with slack (module docstring), judged at the samples of `judged` only
    (default: all; check passes the samples outside fault windows)."""
    total, per = chain_slack(run)
    mask = waiting_mask(run) & (np.nan_to_num(total, nan=0.0) > SLACK_M)
    if judged is not None:
        mask &= judged
    out: list[SlackWait] = []
    for k, j in _runs(mask):
        m = k + int(np.argmax(total[k:j + 1]))
        links = tuple(sorted(per[m].items(), key=lambda kv: -kv[1]))
        out.append(SlackWait(float(run.t[k]), float(run.t[j]), float(total[m]),
                             float(run.t[m]), links))
    return out
