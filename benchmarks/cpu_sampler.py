"""CPU time of this process's descendants, sampled from /proc: what a run costs the host.

Why: a swarm's pose latency tail moves with how busy the host is (docs/results.md: bare
Zenoh's own p99 rose by a third beside a light load), so a latency ratio means more with the
CPU each side kept busy beside it.  Every process a benchmark starts is a descendant of it
(the launcher's nodes, forked by its zygote, the router, bare Zenoh's processes), so the
descendants' utime + stime is the run's CPU; a steady window, when none starts or ends,
gives its rate in cores (core s per wall s).  The main threads' share is sampled beside
(/proc/<pid>/schedstat, the thread-group leader's time on a CPU): in a node process that is
the Python node loop, the rest is Zenoh's runtime threads.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence
from types import TracebackType

TICKS_PER_S = os.sysconf("SC_CLK_TCK")  # [1/s] the unit of /proc/<pid>/stat's times


def parse_stat(text: str) -> tuple[int, float]:
    """(ppid, utime + stime [s]) from a /proc/<pid>/stat line; the command name, in
    parentheses, may hold spaces and parentheses, so the fields are read after its last ')'."""
    fields = text.rsplit(")", 1)[1].split()
    # after the name: state(0) ppid(1) ... utime(11) stime(12)
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / TICKS_PER_S


def descendants_cpu(root: int) -> float:
    """utime + stime [s] of every live descendant of `root` (not `root` itself)."""
    return descendants_cpu_split(root)[0]


def descendants_cpu_split(root: int) -> tuple[float, float]:
    """(all threads, main threads only) CPU time [s] of every live descendant of `root`."""
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid, seconds = parse_stat(fh.read())
        except (OSError, IndexError, ValueError):  # ended meanwhile, or not a process
            continue
        parent[int(entry)], cpu[int(entry)] = ppid, seconds
    total = main = 0.0
    for pid, seconds in cpu.items():
        p, hops = parent.get(pid), 0
        while p is not None and p != root and p > 1 and hops < 64:
            p, hops = parent.get(p), hops + 1
        if p != root:
            continue
        total += seconds
        try:
            with open(f"/proc/{pid}/schedstat") as fh:
                main += int(fh.read().split()[0]) / 1e9  # [ns] on a CPU
        except (OSError, IndexError, ValueError):
            pass
    return total, main


def cores(samples: Sequence[tuple[float, ...]], lo: float, hi: float, column: int = 1) -> float:
    """Mean CPU rate [cores] over the samples (wall [s], cumulative CPU [s], ...) in [lo, hi],
    of the CPU in `column`: NaN with fewer than two, or when the CPU went down (a process
    ended inside)."""
    inside = [s for s in samples if lo <= s[0] <= hi]
    if (len(inside) < 2 or inside[-1][0] <= inside[0][0]
            or inside[-1][column] < inside[0][column]):
        return float("nan")
    return (inside[-1][column] - inside[0][column]) / (inside[-1][0] - inside[0][0])


class CpuSampler:
    """Samples descendants_cpu_split(this process) every `period` [s] in a thread, from
    `with` to its end; `cores(lo, hi)` is the rate over a wall window [s since epoch],
    `main_cores(lo, hi)` the main threads' part of it."""

    def __init__(self, period: float = 0.5) -> None:
        self.period = period  # [s]
        # (wall [s], cumulative CPU [s], of which main threads [s])
        self.samples: list[tuple[float, float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._root = os.getpid()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.time(), *descendants_cpu_split(self._root)))
            self._stop.wait(self.period)  # the sampling period, not synchronisation

    def __enter__(self) -> CpuSampler:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)

    def cores(self, lo: float, hi: float) -> float:
        return cores(list(self.samples), lo, hi)

    def main_cores(self, lo: float, hi: float) -> float:
        return cores(list(self.samples), lo, hi, column=2)
