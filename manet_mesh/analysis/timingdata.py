"""What the timing report measures, record by record, from a run's node logs (OUT/nodes/).

The definitions are in manet_mesh/analysis/timing.py's docstring; this module reads the node
logs and run.json, and turns every pose receipt, every pose sent, every controller step and
every /proc sample into the per-record numbers the report summarises.
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from manet_mesh.network.link import LinkModel, LinkParams
from manet_mesh.runlog.nodelog import NODES_DIR, NodeLog, read_node_log
from manet_mesh.swarm.resources import RESOURCES_CSV, read_resources

KIND_ORDER: Final = ("base", "antenna", "agent")
LEAVES: Final = ("tx", "rx", "used", "state")
_REJECT_SEQ: Final = re.compile(r"^(stale|duplicate) seq (\d+)")
_EPS: Final = 1e-9  # [s] float slack on sim times


class TimingInputError(ValueError):
    """The directory is not a run with node logs; the message names it."""


def link_class(a: str, b: str) -> str:
    """The unordered class of a link between node kinds, e.g. 'antenna<->agent'."""
    x, y = sorted((a, b), key=KIND_ORDER.index)
    return f"{x}<->{y}"


@dataclass
class RunInfo:
    run_dir: Path
    clock: str
    driver: str  # "processes" or run.json's driver
    speed: float  # sim s per wall s (real time), 1 otherwise
    T: float  # control period [s]
    link: LinkParams
    t0_wall: float | None
    kinds: dict[str, str]  # node name -> kind
    scenario: dict[str, Any]
    t_end: float  # the last state record of any node [sim s]


@dataclass
class Receipts:
    """Per delivered pose after the warm-up (parallel lists), and the run's counts."""

    cls: list[str] = field(default_factory=list)
    realized: list[float] = field(default_factory=list)  # [s]
    modelled: list[float] = field(default_factory=list)  # [s]
    middleware: list[float] = field(default_factory=list)  # [sim s]
    transit_wall: list[float] = field(default_factory=list)  # [wall s], tx -> rx stamps
    # [wall s], tx -> the transport's callback, and callback -> rx (nan where not stamped)
    arrival_wall: list[float] = field(default_factory=list)
    pickup_wall: list[float] = field(default_factory=list)
    late: list[bool] = field(default_factory=list)
    # per link class: judged in range by the link model (delivered or lost), lost,
    # out of order, duplicates, sent but never handed over (all / of them in range)
    judged: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    lost: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    out_of_order: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    duplicate: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    missing: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    missing_in_range: dict[str, int] = field(default_factory=lambda: defaultdict(int))


@dataclass
class Steps:
    """Per controller step after the warm-up."""

    role: list[str] = field(default_factory=list)
    compute_us: list[float] = field(default_factory=list)
    missed: int = 0  # deadlines missed, skipped steps included
    total: int = 0  # steps with a deadline, skipped steps included
    age_cls: list[str] = field(default_factory=list)  # per neighbour pose used
    age: list[float] = field(default_factory=list)  # [s]


@dataclass
class Process:
    node: str
    pid: int
    samples: int
    cpu_percent: float  # over the samples after the warm-up (all, if fewer than 2)
    rss_mb_max: float  # the largest VmHWM / VmRSS of any sample [MiB]


def _fail(run_dir: Path, why: str) -> TimingInputError:
    return TimingInputError(f"{run_dir}: {why}")


def load_logs(run_dir: Path | str) -> tuple[RunInfo, list[NodeLog]]:
    """run.json and the node logs of a launch or `sim --clock virtual` run."""
    d = Path(run_dir)
    if not d.is_dir():
        raise _fail(d, "not a directory")
    nodes = d / NODES_DIR
    paths = sorted(nodes.glob("*.mcap")) if nodes.is_dir() else []
    if not paths:
        raise _fail(d, f"no {NODES_DIR}/*.mcap node logs: the timing report needs a `launch` "
                       "or `sim --clock virtual` run (the centralized `sim` has no radio)")
    meta: dict[str, Any] = {}
    if (d / "run.json").exists():
        meta = json.loads((d / "run.json").read_text())
    logs = [read_node_log(p, LEAVES) for p in paths]
    sc = next((lg.scenario for lg in logs if lg.scenario is not None), None)
    if sc is None:
        raise _fail(d, "no node log holds the /scenario record")
    opts = meta.get("options", {})
    clock = str(opts.get("clock") or logs[0].metadata.get("clock", "lockstep"))
    link = LinkParams(tc=float(opts.get("tc", 0.0)), jitter=float(opts.get("jitter", 0.0)),
                      jitter_kind=opts.get("jitter_kind", "uniform"),
                      loss=float(opts.get("loss", 0.0)), los=bool(opts.get("los", False)),
                      los_factor=float(opts.get("los_factor", 0.5)))
    t_end = max((s["t"] for lg in logs for s in lg.leaf("state")), default=0.0)
    info = RunInfo(
        run_dir=d, clock=clock, driver=str(meta.get("driver", "processes")),
        speed=float(opts.get("speed", 1.0)) if clock == "realtime" else 1.0,
        T=float(sc["T"]), link=link,
        t0_wall=None if meta.get("t0_wall") is None else float(meta["t0_wall"]),
        kinds={str(n["name"]): str(n["kind"]) for n in sc["nodes"]}, scenario=sc,
        t_end=float(t_end))
    return info, logs


