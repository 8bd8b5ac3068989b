"""Fault windows and recovery metrics, derived from a merged run log (events, chains, poses).

Every figure here comes from the run log v1 alone (and `run.json` beside it, when there is
one): nothing trusts a node's bookkeeping, like `check`.  docs/recovery.md says the same
for users, with examples.

Fault windows
-------------
A fault is a `fault_injected` event (its `fault` field names the fault as given, e.g.
`--kill antenna-4@30`; its kind is the first word, `kill`, or from its signal when the text
has none: SIGKILL kill, SIGSTOP pause).  Its window is [start, end]:

- start: the `fault_injected` time [s];
- end: the matching `fault_ended` (same `fault` text, else the next one of that kind for
  that node; `launch --restart` logs one naming the kill it heals); a kill (or a node loss)
  without one lasts until a `restart` fault or a `node_restarted` event of that node, else
  to the end of the run; any other fault without an end lasts to the end of the run, except
  a `restart`, which is an instant (start = end) when nothing ends it.
- targets: the nodes its `nodes` field lists (link faults), else the event's node plus
  every node of the scenario named in the fault text (`*` names every node);
- a `fault_injected` with `sent` false (the process had already ended) is no fault;
- a `node_lost` that no fault window of that node explains (from 2 s + 2 T before its start
  to its end plus the grace period) is a fault of kind `lost`, unscheduled: a crash or a
  `kill -9` by hand.  Its start is the `node_lost` time (the merge places an untimed one
  at the node's last state);
- a `--kill`/`--pause` in `run.json`'s options that no event records (the virtual clock
  logs no `fault_injected` for a pause) is taken from there (`source` "run.json").

The grace period after each window (`grace_s`) is the time the swarm is given to see a
fault healed and elect again before `check` judges it: the liveliness lease (2 s: a node
that stops is seen gone, one that resumes is seen back, no later), plus the election's
round period (1 s; T in lockstep) for the next round to start, plus its round timeout
(max(2 s, 3 (3n + 1)(T_c + jitter)), swarm/electionport.py) for that round to end, aborted
or not.  It does not include the antennas' travel back into formation.

Per-fault metrics (seconds of sim time; None where not applicable or never happened)
-----------------------------------------------------------------------------------
- `detect_s`: start -> the first event, from start (less one control period T: a node stamps
  an event with its latest step's time, so in lockstep the loss a kill causes is logged at
  the step before the kill's) to end + grace, by which a node shows it noticed: `peer_lost`
  of a target (logged by another node), `round_aborted` or `hop_abandoned` (logged by a
  node that is not a removed target), or `disconnected`.  0 when logged at the fault's own
  time or before it.
- `recover_s`: start -> the first chain that accounts for the fault.  For a fault that
  removes nodes (kill, pause, restart, lost, base; or signal SIGKILL/SIGSTOP) with a target
  antenna named (order or agent link) by the chain in force at start: the first /chain
  record at or after start, and no later than the fault's end, that names none of them
  (0 when the chain in force named none).  Otherwise, or when no such chain came before
  the fault ended: the first sample at or after the end at which the chain in force holds
  the bridge (series.chain_holds_series: every link from the base to the agent link and
  on to the agent a two-way radio edge).  None when neither happens before the run ends.
- `rejoin_s`: for a healed fault that removed target antennas named by the chain in force
  at start: end -> the first /chain record at or after the end that names them all again.
- `bridge_down_s`: T x the samples at which the bridge (eq. 13, series.bridge_series; a
  sample without base or agent state counts as broken) is broken, from start until the
  bridge holds again after the last sample broken inside [start, end + grace] (to the end
  of the run if it never does).  0 when the bridge never broke inside that span.
- `bridge_back_s`: start -> that first sample holding again (0 when it never broke, None
  when it never held again).

Per-run summary (`recovery_summary`, flat, for summary.json, check.json and study columns)
----------------------------------------------------------------------------------------
`faults` (windows), `faults_detected`, `faults_recovered`, `faults_not_injected` (the run
ended first, or `sent` false), `detect_s_median`/`_max`, `recover_s_median`/`_max`,
`rejoin_s_median`/`_max`, `bridge_back_s_max` (over faults with a value; None when none),
`fault_time_s` (union of the windows with their grace, within the run), `grace_s`,
`bridge_down_s` (T x broken samples over the whole run), `bridge_down_inside_s` and
`bridge_down_outside_s` (the same inside and outside the windows with grace).
"""

