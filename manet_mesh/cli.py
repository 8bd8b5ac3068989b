"""`manet-mesh` command line: argument parsing only; the work is in runner and analysis."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from manet_mesh.family import add_parser as add_scenario_parser
from manet_mesh.initial import InitialisationError
from manet_mesh.scenario import ScenarioError, builtin_names, load_scenario
from manet_mesh.security.certs import add_parser as add_certs_parser
from manet_mesh.study.cli import add_parser as add_study_parser
from manet_mesh.swarm.options import OptionError, add_flags
from manet_mesh.swarm.router import add_parser as add_router_parser

# Exit codes of sim, launch, check and sweep (README "Exit codes").
EXIT_OK = 0  # every guarantee held
EXIT_GUARANTEE_FAILED = 1  # the run ended, and a guarantee checked from its log failed
EXIT_BAD_INPUT = 2  # a bad scenario, config or option: refused before anything started
EXIT_RUN_FAILED = 3  # the run itself failed (a node crashed, no log was written)
EXIT_INTERRUPTED = 130  # Ctrl-C or SIGTERM


# What a run leaves in its output directory (runner, launcher, sim --clock virtual).
RUN_FILES = ("run.json", "run.mcap", "nodes")


def _fresh_out(out: Path) -> Path:
    """`out`, refused (OptionError, exit 2, before anything starts) if a run was already
    written there.  A second run into it would mix with the first: the base resumes from
    the first run's persisted epoch (nodes/base.epoch), so a deterministic run is no longer
    identical to itself (`diff` finds every chain off by 1024 epochs), and the node logs of
    nodes the second run does not have made the merge fail after the whole run.  It would
    also overwrite the first run's logs.  Other files (a study's run.log) are no run."""
    if out.exists() and not out.is_dir():
        raise OptionError(f"--out {out}: is a file, not a directory")
    found = [name for name in RUN_FILES if (out / name).exists()]
    if found:
        raise OptionError(f"--out {out}: already holds a run ({', '.join(found)}); a new "
                          "run there would mix with it: choose another directory or "
                          "remove this one")
    return out


def _sim(args: argparse.Namespace) -> int:
    from manet_mesh.runner import default_out_dir, run_and_log
    from manet_mesh.swarm.options import given

    opts = given(args)
    if opts.get("clock") is not None or args.config:
        return _sim_virtual(args)
    extra = sorted(set(opts) - {"seed", "progress"})
    if extra:
        flags = ", ".join("--" + n.replace("_", "-") for n in extra)
        raise OptionError(f"{flags}: the centralized sim has no radio, clock or faults; "
                          "add --clock virtual to run the swarm's node runtime in this "
                          "process")
    sc = load_scenario(args.scenario)
    if opts.get("seed") is not None:
        sc = sc.with_seed(opts["seed"])
    out = _fresh_out(Path(args.out)) if args.out else default_out_dir(sc)
    art = run_and_log(sc, out, plots=not args.no_plots, progress=True)
    _print_summary(art.summary, out, not args.no_plots)
    return _verdict(out)


def _sim_virtual(args: argparse.Namespace) -> int:
    """`sim --clock virtual`: every node runtime in this process, on the discrete-event
    driver (no Zenoh): the same logs as `launch --clock virtual`, faster."""
    from dataclasses import fields

    from manet_mesh.analysis.timing import write_run_timing
    from manet_mesh.runlog.merge import merge_run
    from manet_mesh.runner import default_out_dir, post_process
    from manet_mesh.swarm.config import load_launch_config
    from manet_mesh.swarm.inmemory import InMemorySwarm
    from manet_mesh.swarm.options import given, to_json
    from manet_mesh.swarm.plan import plan_launch
    from manet_mesh.swarm.resources import RESOURCES_CSV, process_usage

    config = load_launch_config(args.config) if args.config else {}
    plan = plan_launch(load_scenario(args.scenario), config, given(args))
    if plan.options.clock != "virtual":
        raise OptionError(f"--clock {plan.options.clock}: sim runs in one process, on the "
                          "virtual clock only (use launch for lockstep or realtime)")
    for w in plan.warnings:
        print(f"manet-mesh sim: warning: {w}", file=sys.stderr)
    out = _fresh_out(Path(args.out)) if args.out else default_out_dir(plan.scenario)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "run.json").open("w") as fh:
        json.dump({"run_id": "mem", "driver": "in-process discrete-event",
                   "scenario": plan.scenario.name, "scenario_source": plan.scenario.source,
                   "seed": plan.scenario.seed, "options": to_json(plan.options),
                   "faults": [f.spec() for f in plan.faults]}, fh, indent=2)
    layer = {f.name: getattr(plan.options, f.name) for f in fields(plan.options)}
    with (process_usage(out / RESOURCES_CSV, "sim"),
          InMemorySwarm(plan.scenario, out, layer) as swarm):
        swarm.run_virtual()
    merge_run(out, extra_events=swarm.lost_events())
    summary = post_process(out, plots=not args.no_plots)
    _print_summary(summary, out, not args.no_plots)
    print(write_run_timing(out, plot=not args.no_plots))
    return _verdict(out)


def _diff(args: argparse.Namespace) -> int:
    from manet_mesh.analysis.sameness import differences

    for d in (args.a, args.b):
        if not (Path(d) / "nodes").is_dir():
            print(f"manet-mesh diff: bad input: {d}: no nodes/ directory (a launch or "
                  "`sim --clock virtual` run)", file=sys.stderr)
            return EXIT_BAD_INPUT
    diffs = differences(args.a, args.b, limit=args.limit)
    if not diffs:
        print(f"identical: every node's states, chains, events, sends and receipts "
              f"({args.a} and {args.b})")
        return EXIT_OK
    for line in diffs:
        print(line[:400])
    return EXIT_GUARANTEE_FAILED


def _verdict(out: Path) -> int:
    """0 when every guarantee of the run's check held, else 1, saying which failed."""
    report = json.loads((out / "check.json").read_text())
    failed = [c for c in report["checks"] if not c["passed"] and not c.get("informational")]
    for c in failed:
        print(f"  guarantee failed: {c['name']}: {c.get('detail', '')}".rstrip(": "))
    return EXIT_GUARANTEE_FAILED if failed else EXIT_OK


