"""The timing report of one run (`manet-mesh timing RUN_DIR`), from its node logs.

Input: OUT/nodes/*.mcap (a `launch` run on any clock, or `sim --clock virtual`), OUT/run.json
(clock, speed, link options) and OUT/resources.csv (CPU and RSS per process, written by the
launcher or by `sim --clock virtual`; manet_mesh/swarm/resources.py).  Every figure covers
the poses *sent* (and the steps run, the samples taken) at sim time >= the warm-up.

**Warm-up.** Default: the first 5 s of sim time, but at most a quarter of the run (the last
state record of any node), so a short run keeps most of its records; `--warmup S` overrides.
In those 5 s every node joins, the first election round forms the chain (before it, nodes
hold still and run no controller: no `used` record; in real time at 4x the first chain was
followed at 1.1-1.4 s), Zenoh sets up its routes, and each process warms its caches.

Percentiles are numpy's default (linear between closest ranks).  A figure with no data is
NaN (null in timing.json), never 0; a count is an int (0 when nothing was counted).

Figure keys (`TimingReport.figures()`, the top level of timing.json):

- `delay_p50_ms`, `delay_p95_ms`, `delay_p99_ms`, `delay_max_ms`: realized one-way delay of
  the delivered poses [sim ms]: from the sender's step to when the receiver could use the
  pose.  Real time: max(t - t_send, delay) (a pose is held until t_send + delay, and cannot
  be used before the node picked it up at t); lockstep: floor(delay / T) * T (released that
  many steps after its send step); virtual time: delay, exactly.
- `modelled_delay_p50_ms`, `modelled_delay_p95_ms`, `modelled_delay_p99_ms`: the link
  model's delay (T_c plus jitter) of the same poses [sim ms].
- `middleware_delay_p50_ms`, `..._p95_ms`, `..._p99_ms`: the middleware's own share,
  t - t_send [sim ms]: from the sender's step time to the receiver's pick-up (the sender's
  own lateness, Zenoh, the inbound queue, the receiver's loop).  Lockstep: 0 (a pose is heard
  at its step's barrier, which costs no sim time); virtual time: 0 by construction.
- `middleware_wall_p50_ms`, `middleware_wall_p99_ms`: the same share in wall ms (sim /
  speed).
- `transit_wall_p50_ms`, `transit_wall_p99_ms`: wall time from the sender's tx record (just
  after publishing) to the receiver's rx record (when its loop took the message), from the
  two records' wall stamps [wall ms], on every clock.  (In virtual time it includes the wait
  for the window that handles the message.)
- `arrival_wall_p50_ms`, `arrival_wall_p99_ms`: the part of it up to the receiver's Zenoh
  callback (the rx record's `arrived` stamp), which is what bare Zenoh's latency measures;
  `pickup_wall_p50_ms`, `pickup_wall_p99_ms`: the rest, the inbound queue and the node
  loop until its rx record [wall ms].  Null without `arrived` stamps (in-memory runs, and
  logs from before they were written).
- `late_count`: delivered poses whose middleware share exceeded their modelled delay (real
  time only: they reached the node later than the model said; 0 on the other clocks, where
  it cannot happen).  `late_fraction`: of the delivered.
- `sent_in_range_count`: poses the link model judged in range (delivered, or dropped as
  `lost`), plus `middleware_missing_in_range_count`.  `delivered_count`, `lost_count`
  (the model's loss).  `delivery_ratio` = delivered / sent in range.
- `middleware_missing_count`: poses a sender logged (tx) while a receiver was live (it had
  started and logged a state at least T + the worst link delay later, and was not in a span
  it skipped) that the receiver never handed to the link model (no rx record, no reject);
  `middleware_missing_in_range_count`: of them, those in range by the geometry of the two
  nodes' last states at t_send.
- `out_of_order_count`, `duplicate_count`: per (sender, receiver), a pose whose seq is below
  one handled before, or equal to one: in the rx records, plus the poses the sequence filter
  dropped as "stale seq" / "duplicate seq" (`malformed_message` events).
- `age_p50_ms`, `age_p95_ms`, `age_p99_ms`: age of the neighbour poses a controller step
  considered (`used` records: step time minus the pose's t_send) [sim ms].  A node keeps
  every pose it ever heard and its `used` record lists them all, but the controller ignores a
  body not heard for `Tuning.stale_after` (1 s: out of radio range, control/policy.py), so
  only ages up to that count here; `age_stale_fraction` is the share of listed poses older.
- `step_us_p50`, `step_us_p99`, `step_us_p50_<role>` (base, antenna, agent, where present):
  controller compute time per step (`used.compute_us`) [us].
- `deadline_miss_fraction`: real time only (NaN on the clocks without deadlines): steps that
  started more than T/2 late, plus the steps a node skipped (`steps_skipped`), over all steps
  with a deadline, skipped included.  `deadline_miss_count`.
- `cpu_percent_mean`, `cpu_percent_max`: per process, (cpu time) / (wall time) x 100 between
  its first and last /proc sample after the warm-up (all its samples if fewer than two; 100 =
  one core), then the mean and the largest over the node processes (the launcher, sampled as
  `launcher`, is listed but left out; a one-process run has one process, `sim`).
- `rss_mb_max`: the largest resident set of any process at any sample, including its peak
  (VmHWM) [MiB].  `processes`: how many were sampled.
- `warmup_s`: the warm-up used [sim s]; `speed`: sim s per wall s.

Link classes (the table and timing.json's `link_classes`): the unordered pair of node kinds
of a pose's sender and receiver: base<->antenna, antenna<->antenna, antenna<->agent,
base<->agent.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from manet_mesh.analysis import timingdata as td
from manet_mesh.analysis.timingdata import TimingInputError
from manet_mesh.control.policy import Tuning

__all__ = ["DEFAULT_WARMUP", "TimingInputError", "TimingReport", "timing_report"]

DEFAULT_WARMUP: Final = 5.0  # [sim s]
ROLES: Final = ("base", "antenna", "agent")
STALE_AFTER: Final = Tuning().stale_after  # [s] older neighbour poses are ignored by control
TIMING_JSON: Final = "timing.json"
TIMING_PNG: Final = "timing.png"


def pct(values: Any, q: float, scale: float = 1.0) -> float:
    """The q-th percentile of `values` times `scale`; NaN when there are none."""
    a = np.asarray(values, dtype=float)
    a = a[~np.isnan(a)]
    return float(np.percentile(a, q)) * scale if a.size else math.nan


def default_warmup(t_end: float) -> float:
    return min(DEFAULT_WARMUP, 0.25 * max(0.0, t_end))


def _ratio(a: int, b: int) -> float:
    return a / b if b else math.nan


@dataclass
class TimingReport:
    info: td.RunInfo
    warmup_s: float
    warmup_given: bool
    rx: td.Receipts
    steps: td.Steps
    procs: list[td.Process] = field(default_factory=list)

    # -- figures ------------------------------------------------------------------------------
    def delays(self, cls: str | None = None) -> dict[str, np.ndarray]:
        keep = np.array([cls is None or c == cls for c in self.rx.cls], dtype=bool)
        return {k: np.asarray(getattr(self.rx, k), dtype=float)[keep]
                for k in ("realized", "modelled", "middleware", "transit_wall",
                          "arrival_wall", "pickup_wall")}

    def link_classes(self) -> list[str]:
        r = self.rx
        seen = set(r.cls) | set(r.judged) | set(r.missing) | set(self.steps.age_cls)
        order = [td.link_class(a, b) for i, a in enumerate(ROLES) for b in ROLES[i:]]
        return [c for c in order if c in seen]

    def class_figures(self, cls: str | None) -> dict[str, float | int]:
        r, d = self.rx, self.delays(cls)

        def total(counts: dict[str, int]) -> int:
            return int(sum(counts.values()) if cls is None else counts.get(cls, 0))

        delivered = int(d["realized"].size)
        in_range = total(r.judged) + total(r.missing_in_range)
        late = int(sum(lt for c, lt in zip(r.cls, r.late, strict=True)
                       if cls is None or c == cls))
        known = [a for c, a in zip(self.steps.age_cls, self.steps.age, strict=True)
                 if cls is None or c == cls]
        ages = [a for a in known if a <= STALE_AFTER + 1e-9]  # what the controller considers
        speed = self.info.speed
        return {
            "delay_p50_ms": pct(d["realized"], 50, 1e3),
            "delay_p95_ms": pct(d["realized"], 95, 1e3),
            "delay_p99_ms": pct(d["realized"], 99, 1e3),
            "delay_max_ms": pct(d["realized"], 100, 1e3),
            "modelled_delay_p50_ms": pct(d["modelled"], 50, 1e3),
            "modelled_delay_p95_ms": pct(d["modelled"], 95, 1e3),
            "modelled_delay_p99_ms": pct(d["modelled"], 99, 1e3),
            "middleware_delay_p50_ms": pct(d["middleware"], 50, 1e3),
            "middleware_delay_p95_ms": pct(d["middleware"], 95, 1e3),
            "middleware_delay_p99_ms": pct(d["middleware"], 99, 1e3),
            "middleware_wall_p50_ms": pct(d["middleware"], 50, 1e3 / speed),
            "middleware_wall_p99_ms": pct(d["middleware"], 99, 1e3 / speed),
            "transit_wall_p50_ms": pct(d["transit_wall"], 50, 1e3),
            "transit_wall_p99_ms": pct(d["transit_wall"], 99, 1e3),
            "arrival_wall_p50_ms": pct(d["arrival_wall"], 50, 1e3),
            "arrival_wall_p99_ms": pct(d["arrival_wall"], 99, 1e3),
            "pickup_wall_p50_ms": pct(d["pickup_wall"], 50, 1e3),
            "pickup_wall_p99_ms": pct(d["pickup_wall"], 99, 1e3),
            "delivered_count": delivered,
            "lost_count": total(r.lost),
            "sent_in_range_count": in_range,
            "delivery_ratio": _ratio(delivered, in_range),
            "middleware_missing_count": total(r.missing),
            "middleware_missing_in_range_count": total(r.missing_in_range),
            "late_count": late,
            "late_fraction": _ratio(late, delivered),
            "out_of_order_count": total(r.out_of_order),
            "duplicate_count": total(r.duplicate),
            "age_p50_ms": pct(ages, 50, 1e3),
            "age_p95_ms": pct(ages, 95, 1e3),
            "age_p99_ms": pct(ages, 99, 1e3),
            "age_stale_fraction": _ratio(len(known) - len(ages), len(known)),
        }

    def figures(self) -> dict[str, float | int]:
        """The run's flat figures (module docstring); NaN where there is no data."""
        f = self.class_figures(None)
        s = self.steps
        us = np.asarray(s.compute_us, dtype=float)
        f["step_us_p50"] = pct(us, 50)
        f["step_us_p99"] = pct(us, 99)
        for role in ROLES:
            mine = us[np.array([r == role for r in s.role], dtype=bool)] if us.size else us
            if mine.size:
                f[f"step_us_p50_{role}"] = pct(mine, 50)
        realtime = self.info.clock == "realtime"
        f["deadline_miss_count"] = s.missed if realtime else 0
        f["deadline_miss_fraction"] = _ratio(s.missed, s.total) if realtime else math.nan
        nodes = [p for p in self.procs if p.node != "launcher"]
        cpu = [p.cpu_percent for p in nodes if not math.isnan(p.cpu_percent)]
        f["cpu_percent_mean"] = float(np.mean(cpu)) if cpu else math.nan
        f["cpu_percent_max"] = max(cpu) if cpu else math.nan
        rss = [p.rss_mb_max for p in self.procs if not math.isnan(p.rss_mb_max)]
        f["rss_mb_max"] = max(rss) if rss else math.nan
        f["processes"] = len(self.procs)
        f["warmup_s"] = self.warmup_s
        f["speed"] = self.info.speed
        return f

    # -- output -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """timing.json: the flat figures at the top level, then the detail."""
        out: dict[str, Any] = dict(self.figures())
        roles = {}
        for role in ROLES:
            us = [u for r, u in zip(self.steps.role, self.steps.compute_us, strict=True)
                  if r == role]
            if us:
                roles[role] = {"steps": len(us), "step_us_p50": pct(us, 50),
                               "step_us_p99": pct(us, 99)}
        out.update({
            "run_dir": str(self.info.run_dir), "clock": self.info.clock,
            "driver": self.info.driver, "warmup_given": self.warmup_given,
            "link_classes": {c: self.class_figures(c) for c in self.link_classes()},
            "roles": roles,
            "by_process": [{"node": p.node, "pid": p.pid, "samples": p.samples,
                            "cpu_percent": p.cpu_percent, "rss_mb_max": p.rss_mb_max}
                           for p in self.procs],
        })
        clean: dict[str, Any] = _nan_to_none(out)
        return clean

    def write_json(self, path: Path | str) -> Path:
        p = Path(path)
        p.write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")
        return p

    def write_png(self, path: Path | str) -> Path:
        from manet_mesh.analysis.timingplot import plot_timing

        return plot_timing(self, Path(path))

    def headline(self) -> str:
        """Two lines for the end of `launch` and `sim --clock virtual`."""
        f = self.figures()
        miss = f["deadline_miss_fraction"]
        return (
            f"  timing (after a {self.warmup_s:g} s warm-up): delay p50 "
            f"{_fmt(f['delay_p50_ms'])} ms, p99 {_fmt(f['delay_p99_ms'])} ms (modelled p50 "
            f"{_fmt(f['modelled_delay_p50_ms'])} ms; middleware p50 "
            f"{_fmt(f['middleware_delay_p50_ms'])} ms, p99 "
            f"{_fmt(f['middleware_delay_p99_ms'])} ms); delivery "
            f"{_fmt(f['delivery_ratio'], '.4f')}, {f['late_count']} late\n"
            f"  deadlines missed: {'n/a on this clock' if math.isnan(miss) else f'{miss:.2%}'}"
            f"; CPU {_fmt(f['cpu_percent_mean'], '.0f')} % per process (mean), RSS max "
            f"{_fmt(f['rss_mb_max'], '.0f')} MiB (manet-mesh timing {self.info.run_dir})")

    def format(self) -> str:
        from manet_mesh.analysis.timingplot import format_report

        return format_report(self)