from __future__ import annotations

import math
import re
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from manet_mesh.analysis.series import bridge_series, chain_holds_series, run_options
from manet_mesh.runlog.reader import RunData

LEASE_S: Final = 2.0  # Zenoh liveliness lease and the virtual clock's (swarm/coordinator.py)
ROUND_PERIOD_S: Final = 1.0  # the election's round period off lockstep (electionport.py)
ROUND_TIMEOUT_MIN_S: Final = 2.0  # the floor of its round timeout (electionport.py)
EPS: Final = 1e-6  # [s] events logged "at" a time may differ by float noise
LOST_BEFORE_S: Final = 2.0  # [s] a node_lost this much (+ 2 T) before a fault is that fault's

REMOVING_KINDS: Final = frozenset({"kill", "pause", "restart", "lost", "base"})
REMOVING_SIGNALS: Final = frozenset({"SIGKILL", "SIGSTOP"})
KILL_KINDS: Final = frozenset({"kill", "lost"})  # last until a restart when never ended
LOST_LOG_S: Final = 2.0  # [s] a killed node's log may lack this much before its death
NOTICE_KINDS: Final = frozenset({"peer_lost", "round_aborted", "hop_abandoned",
                                 "disconnected"})


@dataclass
class FaultWindow:
    """One fault and when it was in force, [start, end] in sim seconds."""

    kind: str  # kill, pause, restart, partition, ..., or lost (an unscheduled node_lost)
    spec: str  # the fault as logged (`fault` field), or "node_lost NAME"
    node: str  # the node its event names
    targets: tuple[str, ...]  # nodes of the run it is about
    start: float  # [s]
    end: float  # [s]; the run's end when nothing ended it
    ended: bool = False  # a fault_ended (or a restart) closed it before the run's end
    removes: bool = False  # its targets stop taking part (killed, stopped, respawned)
    scheduled: bool = True  # False: a node_lost no scheduled fault explains
    source: str = "events"  # or "run.json": asked for there, never logged
    signal: str = ""
    healed_by: str | None = None  # the restart that ended a kill
    log_cut: float | None = None  # [s] a killed node's log ends here, before `start`

    def label(self) -> str:
        """Short text for reports and plots: `kill antenna-4 @30 s`, `pause antenna-2 @25-37 s`,
        `partition base,antenna-1|* @30-40 s` (what the fault text says it is about)."""
        what = self.spec[2:].partition("@")[0].strip() if self.spec.startswith("--") else ""
        _, _, about = what.partition(" ")
        if about:
            who = about if len(about) <= 40 else about[:37] + "..."
        else:
            who = ", ".join(self.targets[:3]) + (", ..." if len(self.targets) > 3 else "")
        span = f"{self.start:g}-{self.end:g} s" if self.ended and self.end > self.start else \
            f"{self.start:g} s"
        return f"{self.kind} {who} @{span}"