def _one_seed(job: tuple[str, int, str | None]) -> dict[str, Any]:
    """One seed of a sweep: straight from the simulation, or logged and checked (the
    check's verdicts, such as waits with spare chain, need the run log)."""
    from manet_mesh.runner import run_and_log, summarise
    from manet_mesh.sim import simulate

    path, seed, logs = job
    sc = load_scenario(path)
    if logs is None:
        return summarise(simulate(sc, seed=seed))
    art = run_and_log(sc, Path(logs) / f"seed-{seed}", seed=seed, plots=False)
    s = art.summary
    with (art.out / "check.json").open() as fh:
        failed = [c["name"] for c in json.load(fh)["checks"]
                  if not c["passed"] and not c.get("informational")]
    waits = [w["duration_s"] for w in s["slack_waits"]]
    return {"seed": seed, "success": s["route_done"] and s["bridge_every_step"],
            "route_done": s["route_done"], "bridge_every_step": s["bridge_every_step"],
            "goal_times": s["goal_times"],
            "final_distance_to_last_goal": s["final_distance_to_last_goal"],
            "check_ok": art.check_ok, "checks_failed": failed,
            "slack_wait_s_max": max(waits, default=0.0)}


def _print_summary(s: dict[str, Any], out: Path, plots: bool) -> None:
    goals = ", ".join(f"{t:.1f}" for t in s["goal_times"]) or "none"
    print(f"{s['scenario']} seed {s['seed']}: {s['steps']} steps, {s['sim_time']:.1f} s sim time")
    print(f"  goals reached at [s]: {goals}; route done: {s['route_done']}")
    print(f"  bridge (eq. 13) at every step: {s['bridge_every_step']}"
          f" ({s['bridge_broken_steps']} steps broken); chains in force: {s['chain_epochs']}"
          " (distinct chain epochs)")
    print(f"  events: {json.dumps(s['events'])}")
    rec = s.get("recovery") or {}
    if rec.get("faults"):
        def sec(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f} s"
        print(f"  faults: {rec['faults']}, detected {rec['faults_detected']}, detect median "
              f"{sec(rec['detect_s_median'])}, recover median {sec(rec['recover_s_median'])};"
              f" bridge down {rec['bridge_down_inside_s']:.1f} s inside fault windows, "
              f"{rec['bridge_down_outside_s']:.1f} s outside (docs/recovery.md)")
    print(f"  check of the log: {'all guarantees hold' if s['check_ok'] else 'FAILED'}"
          f" (manet-mesh check {out})")
    print(f"  wrote {out}/run.mcap, summary.json, check.json"
          + (", snapshots.png, timeseries.png" if plots else ""))


