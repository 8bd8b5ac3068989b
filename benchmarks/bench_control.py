"""Control-step and simulation-loop speed (issue: step <= 20 us, two-walls loop < 1 s).

    python -m benchmarks.bench_control [--repeat N] [--json PATH]

Per-node step = Node.control() of every node of a mid-mission two-walls state (task policy,
SRTP, activation; no logging), timed one call at a time with perf_counter_ns.  It measures the
control core as installed: compiled by mypyc (the default install, manet_mesh/_core.py), or
Python with MANET_MESH_PURE_PYTHON=1; the first line says which.  Loop = simulate()
with no recorder, plots and process start excluded; median of --repeat runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import manet_mesh
from benchmarks.figures import write_json
from manet_mesh.control.policy import Tuning
from manet_mesh.node import Node
from manet_mesh.scenario import load_scenario
from manet_mesh.sim import simulate
from manet_mesh.supervisor import Supervisor


def node_step_us(samples: int = 20_000) -> dict[str, float]:
    """Median/p90 microseconds of one Node.control() call, per node kind."""
    sc = load_scenario("two-walls")
    result = simulate(sc)
    k = len(result.t) // 2  # mid-mission: chain stretched, tasks active
    pos = result.pos[k]
    nodes = [Node(i, sc, (float(pos[i, 0]), float(pos[i, 1])), Tuning())
             for i in range(len(sc.nodes))]
    import numpy as np

    view, _ = Supervisor(np.array([n.r_max for n in sc.nodes])).update(pos)
    t = float(result.t[k])
    for j, sender in enumerate(nodes):
        for receiver in nodes:
            receiver.hear(j, sender.pos, (0.0, 0.0), t)
    times: dict[str, list[float]] = {"antenna": [], "agent": []}
    for _ in range(samples // len(nodes)):
        for nd in nodes[1:]:
            t0 = time.perf_counter_ns()
            nd.control(t, view)
            times[nd.kind].append((time.perf_counter_ns() - t0) / 1e3)
    out: dict[str, float] = {}
    for kind, xs in times.items():
        xs.sort()
        out[f"{kind}_step_us_median"] = statistics.median(xs)
        out[f"{kind}_step_us_p90"] = xs[int(0.9 * len(xs))]
    return out


def loop_seconds(name: str, repeat: int) -> float:
    sc = load_scenario(name)
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(sc)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", metavar="PATH", help="also write the figures here")
    args = parser.parse_args()
    figures: dict[str, float | int | str] = {"core_compiled": int(manet_mesh.CORE == "compiled")}
    print(f"control core: {manet_mesh.CORE}")
    for key, value in node_step_us().items():
        print(f"node step {key:<24} {value:8.1f} us")
        figures[key] = value
    for name in ("two-walls", "building"):
        sc = load_scenario(name)
        res = simulate(sc)
        node_steps = len(res.t) * len(sc.nodes)
        sec = loop_seconds(name, args.repeat)
        print(f"sim loop  {name:<20} {sec:8.3f} s  ({len(res.t)} steps x {len(sc.nodes)} nodes,"
              f" {sec / node_steps * 1e6:.1f} us per node-step incl. radio and supervisor)")
        figures[f"sim_{name}_loop_s"] = sec
        figures[f"sim_{name}_per_node_step_us"] = sec / node_steps * 1e6
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
