"""`manet-mesh study STUDY.toml`: argument parsing and the printed report; the work is in
study/runner.py."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_RUN_FAILED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "study", help="a grid of run options x seeds: runs.csv, summary.csv with intervals, "
                      "plots (deploy/studies/README.md)")
    p.add_argument("study", help="study file (TOML); deploy/studies/ holds examples")
    p.add_argument("--out", help="study directory (default logs/study-<name>-<UTC time>)")
    p.add_argument("--jobs", type=int, default=0,
                   help="deterministic runs at once (sim, lockstep, virtual; default: every "
                        "core, or the cluster's worker threads)")
    p.add_argument("--realtime-jobs", type=int, default=1,
                   help="real-time runs at once, after the others (default 1: concurrent "
                        "real-time runs miss deadlines on 2 cores, docs/results.md)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the runs and their commands, run nothing")
    p.add_argument("--resume", action="store_true",
                   help="finish a study in --out: only the runs not yet done")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="run on a Dask distributed scheduler (e.g. tcp://127.0.0.1:8786); "
                        "needs pip install 'manet-mesh[cluster]' and a shared --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main_study)


def _fmt(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def main_study(args: argparse.Namespace) -> int:
    from manet_mesh.study.execute import run_dir_of
    from manet_mesh.study.grid import command, expand
    from manet_mesh.study.load import load_study
    from manet_mesh.study.runner import StudyRunError, run_study

    if args.jobs < 0 or args.realtime_jobs < 1:
        print("manet-mesh study: bad input: --jobs must be >= 0 and --realtime-jobs >= 1",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.resume and not args.out:
        print("manet-mesh study: bad input: --resume needs --out DIR (the study to finish)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    study = load_study(args.study)  # a bad file: ScenarioError -> exit 2 in cli.main
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = Path(args.out) if args.out else Path("logs") / f"study-{study.name}-{stamp}"
    runs = expand(study)
    if args.dry_run:
        for r in runs:
            print(f"{r.run_id}: {shlex.join(command(r, str(run_dir_of(out, r))))}")
        rt = sum(r.realtime for r in runs)
        print(f"{len(runs)} runs ({len(runs) - rt} deterministic, {rt} real time) into {out}")
        return EXIT_OK
    realtime = [r for r in runs if r.realtime]
    if realtime and args.realtime_jobs > 1:
        print(f"manet-mesh study: warning: {args.realtime_jobs} real-time runs at once; runs "
              "whose nodes miss > 1% of deadlines are flagged and left out of the summary",
              file=sys.stderr)
    print(f"study {study.name}: {len(runs)} runs ({len(runs) - len(realtime)} deterministic, "
          f"{len(realtime)} real time) -> {out}", file=sys.stderr)
    try:
        res = run_study(study, out, jobs=args.jobs, realtime_jobs=args.realtime_jobs,
                        cluster=args.cluster, resume=args.resume,
                        progress=not args.no_progress)
    except StudyRunError as exc:
        print(f"manet-mesh study: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for row in res.summary:
        cell = ", ".join(f"{k}={row[k]}" for k in study.axes) or "all runs"
        print(f"  {cell}: success {row['successes']}/{row['n']} = "
              f"{_fmt(row['success_rate'], '.0%')} [{_fmt(row['success_ci_low'], '.0%')}, "
              f"{_fmt(row['success_ci_high'], '.0%')}], goal time median "
              f"{_fmt(row['goal_time_s_median'], '.1f')} s, epochs median "
              f"{_fmt(row['epochs_median'], '.0f')}"
              + (f"; {row['n_error']} errors" if row["n_error"] else "")
              + (f"; {row['n_flagged']} flagged" if row["n_flagged"] else ""))
    done = len(res.rows)
    print(f"{done}/{len(runs)} runs done ({len(res.ran)} now, {len(res.reused)} kept); "
          f"wrote {out}/runs.csv, summary.csv, summary.md, study.json"
          + ("" if res.interrupted else ", success.png, goal_time.png"))
    if res.interrupted:
        print(f"interrupted: finish with manet-mesh study {args.study} --out {out} --resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    errors = [k for k, v in res.rows.items() if v.get("status") == "error"]
    if errors:
        print(f"manet-mesh study: {len(errors)} runs could not run: {', '.join(errors[:5])}"
              f"{' ...' if len(errors) > 5 else ''} (see runs/<run_id>/run.log)",
              file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK
