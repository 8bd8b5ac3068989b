"""Where the node loops' CPU goes at scale, by what woke them (manet_mesh/swarm/wakes.py).

    python -m benchmarks.node_wakes [--antennas 48] [--duration 15] [--spacing 14]
        [--topology auto|mesh|router] [--json PATH]

One real-time run of bench_swarm's open-field line (speed 1), every node process with
MANET_MESH_WAKES set: the main thread's CPU (thread_time, on a CPU) per wake cause (the
inbound item's kind; `step`: a timed-out wait followed by the control step; `timeout`: any
other, an election timer or the pump's cap) and per part of the step.  Figures are over
the antennas only (the base and the agent do other work) and the whole run, start-up
included.  Why: the p99 pose latency at 50 processes moves with the swarm's total CPU on 2
cores (issue 13), and a node's CPU is the count of its wakes times their cost.
JSON keys: `wakes_per_s_<cause>` (per antenna per wall second), `wake_cpu_us_<cause>`
(per wake), `share_<cause>` (of the antennas' main-thread CPU), `part_cpu_us_<part>`
(per call), `share_part_<part>`, `main_cpu_cores` (all antennas' main threads); per second
of wall time from launch to the last node's end.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.bench_swarm import field_scenario
from benchmarks.figures import write_json
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.launcher import run_launch
from manet_mesh.swarm.plan import plan_launch
from manet_mesh.swarm.wakes import WAKES_ENV


def totals(ledger_dir: Path) -> tuple[dict[str, list[int]], dict[str, list[int]], int]:
    """The antennas' ledgers summed: (wakes, parts, how many antennas)."""
    wakes: dict[str, list[int]] = {}
    parts: dict[str, list[int]] = {}
    n = 0
    for path in sorted(ledger_dir.glob("antenna-*.json")):
        data = json.loads(path.read_text())
        n += 1
        for table, into in ((data["wakes"], wakes), (data["parts"], parts)):
            for key, (count, ns) in table.items():
                row = into.setdefault(key, [0, 0])
                row[0] += count
                row[1] += ns
    return wakes, parts, n


def figures(wakes: dict[str, list[int]], parts: dict[str, list[int]], n: int,
            wall_s: float) -> dict[str, float]:
    cpu = sum(ns for _, ns in wakes.values())  # [ns] every wake of every antenna
    out: dict[str, float] = {"antennas": float(n), "main_cpu_cores": cpu / 1e9 / wall_s}
    for cause, (count, ns) in wakes.items():
        out[f"wakes_per_s_{cause}"] = count / n / wall_s
        out[f"wake_cpu_us_{cause}"] = ns / 1e3 / max(1, count)
        out[f"share_{cause}"] = ns / max(1, cpu)
    for part, (count, ns) in parts.items():
        out[f"part_cpu_us_{part}"] = ns / 1e3 / max(1, count)
        out[f"share_part_{part}"] = ns / max(1, cpu)
    return out


def run(antennas: int, duration: float, spacing: float, topology: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sc = load_scenario(field_scenario(tmp, antennas, duration, spacing))
        plan = plan_launch(sc, {"clock": "realtime", "topology": topology, "progress": "none"})
        before = os.environ.get(WAKES_ENV)
        os.environ[WAKES_ENV] = str(tmp / "wakes")  # the node processes inherit it
        called = time.monotonic()
        try:
            status, _ = run_launch(plan, tmp / "run")
        finally:
            if before is None:
                del os.environ[WAKES_ENV]
            else:
                os.environ[WAKES_ENV] = before
        if status != 0:
            raise SystemExit(f"node_wakes: the run failed (status {status})")
        wakes, parts, n = totals(tmp / "wakes")
        if n == 0:
            raise SystemExit("node_wakes: no antenna wrote its ledger")
        return figures(wakes, parts, n, time.monotonic() - called)


def report(f: dict[str, Any]) -> str:
    lines = [f"{int(f['antennas'])} antennas: main threads {f['main_cpu_cores']:.3f} cores",
             f"  {'wake cause':<12} {'per s':>7} {'us/wake':>8} {'share':>6}"]
    causes = sorted((k[len("share_"):] for k in f if k.startswith("share_")
                     and not k.startswith("share_part_")), key=lambda c: -f[f"share_{c}"])
    for c in causes:
        lines.append(f"  {c:<12} {f[f'wakes_per_s_{c}']:7.2f} {f[f'wake_cpu_us_{c}']:8.1f} "
                     f"{f[f'share_{c}']:6.1%}")
    lines.append(f"  {'part':<18} {'us/call':>8} {'share':>6}")
    for p in sorted((k[len("share_part_"):] for k in f if k.startswith("share_part_")),
                    key=lambda p: -f[f"share_part_{p}"]):
        lines.append(f"  {p:<18} {f[f'part_cpu_us_{p}']:8.1f} {f[f'share_part_{p}']:6.1%}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--antennas", type=int, default=48)
    ap.add_argument("--duration", type=float, default=15.0, help="[sim s = wall s]")
    ap.add_argument("--spacing", type=float, default=14.0, help="[m] as bench_swarm's")
    ap.add_argument("--topology", choices=("auto", "mesh", "router"), default="auto")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    args = ap.parse_args()
    f: dict[str, float | int | str] = {**run(args.antennas, args.duration, args.spacing,
                                            args.topology)}
    print(report(f))
    if args.json:
        write_json(args.json, f)


if __name__ == "__main__":
    main()
