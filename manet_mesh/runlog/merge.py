"""merge_run: the node logs of a process run (OUT/nodes/*.mcap) -> run log v1 (OUT/run.mcap).

In process mode no single process sees the whole swarm, yet `manet-mesh check`, the plots and
users' tools read one run.mcap with the simulation's topics.  So the launcher calls
`merge_run` after its nodes exit: the states of every node, the chain as the base (which
hosts the supervisor) followed it, every node's events, and a /scene rebuilt per step.  It is
written through RunLogWriter, so the result is v1 by construction.

Node logs of killed nodes are truncated: they are read with the reader's truncation-tolerant
scan and merged up to their cut (reported, and marked by a `log_truncated` event), because a
run in which a node died is exactly the run someone will want to look at.  Logs that cannot
be read at all (empty, cut inside the header) are skipped and reported, never fatal, unless
none is left.  What must agree (run id, scenario) raises, naming the disagreeing logs.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import manet_mesh.runlog.schemas as schemas
from manet_mesh.events import Event, EventKind, make_event
from manet_mesh.runlog.nodelog import NODES_DIR, NodeLog, read_node_log
from manet_mesh.runlog.writer import RunLogWriter, run_file

_EPS = 1e-9  # [s] a record at the step's time belongs before the step's states, as in sim


@dataclass(frozen=True)
class MergeReport:
    """What merge_run wrote and what it had to work around."""

    path: Path  # the run.mcap written
    nodes: tuple[str, ...]  # scenario nodes with a readable log, scenario order
    missing: tuple[str, ...]  # scenario nodes without any readable log
    truncated: tuple[Path, ...]  # logs that end mid-write; merged up to the cut
    unreadable: tuple[tuple[Path, str], ...]  # skipped logs and why
    states: int
    events: int
    chains: int
    steps: int  # distinct control steps with at least one state
    last_common_step: int | None  # last step that every scenario node reported
    last_step: dict[str, int] = field(default_factory=dict)  # per node with states

    def format(self) -> str:
        """A few lines for the launcher's console."""
        lines = [
            f"merged {len(self.nodes)} node logs into {self.path}: {self.states} states, "
            f"{self.steps} steps (last common {self.last_common_step}), {self.chains} chains, "
            f"{self.events} events"
        ]
        if self.missing:
            lines.append(f"  missing nodes: {', '.join(self.missing)}")
        lines += [f"  truncated: {p.name} (merged up to the cut)" for p in self.truncated]
        lines += [f"  skipped: {p.name}: {why}" for p, why in self.unreadable]
        return "\n".join(lines)


def _read_logs(nodes_dir: Path) -> tuple[list[NodeLog], list[tuple[Path, str]]]:
    if not nodes_dir.is_dir():
        raise FileNotFoundError(
            f"merge: no node logs directory {nodes_dir} (each node process writes "
            f"{NODES_DIR}/<name>.mcap under the run directory)"
        )
    files = sorted(nodes_dir.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"merge: no node logs (*.mcap) in {nodes_dir}")
    logs: list[NodeLog] = []
    bad: list[tuple[Path, str]] = []
    for f in files:
        try:
            logs.append(read_node_log(f, leaves=("state", "chain")))
        except ValueError as exc:
            bad.append((f, str(exc)))
    if not logs:
        raise ValueError(f"merge: no readable node log in {nodes_dir}: " +
                         "; ".join(f"{p.name}: {why}" for p, why in bad))
    return logs, bad


def _one_run(logs: list[NodeLog], run_id: str | None, bad: list[tuple[Path, str]]) -> str:
    """Keep the logs of one run: stale logs of an earlier run in the same OUT must not mix."""
    if run_id is not None:
        for log in [g for g in logs if g.metadata.get("run_id") != run_id]:
            bad.append((log.path, f"run_id {log.metadata.get('run_id')!r}, not {run_id!r}"))
            logs.remove(log)
        if not logs:
            raise ValueError(f"merge: no node log of run {run_id!r}")
        return run_id
    ids: dict[str, list[str]] = {}
    for log in logs:
        ids.setdefault(log.metadata.get("run_id", ""), []).append(log.path.name)
    if len(ids) > 1:
        raise ValueError("merge: node logs of different runs: " +
                         "; ".join(f"run_id {k!r}: {', '.join(v)}" for k, v in ids.items()))
    return next(iter(ids))


def _scenario(logs: list[NodeLog]) -> dict[str, Any]:
    groups: dict[str, list[NodeLog]] = {}
    for log in logs:
        if log.scenario is not None:
            key = json.dumps(log.scenario, sort_keys=True)
            groups.setdefault(key, []).append(log)
    if not groups:
        raise ValueError("merge: no node log has a /scenario record")
    if len(groups) > 1:
        described = []  # the majority first: most likely the right one
        for g in sorted(groups.values(), key=len, reverse=True):
            sc = g[0].scenario or {}
            described.append(f"{', '.join(f'{x.name} ({x.path.name})' for x in g)} "
                             f"[scenario {sc.get('name')!r}, seed {sc.get('seed')!r}]")
        raise ValueError("merge: node logs disagree on /scenario: " + " vs ".join(described))
    log = next(iter(groups.values()))[0]
    assert log.scenario is not None
    return log.scenario


def _chains(logs: list[NodeLog]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The base's chain records (the agent's without a base log), epochs strictly rising,
    and an event for each record left out because its epoch did not rise (a bug or a base
    that reused epochs: `check` fails such a run from the node logs; the event says where)."""
    source = [g for g in logs if g.name == "base"] or [g for g in logs if g.name == "agent"]
    out: list[dict[str, Any]] = []
    dropped: list[dict[str, Any]] = []
    for log in source:
        for rec in log.leaf("chain"):
            if not out or int(rec["epoch"]) > int(out[-1]["epoch"]):
                out.append(rec)
            else:
                order = [str(a) for a in rec["order"]]
                dropped.append({
                    "t": float(rec["t"]), "node": log.name,
                    "kind": EventKind.CHAIN_EPOCH_NOT_RISING,
                    "detail": f"epoch {rec['epoch']} ({order}) after epoch "
                              f"{out[-1]['epoch']}: left out of /chain",
                    "fields": {"epoch": int(rec["epoch"]), "order": order,
                               "after_epoch": int(out[-1]["epoch"])}})
    return out, dropped


def _event(where: str, rec: Mapping[str, Any], t: float | None = None) -> Event:
    """A record as a registered Event (t overridden when given); a bad one raises naming
    `where`: every writer of this version validates, so it is a bug, not old data."""
    try:
        fields = rec.get("fields") or {}
        if not isinstance(fields, Mapping):
            raise TypeError(f"fields must be an object, got {fields!r}")
        return make_event(float(rec["t"]) if t is None else t, str(rec["node"]),
                          str(rec["kind"]), str(rec.get("detail", "")), **fields)
    except KeyError as exc:
        raise ValueError(f"merge: {where}: missing {exc}: {dict(rec)!r}") from None
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"merge: {where}: {exc}") from None


def _events(
    logs: list[NodeLog], extra: Iterable[Mapping[str, Any]], last_t: Mapping[str, float]
) -> list[Event]:
    """All node logs' events in time order; a record seen in several logs is kept once."""
    keyed: list[tuple[float, int, int, Event]] = []
    first_log: dict[str, int] = {}
    for rank, log in enumerate(logs):
        for i, rec in enumerate(log.events):
            ev = _event(f"{log.path.name}: event {i}", rec)
            key = json.dumps(ev.record(), sort_keys=True)
            if first_log.setdefault(key, rank) == rank:
                keyed.append((ev.t, rank, i, ev))
        if log.truncated:
            t = last_t.get(log.name, 0.0)
            detail = f"{log.path.name} ends mid-write after {log.messages} records; merged to t={t}"
            keyed.append((t, rank, len(log.events), make_event(
                t, log.name, EventKind.LOG_TRUNCATED, detail, file=log.path.name,
                records=log.messages)))
    for i, raw in enumerate(extra):
        if "node" not in raw or not raw.get("kind"):
            raise ValueError(f"merge: extra event {i} needs a node and a kind: {dict(raw)!r}")
        at = last_t.get(str(raw["node"]), 0.0) if raw.get("t") is None else float(raw["t"])
        keyed.append((at, len(logs), i, _event(f"extra event {i}", raw, at)))
    keyed.sort(key=lambda k: k[:3])
    return [k[3] for k in keyed]


def _states(logs: list[NodeLog], column: Mapping[str, int]) -> dict[tuple[int, int], Any]:
    """(step, column) -> state record; logs come sorted by start, so a restart's log wins."""
    states: dict[tuple[int, int], dict[str, Any]] = {}
    for log in logs:
        for k, rec in enumerate(log.leaf("state")):
            try:
                if rec["name"] != log.name:
                    raise ValueError(f"name {rec['name']!r}")
                states[(int(rec["step"]), column[log.name])] = rec
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"merge: {log.path}: state record {k}: bad {exc}") from None
    return states


