"""Where a lockstep step's wall time goes, from the `tx` records of a run's node logs.

    manet-mesh launch SCENARIO --clock lockstep --chain election --no-plots --out OUT
    python -m benchmarks.lockstep_breakdown OUT [--skip 3] [--json PATH]

Every `tx` record carries the sim time of its step and the wall time it was sent, so one
step of the election's round is: the base's pose, the walk (Tokens), the Reports back,
the base's step marker (`chainmsg`).  Medians over the steps after `--skip`; a step whose
round had no Token (none ran) is left out of the walk's figures.  Wall times are the
senders' clocks: one host, so one clock.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

from manet_mesh.runlog.nodelog import read_node_log


def breakdown(out: Path, skip: int = 3) -> dict[str, float]:
    """Medians [ms] over steps: step length, the base's pose to the first Token, the walk
    (and its first hop, and the hops after the fifth), the Reports, the last Report to the
    step marker; hops per step."""
    sends: dict[float, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for path in sorted((out / "nodes").glob("*.mcap")):
        name = path.stem
        for r in read_node_log(path, ["tx"]).leaf("tx"):
            kind = r["type"]
            if name == "base" and kind in ("pose", "chainmsg"):
                kind = "base-" + kind
            sends[round(r["t"], 9)][kind].append(r["wall"])
    steps = sorted(sends)[skip:]
    figures: dict[str, list[float]] = defaultdict(list)
    pose_walls = [min(sends[t]["base-pose"]) for t in steps if sends[t]["base-pose"]]
    figures["step_ms"] = [1e3 * (b - a) for a, b in itertools.pairwise(pose_walls)]
    for t in steps:
        s = sends[t]
        tokens, reports = sorted(s["elect-token"]), sorted(s["elect-report"])
        if not tokens or not s["base-pose"]:
            continue
        pose = min(s["base-pose"])
        figures["pose_to_walk_ms"].append(1e3 * (tokens[0] - pose))
        figures["walk_ms"].append(1e3 * (tokens[-1] - tokens[0]))
        figures["walk_hops"].append(float(len(tokens)))
        gaps = [1e3 * (b - a) for a, b in itertools.pairwise(tokens)]
        if gaps:  # the first hop waits for its receiver's tick (all poses of the step)
            figures["walk_first_hop_ms"].append(gaps[0])
            figures["walk_hop_after_fifth_ms"].extend(gaps[5:])
        if reports:
            figures["reports_ms"].append(1e3 * (reports[-1] - reports[0]))
            figures["report_hops"].append(float(len(reports)))
            marker = [w for w in s["base-chainmsg"] if w >= reports[-1]]
            if marker:
                figures["report_to_marker_ms"].append(1e3 * (min(marker) - reports[-1]))
    return {f"{k}_median": statistics.median(v) for k, v in sorted(figures.items()) if v}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path, help="the run's output directory")
    p.add_argument("--skip", type=int, default=3, help="steps left out at the start")
    p.add_argument("--json", type=Path, help="write the figures here (flat keys)")
    args = p.parse_args(argv)
    figures = breakdown(args.out, args.skip)
    for k, v in figures.items():
        print(f"{k:28s} {v:9.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
