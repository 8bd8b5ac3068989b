"""Does a code change keep the simulation's results?  Every position, against another commit.

    python -m benchmarks.same_positions --against REV [SCENARIO ...] [--json PATH]

Runs simulate() of each scenario (default two-walls and building) with this tree and with
commit REV (exported by `git archive` into a temporary directory and run in a child process),
and prints the largest difference of any node's position at any step [m].  A speed change
should give 0 or rounding (1e-12); a different number of steps is reported as such.  Nothing
is stored: the reference is recomputed from REV each time, so it cannot go stale.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.figures import write_json
from manet_mesh.scenario import load_scenario
from manet_mesh.sim import simulate

CHILD = """
import sys, numpy as np
from manet_mesh.scenario import load_scenario
from manet_mesh.sim import simulate
np.savez(sys.argv[1], **{n: simulate(load_scenario(n)).pos for n in sys.argv[2:]})
"""


def reference_positions(rev: str, names: list[str]) -> dict[str, np.ndarray]:
    """simulate() positions of each scenario at commit `rev`."""
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], check=True,
                          capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", root, "archive", rev], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        out = Path(tmp) / "pos.npz"
        subprocess.run([sys.executable, "-c", CHILD, str(out), *names], check=True, cwd=tmp,
                       env={"PYTHONPATH": tmp, "PATH": "/usr/bin:/bin"})
        with np.load(out) as data:
            return {n: data[n] for n in names}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--against", required=True, metavar="REV", help="commit to compare with")
    parser.add_argument("scenarios", nargs="*", default=["two-walls", "building"])
    parser.add_argument("--json", metavar="PATH", help="also write the figures here")
    args = parser.parse_args()
    ref = reference_positions(args.against, args.scenarios)
    figures: dict[str, float | int | str] = {"against": args.against}
    for name in args.scenarios:
        pos = simulate(load_scenario(name)).pos
        if pos.shape != ref[name].shape:
            print(f"{name:<24} steps differ: {pos.shape[0]} here, {ref[name].shape[0]} at REV")
            figures[f"{name}_max_position_diff_m"] = float("nan")
            continue
        diff = float(np.abs(pos - ref[name]).max())
        print(f"{name:<24} {pos.shape[0]} steps x {pos.shape[1]} nodes, "
              f"max position difference {diff:.3g} m")
        figures[f"{name}_max_position_diff_m"] = diff
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
