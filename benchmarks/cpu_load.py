"""A synthetic CPU load of a given size, for a baseline that runs beside what a swarm costs.

Why: bare Zenoh idle between its puts and a swarm that keeps the cores busy do not meet the
same host.  Beside a load of the swarm's extra CPU, bare Zenoh shows what the middleware
alone gives on a host that busy, so a latency ratio can be told apart into the swarm's own
message path and the load it puts on the machine (docs/results.md).  The load is spread like
the swarm's: several processes, each busy for a short burst and then asleep, not one spinning
process.  Every loader is in one process group, ended on every path, and ends by itself after
`limit` [s] in case its parent dies first.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator

LOADER = r"""
import sys, time
busy, period, limit = (float(x) for x in sys.argv[1:4])
end = time.monotonic() + limit
while time.monotonic() < end:
    t = time.perf_counter()
    while time.perf_counter() - t < busy:
        pass  # the load itself
    time.sleep(max(0.0, period - busy))  # the load's duty cycle, not synchronisation
"""


def duty(cores: float, processes: int, busy: float) -> float:
    """The period [s] at which `processes` loaders, each busy `busy` [s] a period, keep
    `cores` cores busy in all."""
    if not cores > 0 or processes < 1 or not busy > 0:
        raise ValueError(f"cpu_load: cores {cores!r} > 0, processes {processes!r} >= 1 and "
                         f"busy {busy!r} > 0 [s] needed")
    return processes * busy / cores


@contextlib.contextmanager
def cpu_load(cores: float, *, limit: float, processes: int = 10,
             busy: float = 0.001) -> Iterator[list[int]]:
    """Keep about `cores` cores busy (none if cores <= 0) for at most `limit` [s] or until the
    block ends; yields the loaders' pids.  `busy` [s]: each loader's burst."""
    if not cores > 0:
        yield []
        return
    period = duty(cores, processes, busy)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for _ in range(processes):
            procs.append(subprocess.Popen(
                [sys.executable, "-c", LOADER, str(busy), str(period), str(limit)],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                process_group=procs[0].pid if procs else 0))
        yield [p.pid for p in procs]
    finally:
        if procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(procs[0].pid, signal.SIGKILL)
        for p in procs:
            p.wait()