def _link_model(info: RunInfo) -> LinkModel:
    sc = info.scenario
    walls = [(o["segment"][0][0], o["segment"][0][1], o["segment"][1][0], o["segment"][1][1])
             for o in sc.get("obstacles", [])]
    return LinkModel(info.link, int(sc["seed"]), {str(n["name"]): float(n["r_max"])
                                                  for n in sc["nodes"]}, walls)


def _realized(info: RunInfo, rx: dict[str, Any], middleware: float) -> float:
    delay = float(rx["delay"])
    if info.clock == "realtime":
        return max(middleware, delay)
    if info.clock == "lockstep":  # released floor(delay / T) steps after the send step
        return math.floor(delay / info.T + 1e-12) * info.T
    return delay  # virtual: due at t_send + delay, exactly


def _middleware(info: RunInfo, rx: dict[str, Any]) -> float:
    """Sim time from the sender's step to the receipt (rx `t`: in real time its arrival at
    the receiver's callback, in older logs the loop's pick-up) [s]; 0 in virtual time,
    where a message costs exactly its modelled delay."""
    if info.clock == "virtual":
        return 0.0
    return max(0.0, float(rx["t"]) - float(rx["t_send"]))


def receipts(info: RunInfo, logs: list[NodeLog], warmup: float) -> Receipts:
    out = Receipts()
    by_name: dict[str, list[NodeLog]] = defaultdict(list)
    for lg in logs:
        by_name[lg.name].append(lg)
    sent: dict[tuple[str, int], dict[str, Any]] = {}  # (src, seq) -> its tx record
    for lg in logs:
        for tx in lg.leaf("tx"):
            sent[(lg.name, int(tx["seq"]))] = tx
    arrived: dict[str, set[tuple[str, int]]] = defaultdict(set)  # receiver -> (src, seq)
    for lg in logs:
        dst = lg.name
        seen: dict[str, set[int]] = defaultdict(set)
        top: dict[str, int] = {}
        for rx in lg.leaf("rx"):
            if rx["type"] != "pose":
                continue
            src, seq = str(rx["src"]), int(rx["seq"])
            arrived[dst].add((src, seq))
            if float(rx["t_send"]) < warmup - _EPS or src not in info.kinds:
                seen[src].add(seq)
                top[src] = max(top.get(src, seq), seq)
                continue
            cls = link_class(info.kinds[src], info.kinds[dst])
            if seq in seen[src]:  # counted once, as a duplicate, and not delivered again
                out.duplicate[cls] += 1
                continue
            if seq < top.get(src, -1):
                out.out_of_order[cls] += 1
            seen[src].add(seq)
            top[src] = max(top.get(src, seq), seq)
            if rx["delivered"]:
                out.judged[cls] += 1
                mw = _middleware(info, rx)
                out.cls.append(cls)
                out.middleware.append(mw)
                out.modelled.append(float(rx["delay"]))
                out.realized.append(_realized(info, rx, mw))
                out.late.append(info.clock == "realtime" and mw > float(rx["delay"]) + 1e-12)
                sent_tx = sent.get((src, seq))
                w, a = rx.get("wall"), rx.get("arrived")
                sw = None if sent_tx is None else sent_tx.get("wall")
                out.transit_wall.append(
                    math.nan if sw is None or w is None else float(w) - float(sw))
                out.arrival_wall.append(
                    math.nan if sw is None or a is None else float(a) - float(sw))
                out.pickup_wall.append(
                    math.nan if w is None or a is None else float(w) - float(a))
            elif rx["reason"] == "lost":
                out.judged[cls] += 1
                out.lost[cls] += 1
        for ev in lg.events:  # poses the sequence filter dropped before any rx record
            m = _REJECT_SEQ.match(str(ev.get("fields", {}).get("reason", "")))
            src = str(ev.get("fields", {}).get("src", ""))
            if (ev["kind"] != "malformed_message" or m is None or src not in info.kinds
                    or ev["node"] != dst):
                continue
            seq = int(m.group(2))
            sent_tx = sent.get((src, seq))
            if sent_tx is None or sent_tx["type"] != "pose":
                continue
            arrived[dst].add((src, seq))
            if float(sent_tx["t"]) >= warmup - _EPS:
                cls = link_class(info.kinds[src], info.kinds[dst])
                (out.duplicate if m.group(1) == "duplicate" else out.out_of_order)[cls] += 1
    _missing(info, logs, by_name, arrived, warmup, out)
    return out


