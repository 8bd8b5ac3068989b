"""CPU time and memory of the processes of a run, from /proc, into OUT/resources.csv.

The launcher samples each node process it started about once a wall second (and itself, as
`launcher`); `sim --clock virtual` samples its own process at the start and the end of the
run (`process_usage`).  Only processes this program started are read, and only while they are
its unreaped children (Popen.returncode is None): a zombie keeps its PID until it is reaped,
so a PID read here can never be another program's.  A node forked by the zygote is the
zygote's child: it reaps it and reports the end at once (zygote.py), so the window in which
its PID could be read after the reaping is the report's few milliseconds.

Linux /proc (proc(5)):
- /proc/<pid>/stat, fields 14 and 15 (utime, stime) in clock ticks (os.sysconf
  SC_CLK_TCK); the second field (comm) may hold spaces and parentheses, so the fields are
  counted after the last ')';
- /proc/<pid>/status, VmRSS (resident set now) and VmHWM (its peak, "high water mark") in kB.
  A zombie has neither.

Columns of resources.csv, one row per process per sample: `wall` [s since epoch], `sim_t`
[sim s, empty when the launcher cannot know it: lockstep and virtual time; the timing
report maps it from the node's own tx records], `node`, `pid`, `cpu_s` (utime + stime since
the process started [s]), `cpu_percent` (over the time since that process's previous row,
100 = one core; empty on its first row), `rss_mb`, `rss_peak_mb` [MiB; empty for a zombie].

The samples stay in this CSV rather than in run.mcap: run log v1 keeps the topics of `sim`,
the node logs (which `manet-mesh diff` compares) stay a function of the inputs alone on the
deterministic clocks, and a CSV loads with `csv` or pandas as it is.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, TextIO

RESOURCES_CSV: Final = "resources.csv"
COLUMNS: Final = ("wall", "sim_t", "node", "pid", "cpu_s", "cpu_percent", "rss_mb",
                  "rss_peak_mb")
PERIOD: Final = 1.0  # between two samples of the launcher [wall s]
CLK_TCK: Final = os.sysconf("SC_CLK_TCK")  # clock ticks per second [1/s]
_MIB: Final = 1024.0  # kB per MiB


def parse_stat(text: str, clk_tck: int = CLK_TCK) -> float:
    """utime + stime [s] from the text of /proc/<pid>/stat."""
    close = text.rfind(")")
    if close < 0:
        raise ValueError(f"/proc stat: no ')' after the command name in {text[:80]!r}")
    fields = text[close + 1:].split()  # fields[0] is field 3 (state)
    if len(fields) < 13:
        raise ValueError(f"/proc stat: {len(fields) + 2} fields, need at least 15")
    return (int(fields[11]) + int(fields[12])) / clk_tck


def parse_status(text: str) -> tuple[float | None, float | None]:
    """(VmRSS, VmHWM) [MiB] from the text of /proc/<pid>/status; None where absent."""
    found: dict[str, float] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            parts = value.split()
            if len(parts) != 2 or parts[1] != "kB":
                raise ValueError(f"/proc status: {line!r} is not '<number> kB'")
            found[key] = int(parts[0]) / _MIB
    return found.get("VmRSS"), found.get("VmHWM")


@dataclass(frozen=True)
class Usage:
    cpu_s: float  # utime + stime [s]
    rss_mb: float | None  # [MiB]
    rss_peak_mb: float | None  # [MiB]


def read_usage(pid: int) -> Usage | None:
    """The usage of process `pid` now; None when it is gone (or /proc cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            cpu = parse_stat(fh.read())
        with open(f"/proc/{pid}/status") as fh:
            rss, hwm = parse_status(fh.read())
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return Usage(cpu, rss, hwm)


def _cell(x: float | None, digits: int) -> str:
    return "" if x is None else f"{x:.{digits}f}"


class ResourceSampler:
    """Appends rows to a resources.csv; `sim_time(wall)` gives the sim time of a wall time
    [s since epoch] when it is known (real time), else None."""

    def __init__(self, path: Path | str, *, period: float = PERIOD,
                 sim_time: Callable[[float], float | None] | None = None) -> None:
        self.path = Path(path)
        self.period = period
        self.sim_time = sim_time or (lambda wall: None)
        self._fh: TextIO | None = self.path.open("w", newline="")
        self._csv = csv.writer(self._fh)
        self._csv.writerow(COLUMNS)
        self._fh.flush()
        self._last: dict[int, tuple[float, float]] = {}  # pid -> (wall, cpu_s) of its last row
        self._sampled_at: float | None = None  # [wall s since epoch]
        self.rows = 0

    def sample(self, procs: Iterable[tuple[str, int]], wall: float | None = None) -> int:
        """One row per (name, pid) that can be read now; how many rows."""
        if self._fh is None:
            return 0
        now = time.time() if wall is None else wall
        sim_t = self.sim_time(now)
        n = 0
        for name, pid in procs:
            u = read_usage(pid)
            if u is None:
                continue
            prev = self._last.get(pid)
            pct = None
            if prev is not None and now > prev[0]:
                pct = 100.0 * (u.cpu_s - prev[1]) / (now - prev[0])
            self._last[pid] = (now, u.cpu_s)
            self._csv.writerow([f"{now:.3f}", _cell(sim_t, 3), name, pid, f"{u.cpu_s:.2f}",
                                _cell(pct, 1), _cell(u.rss_mb, 1), _cell(u.rss_peak_mb, 1)])
            n += 1
        self._fh.flush()
        self._sampled_at = now
        self.rows += n
        return n

    def maybe_sample(self, procs: Callable[[], Iterable[tuple[str, int]]],
                     wall: float | None = None) -> int:
        """`sample(procs())` when `period` has passed since the last sample, else 0."""
        now = time.time() if wall is None else wall
        if self._sampled_at is not None and now - self._sampled_at < self.period:
            return 0
        return self.sample(procs(), now)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


@contextmanager
def process_usage(path: Path | str, name: str) -> Iterator[ResourceSampler]:
    """This process's usage at the start and at the end of the block (one-process runs:
    its peak RSS is VmHWM, so a peak between the two samples is not missed)."""
    sampler = ResourceSampler(path)
    pid = os.getpid()
    try:
        sampler.sample([(name, pid)])
        yield sampler
        sampler.sample([(name, pid)])
    finally:
        sampler.close()


def read_resources(path: Path | str) -> list[dict[str, Any]]:
    """The rows of a resources.csv with numbers as floats (NaN for an empty cell) and `pid`
    an int; [] when the file does not exist."""
    p = Path(path)
    if not p.exists():
        return []
    rows = []
    with p.open(newline="") as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, Any] = {"node": raw["node"], "pid": int(raw["pid"])}
            for key in ("wall", "sim_t", "cpu_s", "cpu_percent", "rss_mb", "rss_peak_mb"):
                cell = raw.get(key) or ""
                row[key] = float(cell) if cell else math.nan
            rows.append(row)
    return rows
