"""The node runtime (process, clocks, election port, outbox) tested in one process.

Every case runs real NodeProcess objects over the in-memory bus (manet_mesh.swarm.inmemory):
no Zenoh, no subprocess, no wall-clock waits; real time runs on a fake wall clock, so every
case is deterministic.  What only real processes show (Zenoh, signals, process groups) stays
in tests/test_swarm*.py.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.chains import chain_agreement
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import Scenario, load_scenario
from manet_mesh.sim import simulate
from manet_mesh.swarm.inmemory import InMemorySwarm
from manet_mesh.wire import Pose, encode


@pytest.fixture(scope="module")
def two_walls() -> Scenario:
    return load_scenario("two-walls")


def _states(run_dir: Path, name: str) -> list[dict[str, Any]]:
    return read_node_log(run_dir / "nodes" / f"{name}.mcap", ["state"]).leaf("state")


def _events(run_dir: Path, name: str, kind: str) -> list[dict[str, Any]]:
    return [e for e in read_node_log(run_dir / "nodes" / f"{name}.mcap", []).events
            if e["kind"] == kind]


def _fields(e: dict[str, Any]) -> dict[str, Any]:
    return dict(e.get("fields") or {})


# -- lockstep -------------------------------------------------------------------------------
@pytest.mark.parametrize("chain", ["supervisor", "election"])
def test_lockstep_in_memory_equals_the_simulation(two_walls: Scenario, tmp_path: Path,
                                                  chain: str) -> None:
    """A step of every node, as `sim` takes it: same positions at every step, either owner."""
    with InMemorySwarm(two_walls, tmp_path, {"clock": "lockstep", "chain": chain,
                                             "duration": 4.5}) as sw:
        sw.run_lockstep()
    assert sw.errors == {}
    ref = simulate(replace(two_walls, duration=4.5))
    for i, name in enumerate(sw.names):
        states = _states(tmp_path, name)
        assert [s["step"] for s in states] == list(range(16)), name
        pos = np.array([s["pos"] for s in states])
        assert np.array_equal(pos, ref.pos[:16, i]), name
    agreement = chain_agreement(tmp_path / "nodes")
    assert agreement.ok and agreement.logs == 9, agreement


def test_outbox_numbers_both_channels_in_one_sequence(two_walls: Scenario,
                                                      tmp_path: Path) -> None:
    with InMemorySwarm(two_walls, tmp_path, {"clock": "lockstep", "duration": 1.5}) as sw:
        sw.run_lockstep()
    tx = read_node_log(tmp_path / "nodes" / "antenna-2.mcap", ["tx"]).leaf("tx")
    kinds = {str(r["type"]) for r in tx}
    assert "pose" in kinds and any(k.startswith("elect-") for k in kinds), kinds
    assert [r["seq"] for r in tx] == list(range(len(tx)))


def test_lockstep_kill_drops_the_node_and_the_election_goes_on(two_walls: Scenario,
                                                               tmp_path: Path) -> None:
    """A lost node: the victim stops at its step, the others see it go and elect without it."""
    with InMemorySwarm(two_walls, tmp_path, {"clock": "lockstep", "duration": 3.0,
                                             "kill": ("antenna-4@1.5",)}) as sw:
        sw.run_lockstep()
    assert sw.errors == {} and sw.killed == ["antenna-4"]
    assert [s["step"] for s in _states(tmp_path, "antenna-4")] == [0, 1, 2, 3, 4]
    (fault,) = _events(tmp_path, "antenna-4", "fault_injected")
    assert _fields(fault)["fault"] == "--kill antenna-4@1.5"
    lost = _events(tmp_path, "base", "peer_lost")
    assert [_fields(e)["peer"] for e in lost] == ["antenna-4"]
    for name in sw.names:
        if name != "antenna-4":
            assert _states(tmp_path, name)[-1]["step"] == 10, name
    chains = read_node_log(tmp_path / "nodes" / "base.mcap", ["chain"]).leaf("chain")
    after = [c for c in chains if c["t"] >= 1.5 - 1e-9]
    assert after and all("antenna-4" not in c["order"] for c in after), after
    aborted = _events(tmp_path, "base", "round_aborted")
    assert aborted and all("antenna-4" in _fields(e)["reason"] for e in aborted)
    assert not _events(tmp_path, "base", "peer_bye")  # a killed node says no goodbye


# -- real time on a fake wall clock ---------------------------------------------------------
def _realtime(sc: Scenario, out: Path, **options: Any) -> InMemorySwarm:
    return InMemorySwarm(sc, out, {"clock": "realtime", "speed": 1.0, "tc": 0.05,
                                   "duration": 3.5, **options})


def test_realtime_in_memory_is_deterministic_and_follows_one_chain(two_walls: Scenario,
                                                                   tmp_path: Path) -> None:
    """A commit applied: every node follows the base's committed chain, in its order."""
    runs = []
    for i in range(2):
        out = tmp_path / str(i)
        with _realtime(two_walls, out) as sw:
            sw.run_realtime()
        runs.append([np.array([s["pos"] for s in _states(out, n)]) for n in sw.names])
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))
    out = tmp_path / "0"
    assert chain_agreement(out / "nodes").ok
    base = read_node_log(out / "nodes" / "base.mcap", ["chain"]).leaf("chain")
    assert base, "the base committed no chain"
    last = base[-1]
    for name in sw.names[1:]:
        mine = read_node_log(out / "nodes" / f"{name}.mcap", ["chain"]).leaf("chain")
        assert mine and mine[-1]["order"] == last["order"], name  # same order, not reversed
        assert mine[-1]["epoch"] == last["epoch"]