def _launch(args: argparse.Namespace) -> int:
    from manet_mesh.runner import default_out_dir
    from manet_mesh.swarm.collect import write_events
    from manet_mesh.swarm.config import load_launch_config
    from manet_mesh.swarm.launcher import run_launch
    from manet_mesh.swarm.options import given
    from manet_mesh.swarm.plan import plan_launch

    config = load_launch_config(args.config) if args.config else {}
    plan = plan_launch(load_scenario(args.scenario), config, given(args))
    for w in plan.warnings:
        print(f"manet-mesh launch: warning: {w}", file=sys.stderr)
    out = _fresh_out(Path(args.out)) if args.out else default_out_dir(plan.scenario)
    status, la = run_launch(plan, out)
    write_events(out, la.events)
    interrupted = status == EXIT_INTERRUPTED  # what ran until then is merged and kept
    if plan.options.nodes is not None:  # one host's part: merged with the others' later
        print(f"launch: this host ran {', '.join(la.local)} of run {la.run_id}; merge the "
              f"hosts' output directories with `manet-mesh merge OUT {out} DIR...`")
        if interrupted:
            return EXIT_INTERRUPTED
        return EXIT_RUN_FAILED if status != 0 else EXIT_OK
    verdict = finish_run(out, la.events, plots=not args.no_plots, interrupted=interrupted)
    if status != 0 and not interrupted:
        print("manet-mesh launch: a node process failed (see OUT/nodes/*.stderr)",
              file=sys.stderr)
        return EXIT_RUN_FAILED
    return verdict


def _merge(args: argparse.Namespace) -> int:
    """`manet-mesh merge OUT DIR...`: the hosts' parts of one run (swarm/collect.py)."""
    from manet_mesh.swarm.collect import collect

    out = Path(args.out)
    try:
        events = collect(out, [Path(d) for d in args.dirs])
    except ValueError as exc:
        print(f"manet-mesh {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return finish_run(out, events, plots=not args.no_plots)


def finish_run(out: Path, events: Sequence[dict[str, Any]], *, plots: bool,
               interrupted: bool = False) -> int:
    """After the node processes: merge their logs (and the launchers' `events`) into
    run.mcap, summarise, plot, report the timing and check; the exit status."""
    from manet_mesh.analysis.timing import write_run_timing
    from manet_mesh.runlog.merge import merge_run
    from manet_mesh.runner import post_process

    if not (out / "nodes").exists() or not any((out / "nodes").glob("*.mcap")):
        print("manet-mesh: no node log was written", file=sys.stderr)
        return EXIT_INTERRUPTED if interrupted else EXIT_RUN_FAILED
    report = merge_run(out, extra_events=events)
    if report.truncated:
        cut = ", ".join(str(p) for p in report.truncated)
        print(f"  truncated node logs (recovered up to the cut): {cut}")
    if report.missing:
        print(f"  no log of: {', '.join(report.missing)}")
    try:
        summary = post_process(out, plots=plots)
    except RuntimeError:
        if interrupted:  # before the first step: nothing to summarise
            return EXIT_INTERRUPTED
        raise
    _print_summary(summary, out, plots)
    print(write_run_timing(out, plot=plots))
    verdict = _verdict(out)
    return EXIT_INTERRUPTED if interrupted else verdict


STALL_CHECK = "robot stalled with spare chain"  # analysis/check.py's name for it


def _sweep(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    seeds = list(range(args.first, args.first + args.seeds))
    workers = args.jobs or os.cpu_count() or 1
    out = Path(args.out) if args.out else Path("logs") / (
        f"{sc.name}-sweep-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}")
    out.mkdir(parents=True, exist_ok=True)
    logs = None if args.no_logs else str(out / "runs")
    jobs = [(sc.source, s, logs) for s in seeds]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_one_seed, jobs))
    ok = sum(r["success"] for r in rows)
    rate = ok / len(rows)
    report: dict[str, Any] = {
        "scenario": sc.name, "seeds": seeds, "successes": ok, "success_rate": rate,
        "criterion": "every goal reached and the bridge (eq. 13) held at every step",
        "rested_with_bridge": sum(not r["route_done"] and r["bridge_every_step"]
                                  for r in rows),
        "runs": rows}
    if logs is not None:
        report["check_passed"] = sum(r["check_ok"] for r in rows)
        report["stalled_with_spare_chain"] = sum(STALL_CHECK in r["checks_failed"]
                                                 for r in rows)
    with (out / "sweep.json").open("w") as fh:
        json.dump(report, fh, indent=2)
    failed = [r["seed"] for r in rows if not r["success"]]
    print(f"{sc.name}: success {ok}/{len(rows)} = {rate:.0%} (seeds {seeds[0]}..{seeds[-1]})")
    if failed:
        print(f"  failed seeds: {failed}")
    print(f"  rested short of the goal with the bridge held at every step: "
          f"{report['rested_with_bridge']}/{len(rows)}")
    if logs is not None:
        print(f"  check passed: {report['check_passed']}/{len(rows)}; {STALL_CHECK}: "
              f"{report['stalled_with_spare_chain']} (run logs in {logs}/seed-N)")
    print(f"  wrote {out}/sweep.json")
    return EXIT_GUARANTEE_FAILED if failed else EXIT_OK


