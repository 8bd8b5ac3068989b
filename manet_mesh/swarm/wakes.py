"""Where a node loop's CPU goes, by what woke it: a development aid for the node's cost.

At 50 processes on 2 cores a node's main thread is busy about 0.5 % of the time, so a
sampling profiler sees a few dozen samples a run, and cProfile's own cost is larger than the
calls it times.  Every process wakes with cold caches (issue 13: a Zenoh put costs its main
thread 5x its warm cost), so what counts is how often the loop wakes and what each wake
costs.  This ledger reads the main thread's CPU clock (`time.thread_time_ns`: on a CPU, not
waiting) at every wake and sleep of the loop, and around the step's parts.

With MANET_MESH_WAKES=DIR in its environment, a node process installs it (process._main)
and writes DIR/<name>.json at its end:
- `wakes`: cause -> [count, CPU ns].  A cause is the kind of the inbound item that ended the
  wait ("elect", "msg", "alive", ...), "step" for a timed-out wait followed by a control step,
  "timeout" for any other (an election timer, the pump's cap);
- `parts`: the step's parts (and the poses taken without a wake) -> [count, CPU ns], part
  of the wake they happen in.
Nothing of the node's code knows of it: it wraps, on the one node process, its inbox's get
and the methods named in PARTS.  Off (the default), nothing is wrapped.
"""

from __future__ import annotations

import functools
import json
import os
import queue
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

WAKES_ENV = "MANET_MESH_WAKES"  # DIR: write DIR/<node>.json
# what the real-time step does, in its order (clocks.RealtimeStepper.step), and the poses
# the loop takes when it wakes for anything (process.take_quiet_poses)
PARTS = ("take_quiet_poses", "election_tick", "supervise_live", "control", "publish_pose")


class WakeLedger:
    """Thread CPU [ns] per wake cause and per part; see the module docstring."""

    def __init__(self, clock: Callable[[], int] = time.thread_time_ns) -> None:
        self.clock = clock
        self.wakes: dict[str, list[int]] = {}
        self.parts: dict[str, list[int]] = {}
        self._woke_at: int | None = None  # CPU clock at the wake in progress [ns]
        self._cause = ""
        self._stepped = False  # the wake in progress ran a control step

    def sleep(self) -> None:
        """The loop is about to wait: the wake in progress ends."""
        if self._woke_at is not None:
            cause = "step" if self._cause == "timeout" and self._stepped else self._cause
            _add(self.wakes, cause, self.clock() - self._woke_at)
        self._woke_at = None

    def woke(self, cause: str) -> None:
        self._woke_at, self._cause, self._stepped = self.clock(), cause, False

    def part(self, name: str, ns: int) -> None:
        _add(self.parts, name, ns)
        self._stepped = self._stepped or name == "control"

    def to_json(self) -> dict[str, Any]:
        return {"wakes": self.wakes, "parts": self.parts}

    def install(self, proc: Any) -> WakeLedger:
        """Wrap `proc`'s inbox get (the loop's only wait) and its PARTS methods."""
        inbox = proc.tr.inbox
        get = inbox.get

        def timed_get(block: bool = True, timeout: float | None = None) -> Any:
            if not block:  # get_nowait: no wait, no wake
                return get(block, timeout)
            self.sleep()
            try:
                item = get(block, timeout)
            except queue.Empty:
                self.woke("timeout")
                raise
            self.woke(str(item.kind))
            return item

        inbox.get = timed_get
        for name in PARTS:
            setattr(proc, name, self._timed(name, getattr(proc, name)))
        flush = proc.log.maybe_flush
        proc.log.maybe_flush = self._timed("maybe_flush", flush)
        return self

    def _timed(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            c0 = self.clock()
            try:
                return fn(*args, **kwargs)
            finally:
                self.part(name, self.clock() - c0)
        return timed

    def write(self, path: Path) -> None:
        self.sleep()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1))


def _add(table: dict[str, list[int]], key: str, ns: int) -> None:
    row = table.setdefault(key, [0, 0])
    row[0] += 1
    row[1] += ns


def from_env(name: str) -> tuple[WakeLedger, Path] | None:
    """The ledger and where to write it, when MANET_MESH_WAKES names a directory."""
    where = os.environ.get(WAKES_ENV)
    return (WakeLedger(), Path(where) / f"{name}.json") if where else None
