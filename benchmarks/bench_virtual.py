"""How fast the virtual clock runs a whole scenario, in one process and as a launched swarm.

The virtual clock is deterministic, so speed is all that differs between runs; these two
figures decide how many runs a latency or fault study can afford: the in-process driver
(`sim --clock virtual`, targeted at <= 3 s wall for two-walls with the election at
T_c = 0.1 s) and the launched swarm over Zenoh (`launch --clock virtual`, targeted at >= 10x
faster than real time).  Prints one line per case and writes `--json PATH`.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.figures import write_json
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.inmemory import InMemorySwarm

ROOT = Path(__file__).resolve().parents[1]
SPEED = re.compile(r"virtual clock: (\d+) windows, ([\d.]+) s of sim time in ([\d.]+) s wall")


def in_process(scenario: str, chain: str, tc: float) -> tuple[float, float, int]:
    """(wall s, sim s, windows) of one in-process run, log writing included, merge not."""
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        with InMemorySwarm(load_scenario(scenario), Path(d),
                           {"clock": "virtual", "chain": chain, "tc": tc}) as sw:
            windows = sw.run_virtual()
            sim = max(p.vnow for p in sw.procs.values())
        return time.perf_counter() - t0, sim, windows


def launched(scenario: str, chain: str, tc: float) -> tuple[float, float, float, int]:
    """(whole command wall s, sim s, wall s of the windows, windows) of one launched run."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "manet_mesh.cli", "launch", scenario, "--clock",
               "virtual", "--chain", chain, "--tc", repr(tc), "--no-plots", "--progress",
               "none", "--out", str(Path(d) / "run")]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                start_new_session=True, text=True)
        try:
            out, _ = proc.communicate(timeout=1800)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        whole = time.perf_counter() - t0
    m = SPEED.search(out)
    if m is None:
        raise RuntimeError(f"no speed line in the launch output:\n{out[-2000:]}")
    return whole, float(m.group(2)), float(m.group(3)), int(m.group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="two-walls")
    ap.add_argument("--chain", default="election")
    ap.add_argument("--tc", type=float, default=0.1, help="link latency [s]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-launch", action="store_true", help="only the in-process driver")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    a = ap.parse_args()
    fig: dict[str, float | int | str] = {"scenario": a.scenario, "chain": a.chain,
                                         "tc_s": a.tc, "repeat": a.repeat}
    runs = [in_process(a.scenario, a.chain, a.tc) for _ in range(a.repeat)]
    wall = statistics.median(r[0] for r in runs)
    sim, windows = runs[0][1], runs[0][2]
    print(f"in process : {wall:6.2f} s wall for {sim:.1f} s of sim time ({sim / wall:.1f}x "
          f"real time), {windows} windows, {wall / windows * 1e3:.2f} ms per window "
          f"(median of {a.repeat}; target <= 3 s)", flush=True)
    fig.update({"inprocess_wall_s": wall, "inprocess_sim_s": sim, "inprocess_windows": windows,
                "inprocess_x_realtime": sim / wall})
    if not a.no_launch:
        lruns = [launched(a.scenario, a.chain, a.tc) for _ in range(a.repeat)]
        whole = statistics.median(r[0] for r in lruns)
        vwall = statistics.median(r[2] for r in lruns)
        lsim, lwin = lruns[0][1], lruns[0][3]
        print(f"launched   : {vwall:6.2f} s wall from the first grant to the end for "
              f"{lsim:.1f} s of sim time ({lsim / vwall:.1f}x real time), {lwin} windows, "
              f"{vwall / lwin * 1e3:.2f} ms per window; whole command {whole:.1f} s "
              f"({lsim / whole:.1f}x; median of {a.repeat}; target >= 10x)", flush=True)
        fig.update({"launched_windows_wall_s": vwall, "launched_command_wall_s": whole,
                    "launched_sim_s": lsim, "launched_windows": lwin,
                    "launched_x_realtime": lsim / vwall,
                    "launched_command_x_realtime": lsim / whole})
    write_json(a.json, fig)


if __name__ == "__main__":
    main()