def _timing(args: argparse.Namespace) -> int:
    from manet_mesh.analysis.timing import TIMING_JSON, TIMING_PNG, timing_report

    try:
        report = timing_report(args.run_dir, warmup=args.warmup)
    except ValueError as exc:
        print(f"manet-mesh timing: bad input: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(report.format())
    wrote = [report.write_json(args.json or Path(args.run_dir) / TIMING_JSON)]
    if not args.no_plot:
        wrote.append(report.write_png(Path(args.run_dir) / TIMING_PNG))
    print(f"wrote {', '.join(str(p) for p in wrote)}")
    return EXIT_OK


def _check(args: argparse.Namespace) -> int:
    from manet_mesh.analysis.check import check_run

    try:
        report = check_run(args.run_dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"manet-mesh check: bad input: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(report.format())
    return EXIT_OK if report.ok else EXIT_GUARANTEE_FAILED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="manet-mesh",
        description="Mobile repeater antennas keeping an agent connected to a base station.")
    sub = parser.add_subparsers(dest="command", required=True)
    scen_help = f"built-in name ({', '.join(builtin_names())}) or path to a TOML file"
    p = sub.add_parser("sim", help="centralized reference simulation of one scenario; with "
                                   "--clock virtual, the swarm's node runtime in one process")
    p.add_argument("scenario", help=scen_help)
    p.add_argument("--config", help="with --clock virtual: a launch config (deploy/ name or "
                                    "TOML path)")
    add_flags(p, "launch")
    p.add_argument("--out", help="output directory, new or without a run in it (default "
                                 "logs/<scenario>-<UTC time>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_sim)
    p = sub.add_parser("launch", help="the swarm as separate processes over Zenoh")
    p.add_argument("scenario", help=scen_help)
    p.add_argument("--config", help="launch config: a name in deploy/ or a TOML path; flags "
                                    "given on the command line win over it")
    add_flags(p, "launch")
    p.add_argument("--out", help="output directory, new or without a run in it (default "
                                 "logs/<scenario>-<UTC time>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_launch)
    p = sub.add_parser("sweep", help="success rate over random initialisations")
    p.add_argument("scenario", help=scen_help)
    p.add_argument("--seeds", type=int, default=50, help="number of seeds (default 50)")
    p.add_argument("--first", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")
    p.add_argument("--out", help="output directory for sweep.json (and runs/seed-N/)")
    p.add_argument("--no-logs", action="store_true",
                   help="no run logs and no check (faster): success from the simulation only")
    p.set_defaults(func=_sweep)
    add_study_parser(sub)
    add_scenario_parser(sub)
    add_router_parser(sub)
    p = sub.add_parser("merge", help="merge the output directories of one run's hosts into "
                                     "one run log (then summary and check, as after launch)")
    p.add_argument("out", help="output directory (may be one of the parts)")
    p.add_argument("dirs", nargs="+", help="each host's launch output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_merge)
    add_certs_parser(sub)
    p = sub.add_parser("diff", help="compare the node logs of two runs record by record "
                                    "(identical for identical inputs on a deterministic clock)")
    p.add_argument("a", help="run directory")
    p.add_argument("b", help="run directory")
    p.add_argument("--limit", type=int, default=10, help="differences shown (default 10)")
    p.set_defaults(func=_diff)
    p = sub.add_parser("check", help="re-derive the guarantees from a run log alone")
    p.add_argument("run_dir", help="run directory or run.mcap")
    p.set_defaults(func=_check)
    p = sub.add_parser("timing", help="timing report of a launch or `sim --clock virtual` "
                                      "run: delays, delivery, ages, compute, CPU and RSS")
    p.add_argument("run_dir", help="run directory (with nodes/*.mcap)")
    p.add_argument("--warmup", type=float, default=None, metavar="S",
                   help="sim seconds excluded at the start (default: 5, at most a quarter "
                        "of the run)")
    p.add_argument("--json", help="write the figures here instead of RUN_DIR/timing.json")
    p.add_argument("--no-plot", action="store_true", help="skip RUN_DIR/timing.png")
    p.set_defaults(func=_timing)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"manet-mesh: bad input: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (InitialisationError, OptionError) as exc:
        print(f"manet-mesh {args.command}: bad input: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("manet-mesh: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `manet-mesh study ... --dry-run | head`: the reader left
        devnull = os.open(os.devnull, os.O_WRONLY)  # (the Python docs' recipe: no second
        os.dup2(devnull, sys.stdout.fileno())         # error when stdout is flushed at exit)
        return 1
    except RuntimeError as exc:
        print(f"manet-mesh {args.command}: the run failed: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED


if __name__ == "__main__":
    sys.exit(main())
