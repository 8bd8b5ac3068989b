"""Process checks shared by the tests that start OS processes."""

from __future__ import annotations

import os


def alive(pid: int) -> bool:
    """The process runs (a zombie, dead but not reaped yet, is gone for our purposes)."""
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except (ProcessLookupError, FileNotFoundError):
        return False
