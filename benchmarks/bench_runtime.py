"""The node runtime in one process (manet_mesh.swarm.inmemory): how fast a whole swarm of
NodeProcess objects steps without Zenoh, per clock and chain owner.

This is the cost of the runtime's own code (decode, link model, election port, control,
log writing) without the middleware, so it bounds what the in-memory tests and a future
discrete-event driver can do.  Prints one line per case and writes `--json PATH`.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks.figures import write_json
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.inmemory import InMemorySwarm

CASES = (("lockstep", "supervisor"), ("lockstep", "election"), ("realtime", "election"))


def one_run(scenario: str, clock: str, chain: str, duration: float) -> tuple[float, int]:
    """(wall seconds, node steps) of one in-memory run."""
    sc = load_scenario(scenario)
    with tempfile.TemporaryDirectory() as d:
        opts = {"clock": clock, "chain": chain, "duration": duration,
                "tc": 0.05 if clock == "realtime" else 0.0}
        t0 = time.perf_counter()
        with InMemorySwarm(sc, Path(d), opts) as sw:
            if clock == "lockstep":
                sw.run_lockstep()
            else:
                sw.run_realtime()
        wall = time.perf_counter() - t0
    return wall, round(duration / sc.T) * len(sc.nodes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="two-walls")
    ap.add_argument("--duration", type=float, default=6.0, help="sim time per run [s]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    a = ap.parse_args()
    figures: dict[str, float | int | str] = {"scenario": a.scenario,
                                             "duration_sim_s": a.duration}
    for clock, chain in CASES:
        runs = [one_run(a.scenario, clock, chain, a.duration) for _ in range(a.repeat)]
        wall = statistics.median(w for w, _ in runs)
        steps = runs[0][1]
        print(f"{clock:8} {chain:10} {a.scenario}: {wall:6.2f} s wall for {a.duration:g} s "
              f"sim ({steps} node steps, {wall / steps * 1e3:.2f} ms per node step; "
              f"median of {a.repeat})", flush=True)
        figures[f"{clock}_{chain}_wall_s"] = wall
        figures[f"{clock}_{chain}_per_node_step_ms"] = wall / steps * 1e3
    write_json(a.json, figures)


if __name__ == "__main__":
    main()
