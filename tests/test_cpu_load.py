"""The benchmarks' synthetic CPU load: its duty cycle, that it loads, and that it ends."""

from __future__ import annotations

import os
import time

import pytest

from benchmarks.cpu_load import cpu_load, duty
from benchmarks.cpu_sampler import descendants_cpu


def test_the_period_spreads_the_cores_over_the_loaders() -> None:
    assert duty(0.2, 10, 0.001) == pytest.approx(0.05)  # 10 x 1 ms every 50 ms
    assert duty(1.0, 2, 0.005) == pytest.approx(0.01)


@pytest.mark.parametrize(("cores", "processes", "busy"), [(0.2, 0, 0.001), (0.2, 2, 0.0),
                                                          (float("nan"), 2, 0.001)])
def test_a_bad_load_is_refused_naming_what(cores: float, processes: int, busy: float) -> None:
    with pytest.raises(ValueError, match="cpu_load"):
        duty(cores, processes, busy)


def test_no_load_starts_nothing() -> None:
    with cpu_load(0.0, limit=5.0) as pids:
        assert pids == []


def test_the_load_burns_cpu_and_every_loader_is_gone_after_the_block() -> None:
    before = descendants_cpu(os.getpid())
    with cpu_load(0.5, limit=60.0, processes=2) as pids:
        assert len(pids) == 2
        deadline = time.monotonic() + 30.0
        while descendants_cpu(os.getpid()) - before < 0.1:
            assert time.monotonic() < deadline, "the loaders never burned 0.1 CPU s"
            time.sleep(0.05)  # polling a condition, bounded by the deadline
    for pid in pids:  # killed by their group and reaped
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
