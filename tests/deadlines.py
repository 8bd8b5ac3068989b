"""Test deadlines that hold on a loaded machine: a wall-clock budget scaled by the load.

A test that waits for processes to start, step or exit cannot know how busy the machine is
(CI runs on 2 cores, often beside other jobs).  A fixed 10 s deadline failed once on a
loaded machine and passed on the rerun; so every such budget is multiplied by the load per
core (1-minute load average / cores, at least 1), re-read while waiting.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable


def load_factor() -> float:
    """1 on an idle machine; the runnable processes per core on a loaded one [1]."""
    return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


def scaled(seconds: float) -> float:
    """A wall-clock budget [s] for work that takes `seconds` on an idle machine."""
    return seconds * load_factor()


def wait_for(cond: Callable[[], bool], timeout: float, what: str) -> None:
    """Until `cond()` holds; AssertionError once `timeout` seconds, scaled by the load as it
    is while waiting, have passed."""
    start = time.monotonic()
    while not cond():
        waited = time.monotonic() - start
        if waited > timeout * load_factor():
            raise AssertionError(f"timed out after {waited:.0f} s (budget {timeout} s x load "
                                 f"{load_factor():.1f}) waiting for {what}")
        time.sleep(0.05)  # polling period of a condition with a deadline, not a sync sleep
