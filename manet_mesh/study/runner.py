"""Run a study: every run not yet done, in parallel where that is honest, then its tables.

Honest parallelism: sim, lockstep and virtual-time runs are deterministic (their outcome is a
function of their options), so they share the cores, `jobs` at a time (default: every core).
A real-time run is timed by the wall clock, and runs that compete for the cores miss
deadlines, which changes what they measure: real-time runs go after the others,
`realtime_jobs` at a time (default 1: docs/results.md has the measurement), and a run whose
nodes still missed more than 1% of deadlines is flagged in its row and left out of the
summary (never silently kept).

On a Dask cluster (`cluster` = a scheduler address) the runs are submitted to
`distributed.Client(address).get_executor()`, a `concurrent.futures.Executor`, with the same
limits in flight; the workers must see the study directory (a shared file system) and have
manet-mesh installed.

Ctrl-C (or SIGTERM) stops cleanly: no new run starts, the runs under way are ended (local
runs by process group; on a cluster they are cancelled, and a run already started on a worker
finishes there), every finished run is kept, and `--resume` later runs only the rest.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType
from typing import Any

from manet_mesh.study.execute import begin, end_all, execute_run, finished_row
from manet_mesh.study.grid import Run, expand
from manet_mesh.study.provenance import git_commit, source_stamp, versions
from manet_mesh.study.spec import Study
from manet_mesh.study.tables import write_runs, write_summary

STUDY_FILE = "study.json"


class StudyRunError(RuntimeError):
    """The study cannot run into this directory (e.g. it holds another study)."""


@dataclass
class StudyResult:
    runs: list[Run]
    rows: dict[str, dict[str, Any]] = field(default_factory=dict)
    ran: list[str] = field(default_factory=list)  # run ids executed by this invocation
    reused: list[str] = field(default_factory=list)  # run ids found done (--resume)
    interrupted: bool = False
    summary: list[dict[str, Any]] = field(default_factory=list)


def _prepare(study: Study, out: Path, resume: bool) -> None:
    meta = out / STUDY_FILE
    if meta.exists() and not resume:
        raise StudyRunError(f"{out} already holds a study ({meta}); add --resume to finish "
                            "it, or choose another --out")
    if meta.exists():
        old = json.loads(meta.read_text())["study"]
        new = study.to_json()
        keep = ("scenario", "mode", "fixed")
        diff = [k for k in keep if old.get(k) != new.get(k)]
        if diff:
            raise StudyRunError(f"--resume: {out} holds a study with another "
                                f"{', '.join(diff)}; its runs are not this study's")


def _write_meta(out: Path, study: Study, info: dict[str, Any]) -> None:
    tmp = out / (STUDY_FILE + ".tmp")
    tmp.write_text(json.dumps({"study": study.to_json(), **info}, indent=2, default=str))
    tmp.replace(out / STUDY_FILE)


@contextlib.contextmanager
def _signals_interrupt() -> Iterator[Callable[[], None]]:
    """SIGTERM and SIGHUP (a closed terminal) stop the study like Ctrl-C, once: the first
    raises KeyboardInterrupt, later ones are ignored until the cleanup (the callable given,
    which ends the runs and writes the tables) is over."""
    state = {"stopping": False}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if state["stopping"]:
            return
        state["stopping"] = True
        raise KeyboardInterrupt

    def stopping() -> None:
        state["stopping"] = True  # from here on, a further signal does not cut the cleanup

    import threading

    if threading.current_thread() is not threading.main_thread():  # signals go to main
        yield stopping
        return
    names = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
    previous = {s: signal.getsignal(s) for s in names}
    for s in names:
        if s != signal.SIGINT or previous[s] is not signal.SIG_IGN:  # nohup/& stays ignored
            signal.signal(s, on_signal)
    try:
        yield stopping
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _bounded(executor: Executor, todo: Sequence[Run], limit: int, root: str, timeout: float,
             done: Callable[[dict[str, Any]], None]) -> None:
    """Submit the runs with at most `limit` in flight; `done(row)` as each finishes."""
    queue = list(todo)
    flying: dict[Future[dict[str, Any]], Run] = {}
    try:
        while queue or flying:
            while queue and len(flying) < limit:
                run = queue.pop(0)
                flying[executor.submit(execute_run, run, root, timeout)] = run
            finished, _ = wait(list(flying), timeout=0.5, return_when=FIRST_COMPLETED)
            for f in finished:
                run = flying.pop(f)
                try:
                    row = f.result()
                except Exception as exc:  # a worker lost, a run cancelled: not the study
                    row = {"run_id": run.run_id, "status": "error", "exit_code": None,
                           "wall_s": 0.0, "flagged": False,
                           "note": f"the executor failed the run: {type(exc).__name__}: {exc}"}
                done(row)
    except BaseException:
        for f in flying:
            f.cancel()
        raise


def run_study(study: Study, out: Path, *, jobs: int = 0, realtime_jobs: int = 1,
              cluster: str | None = None, resume: bool = False,
              progress: bool = True) -> StudyResult:
    """Run what is not yet done into `out`; write runs.csv, summary.csv, study.json, plots."""
    runs = expand(study)
    out.mkdir(parents=True, exist_ok=True)
    _prepare(study, out, resume)
    executor, limit, client = _executor(cluster, jobs)  # a bad --cluster: before study.json
    begin()
    res = StudyResult(runs)
    for r in runs:
        row = finished_row(out, r) if resume else None
        if row is not None:
            res.rows[r.run_id] = row
            res.reused.append(r.run_id)
    todo = [r for r in runs if r.run_id not in res.rows]
    started = datetime.now(UTC).isoformat()
    meta = out / STUDY_FILE
    earlier = json.loads(meta.read_text()).get("invocations", []) if meta.exists() else []
    info: dict[str, Any] = {
        "started": started, "finished": None, "interrupted": False,
        "git_commit": git_commit(), "versions": versions(), "python": sys.version,
        "platform": platform.platform(), "cpu_count": os.cpu_count(),
        "jobs": jobs or os.cpu_count() or 1, "realtime_jobs": realtime_jobs,
        "cluster": cluster, "runs": len(runs), "reused": len(res.reused),
    }
    info["invocations"] = [*earlier, {"started": started, "git_commit": info["git_commit"],
                                      "to_run": len(todo), "reused": len(res.reused)}]
    _write_meta(out, study, info)
    stamp = source_stamp()
    bar = _progress(len(todo), progress)

    t_start = time.monotonic()

    def done(row: dict[str, Any]) -> None:
        res.rows[row["run_id"]] = row
        res.ran.append(row["run_id"])
        write_runs(out / "runs.csv", study, runs, res.rows)
        _report(bar, row, len(res.ran), len(todo), time.monotonic() - t_start)

    with _signals_interrupt() as cleanup_begins:
        try:
            batch = [r for r in todo if not r.realtime]
            _bounded(executor, batch, limit, str(out), study.timeout_s, done)
            batch = [r for r in todo if r.realtime]
            _bounded(executor, batch, max(1, realtime_jobs), str(out), study.timeout_s, done)
        except KeyboardInterrupt:
            cleanup_begins()
            res.interrupted = True
            print("manet-mesh study: interrupted; ending the runs under way", file=sys.stderr)
            end_all()
        finally:
            cleanup_begins()
            if client is None:
                executor.shutdown(wait=not res.interrupted, cancel_futures=True)
            else:  # Dask's executor has no cancel_futures: pending ones were cancelled above
                executor.shutdown(wait=not res.interrupted)
                client.close()
            if bar is not None:
                bar.close()
        finished = {k: v for k, v in res.rows.items() if v.get("status") != "interrupted"}
        res.rows = finished
        write_runs(out / "runs.csv", study, runs, finished)
        res.summary = write_summary(out / "summary.csv", study, runs, finished)
        if not res.interrupted:
            from manet_mesh.study.plots import plot_study

            plot_study(study, runs, finished, out)
        moved = sorted({k for k, _ in source_stamp().items() ^ stamp.items()})
        if moved:
            print(f"manet-mesh study: warning: the source changed during the study "
                  f"({', '.join(moved[:5])}): its runs may not all be of the same code",
                  file=sys.stderr)
        info.update(finished=datetime.now(UTC).isoformat(), interrupted=res.interrupted,
                    done=len(finished), source_changed_during_study=moved)
        _write_meta(out, study, info)
    return res


def _executor(cluster: str | None, jobs: int) -> tuple[Executor, int, Any]:
    """(executor, runs in flight, the Dask client to close or None)."""
    if cluster is None:
        n = jobs or os.cpu_count() or 1
        return ThreadPoolExecutor(max_workers=n), n, None
    try:
        from distributed import Client
    except ImportError:
        raise StudyRunError("--cluster needs Dask: pip install 'manet-mesh[cluster]'") from None
    try:
        client = Client(cluster, timeout=30)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise StudyRunError(f"--cluster {cluster}: no Dask scheduler there ({exc})") from None
    n = jobs or max(1, sum(client.nthreads().values()))  # type: ignore[no-untyped-call]
    return client.get_executor(pure=False), n, client  # type: ignore[no-untyped-call]


def _progress(total: int, enabled: bool) -> Any:
    if not enabled or total == 0 or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", file=sys.stderr, dynamic_ncols=True)


def _report(bar: Any, row: dict[str, Any], k: int, total: int, elapsed: float) -> None:
    status = row.get("status", "?")
    what = status + (", success" if row.get("success") else
                     ", no success" if status in ("ok", "failed") else "")
    if row.get("flagged"):
        what += ", FLAGGED (deadline misses)"
    line = f"[{k}/{total}] {row['run_id']}: {what} ({row.get('wall_s', 0.0):.1f} s wall)"
    if bar is not None:
        bar.update(1)
        bar.write(line, file=sys.stderr)
    else:
        eta = elapsed / k * (total - k)
        print(f"{line}; ETA {eta / 60:.1f} min", file=sys.stderr, flush=True)
