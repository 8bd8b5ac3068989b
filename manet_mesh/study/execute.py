"""One study run: its command in a child process of its own, then its row, read back from the
run's own directory (check.json and the node logs), never from what the run printed.

`execute_run` is a plain top-level function of picklable arguments, so the same code runs in
a local thread pool and on a Dask worker (the worker must see the study directory).  The
child gets a session of its own: a Ctrl-C at the terminal reaches only the study, which ends
its runs itself (`end_all`), by process group, SIGTERM first so that a launcher stops its nodes
and merges what they logged.

Row `status`: ok (the run ended and every guarantee held), failed (it ended and a guarantee
failed: exit 1), error (it could not run or did not end: a crash, a timeout, no log), and
interrupted (stopped by the study's Ctrl-C: not a row; --resume runs it again).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from manet_mesh.study.grid import Run, command

ROW_FILE = "row.json"  # written last, atomically: its presence means the run is done
SPEC_FILE = "study-run.json"  # what the run was asked to be (compared on --resume)
PID_FILE = "study-run.pid"  # the run's command (leader of its own session and group)
DEADLINE_FLAG = 0.01  # a run whose nodes missed more deadlines than this is flagged [1]
TERM_GRACE_S = 20.0  # SIGTERM -> SIGKILL of an interrupted run's group [wall s]
EXIT_INTERRUPTED = 130
# check.json recovery.summary key -> runs.csv column (docs/recovery.md defines them)
RECOVERY_COLUMNS = {
    "faults": "faults_injected", "detect_s_median": "detect_s", "detect_s_max": "detect_s_max",
    "recover_s_median": "recover_s", "recover_s_max": "recover_s_max",
    "rejoin_s_median": "rejoin_s", "bridge_down_s": "bridge_down_s",
    "bridge_down_outside_s": "bridge_down_outside_s",
}

_lock = threading.Lock()  # guards _children and the stopping flag together
_children: dict[int, subprocess.Popen[bytes]] = {}
_stopping = threading.Event()


def begin() -> None:
    """A study starts in this process: runs may start again (after an earlier end_all)."""
    with _lock:
        _stopping.clear()


def end_all() -> None:
    """Stop every run this process started and is still waiting on (Ctrl-C of the study);
    no run starts after this (registration and the flag share the lock)."""
    with _lock:
        _stopping.set()
        procs = list(_children.values())
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + TERM_GRACE_S
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def _die_with_study() -> None:
    """In the child, before exec: SIGKILL when the study's thread that started it is gone
    (a SIGKILLed or crashed study does not leave its runs running; Linux only)."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=TERM_GRACE_S)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def run_dir_of(root: str | Path, run: Run) -> Path:
    return Path(root) / "runs" / run.run_id