def _write_run(
    w: RunLogWriter, n_nodes: int, by_step: Mapping[int, list[dict[str, Any]]],
    chains: list[dict[str, Any]], events: list[Event],
) -> int | None:
    """Write step by step as the simulation does (chains and events due, states, scene);
    return the last step that all n_nodes reported."""
    pending = sorted([(float(c["t"]), 0, i) for i, c in enumerate(chains)] +
                     [(e.t, 1, i) for i, e in enumerate(events)])
    p, common = 0, None
    chain: dict[str, Any] | None = None
    where: dict[str, tuple[float, float]] = {}  # last known position: a dead node stays drawn
    for step in [*sorted(by_step), None]:
        recs = by_step[step] if step is not None else []
        t_step = min(float(r["t"]) for r in recs) if recs else math.inf
        while p < len(pending) and pending[p][0] <= t_step + _EPS:
            _, what, i = pending[p]
            p += 1
            if what == 0:
                chain = chains[i]
                w.chain(chain["t"], chain["epoch"], chain["order"], chain["agent_link"])
            else:
                e = events[i]
                w.event(e.t, e.node, e.kind, e.detail, **e.fields)
        if step is None:
            break
        for r in recs:
            w.state(r["t"], step, r["name"], r["kind"], r["pos"], r["vel"], r.get("active"))
            where[r["name"]] = (float(r["pos"][0]), float(r["pos"][1]))
        common = step if len(recs) == n_nodes else common
        order = chain["order"] if chain else []
        w.scene(t_step, dict(where), order, chain["agent_link"] if chain else None)
    return common


def merge_run(
    out_dir: Path | str,
    *,
    scene_every: int | None = None,
    extra_events: Iterable[Mapping[str, Any]] = (),
    run_id: str | None = None,
    metadata: Mapping[str, str] | None = None,
) -> MergeReport:
    """Merge out_dir/nodes/*.mcap into out_dir/run.mcap (run log v1) and report.

    `scene_every`: write /scene every k steps (default: 1 Hz, as `manet-mesh sim`).
    `extra_events`: what only the launcher knows, e.g. {"t": None, "node": "antenna-2",
    "kind": "node_lost", "detail": "exit status -9", "fields": {"exit_status": -9}}; t None =
    the node's last logged state time.  Like every event they must be registered kinds with
    their declared fields (manet_mesh/events.py), else ValueError/TypeError.
    `run_id`: merge only that run's logs (others are skipped); None: all must share one.
    `metadata`: added to run.mcap's "manet-mesh" record (e.g. {"mode": "processes"}).
    Several logs of one node (a restarted node) are merged; for a step in both, the log
    started later wins.  run.mcap is replaced only when the merge succeeded.
    """
    out = Path(out_dir)
    logs, bad = _read_logs(out / NODES_DIR)
    rid = _one_run(logs, run_id, bad)
    scenario = _scenario(logs)
    schemas.check_scenario(scenario)
    names = [str(n["name"]) for n in scenario["nodes"]]
    column = {n: i for i, n in enumerate(names)}
    for log in logs:
        if log.name not in column:
            raise ValueError(f"merge: {log.path}: node {log.name!r} is not in the scenario")
    logs.sort(key=lambda g: (column[g.name], g.first_wall_ns or 0))
    states = _states(logs, column)
    last_t: dict[str, float] = {}
    last_step: dict[str, int] = {}
    for (step, col), rec in sorted(states.items()):
        last_t[names[col]], last_step[names[col]] = float(rec["t"]), step
    chains, not_rising = _chains(logs)
    extra = [*extra_events, *not_rising]
    events = _events(logs, extra, last_t)
    # Nodes that ran to the end stop a step apart in real time (each sees the end of the run
    # at its own phase): keep the steps every one of them reported, so the last sample is not
    # a half-empty swarm.  A node that died (node_lost) does not hold the run back.
    lost = {e.node for e in events if e.kind == EventKind.NODE_LOST}
    lost |= {g.name for g in logs if g.truncated}
    finishers = [last_step[n] for n in names if n in last_step and n not in lost]
    end = min(finishers) if finishers else None
    by_step: dict[int, list[dict[str, Any]]] = {}
    for (step, _), rec in sorted(states.items(), key=lambda kv: (kv[0][0], kv[1]["t"], kv[0][1])):
        if end is None or step <= end:
            by_step.setdefault(step, []).append(rec)
    every = scene_every if scene_every is not None else max(1, round(1.0 / float(scenario["T"])))
    meta = {"scenario": str(scenario["name"]), "seed": str(scenario["seed"]), "run_id": rid,
            "merged_from": f"{len(logs)} node logs", **(metadata or {})}
    dst, tmp = run_file(out), out / "run.merging.mcap"
    try:
        with RunLogWriter(tmp, metadata=meta, scene_every=every) as w:
            w.scenario(scenario)
            common = _write_run(w, len(names), by_step, chains, events)
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)
    present = {g.name for g in logs}
    return MergeReport(
        path=dst,
        nodes=tuple(n for n in names if n in present),
        missing=tuple(n for n in names if n not in present),
        truncated=tuple(g.path for g in logs if g.truncated),
        unreadable=tuple(bad),
        states=len(states),
        events=len(events),
        chains=len(chains),
        steps=len(by_step),
        last_common_step=common,
        last_step=last_step,
    )
