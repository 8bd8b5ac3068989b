"""/proc sampling (manet_mesh/swarm/resources.py): parsing on sample text, a child process of
this test, and the CSV the launcher and `sim --clock virtual` write."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from manet_mesh.swarm.resources import (
    COLUMNS,
    ResourceSampler,
    parse_stat,
    parse_status,
    process_usage,
    read_resources,
    read_usage,
)

# /proc/<pid>/stat of a process whose name has spaces and parentheses: utime 250 and
# stime 50 ticks (fields 14 and 15)
STAT = ("4242 (a (weird) name) S 1 4242 4242 0 -1 4194560 1200 0 0 0 250 50 0 0 20 0 3 0 "
        "98765 123456789 2500 18446744073709551615 1 1 0 0 0 0 0 16781312 134234626 0 0 0 "
        "17 1 0 0 0 0 0\n")
STATUS = """Name:\tpython
State:\tS (sleeping)
Pid:\t4242
VmPeak:\t  300000 kB
VmHWM:\t   81920 kB
VmRSS:\t   51200 kB
Threads:\t3
"""
ZOMBIE_STATUS = "Name:\tpython\nState:\tZ (zombie)\nPid:\t4242\nThreads:\t1\n"


def test_parse_stat_counts_fields_after_the_command_name() -> None:
    assert parse_stat(STAT, clk_tck=100) == pytest.approx(3.0)
    assert parse_stat(STAT, clk_tck=1000) == pytest.approx(0.3)


@pytest.mark.parametrize("bad", ["", "4242 no parenthesis S 1", "4242 (x) S 1 2 3"])
def test_parse_stat_refuses_what_is_not_a_stat_line(bad: str) -> None:
    with pytest.raises(ValueError, match="/proc stat"):
        parse_stat(bad)


def test_parse_status_reads_rss_and_its_peak_in_mib() -> None:
    assert parse_status(STATUS) == (50.0, 80.0)
    assert parse_status(ZOMBIE_STATUS) == (None, None)
    with pytest.raises(ValueError, match="VmRSS"):
        parse_status("VmRSS:\t12 pages\n")


def test_this_process_reads_as_itself() -> None:
    u = read_usage(os.getpid())
    assert u is not None and u.cpu_s > 0
    assert u.rss_mb is not None and u.rss_peak_mb is not None and u.rss_peak_mb >= u.rss_mb


@pytest.mark.slow  # starts a child process
def test_a_child_that_burnt_cpu_reads_so_then_its_zombie_has_no_rss() -> None:
    code = ("import sys, time\n"
            "t = time.process_time()\n"
            "while time.process_time() - t < 0.3: pass\n"
            "print('ready', flush=True)\n"
            "sys.stdin.read()\n")
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdin is not None
        assert child.stdout.readline() == "ready\n"  # it has burnt its CPU
        u = read_usage(child.pid)
        assert u is not None
        assert u.cpu_s >= 0.3 - 2 / os.sysconf("SC_CLK_TCK")
        assert u.rss_mb is not None and u.rss_mb > 1.0
        child.stdin.close()
        # exited, not reaped: a zombie keeps its PID (ours) and its CPU time, not its memory
        os.waitid(os.P_PID, child.pid, os.WEXITED | os.WNOWAIT)
        z = read_usage(child.pid)
        assert z is not None and z.rss_mb is None and z.cpu_s >= u.cpu_s
    finally:
        child.kill()
        child.wait()


def test_the_sampler_writes_rows_with_cpu_percent_since_the_last(tmp_path: Path) -> None:
    path = tmp_path / "resources.csv"
    pid = os.getpid()
    sampler = ResourceSampler(path, period=1.0, sim_time=lambda wall: wall - 1000.0)
    assert sampler.maybe_sample(lambda: [("me", pid)], wall=1000.0) == 1
    assert sampler.maybe_sample(lambda: [("me", pid)], wall=1000.5) == 0  # too soon
    assert sampler.maybe_sample(lambda: [("me", pid), ("gone", 2**22 + 1)], wall=1001.0) == 1
    sampler.close()
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)
    rows = read_resources(path)
    assert [r["sim_t"] for r in rows] == [0.0, 1.0]
    assert math.isnan(rows[0]["cpu_percent"]) and rows[1]["cpu_percent"] >= 0.0
    assert rows[1]["cpu_s"] >= rows[0]["cpu_s"] and rows[0]["pid"] == pid
    assert read_resources(tmp_path / "absent.csv") == []


def test_process_usage_samples_this_process_at_both_ends(tmp_path: Path) -> None:
    path = tmp_path / "resources.csv"
    with process_usage(path, "sim"):
        sum(i * i for i in range(200_000))
    rows = read_resources(path)
    assert [r["node"] for r in rows] == ["sim", "sim"]
    assert rows[1]["cpu_s"] >= rows[0]["cpu_s"] and math.isnan(rows[0]["sim_t"])
    assert rows[1]["rss_peak_mb"] >= rows[1]["rss_mb"] > 0