def finished_row(root: str | Path, run: Run) -> dict[str, Any] | None:
    """The row of a run already done with exactly this spec (for --resume), else None:
    runs that ended (ok or failed) are kept, runs that could not run are run again."""
    d = run_dir_of(root, run)
    try:
        spec = json.loads((d / SPEC_FILE).read_text())
        row = json.loads((d / ROW_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    want = run_spec(run)
    if spec.get("inputs", {}) == {}:  # written before inputs were recorded: none then
        spec = {**spec, "inputs": {}}
    if spec != want or row.get("status") in ("interrupted", "error"):
        return None  # an error is not an outcome: a resumed study tries the run again
    return dict(row)


def run_spec(run: Run) -> dict[str, Any]:
    """What a run is, for --resume: its options, and the content of the files it reads (a
    scenario or fault schedule given by path, edited since, makes it another run)."""
    import hashlib

    files = [run.scenario] if Path(run.scenario).is_file() else []
    faults = run.option_map.get("faults")
    if isinstance(faults, str) and Path(faults).is_file():
        files.append(faults)
    return {**run.to_json(), "inputs": {
        f: hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in files}}


def execute_run(run: Run, root: str, timeout_s: float) -> dict[str, Any]:
    """Run one study run from scratch into ROOT/runs/<run_id>/ and return its row; a run
    that cannot even start (a file system error, a missing interpreter) is an error row."""
    try:
        return _execute(run, root, timeout_s)
    except OSError as exc:
        return {"run_id": run.run_id, "status": "error", "exit_code": None, "wall_s": 0.0,
                "flagged": False, "note": f"could not run: {type(exc).__name__}: {exc}"}


def _execute(run: Run, root: str, timeout_s: float) -> dict[str, Any]:
    d = run_dir_of(root, run)
    if d.exists():  # an interrupted or outdated attempt: start clean
        shutil.rmtree(d)
    d.mkdir(parents=True)
    (d / SPEC_FILE).write_text(json.dumps(run_spec(run), indent=2))
    argv = command(run, str(d))
    t0 = time.perf_counter()
    rc: int | None = None
    note = ""
    with (d / "run.log").open("wb") as log, _lock:
        if _stopping.is_set():
            return {"run_id": run.run_id, "status": "interrupted"}
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True,
                                preexec_fn=_die_with_study,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))
        _children[proc.pid] = proc
    (d / PID_FILE).write_text(f"{proc.pid}\n")  # which process is this run, while it runs
    try:
        rc = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        note = f"timed out after {timeout_s:g} s wall; ended"
    finally:
        with _lock:
            _children.pop(proc.pid, None)
    with contextlib.suppress(ProcessLookupError):  # anything of its group left behind
        os.killpg(proc.pid, signal.SIGKILL)
    wall = time.perf_counter() - t0
    try:
        row = collect_row(run, d, rc, wall, note)
    except Exception as exc:  # a bug in reading one run must not lose the study's others
        (d / "row-error.txt").write_text(traceback.format_exc())
        row = {"run_id": run.run_id, "exit_code": rc, "wall_s": wall, "status": "error",
               "flagged": False,
               "note": f"reading the run back failed: {type(exc).__name__}: {exc} "
                       f"(traceback in {d / 'row-error.txt'})"}
    row["git_commit"] = _commit()
    tmp = d / (ROW_FILE + ".tmp")
    tmp.write_text(json.dumps(row, indent=2))
    tmp.replace(d / ROW_FILE)
    return row


def _commit() -> str | None:
    """The project's commit the run's command ran (for a study resumed across commits)."""
    from manet_mesh.study.provenance import git_commit

    return git_commit()


def collect_row(run: Run, d: Path, rc: int | None, wall: float, note: str = "") -> dict[str, Any]:
    """A run's row from its directory: outcomes from check.json (what `manet-mesh check`
    derives), timing from its node logs (manet_mesh.analysis.timing), and how it ended."""
    row: dict[str, Any] = {"run_id": run.run_id, "exit_code": rc, "wall_s": wall}
    if rc == EXIT_INTERRUPTED or (rc is not None and rc < 0 and _stopping.is_set()):
        row["status"] = "interrupted"
        return row
    check_path = d / "check.json"
    if rc in (0, 1) and check_path.exists():
        report = json.loads(check_path.read_text())
        row.update(report["outcomes"])
        if rc == 1 and report["ok"]:  # exit 1 with every guarantee held: a crash after it
            row["status"] = "error"
            note = f"exit status 1 although its check passed; see {d / 'run.log'}"
        else:
            row["status"] = "ok" if rc == 0 and report["ok"] else "failed"
        failed = [c["name"] for c in report["checks"]
                  if not c["passed"] and not c.get("informational")]
        note = "; ".join(filter(None, [note, "failed: " + ", ".join(failed) if failed else ""]))
    else:
        row["status"] = "error"
        note = note or f"exit status {rc}; see {d / 'run.log'}"
    if check_path.exists():  # recovery figures of the faults (manet_mesh/analysis/recovery)
        summary = json.loads(check_path.read_text()).get("recovery", {}).get("summary", {})
        for key, column in RECOVERY_COLUMNS.items():
            if key in summary:
                row[column] = summary[key]
    if (d / "nodes").is_dir():
        try:
            from manet_mesh.analysis.timing import timing_report

            row.update(timing_report(d).figures())
        except (OSError, ValueError, KeyError) as exc:
            note = "; ".join(filter(None, [note, f"timing unreadable: {exc}"]))
    miss = row.get("deadline_miss_fraction")
    row["flagged"] = bool(isinstance(miss, float) and math.isfinite(miss)
                          and miss > DEADLINE_FLAG)
    if row["flagged"]:
        note = "; ".join(filter(None, [note, f"nodes missed {miss:.1%} of deadlines "
                                             f"(> {DEADLINE_FLAG:.0%}): excluded from summary"]))
    row["note"] = note
    return row