def _live_spans(lg: NodeLog, T: float) -> tuple[float, float, list[tuple[float, float]]]:
    """First and last state time of a node [s], and the spans it skipped (paused)."""
    ts = [float(s["t"]) for s in lg.leaf("state")]
    skipped = []
    for ev in lg.events:
        if ev["kind"] == "steps_skipped" and ev["node"] == lg.name:
            n = int(ev.get("fields", {}).get("count", 0))
            skipped.append((float(ev["t"]) - T, float(ev["t"]) + (n + 1) * T))
    return (min(ts, default=math.inf), max(ts, default=-math.inf), skipped)


def _missing(info: RunInfo, logs: list[NodeLog], by_name: dict[str, list[NodeLog]],
             arrived: dict[str, set[tuple[str, int]]], warmup: float, out: Receipts) -> None:
    """Poses sent while a receiver was live that it never handed to the link model."""
    link = _link_model(info)
    tail = info.T + info.link.worst_delay()  # the receiver ran on after the send [s]
    spans = {n: [_live_spans(lg, info.T) for lg in lgs] for n, lgs in by_name.items()}
    states: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, lgs in by_name.items():
        recs = sorted((s for lg in lgs for s in lg.leaf("state")), key=lambda s: s["t"])
        states[name] = (np.array([s["t"] for s in recs], dtype=float),
                        np.array([s["pos"] for s in recs], dtype=float).reshape(-1, 2))

    def pos_at(name: str, t: float) -> tuple[float, float] | None:
        ts, pos = states[name]
        i = int(np.searchsorted(ts, t + _EPS, side="right")) - 1
        return None if i < 0 else (float(pos[i, 0]), float(pos[i, 1]))

    for lg in logs:
        src = lg.name
        if src not in info.kinds:
            continue
        for tx in lg.leaf("tx"):
            t = float(tx["t"])
            if tx["type"] != "pose" or t < warmup - _EPS:
                continue
            seq = int(tx["seq"])
            for dst, dst_spans in spans.items():
                if dst == src or dst not in info.kinds or (src, seq) in arrived[dst]:
                    continue
                live = any(first <= t + _EPS and t + tail <= last + _EPS
                           and not any(a <= t <= b for a, b in skipped)
                           for first, last, skipped in dst_spans)
                if not live:
                    continue
                cls = link_class(info.kinds[src], info.kinds[dst])
                out.missing[cls] += 1
                ps, pr = pos_at(src, t), pos_at(dst, t)
                if ps is not None and pr is not None and link.in_range(src, dst, ps, pr):
                    out.missing_in_range[cls] += 1


def steps(info: RunInfo, logs: list[NodeLog], warmup: float) -> Steps:
    out = Steps()
    for lg in logs:
        role = info.kinds.get(lg.name, "?")
        for u in lg.leaf("used"):
            if float(u["t"]) < warmup - _EPS:
                continue
            out.role.append(role)
            out.compute_us.append(float(u["compute_us"]))
            out.total += 1
            out.missed += bool(u["deadline_missed"])
            for nb in u["neighbours"]:
                kind = info.kinds.get(str(nb["name"]))
                if kind is not None:
                    out.age_cls.append(link_class(role, kind))
                    out.age.append(float(nb["age"]))
        for ev in lg.events:
            if (ev["kind"] == "steps_skipped" and ev["node"] == lg.name
                    and float(ev["t"]) >= warmup - _EPS):
                n = int(ev.get("fields", {}).get("count", 0))
                out.missed += n
                out.total += n
    return out


def _sim_of_wall(logs: Iterable[NodeLog]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per node, (wall, sim t) of its tx records: when it sent what, to date /proc samples."""
    out = {}
    for lg in logs:
        pairs = sorted((float(tx["wall"]), float(tx["t"])) for tx in lg.leaf("tx")
                       if "wall" in tx)
        if pairs:
            arr = np.array(pairs)
            out[lg.name] = (arr[:, 0], arr[:, 1])
    return out


def processes(info: RunInfo, logs: list[NodeLog], warmup: float) -> list[Process]:
    rows = read_resources(info.run_dir / RESOURCES_CSV)
    clocks = _sim_of_wall(logs)
    series: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        series[(r["node"], r["pid"])].append(r)
    out = []
    for (node, pid), rs in sorted(series.items()):
        rs.sort(key=lambda r: r["wall"])
        sim = np.array([r["sim_t"] for r in rs])
        if node in clocks and np.isnan(sim).all():
            w, t = clocks[node]
            sim = np.interp([r["wall"] for r in rs], w, t, left=-math.inf)
        after = [r for r, s in zip(rs, sim, strict=True) if s >= warmup - _EPS]
        use = after if len(after) >= 2 else rs
        pct = math.nan
        if len(use) >= 2 and use[-1]["wall"] > use[0]["wall"]:
            pct = 100.0 * (use[-1]["cpu_s"] - use[0]["cpu_s"]) / (use[-1]["wall"] - use[0]["wall"])
        peaks = [x for r in rs for x in (r["rss_mb"], r["rss_peak_mb"]) if not math.isnan(x)]
        out.append(Process(node, pid, len(rs), pct, max(peaks, default=math.nan)))
    return out
