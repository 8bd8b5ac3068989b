"""The benchmarks' CPU accounting: /proc stat parsing, the windowed rate, and descendants."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.cpu_sampler import (
    TICKS_PER_S,
    CpuSampler,
    cores,
    descendants_cpu,
    descendants_cpu_split,
    parse_stat,
)


def test_stat_fields_are_read_after_the_last_parenthesis_of_the_name() -> None:
    # a command name may hold spaces and parentheses; utime 250 + stime 50 ticks
    rest = " ".join(["S", "42"] + ["0"] * 9 + ["250", "50"] + ["0"] * 30)
    ppid, seconds = parse_stat(f"1234 (a (b) c) {rest}")
    assert ppid == 42
    assert seconds == pytest.approx(300 / TICKS_PER_S)


def test_the_rate_is_over_the_window_only() -> None:
    samples = [(0.0, 0.0), (1.0, 0.5), (2.0, 1.5), (3.0, 2.5), (4.0, 2.6)]
    assert cores(samples, 1.0, 3.0) == pytest.approx(1.0)  # 2.0 CPU s over 2 wall s
    assert cores(samples, 0.0, 4.0) == pytest.approx(0.65)


def test_no_rate_without_two_samples_or_when_a_process_ended_inside() -> None:
    assert math.isnan(cores([(0.0, 1.0)], 0.0, 5.0))
    assert math.isnan(cores([(0.0, 1.0), (1.0, 2.0)], 3.0, 5.0))
    assert math.isnan(cores([(0.0, 1.0), (1.0, 0.4)], 0.0, 5.0))  # the sum went down


BURN = ("import sys, time\n"
        "t = time.process_time()\n"
        "while time.process_time() - t < 0.3:\n"
        "    pass\n"
        "sys.stdin.read()\n")  # then idle until the test ends it


def test_a_grandchilds_cpu_counts_and_the_root_itself_does_not() -> None:
    before = descendants_cpu(os.getpid())
    # the grandchild: a shell that runs the burner (as the launcher's zygote forks nodes)
    child = subprocess.Popen(["sh", "-c", f'"{sys.executable}" -c "$0"; :', BURN],
                             stdin=subprocess.PIPE, process_group=0)
    try:
        with CpuSampler(period=0.05) as sampler:
            deadline = time.monotonic() + 30.0
            while descendants_cpu(os.getpid()) - before < 0.25:
                assert time.monotonic() < deadline, "the burner's CPU never showed"
                time.sleep(0.05)  # polling a condition, bounded by the deadline
        assert sampler.samples and sampler.samples[-1][1] >= sampler.samples[0][1]
        # the shell's descendants hold the burner; the burner's own (none) do not: a root
        # is not counted itself
        assert descendants_cpu(child.pid) >= 0.25
        burner = int(Path(f"/proc/{child.pid}/task/{child.pid}/children").read_text().split()[0])
        assert descendants_cpu(burner) == 0.0
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()


def test_the_main_threads_column_has_its_own_rate() -> None:
    samples = [(0.0, 0.0, 0.0), (2.0, 1.0, 0.25)]
    assert cores(samples, 0.0, 2.0) == pytest.approx(0.5)
    assert cores(samples, 0.0, 2.0, column=2) == pytest.approx(0.125)


def test_a_busy_child_main_thread_is_its_main_cpu() -> None:
    # the burner spins in its main thread: its main-thread time is most of its CPU
    child = subprocess.Popen([sys.executable, "-c", BURN], stdin=subprocess.PIPE,
                             process_group=0)
    try:
        deadline = time.monotonic() + 30.0
        while descendants_cpu_split(os.getpid())[1] < 0.25:
            assert time.monotonic() < deadline, "the burner's main thread never showed"
            time.sleep(0.05)  # polling a condition, bounded by the deadline
        total, main = descendants_cpu_split(os.getpid())
        assert main <= total + 0.05  # [s] the two clocks' granularity (ticks against ns)
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
