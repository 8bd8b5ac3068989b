"""Run one scenario end to end: simulate, log (run log v1), summarise, plot, check.

Shared by `manet-mesh sim` and `manet-mesh sweep`; the distributed launcher writes the same
artefacts, so everything downstream (check, plots, users' tools) reads one format.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from manet_mesh.analysis.check import CheckReport, bridge_series, check_run
from manet_mesh.analysis.plots import plot_snapshots, plot_timeseries
from manet_mesh.analysis.recovery import recovery_report
from manet_mesh.control.policy import Tuning
from manet_mesh.events import EventKind
from manet_mesh.runlog.reader import RunData, read_run
from manet_mesh.runlog.writer import RunLogWriter
from manet_mesh.scenario import Scenario
from manet_mesh.sim import SimResult, simulate

LOGS_DIR = Path("logs")


def default_out_dir(scenario: Scenario) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    return LOGS_DIR / f"{scenario.name}-{stamp}"


def summarise(result: SimResult) -> dict[str, Any]:
    """The sweep's per-seed numbers, straight from a simulation (no log)."""
    sc = result.scenario
    return {
        "seed": result.seed,
        "success": result.success,
        "route_done": result.route_done,
        "bridge_every_step": bool(result.bridge.all()),
        "goal_times": result.goal_times,
        "final_distance_to_last_goal": math.dist(result.pos[-1, -1], sc.agent.route[-1].pos),
    }


def _finite(value: float) -> float | None:
    """A float for summary.json, None for NaN (an absent agent): JSON has no NaN."""
    return float(value) if math.isfinite(value) else None


def summarise_run(run: RunData, report: CheckReport) -> dict[str, Any]:
    """The numbers a user looks at first, derived from the run log alone (sim or launch).

    Any log the swarm can write is summarised: no samples, no agent state, no goals.
    `recovery` is the flat per-run recovery summary (analysis/recovery.py, the same as
    check.json's `recovery.summary`); `fault_recovery` one row per fault window."""
    sc = run.scenario
    agent = run.pos[:, -1, :]
    goals = [g for g in sc["agent"]["goals"] if g["kind"] == "goal"]
    goal_times = [float(e["t"]) for e in run.events if e["kind"] == EventKind.GOAL_REACHED]
    route = goals or sc["agent"]["goals"]
    last = route[-1]["pos"] if route else None
    t_end = float(run.t[-1]) if run.t.size else 0.0
    tail = run.t >= t_end - 30.0 + 1e-9
    speeds = np.hypot(run.vel[tail, -1, 0], run.vel[tail, -1, 1])
    speeds = speeds[np.isfinite(speeds)]
    bridge = bridge_series(run)
    kinds: dict[str, int] = {}  # by kind; a kind this version does not know is counted too
    for ev in run.events:
        kinds[str(ev["kind"])] = kinds.get(str(ev["kind"]), 0) + 1
    final = agent[-1] if run.t.size else np.array([np.nan, np.nan])
    recovery = report.recovery or recovery_report(run)
    return {
        "scenario": sc["name"],
        "seed": sc["seed"],
        "sim_time": t_end,
        "steps": len(run.t),
        "route_done": len(goal_times) >= len(goals),
        "goal_times": goal_times,
        "bridge_every_step": bool(bridge.all()),
        "bridge_broken_steps": int((~bridge).sum()),
        "final_agent_pos": [_finite(final[0]), _finite(final[1])],
        "final_distance_to_last_goal": (None if last is None
                                        else _finite(math.dist(final, last))),
        "agent_max_speed_last_30s": float(speeds.max()) if speeds.size else 0.0,
        "chain_epochs": len({c["epoch"] for c in run.chains}),
        "events": kinds,
        "check_ok": report.ok,
        # issue 12: every interval the robot waited with spare chain (analysis/slack.py)
        "slack_waits": _slack_waits(report),
        "truncated_log": run.truncated,
        "recovery": dict(recovery["summary"]),
        "fault_recovery": list(recovery["faults"]),
    }


def _slack_waits(report: CheckReport) -> list[dict[str, Any]]:
    for c in report.checks:
        if c.name == "robot stalled with spare chain":
            return list(c.extra.get("intervals", []))
    return []


def post_process(out: Path, *, plots: bool = True) -> dict[str, Any]:
    """summary.json, check.json and the plots of the run log in `out`."""
    run = read_run(out)
    if run.t.size == 0:
        raise RuntimeError(f"{out}: the run log holds no control step (see nodes/*.stderr)")
    report = check_run(run)
    summary = summarise_run(run, report)
    with (out / "summary.json").open("w") as fh:
        json.dump(summary, fh, indent=2)
    with (out / "check.json").open("w") as fh:
        json.dump(report.to_dict(), fh, indent=2)
    if plots:
        plot_snapshots(run, out / "snapshots.png")
        plot_timeseries(run, out / "timeseries.png")
    return summary


@dataclass
class RunArtefacts:
    out: Path
    summary: dict[str, Any]
    check_ok: bool


def run_and_log(
    scenario: Scenario,
    out: Path,
    *,
    seed: int | None = None,
    tuning: Tuning | None = None,
    plots: bool = True,
    progress: bool = False,
) -> RunArtefacts:
    """Simulate into `out/run.mcap`, then write summary.json, check.json and the plots."""
    sc = scenario if seed is None else scenario.with_seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(sc.duration), unit="sim s", leave=False,
                   disable=not os.isatty(2))
    shown = 0

    def tick(t: float) -> None:
        nonlocal shown
        if bar is not None and int(t) > shown:
            bar.update(int(t) - shown)
            shown = int(t)

    meta = {"scenario": sc.name, "seed": str(sc.seed), "mode": "sim"}
    with RunLogWriter(out, metadata=meta, scene_every=max(1, round(1.0 / sc.T))) as log:
        log.scenario(sc.to_record())
        simulate(sc, tuning=tuning, recorder=log, progress=tick)
    if bar is not None:
        bar.close()
    summary = post_process(out, plots=plots)
    return RunArtefacts(out, summary, bool(summary["check_ok"]))
