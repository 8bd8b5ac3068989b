"""Faults injected into a live swarm of real processes: a killed node, Ctrl-C, a killed launcher.

Each test starts `manet-mesh launch` as a child in its own session, waits on conditions with
deadlines (files appearing, logs growing), injects the fault by PID, and always ends both
process groups it started (the launcher's and the nodes') in `finally`, by PID.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.runlog.reader import read_run
from manet_mesh.swarm.launcher import HELPERS
from tests.deadlines import scaled, wait_for

pytestmark = pytest.mark.slow  # starts the swarm: node processes over Zenoh


def assert_run_ended(out: Path, code: int | None, text: str,
                     may_fail: tuple[str, ...] | None = ()) -> None:
    """The launch ran to its end: exit 0, or 1 where only guarantees in `may_fail` failed (a
    run cut short by --duration does not reach its goal; None: any, for a test that studies
    something else in a run whose guarantees a fault may break)."""
    assert code in (0, 1), text[-3000:]
    report = json.loads((out / "check.json").read_text())
    failed = [c["name"] for c in report["checks"]
              if not c["passed"] and not c.get("informational")]
    assert (code == 1) == bool(failed), (code, failed)
    if may_fail is not None:
        assert set(failed) <= set(may_fail), (failed, text[-3000:])


GOAL = ("goals reached in order",)


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def pids_of(out: Path, helpers: bool = False) -> dict[str, int]:
    """The node processes of pids.json (with the router and the zygote if `helpers`)."""
    try:
        return {k: int(v) for k, v in json.loads((out / "pids.json").read_text()).items()
                if helpers or k not in HELPERS}
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


@contextlib.contextmanager
def launched(out: Path, *args: str) -> Iterator[subprocess.Popen[bytes]]:
    cmd = [sys.executable, "-m", "manet_mesh.cli", "launch", "two-walls", "--out", str(out),
           "--no-plots", *args]
    # SIGINT as in a terminal's foreground job: a suite started in the background (CI, `&`)
    # inherits SIGINT ignored, and Python then never raises KeyboardInterrupt for it
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        yield proc
    finally:
        groups = {proc.pid} | ({min(pids_of(out).values())} if pids_of(out) else set())
        for pgid in groups:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=scaled(10))


def stepping(out: Path, name: str = "agent", size: int = 30_000) -> Callable[[], bool]:
    """True once `name`'s node log holds about a second of flushed steps."""
    path = out / "nodes" / f"{name}.mcap"
    return lambda: path.exists() and path.stat().st_size > size


def test_sigkill_of_an_antenna_is_survived(tmp_path: Path) -> None:
    with launched(tmp_path, "--clock", "lockstep") as proc:
        wait_for(lambda: len(pids_of(tmp_path)) == 9, 60, "all node PIDs")
        wait_for(stepping(tmp_path), 120, "the swarm to step")
        victim = pids_of(tmp_path)["antenna-4"]
        os.kill(victim, signal.SIGKILL)
        out, _ = proc.communicate(timeout=scaled(300))
        text = out.decode(errors="replace")
        # without antenna-4 the robot may stall short of its goal (seen: 3.7 m short, the
        # chain one antenna shorter): the run must end with every other guarantee held
        assert_run_ended(tmp_path, proc.returncode, text, GOAL)
    run = read_run(tmp_path)
    lost = [e for e in run.events if e["kind"] == "node_lost"]
    assert lost and lost[0]["node"] == "antenna-4" and "-9" in lost[0]["detail"], lost
    k4 = run.index("antenna-4")
    import numpy as np

    assert np.isnan(run.pos[-1, k4]).all()  # it stopped logging when it died
    assert not np.isnan(np.delete(run.pos[-1], k4, axis=0)).any()  # the others went on
    last_chain = run.chains[-1]
    assert "antenna-4" not in last_chain["order"]
    assert not [n for n, p in pids_of(tmp_path, helpers=True).items() if alive(p)]


def test_ctrl_c_stops_every_node(tmp_path: Path) -> None:
    with launched(tmp_path, "--clock", "realtime", "--speed", "4") as proc:
        wait_for(lambda: len(pids_of(tmp_path)) == 9, 60, "all node PIDs")
        wait_for(stepping(tmp_path, size=5_000), 120, "the swarm to step")
        os.kill(proc.pid, signal.SIGINT)
        proc.communicate(timeout=scaled(60))
        assert proc.returncode == 130
        pids = pids_of(tmp_path, helpers=True)
        wait_for(lambda: not any(alive(p) for p in pids.values()), 10, "nodes to exit")
    assert (tmp_path / "run.mcap").exists()  # what ran until Ctrl-C is merged and kept


def test_nodes_exit_when_the_launcher_is_killed(tmp_path: Path) -> None:
    with launched(tmp_path, "--clock", "realtime", "--speed", "4") as proc:
        wait_for(lambda: len(pids_of(tmp_path)) == 9, 60, "all node PIDs")
        pids = pids_of(tmp_path, helpers=True)
        wait_for(lambda: all(alive(p) for p in pids.values()), 30, "nodes running")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=scaled(10))
        wait_for(lambda: not any(alive(p) for p in pids.values()), 10,
                 "orphaned nodes to notice their parent is gone")