def _fmt(x: float | int, spec: str = ".1f") -> str:
    return "n/a" if isinstance(x, float) and math.isnan(x) else format(x, spec)


def _nan_to_none(x: Any) -> Any:
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_to_none(v) for v in x]
    return x


def timing_report(run_dir: Path | str, *, warmup: float | None = None) -> TimingReport:
    """The timing report of the run in `run_dir`.  TimingInputError (a ValueError naming the
    directory) when it has no node logs: a centralized `sim` run, or not a run at all."""
    info, logs = td.load_logs(run_dir)
    if warmup is not None and not (math.isfinite(warmup) and warmup >= 0):
        raise ValueError(f"warm-up must be a finite number >= 0 [s], got {warmup!r}")
    w = default_warmup(info.t_end) if warmup is None else float(warmup)
    return TimingReport(info, w, warmup is not None, td.receipts(info, logs, w),
                        td.steps(info, logs, w), td.processes(info, logs, w))



def write_run_timing(run_dir: Path | str, *, plot: bool = True) -> str:
    """At the end of `launch` and `sim --clock virtual`: timing.json (and timing.png) into
    the run directory; returns the headline to print (or why there is none)."""
    try:
        rep = timing_report(run_dir)
    except ValueError as exc:  # a run with no node log left: nothing to time
        return f"  timing: not available: {exc}"
    rep.write_json(Path(run_dir) / TIMING_JSON)
    if plot:
        rep.write_png(Path(run_dir) / TIMING_PNG)
    return rep.headline()