@dataclass(frozen=True)
class FaultTimeline:
    """The windows of a run, the grace after each, and how many faults never landed."""

    windows: list[FaultWindow]
    grace_s: float
    not_injected: int = 0
    t_end: float = 0.0  # [s] the run's last sample (or event)
    options: dict[str, Any] = field(default_factory=dict)

    def judged(self, t: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(S,) True at the samples outside every window and its grace [start, end + grace]."""
        out = np.ones(t.shape[0], dtype=bool)
        for w in self.windows:
            begin = w.start if w.log_cut is None else min(w.start, w.log_cut)
            out &= ~((t >= begin - EPS) & (t <= w.end + self.grace_s + EPS))
        return out

    def labels(self) -> str:
        return ", ".join(w.label() for w in self.windows)


# -- run metadata ---------------------------------------------------------------------------


def grace_s(run: RunData, options: dict[str, Any] | None = None) -> float:
    """The grace period after a fault window [s] (module docstring)."""
    opts = run_options(run) if options is None else options
    period = float(run.scenario.get("T", 0.3))
    n = sum(1 for k in run.kinds if k == "antenna")
    hop = _num(opts.get("tc")) + _num(opts.get("jitter"))  # [s]
    round_period = period if opts.get("clock") == "lockstep" else ROUND_PERIOD_S
    # the lease is wall time: in real time at speed x it is x times as long in sim time
    speed = (_num(opts.get("speed")) or 1.0) if opts.get("clock") == "realtime" else 1.0
    return LEASE_S * speed + round_period + max(ROUND_TIMEOUT_MIN_S, 3.0 * (3 * n + 1) * hop)


def _num(value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return 0.0
    return v if math.isfinite(v) and v > 0 else 0.0


# -- fault windows --------------------------------------------------------------------------


def _fault_kind(text: str, signal: str) -> str:
    first = text.strip().lstrip("-").split(maxsplit=1)
    word = first[0] if first else ""
    if word and "@" not in word and re.fullmatch(r"[A-Za-z][\w-]*", word):
        return word.lower()
    return {"SIGKILL": "kill", "SIGSTOP": "pause"}.get(signal, "fault")


def _targets(run: RunData, node: str, text: str) -> tuple[str, ...]:
    tokens = set(re.split(r"[^\w-]+", text))
    named = [n for n in run.names if n in tokens]
    if "*" in text:
        named = list(run.names)
    first = [node] if node in run.names else []
    return tuple(dict.fromkeys(first + named))


def _t_end(run: RunData) -> float:
    if run.t.size:
        return float(run.t[-1])
    times = [float(e["t"]) for e in run.events if _is_time(e.get("t"))]
    return max(times, default=0.0)


def _is_time(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def fault_timeline(run: RunData, *, grace: float | None = None) -> FaultTimeline:
    """Every fault window of the run (module docstring), in start order."""
    opts = run_options(run)
    g = grace_s(run, opts) if grace is None else float(grace)
    t_end = _t_end(run)
    windows: list[FaultWindow] = []
    open_: list[FaultWindow] = []
    not_injected = 0
    events = sorted((e for e in run.events if _is_time(e.get("t"))), key=lambda e: float(e["t"]))
    for e in events:
        kind, t, node = str(e.get("kind")), float(e["t"]), str(e.get("node", ""))
        fields = e.get("fields") or {}
        text, sig = str(fields.get("fault", "")), str(fields.get("signal", ""))
        if kind == "fault_not_injected":
            not_injected += 1
        elif kind == "fault_injected":
            if fields.get("sent") is False:
                not_injected += 1
                continue
            if any(w.spec == text and w.node == node for w in open_):
                continue  # the same fault logged twice (by the launcher and by the node)
            fk = _fault_kind(text, sig)
            nodes = fields.get("nodes")  # a link fault names the nodes it is about
            targets = (tuple(n for n in run.names if n in nodes) if isinstance(nodes, list)
                       else _targets(run, node, text))
            w = FaultWindow(fk, text or f"{fk} {node}", node, targets, t,
                            t_end, removes=fk in REMOVING_KINDS or sig in REMOVING_SIGNALS,
                            signal=sig)
            if fk == "restart":
                for k in open_[:]:
                    if k.kind in KILL_KINDS and set(k.targets) & set(w.targets):
                        k.end, k.ended, k.healed_by = t, True, w.spec
                        open_.remove(k)
                w.end = t  # an instant unless a fault_ended comes
                w.ended = True
            windows.append(w)
            open_.append(w)
        elif kind == "node_restarted":  # a kill nothing else ended ends when it respawns
            for k in open_[:]:
                if k.kind in KILL_KINDS and node in k.targets:
                    k.end, k.ended = t, True
                    k.healed_by = str(fields.get("fault") or "node_restarted")
                    open_.remove(k)
        elif kind == "fault_ended":
            match = next((w for w in open_ if text and w.spec == text), None)
            if match is None:
                fk = _fault_kind(text, sig)
                match = next((w for w in open_ if w.node == node and w.kind == fk), None)
            if match is not None:
                match.end, match.ended = max(t, match.start), True
                if sig == "respawn" and match.kind in KILL_KINDS:
                    match.healed_by = f"respawn ({node})"
                open_.remove(match)
    # a respawned node is down until it has rejoined the swarm (node_rejoined: it steps
    # again), not from the moment the launcher started its process (imports, the mesh)
    rejoined = sorted((float(e["t"]), str(e.get("node"))) for e in events
                      if e.get("kind") == "node_rejoined")
    for w in windows:
        if w.kind in KILL_KINDS and w.healed_by is not None:
            back = [t for t, n in rejoined if n in w.targets and t >= w.end - EPS]
            if back:
                w.end = back[0]
    # a SIGKILLed node's log loses its last records (the node log flushes about once a wall
    # second: runlog/nodelog.py): its samples are missing from just before the kill, and it
    # is the log that is missing there, not the node: the window starts at the first of them
    step = float(run.scenario["T"])
    for w in windows:
        if w.kind not in KILL_KINDS or not w.targets:
            continue
        for n in w.targets:
            if n not in run.names:
                continue
            seen = np.isfinite(run.pos[:, run.index(n), 0]) & (run.t < w.start - EPS)
            if seen.any():
                first_missing = float(run.t[np.nonzero(seen)[0][-1]]) + step
                if w.start - LOST_LOG_S <= first_missing < w.start:
                    w.log_cut = first_missing  # judged from here; timed from the kill
    windows += _from_options(run, opts, windows, t_end)
    windows += _unexplained_losses(run, events, windows, g, t_end)
    for w in windows:
        w.end = min(w.end, max(t_end, w.start))
        w.ended = w.ended and w.end < t_end - EPS
    windows.sort(key=lambda w: (w.start, w.spec))
    return FaultTimeline(windows, g, not_injected, t_end, opts)


def _from_options(run: RunData, opts: dict[str, Any], logged: list[FaultWindow],
                  t_end: float) -> list[FaultWindow]:
    """--kill NAME@T / --pause NAME@T+D asked in run.json that no event records."""
    out: list[FaultWindow] = []
    period = float(run.scenario.get("T", 0.3))
    for kind in ("kill", "pause"):
        specs = opts.get(kind)
        for text in specs if isinstance(specs, list) else []:
            name, _, when = str(text).partition("@")
            at_text, _, dur_text = when.partition("+")
            try:
                at = float(at_text)
                dur = float(dur_text) if kind == "pause" else 0.0
            except ValueError:
                continue
            if name not in run.names or at > t_end or any(
                    w.kind == kind and name in w.targets
                    and abs(w.start - at) <= LOST_LOG_S + period + EPS
                    for w in logged):  # a kill's window may start at its log's cut, before
                continue
            end = min(at + dur, t_end) if kind == "pause" else t_end
            out.append(FaultWindow(kind, f"--{kind} {text}", name, (name,), at, end,
                                   ended=kind == "pause" and at + dur < t_end, removes=True,
                                   source="run.json"))
    return out


def _unexplained_losses(run: RunData, events: list[dict[str, Any]], windows: list[FaultWindow],
                        g: float, t_end: float) -> list[FaultWindow]:
    out: list[FaultWindow] = []
    before = LOST_BEFORE_S + 2.0 * float(run.scenario.get("T", 0.3))
    for e in events:
        if e.get("kind") != "node_lost":
            continue
        t, node = float(e["t"]), str(e.get("node", ""))
        if any(node in w.targets and w.start - before <= t <= w.end + g + EPS
               for w in [*windows, *out]):
            continue
        status = (e.get("fields") or {}).get("exit_status")
        restart = next((w for w in windows if w.kind == "restart" and node in w.targets
                        and w.start >= t), None)
        end = restart.start if restart is not None else t_end
        out.append(FaultWindow("lost", f"node_lost {node} (exit status {status})", node,
                               (node,) if node in run.names else (), t, end,
                               ended=restart is not None, removes=True, scheduled=False,
                               healed_by=None if restart is None else restart.spec))
    return out


# -- per-fault metrics ----------------------------------------------------------------------


def _named(chain: dict[str, Any] | None) -> set[str]:
    if chain is None:
        return set()
    out = {str(o) for o in chain.get("order") or []}
    if chain.get("agent_link") is not None:
        out.add(str(chain["agent_link"]))
    return out


def _detect(run: RunData, w: FaultWindow, g: float) -> tuple[float | None, str | None]:
    # a node stamps an event with its latest step's time: in lockstep the loss a kill causes
    # is logged at the step before the one the kill lands on
    early = float(run.scenario.get("T", 0.3)) + EPS
    for e in run.events:
        if not _is_time(e.get("t")):
            continue
        t, kind, node = float(e["t"]), str(e.get("kind")), str(e.get("node", ""))
        if kind not in NOTICE_KINDS or not w.start - early <= t <= w.end + g + EPS:
            continue
        fields = e.get("fields") or {}
        peer = fields.get("peer")
        if kind == "peer_lost" and (peer not in w.targets or node == peer):
            continue  # a loss of another node, or a node's note about itself
        if kind in ("round_aborted", "hop_abandoned") and w.removes and node in w.targets:
            continue  # a removed node cannot notice its own removal
        return max(0.0, t - w.start), f"{node} {kind}"
    return None, None


def _recover(run: RunData, w: FaultWindow, holds: NDArray[np.bool_],
             antennas: set[str]) -> tuple[float | None, int | None, str]:
    gone = (set(w.targets) & antennas) if w.removes else set()
    named_at_start = gone & _named(run.chain_at(w.start))
    if w.removes and gone:
        if not named_at_start:
            c0 = run.chain_at(w.start)
            return 0.0, None if c0 is None else int(c0["epoch"]), "chain in force left it out"
        for c in run.chains:
            t = float(c["t"])
            if t < w.start - EPS or (w.ended and t > w.end + EPS):
                continue
            if not _named(c) & named_at_start:
                return t - w.start, int(c["epoch"]), f"first chain without {_names(gone)}"
        if not w.ended:
            return None, None, f"no chain without {_names(gone)}"
    rows = np.nonzero((run.t >= w.end - EPS) & holds)[0]
    if rows.size == 0:
        return None, None, "the chain in force never held the bridge after the end"
    k = int(rows[0])
    now = run.chain_at(float(run.t[k]))
    return (float(run.t[k]) - w.start, None if now is None else int(now["epoch"]),
            "chain in force holds the bridge after the end")


def _names(names: set[str]) -> str:
    return ", ".join(sorted(names))


def _rejoin(run: RunData, w: FaultWindow, antennas: set[str]) -> tuple[float | None, int | None]:
    gone = set(w.targets) & antennas & _named(run.chain_at(w.start)) if w.removes else set()
    if not gone or not w.ended:
        return None, None
    for c in run.chains:
        if float(c["t"]) >= w.end - EPS and gone <= _named(c):
            return float(c["t"]) - w.end, int(c["epoch"])
    return None, None


def _bridge(run: RunData, w: FaultWindow, g: float,
            broken: NDArray[np.bool_]) -> tuple[float, float | None]:
    period = float(run.scenario.get("T", 0.3))
    t = run.t
    inside = np.nonzero(broken & (t >= w.start - EPS) & (t <= w.end + g + EPS))[0]
    if inside.size == 0:
        return 0.0, 0.0
    last = int(inside[-1])
    back = np.nonzero(~broken[last:])[0]
    stop = last + int(back[0]) if back.size else t.size
    span = broken[:stop] & (t[:stop] >= w.start - EPS)
    down = float(span.sum()) * period
    return down, (float(t[stop]) - w.start if back.size else None)


def broken_series(run: RunData) -> NDArray[np.bool_]:
    """(S,) the bridge is broken, or cannot be judged (no base or agent state): as `check`."""
    if run.pos.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    ends_known = np.isfinite(run.pos[:, [0, -1], :]).all(axis=(1, 2))
    return np.asarray(~bridge_series(run) | ~ends_known)


def recovery(run: RunData, timeline: FaultTimeline | None = None) -> list[dict[str, Any]]:
    """One dict per fault window: what it was, when, and its metrics (module docstring)."""
    tl = fault_timeline(run) if timeline is None else timeline
    if not tl.windows:
        return []
    holds = chain_holds_series(run)
    broken = broken_series(run)
    antennas = {n for n, k in zip(run.names, run.kinds, strict=False) if k == "antenna"}
    rows = []
    for w in tl.windows:
        detect, by = _detect(run, w, tl.grace_s)
        recover, epoch, how = _recover(run, w, holds, antennas)
        rejoin, rejoin_epoch = _rejoin(run, w, antennas)
        down, back = _bridge(run, w, tl.grace_s, broken)
        rows.append({key: _round(v) for key, v in {
            "fault": w.spec, "kind": w.kind, "label": w.label(), "node": w.node,
            "targets": list(w.targets), "scheduled": w.scheduled, "source": w.source,
            "start_s": w.start, "end_s": w.end, "ended": w.ended, "healed_by": w.healed_by,
            "judged_from_s": w.end + tl.grace_s,
            "detect_s": detect, "detected_by": by,
            "recover_s": recover, "recover_epoch": epoch, "recover_rule": how,
            "rejoin_s": rejoin, "rejoin_epoch": rejoin_epoch,
            "bridge_down_s": down, "bridge_back_s": back,
        }.items()})
    return rows


def _round(value: Any) -> Any:
    """Times to the microsecond: k T sums carry float noise (1.2000000000000171 s)."""
    return round(value, 6) if isinstance(value, float) and math.isfinite(value) else value


def _stat(values: Sequence[float | None], how: str) -> float | None:
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return None
    return float(statistics.median(finite)) if how == "median" else max(finite)


def recovery_summary(run: RunData, rows: list[dict[str, Any]],
                     timeline: FaultTimeline) -> dict[str, Any]:
    """The flat per-run figures (module docstring); keys are stable, units in the names."""
    period = float(run.scenario.get("T", 0.3))
    broken = broken_series(run)
    judged = timeline.judged(run.t)
    t_end = timeline.t_end
    spans = sorted((w.start, min(w.end + timeline.grace_s, t_end)) for w in timeline.windows)
    covered, reach = 0.0, -math.inf
    for a, b in spans:
        if b > reach:
            covered += b - max(a, reach)
            reach = b
    out: dict[str, Any] = {
        "faults": len(rows),
        "faults_detected": sum(r["detect_s"] is not None for r in rows),
        "faults_recovered": sum(r["recover_s"] is not None for r in rows),
        "faults_not_injected": timeline.not_injected,
    }
    for key in ("detect_s", "recover_s", "rejoin_s"):
        out[f"{key}_median"] = _stat([r[key] for r in rows], "median")
        out[f"{key}_max"] = _stat([r[key] for r in rows], "max")
    out["bridge_back_s_max"] = _stat([r["bridge_back_s"] for r in rows], "max")
    out["fault_time_s"] = covered
    out["grace_s"] = timeline.grace_s
    out["bridge_down_s"] = float(broken.sum()) * period
    out["bridge_down_inside_s"] = float((broken & ~judged).sum()) * period
    out["bridge_down_outside_s"] = float((broken & judged).sum()) * period
    return {key: _round(v) for key, v in out.items()}


def recovery_report(run: RunData, timeline: FaultTimeline | None = None) -> dict[str, Any]:
    """check.json's `recovery` part: the grace period, one row per fault, the summary."""
    tl = fault_timeline(run) if timeline is None else timeline
    rows = recovery(run, tl)
    return {"grace_s": tl.grace_s, "faults": rows, "summary": recovery_summary(run, rows, tl)}


def format_recovery(report: dict[str, Any]) -> list[str]:
    """Lines for `manet-mesh check` (none for a run without faults)."""
    rows = report.get("faults") or []
    if not rows:
        return []

    def s(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f} s"

    lines = []
    for r in rows:
        rejoin = f", back in a chain {s(r['rejoin_s'])} after its end" \
            if r["rejoin_s"] is not None else ""
        lines.append(f"  fault {r['label']}: detected {s(r['detect_s'])}"
                     f"{' (' + r['detected_by'] + ')' if r['detected_by'] else ''}, "
                     f"recovered {s(r['recover_s'])} ({r['recover_rule']}){rejoin}, "
                     f"bridge down {r['bridge_down_s']:.1f} s")
    m = report["summary"]
    many = "fault" if m["faults"] == 1 else "faults"
    lines.append(f"  recovery: {m['faults']} {many}, detect median {s(m['detect_s_median'])}, "
                 f"recover median {s(m['recover_s_median'])}; bridge down "
                 f"{m['bridge_down_inside_s']:.1f} s inside fault windows, "
                 f"{m['bridge_down_outside_s']:.1f} s outside (grace {m['grace_s']:.1f} s "
                 "after each)")
    return lines
