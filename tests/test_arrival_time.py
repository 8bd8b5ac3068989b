"""The real-time receipt stamp (NodeProcess.arrival_t) is never before sim t = 0, and never
before the pose reached the callback, whatever the host does between the node's clock reads.

A negative stamp is refused by the node log (a local bug raises), so it killed the node: in
CI, three nodes of a 4x run through the router died at the start with "t must be a finite
sim time >= 0 [s], got -0.0059".  The clocks here are fake and the receipt goes through
`schedule`, the path that wrote the record.
"""

from __future__ import annotations

import types
from pathlib import Path

import pytest

from manet_mesh.runlog.nodelog import NodeLogWriter, read_node_log
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm import process as process_module
from manet_mesh.swarm.memory import MemoryBus
from manet_mesh.swarm.options import resolve
from manet_mesh.swarm.process import NodeConfig, NodeProcess
from manet_mesh.wire import Pose

T0 = 1_000.0  # [wall s] the agreed sim t = 0
SPEED = 4.0  # [sim s per wall s]


class SteppingClock:
    """A wall clock that moves `step` seconds after every read: a host that pauses the
    reading thread between any two reads."""

    def __init__(self, now: float, step: float) -> None:
        self.now, self.step = now, step  # [wall s]

    def time(self) -> float:
        t = self.now
        self.now += self.step
        return t

    def monotonic(self) -> float:
        return self.time()


def receipt_t(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, clock: SteppingClock,
              arrived: float) -> float:
    """The t of the rx record antenna-1 writes for a pose of antenna-2 that reached its
    callback at `arrived` [wall s], read back from its log."""
    sc = load_scenario("two-walls")
    bus = MemoryBus()
    tr = bus.transport("antenna-1")
    path = tmp_path / "antenna-1.mcap"
    with NodeLogWriter(path, name="antenna-1", run_id="t", incarnation=tr.incarnation,
                       clock="realtime") as log:
        cfg = NodeConfig(name="antenna-1", scenario=sc, run_id="t", run_dir=tmp_path,
                         listen="", connect=[],
                         options=resolve({"clock": "realtime", "speed": SPEED}), t0_wall=T0)
        proc = NodeProcess(cfg, tr, log, wall=clock)
        # the process's unskewed clock (time.time()) is the same fake clock
        monkeypatch.setattr(process_module, "time", types.SimpleNamespace(time=clock.time))
        x, y = proc.node.pos
        pose = Pose("antenna-2", 1, 0.0, 0, (x + 1.0, y), (0.0, 0.0), False, None, "inc-2")
        proc.schedule(pose, x, y, arrived)
    (rx,) = read_node_log(path, ["rx"]).leaf("rx")
    return float(rx["t"])


def test_a_pause_between_the_clock_reads_never_stamps_a_receipt_early(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Handled 0.5 ms after it arrived, with 2 ms of pause after each read: the stamp is at
    or after the true arrival (before the fix: -0.006 s, and the node died)."""
    arrived = T0 + 0.0005  # [wall s] just after the start, as a first pose
    t = receipt_t(tmp_path, monkeypatch, SteppingClock(T0 + 0.001, step=0.002), arrived)
    assert t >= (arrived - T0) * SPEED


def test_a_pose_from_a_clock_that_runs_ahead_is_stamped_at_the_start(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A sender whose clock runs 10 ms ahead (--skew) stepped before this node's t0: its
    pose, in the callback before the start, is received at the start."""
    t = receipt_t(tmp_path, monkeypatch, SteppingClock(T0 + 0.001, step=0.0), T0 - 0.010)
    assert t == 0.0


def test_a_receipt_mid_run_is_its_arrival(tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Away from the start, on a clock that does not pause, the stamp is exactly the sim
    time of the arrival: the clamp and the read order change nothing there."""
    arrived = T0 + 2.0  # [wall s]
    t = receipt_t(tmp_path, monkeypatch, SteppingClock(T0 + 2.05, step=0.0), arrived)
    assert t == pytest.approx((arrived - T0) * SPEED, abs=1e-9)
