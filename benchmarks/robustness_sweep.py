"""Random unseen cases, virtual or real time: what crashes, what is refused, what fails.

    python -m benchmarks.robustness_sweep [--cases 150] [--seed 1] [--jobs 2]
        [--clock virtual|realtime] [--out DIR] [--json PATH]

Each case is a scenario (a built-in, or one of the generated family with random antennas,
length and seed) with random run options: T_c, jitter, loss, line of sight, the chain's
owner, step phases, and faults (kill, pause, partition, degrade, reorder, duplicate, burst
loss) at random times.  Each runs as `manet-mesh sim --clock virtual` (the swarm's node
runtime in one process, deterministic: a case is reproduced by its command line, printed)
and is sorted by how it ended:
- `crash`: a traceback or exit 3 (a bug, whatever the options);
- `refused`: exit 2, with the message (the generator does not know every rule);
- `failed`: exit 1, with the checks that failed.  A failure is `expected` when the case
  asks for it: a goal beyond reach by design (long-corridor, the family's corridor,
  open-field-unreachable) or a killed agent fails "goals reached"; a radio that loses half
  of its messages or more, or in bursts, may break the bridge and stall the robot.
  Anything else is `unexpected`;
- `passed`: exit 0.
With `--clock realtime` each case is `manet-mesh launch` of a short built-in at 4x, with
--restart and --skew among its faults (what only real time has: the clock-skew crash of
`cf02cb6` showed only there).
Why: the team's own scenarios and seeds are the ones the code was developed on; this is
how the cases nobody tried are found (docs/results.md, "Random unseen cases").
Every case runs in its own session, ended with its process group on a timeout or Ctrl-C.
JSON keys: `cases`, `passed`, `crash`, `refused`, `failed_expected`, `failed_unexpected`,
`failed_<check name>` (cases failing that check, unexpected ones only).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from benchmarks.figures import write_json
from manet_mesh.family import spec_of, to_toml
from manet_mesh.scenario import builtin_names

CASE_TIMEOUT_S = 400.0  # [wall s] a case's bound (the longest take about a minute)
# --clock realtime: the built-ins whose missions last at most 370 s of sim time, run at 4x
# (up to about 100 s of wall time each), as `launch` processes
REALTIME_SCENARIOS = ("two-walls", "room-door", "zigzag", "human-walkaway")
REALTIME_SPEED = 4.0  # [sim s / wall s]
BY_DESIGN = ("long-corridor", "corridor", "open-field-unreachable")  # goal beyond reach
LIVENESS = {"goals reached in order", "bridge (eq. 13)", "antennas reach the base",
            "robot stalled with spare chain"}
_running: dict[int, subprocess.Popen[str]] = {}  # the cases under way, by pid
_lock = threading.Lock()  # over _running and _stopping: no case starts after the stop
_stopping = threading.Event()


def draw_case(rng: random.Random, i: int, out: Path, realtime: bool = False
              ) -> dict[str, Any]:
    """Case `i`: its scenario (a file written under `out` for a family one) and options.
    `realtime`: a built-in of REALTIME_SCENARIOS, and the faults only real time has
    (--restart, --skew) besides the others."""
    case: dict[str, Any] = {"i": i, "clock": "realtime" if realtime else "virtual"}
    if realtime:
        case["scenario"] = rng.choice(REALTIME_SCENARIOS)
    elif rng.random() < 0.5:
        case["scenario"] = rng.choice(builtin_names())
    else:
        while True:  # a family member the generator accepts
            kind = rng.choice(["u-turn", "zigzag", "room", "corridor"])
            values: dict[str, Any] = {"antennas": rng.randint(4, 12),
                                      "seed": rng.randint(2, 10**6)}
            if kind in ("u-turn", "zigzag") and rng.random() < 0.5:
                values["length"] = float(rng.randint(35, 70))
            if kind == "corridor":
                values["length"] = float((values["antennas"] + 1) * 16 + rng.randint(0, 40))
            try:
                spec = spec_of(kind, **values)
            except ValueError:
                continue
            path = out / f"c{i:03d}.toml"
            path.write_text(to_toml(spec))
            case["scenario"], case["family"] = str(path), spec.name()
            case["generate"] = f"manet-mesh scenario {kind} " + " ".join(
                f"--{k} {v:g}" for k, v in values.items()) + f" --out {path}"
            break
    a = ["--seed", str(rng.randint(1, 10**6)),
         "--tc", str(rng.choice([0, 0, 0.02, 0.05, 0.1, 0.3]))]
    if rng.random() < 0.4:
        a += ["--jitter", str(rng.choice([0.01, 0.05, 0.2])),
              "--jitter-kind", rng.choice(["constant", "uniform", "normal"])]
    if rng.random() < 0.5:
        a += ["--loss", str(rng.choice([0.05, 0.2, 0.5, 0.9]))]
    if rng.random() < 0.3:
        a += ["--los"]
    if rng.random() < 0.3:
        a += ["--chain", "supervisor"]
    if rng.random() < 0.2:
        a += ["--phases", rng.choice(["aligned", "spread"])]

    def name() -> str:
        return rng.choice(["antenna-1", "antenna-2", "antenna-3", "agent", "base"])

    def at() -> float:
        return round(rng.uniform(0, 80), 1)

    if rng.random() < 0.3:
        a += ["--kill", f"{name()}@{at()}"]
    if rng.random() < 0.3:
        a += ["--pause", f"{name()}@{at()}+{rng.choice([0.5, 3, 20])}"]
    if rng.random() < 0.2:
        a += ["--partition", f"base,antenna-1|antenna-2,antenna-3@{at()}+"
                             f"{rng.choice([1, 5, 30])}"]
    if rng.random() < 0.2:
        a += ["--degrade", f"antenna-1-antenna-2@{at()}+{rng.choice([2, 10])} tc=0.2 loss=0.5"]
    if rng.random() < 0.2:
        a += ["--reorder", str(rng.choice([0.1, 0.5]))]
    if rng.random() < 0.2:
        a += ["--duplicate", str(rng.choice([0.1, 0.5]))]
    if rng.random() < 0.15:
        a += ["--burst-p", "0.1", "--burst-r", "0.3", "--burst-loss", "0.8"]
    if realtime:
        if rng.random() < 0.3:
            a += ["--restart", f"{name()}@{at()}"]
        if rng.random() < 0.3:
            a += ["--skew", f"{name()}={rng.choice(['+', '-'])}{rng.choice([0.05, 0.2])}"]
    case["args"] = a
    return case


def command(case: dict[str, Any], run_dir: Path) -> list[str]:
    if case.get("clock") == "realtime":
        return [sys.executable, "-m", "manet_mesh.cli", "launch", case["scenario"], "--clock",
                "realtime", "--speed", str(REALTIME_SPEED), "--progress", "none",
                *case["args"], "--no-plots", "--out", str(run_dir)]
    return [sys.executable, "-m", "manet_mesh.cli", "sim", case["scenario"], "--clock",
            "virtual", *case["args"], "--no-plots", "--out", str(run_dir)]


def run_case(case: dict[str, Any], out: Path) -> dict[str, Any]:
    run_dir = out / f"c{case['i']:03d}"
    argv = command(case, run_dir)
    with _lock:
        if _stopping.is_set():
            return {**case, "rc": None, "command": " ".join(argv[3:]), "outcome": "stopped"}
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, stdin=subprocess.DEVNULL, start_new_session=True)
        _running[proc.pid] = proc
    try:
        _, err = proc.communicate(timeout=CASE_TIMEOUT_S)
        rc: int | str = proc.returncode
    except subprocess.TimeoutExpired:
        rc, err = "timeout", ""
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        with _lock:
            _running.pop(proc.pid, None)
    if _stopping.is_set():
        return {**case, "rc": rc, "command": " ".join(argv[3:]), "outcome": "stopped"}
    res: dict[str, Any] = {**case, "rc": rc, "command": " ".join(argv[3:])}
    if rc == "timeout" or rc == 3 or "Traceback" in err:
        res["outcome"], res["detail"] = "crash", err.strip()[-2000:]
    elif rc == 2:
        res["outcome"], res["detail"] = "refused", err.strip()[-400:]
    elif rc == 0:
        res["outcome"] = "passed"
    elif not (run_dir / "check.json").exists():  # exit 1 without the check: not a verdict
        res["outcome"], res["detail"] = "crash", f"exit {rc} without check.json: " + (
            err.strip()[-1800:])
    else:
        report = json.loads((run_dir / "check.json").read_text())
        res["failed"] = [c["name"] for c in report["checks"]
                         if not c.get("passed", True) and not c.get("informational")]
        res["detail"] = {c["name"]: c["detail"][:300] for c in report["checks"]
                         if c["name"] in res["failed"]}
        res["outcome"] = "failed_expected" if expected(case, res["failed"]) else (
            "failed_unexpected")
    return res


def expected(case: dict[str, Any], failed: list[str]) -> bool:
    """Whether every failed check is one the case asks for (module docstring)."""
    scenario = case.get("family") or case["scenario"]
    args = " ".join(case["args"])
    allowed: set[str] = set()
    if any(s in scenario for s in BY_DESIGN) or "--kill agent" in args:
        allowed.add("goals reached in order")
    lossy = "--burst-p" in args or any(f"--loss {p}" in args for p in ("0.5", "0.9"))
    if lossy:
        allowed |= LIVENESS
    return set(failed) <= allowed


def summary(results: list[dict[str, Any]]) -> dict[str, float | int | str]:
    out: dict[str, float | int | str] = {"cases": len(results)}
    for kind in ("passed", "crash", "refused", "failed_expected", "failed_unexpected"):
        out[kind] = sum(r["outcome"] == kind for r in results)
    for r in results:
        if r["outcome"] == "failed_unexpected":
            for name in r["failed"]:
                key = "failed_" + name.replace(" ", "_")
                out[key] = int(out.get(key, 0)) + 1
    return out


def line(r: dict[str, Any]) -> str:
    what = {"passed": "ok", "crash": "CRASH", "refused": "refused",
            "failed_expected": "failed (asked for)",
            "failed_unexpected": "FAILED", "stopped": "stopped"}[r["outcome"]]
    extra = ", ".join(r.get("failed", []))
    made = f"{r['generate']}; " if "generate" in r else ""
    return f"{r['i']:3d} {what:<18} {extra[:60]:<60} {made}manet-mesh {r['command']}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=150)
    ap.add_argument("--seed", type=int, default=1, help="of the case generator")
    ap.add_argument("--jobs", type=int, default=None,
                    help="cases at once (default: 2 on the virtual clock, 1 in real time)")
    ap.add_argument("--out", help="where the cases' runs go (default: a temporary directory)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    ap.add_argument("--clock", choices=("virtual", "realtime"), default="virtual",
                    help="realtime: `launch` at 4x, one case at a time unless --jobs says "
                         "otherwise (two at once miss deadlines on 2 cores)")
    args = ap.parse_args()
    if args.jobs is None:
        args.jobs = 1 if args.clock == "realtime" else 2
    if args.cases < 1 or args.jobs < 1:
        raise SystemExit("robustness_sweep: --cases and --jobs must be >= 1")

    def on_term(signum: int, frame: Any) -> None:  # SIGTERM as Ctrl-C: the cases end too
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    with contextlib.ExitStack() as stack:
        out = Path(args.out) if args.out else Path(stack.enter_context(
            tempfile.TemporaryDirectory()))
        out.mkdir(parents=True, exist_ok=True)
        rng = random.Random(args.seed)
        cases = [draw_case(rng, i, out, args.clock == "realtime") for i in range(args.cases)]
        results: list[dict[str, Any]] = []
        pool = ThreadPoolExecutor(args.jobs)
        try:
            with (out / "results.jsonl").open("w") as fh:
                for r in pool.map(lambda c: run_case(c, out), cases):
                    results.append(r)
                    fh.write(json.dumps(r) + "\n")
                    fh.flush()
                    print(line(r), flush=True)
        finally:  # Ctrl-C, SIGTERM, an error: the cases under way end with their groups
            with _lock:
                _stopping.set()
                for proc in _running.values():
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
            pool.shutdown(wait=True, cancel_futures=True)
        figures = summary(results)
        print(", ".join(f"{k} {v}" for k, v in figures.items()))
        write_json(args.json, figures)


if __name__ == "__main__":
    main()