def test_malformed_and_spoofed_messages_are_counted_logged_and_dropped(
        two_walls: Scenario, tmp_path: Path) -> None:
    forged = encode(Pose("antenna-3", 10_000, 1.0, 3, (0.0, 0.0), (0.0, 0.0), False, None,
                         "forged-inc"))
    with _realtime(two_walls, tmp_path) as sw:
        injected = False
        for t in sw.realtime_events():
            if not injected and t >= 1.5:
                sw.bus.inject("msg", "antenna-2", b"\xc1 not msgpack")
                sw.bus.inject("msg", "antenna-2", forged)  # antenna-3's pose, antenna-2's key
                sw.bus.inject("elect", "antenna-5", b"\x93\x01\x02")
                injected = True
    assert injected
    for name in sw.names:
        bad = _events(tmp_path, name, "malformed_message")
        reasons = [str(_fields(e)["reason"]) for e in bad]
        assert len(bad) == 3, (name, reasons)
        assert any("'antenna-3'" in r and "'antenna-2'" in r for r in reasons), reasons
        assert {_fields(e)["src"] for e in bad} >= {"antenna-2", "antenna-5"}
        (summary,) = _events(tmp_path, name, "malformed_summary")
        assert _fields(summary)["count"] == 3
        assert _states(tmp_path, name)[-1]["t"] > 3.0, name  # and it went on to the end


def test_a_late_wake_up_holds_still_through_the_missed_steps(two_walls: Scenario,
                                                             tmp_path: Path) -> None:
    """Woken 3.5 periods late (paused, starved): steps logged held still, not replayed."""
    with _realtime(two_walls, tmp_path) as sw:
        delayed = False
        for t in sw.realtime_events():
            if not delayed and t >= 1.5:
                assert sw.wall is not None
                sw.wall.now += 3.5 * two_walls.T  # every node oversleeps
                delayed = True
    for name in sw.names:
        (skip,) = _events(tmp_path, name, "steps_skipped")
        f = _fields(skip)
        n = int(f["count"])  # 3.5 periods late, less the node's phase within its step
        assert n in (2, 3), (name, f)
        states = {s["step"]: s for s in _states(tmp_path, name)}
        first = int(f["first_step"])
        assert set(range(first, first + n)) <= set(states), name
        for k in range(first, first + n):
            assert states[k]["vel"] == [0.0, 0.0] or tuple(states[k]["vel"]) == (0.0, 0.0)
        steps = sorted(states)
        assert steps == list(range(steps[0], steps[-1] + 1)), name  # no gap, no replay


def test_lost_node_in_real_time_is_seen_and_left_out(two_walls: Scenario,
                                                     tmp_path: Path) -> None:
    with _realtime(two_walls, tmp_path, duration=4.5) as sw:
        t_crash = math.nan
        for t in sw.realtime_events():
            if math.isnan(t_crash) and t >= 2.0:
                sw.crash("antenna-6")
                t_crash = t
    lost = _events(tmp_path, "base", "peer_lost")
    assert [_fields(e)["peer"] for e in lost] == ["antenna-6"]
    assert abs(float(lost[0]["t"]) - t_crash) < 0.05
    chains = read_node_log(tmp_path / "nodes" / "base.mcap", ["chain"]).leaf("chain")
    without = [c for c in chains if c["t"] >= t_crash and "antenna-6" not in c["order"]]
    assert without and without[0]["t"] - t_crash < 2.0, without[:1]