@pytest.mark.parametrize("sig", [signal.SIGTERM])
def test_sigterm_to_the_launcher_stops_the_run(tmp_path: Path, sig: signal.Signals) -> None:
    with launched(tmp_path, "--clock", "lockstep") as proc:
        wait_for(lambda: len(pids_of(tmp_path)) == 9, 60, "all node PIDs")
        wait_for(stepping(tmp_path, size=5_000), 120, "the swarm to step")
        os.kill(proc.pid, sig)
        proc.communicate(timeout=scaled(60))
        assert proc.returncode != 0
        pids = pids_of(tmp_path, helpers=True)
        wait_for(lambda: not any(alive(p) for p in pids.values()), 10, "nodes to exit")


def test_scheduled_kill_and_pause_in_real_time(tmp_path: Path) -> None:
    """`--kill` and `--pause` by the launcher: signals at the given sim times, events saying
    so, the paused antenna seen lost by the base and back in a round, no catch-up replay."""
    with launched(tmp_path, "--clock", "realtime", "--speed", "4", "--tc", "0.05",
                  "--duration", "45", "--kill", "antenna-4@12",
                  "--pause", "antenna-2@16+12") as proc:
        out, _ = proc.communicate(timeout=scaled(300))
        assert_run_ended(tmp_path, proc.returncode, out.decode(errors="replace"), GOAL)
    assert not [n for n, p in pids_of(tmp_path, helpers=True).items() if alive(p)]
    run = read_run(tmp_path)
    faults = [(e["node"], e["kind"], float(e["t"])) for e in run.events
              if e["kind"] in ("fault_injected", "fault_ended")]
    assert [f[:2] for f in faults] == [("antenna-4", "fault_injected"),
                                       ("antenna-2", "fault_injected"),
                                       ("antenna-2", "fault_ended")], faults
    for (_, _, t), at in zip(faults, (12.0, 16.0, 28.0), strict=True):
        assert at <= t <= at + 1.0, faults  # the launcher polls every 20 ms wall
    lost_ev = [e for e in run.events if e["kind"] == "node_lost"]
    assert [e["node"] for e in lost_ev] == ["antenna-4"]
    assert float(lost_ev[0]["t"]) == faults[0][2]  # dated by the kill, not by its last log
    base = read_node_log(tmp_path / "nodes" / "base.mcap", [])
    lost = [float(e["t"]) for e in base.events
            if e["kind"] == "peer_lost" and e["detail"].startswith("antenna-2 ")]
    assert lost and 16.0 < lost[0] < 28.5, lost  # the lease ran out during the pause
    chains = read_node_log(tmp_path / "nodes" / "base.mcap", ["chain"]).leaf("chain")
    out_of = [float(c["t"]) for c in chains
              if lost[0] <= float(c["t"]) and "antenna-2" not in c["order"]]
    back = [float(c["t"]) for c in chains if float(c["t"]) > 28.0 and "antenna-2" in c["order"]]
    assert out_of, "the base never left the paused antenna out"
    assert back and back[0] > out_of[0], back  # its token came back: chained again
    a2 = read_node_log(tmp_path / "nodes" / "antenna-2.mcap", ["state"])
    skipped = [e for e in a2.events if e["kind"] == "steps_skipped"]
    assert len(skipped) == 1 and 16.0 <= float(skipped[0]["t"]) <= 17.5, skipped
    held = {tuple(r["pos"]) for r in a2.leaf("state") if 16.5 < float(r["t"]) < 27.5}
    assert len(held) == 1, held  # paused: it stood still, and was not replayed after
    steps = [int(r["step"]) for r in a2.leaf("state")]
    assert steps == list(range(steps[0], steps[-1] + 1))  # every step logged, once
    assert float(a2.leaf("state")[-1]["t"]) > 40.0  # and it ran to the end


def test_scheduled_kill_in_lockstep_lands_on_its_step(tmp_path: Path) -> None:
    """Lockstep: the node kills itself before the first step at or after T, in every run."""
    with launched(tmp_path, "--clock", "lockstep", "--duration", "20",
                  "--kill", "antenna-3@10") as proc:
        out, _ = proc.communicate(timeout=scaled(300))
        assert_run_ended(tmp_path, proc.returncode, out.decode(errors="replace"), GOAL)
    run = read_run(tmp_path)
    got = [(e["node"], e["kind"], float(e["t"])) for e in run.events
           if e["kind"] in ("fault_injected", "node_lost")]
    assert [g[:2] for g in got] == [("antenna-3", "fault_injected"),
                                    ("antenna-3", "node_lost")], got
    step = math.ceil(10.0 / 0.3 - 1e-9)  # two-walls: T = 0.3 s
    assert got[0][2] == pytest.approx(step * 0.3) and got[1][2] == got[0][2], got
    a3 = read_node_log(tmp_path / "nodes" / "antenna-3.mcap", ["state"])
    assert int(a3.leaf("state")[-1]["step"]) == step - 1  # every step before it, none after
    assert float(run.t[-1]) >= 19.5  # the others ran on to the end
