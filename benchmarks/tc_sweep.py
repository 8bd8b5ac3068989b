"""Latency sweep on the virtual clock: how the goal time and the bridge (eq. 13) degrade as the
link latency T_c grows.

The virtual clock makes a run's outcome a function of its options alone (no wall-clock noise),
so one run per T_c is the figure: no repeats, no medians.  Each T_c is one
`manet-mesh sim SCENARIO --clock virtual --tc T_c` in its own subprocess (the driver is
single-threaded, so --jobs of them fill the cores), writing OUT/tc-<T_c>/.  What is read back
is the run's own summary.json and check.json, and the merged log for the first sample at
which the bridge was broken.  Each run imports manet_mesh afresh, so the code must not change
under a sweep: a change is warned about and flagged (`source_changed_during_sweep`).  Prints a
table, and writes `--plot PATH` and `--json PATH`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.figures import write_json

DEFAULT_TC = "0,0.1,0.2,0.3,0.4,0.5,0.6,0.8,1.0,1.2,1.5"
RUN_TIMEOUT_S = 600.0  # per run [wall s]; a two-walls run takes 10-15 s
NAN = float("nan")


@dataclass(frozen=True)
class Result:
    """One T_c: what its run reached, read from its summary.json, check.json and run log."""

    tc: float  # link latency [s]
    returncode: int | None  # of the sim process; None when it was killed at the timeout
    wall_s: float  # wall time of the sim process [s]
    ok: bool  # the run wrote its summary (whatever its guarantees said)
    goal_reached: bool = False  # every goal of the route reached
    goal_time_s: float = NAN  # sim time the last goal was reached [s]
    sim_time_s: float = NAN  # sim time of the last step [s]
    steps: int = 0
    bridge_broken_steps: int = 0
    bridge_first_broken_s: float = NAN  # sim time of the first sample without the bridge [s]
    chain_epochs: int = 0
    check_ok: bool = False
    seed: int | None = None
    error: str = ""

    @property
    def bridge_broken_fraction(self) -> float:
        return self.bridge_broken_steps / self.steps if self.steps else NAN


def tc_label(tc: float) -> str:
    """T_c as it appears in directory names and JSON keys: 0.4 -> '0.4', 1.0 -> '1'."""
    return f"{tc:g}"


class Children:
    """The sim processes this sweep started, so an interrupt ends exactly those (by pid)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen[bytes]] = set()

    def add(self, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._procs.add(proc)

    def discard(self, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._procs.discard(proc)

    def kill_all(self) -> None:
        with self._lock:
            procs = list(self._procs)
        for p in procs:
            kill(p)


def kill(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL one child and its process group (it was started in a session of its own)."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def first_broken(run_dir: Path) -> float:
    """Sim time [s] of the first logged step at which the bridge (eq. 13) did not hold (NaN if
    it held throughout): the same series as summary.json's bridge_broken_steps."""
    from manet_mesh.analysis.check import bridge_series
    from manet_mesh.runlog.reader import read_run

    run = read_run(run_dir)
    bad = ~bridge_series(run)
    return float(run.t[int(np.argmax(bad))]) if bad.any() else NAN


def check_t_broken(check: dict[str, Any]) -> float:
    """The bridge check's time of its first failed sample (the fallback to first_broken)."""
    for c in check["checks"]:
        if c["name"].startswith("bridge") and not c["passed"] and c.get("t_worst") is not None:
            return float(c["t_worst"])
    return NAN


def collect(tc: float, run_dir: Path, rc: int | None, wall: float) -> Result:
    """Read one finished run back."""
    if rc is None:
        return Result(tc, rc, wall, ok=False, error=f"killed at the {RUN_TIMEOUT_S:g} s timeout")
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
        check = json.loads((run_dir / "check.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return Result(tc, rc, wall, ok=False,
                      error=f"exit {rc}, no summary ({exc}; see {run_dir / 'sim.log'})")
    try:
        t_broken = first_broken(run_dir)
    except (OSError, ValueError) as exc:
        print(f"tc_sweep: T_c={tc:g}: run log unreadable ({exc}); first break from check.json",
              file=sys.stderr)
        t_broken = check_t_broken(check)
    goals = [float(t) for t in summary["goal_times"]]
    done = bool(summary["route_done"])
    return Result(
        tc, rc, wall,
        ok=True,
        goal_reached=done,
        goal_time_s=goals[-1] if done and goals else NAN,
        sim_time_s=float(summary["sim_time"]),
        steps=int(summary["steps"]),
        bridge_broken_steps=int(summary["bridge_broken_steps"]),
        bridge_first_broken_s=t_broken,
        chain_epochs=int(summary["chain_epochs"]),
        check_ok=bool(summary["check_ok"]),
        seed=int(summary["seed"]),
    )


def run_one(cmd_base: Sequence[str], tc: float, out: Path, children: Children) -> Result:
    """One `sim --clock virtual` at this T_c, in a subprocess bounded by RUN_TIMEOUT_S."""
    run_dir = out / f"tc-{tc_label(tc)}"
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("summary.json", "check.json"):  # of an earlier sweep into the same --out
        (run_dir / stale).unlink(missing_ok=True)
    cmd = [*cmd_base, "--tc", repr(tc), "--out", str(run_dir)]
    rc: int | None
    with (run_dir / "sim.log").open("wb") as log:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        children.add(proc)
        try:
            rc = proc.wait(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            kill(proc)
            rc = None
        finally:
            children.discard(proc)
        wall = time.perf_counter() - t0
    return collect(tc, run_dir, rc, wall)


def source_stamp() -> dict[str, int]:
    """mtime [ns] of every source file of the manet_mesh the runs import: a sweep is only one
    measurement if the code did not change under it (each run imports it afresh)."""
    import manet_mesh

    root = Path(manet_mesh.__file__).parent
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in sorted(root.rglob("*.py"))}


def changed(before: dict[str, int], after: dict[str, int]) -> list[str]:
    return sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))


def first_tc(results: Sequence[Result], bad: str) -> float:
    """The smallest T_c whose run shows `bad` ('bridge' broken or 'goal' missed); NaN if none."""
    for r in results:
        if r.ok and ((bad == "bridge" and r.bridge_broken_steps > 0)
                     or (bad == "goal" and not r.goal_reached)):
            return r.tc
    return NAN


def _bracket(results: Sequence[Result], tc: float) -> str:
    """'0.4 s (0.3 s was fine)': the first bad T_c and the swept one before it."""
    if math.isnan(tc):
        return "none of those swept"
    before = [r.tc for r in results if r.ok and r.tc < tc]
    return f"{tc:g} s" + (f" ({before[-1]:g} s was fine)" if before else "")


def _fmt(x: float, spec: str = ".1f") -> str:
    return "-" if math.isnan(x) else format(x, spec)


def print_table(results: Sequence[Result]) -> None:
    print(f"{'T_c [s]':>7}  {'goal':>4}  {'goal t [s]':>10}  {'bridge broken':>13}  "
          f"{'1st break [s]':>13}  {'epochs':>6}  {'check':>5}  {'wall [s]':>8}")
    for r in results:
        if not r.ok:
            print(f"{r.tc:7g}  run failed: {r.error} (wall {r.wall_s:.1f} s)")
            continue
        frac = f"{r.bridge_broken_fraction * 100:5.1f} % ({r.bridge_broken_steps:3d})"
        print(f"{r.tc:7g}  {'yes' if r.goal_reached else 'NO':>4}  {_fmt(r.goal_time_s):>10}  "
              f"{frac:>13}  {_fmt(r.bridge_first_broken_s):>13}  {r.chain_epochs:6d}  "
              f"{'ok' if r.check_ok else 'FAIL':>5}  {r.wall_s:8.1f}")


def plot(results: Sequence[Result], path: str, title: str, period: float) -> None:
    """Two panels on one T_c axis: goal time (and first bridge break), bridge-broken fraction;
    vertical markers at the first T_c that breaks the bridge and that misses the goal, and at
    the control period T (beyond it a pose is used at least two steps late)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in results if r.ok]
    tcs = np.array([r.tc for r in ok])
    fig, (ax_t, ax_b) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5),
                                     gridspec_kw={"height_ratios": [3, 2]})
    reached = [r for r in ok if r.goal_reached]
    missed = [r for r in ok if not r.goal_reached]
    ax_t.plot([r.tc for r in reached], [r.goal_time_s for r in reached], "o-", color="C0",
              label="goal reached at")
    if missed:
        ax_t.plot([r.tc for r in missed], [r.sim_time_s for r in missed], "x", color="C3",
                  markersize=10, mew=2, label="goal not reached (end of run)")
    brk = [r for r in ok if not math.isnan(r.bridge_first_broken_s)]
    if brk:
        ax_t.plot([r.tc for r in brk], [r.bridge_first_broken_s for r in brk], "s--",
                  color="C1", markersize=4, alpha=0.8, label="bridge first broken at")
    ax_t.set_ylabel("sim time [s]")
    ax_b.plot(tcs, [r.bridge_broken_fraction * 100 for r in ok], "o-", color="C1")
    ax_b.set_ylabel("steps with the bridge\n(eq. 13) broken [%]")
    ax_b.set_xlabel("link latency T_c [s]")
    ax_b.set_ylim(-3, 103)
    tc_bridge, tc_goal = first_tc(results, "bridge"), first_tc(results, "goal")
    for ax in (ax_t, ax_b):
        ax.axvline(period, color="0.5", ls="--", lw=1, label=f"control period T = {period:g} s")
        if not math.isnan(tc_bridge):
            ax.axvline(tc_bridge, color="C1", ls=":", lw=1.5,
                       label=f"first T_c swept with the bridge broken: {tc_bridge:g} s")
        if not math.isnan(tc_goal):
            ax.axvline(tc_goal, color="C3", ls=":", lw=1.5,
                       label=f"first T_c swept with the goal missed: {tc_goal:g} s")
        ax.grid(alpha=0.3)
    if ok and math.isnan(tc_goal):
        ax_t.text(0.98, 0.55, "goal reached at every T_c swept", transform=ax_t.transAxes,
                  fontsize=8, color="C0", ha="right")
    ax_t.legend(fontsize=8, loc="best")
    ax_t.set_title(title, fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figures(results: Sequence[Result], a: argparse.Namespace,
            wall: float) -> dict[str, float | int | str]:
    seeds = {r.seed for r in results if r.seed is not None}
    out: dict[str, float | int | str] = {
        "scenario": a.scenario, "chain": a.chain, "loss": a.loss, "phases": a.phases,
        "seed": seeds.pop() if len(seeds) == 1 else (a.seed if a.seed is not None else "mixed"),
        "runs": len(results), "runs_failed": sum(not r.ok for r in results), "jobs": a.jobs,
        "wall_s": wall,
        "first_tc_bridge_broken_s": first_tc(results, "bridge"),
        "first_tc_goal_missed_s": first_tc(results, "goal"),
    }
    for r in results:
        k = f"tc_{tc_label(r.tc)}"
        out[f"{k}_run_ok"] = int(r.ok)
        out[f"{k}_wall_s"] = r.wall_s
        if not r.ok:
            continue
        out[f"{k}_goal_reached"] = int(r.goal_reached)
        out[f"{k}_goal_time_s"] = r.goal_time_s
        out[f"{k}_bridge_broken_fraction"] = r.bridge_broken_fraction
        out[f"{k}_bridge_first_broken_s"] = r.bridge_first_broken_s
        out[f"{k}_chain_epochs"] = r.chain_epochs
        out[f"{k}_check_ok"] = int(r.check_ok)
        out[f"{k}_sim_time_s"] = r.sim_time_s
    return out


def sweep(a: argparse.Namespace, tcs: Sequence[float], out: Path) -> list[Result]:
    cmd = [sys.executable, "-m", "manet_mesh.cli", "sim", a.scenario, "--clock", "virtual",
           "--chain", a.chain, "--loss", repr(a.loss), "--phases", a.phases,
           "--progress", "none", "--no-plots"]
    if a.seed is not None:
        cmd += ["--seed", str(a.seed)]
    children = Children()
    results: list[Result] = []
    pool = ThreadPoolExecutor(max_workers=a.jobs)
    try:
        futs: dict[Future[Result], float] = {pool.submit(run_one, cmd, tc, out, children): tc
                                             for tc in tcs}
        for f in as_completed(futs):
            r = f.result()
            results.append(r)
            state = ("failed: " + r.error) if not r.ok else (
                f"goal {'at ' + _fmt(r.goal_time_s) + ' s' if r.goal_reached else 'MISSED'}, "
                f"bridge broken {r.bridge_broken_steps}/{r.steps} steps")
            print(f"  [{len(results)}/{len(tcs)}] T_c={r.tc:g} s: {state} "
                  f"({r.wall_s:.1f} s wall)", file=sys.stderr, flush=True)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        children.kill_all()
        raise
    pool.shutdown()
    return sorted(results, key=lambda r: r.tc)


def parse_tcs(text: str) -> list[float]:
    try:
        tcs = sorted({float(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a comma-separated list of numbers")\
            from None
    if not tcs or tcs[0] < 0 or not all(math.isfinite(t) for t in tcs):
        raise argparse.ArgumentTypeError(f"{text!r}: T_c values must be finite and >= 0")
    return tcs


def _terminate(signum: int, _frame: object) -> None:
    """SIGTERM unwinds like Ctrl-C, so the runs under way are ended (they have sessions of
    their own and would outlive this process)."""
    raise SystemExit(128 + signum)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="two-walls")
    ap.add_argument("--chain", default="election", choices=("election", "supervisor"))
    ap.add_argument("--tc", type=parse_tcs, default=parse_tcs(DEFAULT_TC),
                    help=f"comma-separated link latencies [s] (default {DEFAULT_TC})")
    ap.add_argument("--loss", type=float, default=0.0, help="per-message drop probability")
    ap.add_argument("--phases", default="aligned", choices=("aligned", "spread"),
                    help="nodes step together at kT, or each at its real-time offset")
    ap.add_argument("--seed", type=int, help="initialisation seed (default: the scenario's)")
    ap.add_argument("--jobs", type=int, default=0, help="runs at once (default: all cores)")
    ap.add_argument("--out", help="directory of the runs (default logs/tc-sweep-<UTC time>)")
    ap.add_argument("--plot", metavar="PATH", help="write the figure here (PNG)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    a = ap.parse_args()
    a.jobs = a.jobs if a.jobs > 0 else (os.cpu_count() or 1)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = Path(a.out) if a.out else Path("logs") / f"tc-sweep-{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    print(f"tc_sweep: {a.scenario}, chain {a.chain}, loss {a.loss:g}, {len(a.tc)} values of "
          f"T_c, {a.jobs} at once -> {out}", file=sys.stderr, flush=True)
    signal.signal(signal.SIGTERM, _terminate)
    stamp_before = source_stamp()
    t0 = time.perf_counter()
    results = sweep(a, a.tc, out)
    wall = time.perf_counter() - t0
    moved = changed(stamp_before, source_stamp())
    if moved:
        print(f"tc_sweep: warning: manet_mesh changed during the sweep ({', '.join(moved)}): "
              "the runs may not all be of the same code", file=sys.stderr)
    print_table(results)
    tc_bridge, tc_goal = first_tc(results, "bridge"), first_tc(results, "goal")
    print(f"bridge (eq. 13) first broken at T_c = {_bracket(results, tc_bridge)}; "
          f"goal first missed at T_c = {_bracket(results, tc_goal)}; "
          f"{len(results)} runs in {wall:.1f} s wall ({a.jobs} at once)")
    if a.plot:
        from manet_mesh.scenario import load_scenario

        seed = next((r.seed for r in results if r.seed is not None), a.seed)
        plot(results, a.plot, f"{a.scenario}, virtual clock ({a.phases} phases), chain "
                              f"{a.chain}, loss {a.loss:g}, seed {seed}: latency sweep",
             load_scenario(a.scenario).T)
    figs = figures(results, a, wall)
    figs["source_changed_during_sweep"] = int(bool(moved))
    write_json(a.json, figs)
    if any(not r.ok for r in results):
        sys.exit(1)


if __name__ == "__main__":
    main()
