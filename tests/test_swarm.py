"""The swarm as real OS processes over Zenoh (loopback only): equivalence, faults, cleanup."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from manet_mesh.runlog.merge import merge_run
from manet_mesh.runlog.reader import read_run
from manet_mesh.scenario import load_scenario
from manet_mesh.sim import simulate
from manet_mesh.swarm.launcher import HELPERS, run_launch
from manet_mesh.swarm.plan import plan_launch
from tests.procs import alive

pytestmark = pytest.mark.slow  # starts the swarm: node processes over Zenoh


@pytest.fixture(scope="module")
def lockstep_two_walls(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("lockstep")
    status, la = run_launch(plan_launch(load_scenario("two-walls"), {
        "clock": "lockstep", "chain": "supervisor", "progress": "none"}), out)
    merge_run(out, extra_events=la.events)
    return out, status


def test_lockstep_swarm_reproduces_the_simulation(lockstep_two_walls: tuple[Path, int]) -> None:
    out, status = lockstep_two_walls
    assert status == 0
    run = read_run(out)
    ref = simulate(load_scenario("two-walls"))
    assert run.pos.shape == ref.pos.shape, (run.pos.shape, ref.pos.shape)
    assert np.abs(run.pos - ref.pos).max() <= 1e-9
    ref_chains = [(round(t, 6), v.epoch, [f"antenna-{i}" for i in v.order]) for t, v in ref.chains]
    got = [(round(c["t"], 6), c["epoch"], list(c["order"])) for c in run.chains]
    assert got == ref_chains


def _chain_per_step(chains: list[tuple[float, tuple[str, ...], str | None]], T: float,
                    steps: int) -> list[tuple[tuple[str, ...], str | None]]:
    """The (order, agent link) in force at each step, from a list of changes."""
    out, j = [], 0
    for k in range(steps):
        while j + 1 < len(chains) and chains[j + 1][0] <= k * T + 1e-9:
            j += 1
        out.append(chains[j][1:])
    return out


@pytest.mark.parametrize("name", ["two-walls", "open-field-unreachable"])
def test_lockstep_election_equals_the_supervisor_step_for_step(tmp_path: Path,
                                                               name: str) -> None:
    """With T_c = 0 and nothing lost the elected chain is Section 3.2's, each step.

    Compared: the order and the agent's link in force at every step, and every position.
    Not compared: epoch numbers (a round that ends unchanged still spends its epoch, and a
    kept chain that becomes complete again is a new commit with the same order).
    open-field-unreachable stretches the chain to its limit: it differed at two steps while
    the election walked changes at r_max and the supervisor at r_max - 2 v_max T.
    """
    status, la = run_launch(plan_launch(load_scenario(name), {
        "clock": "lockstep", "chain": "election", "progress": "none"}), tmp_path)
    assert status == 0
    merge_run(tmp_path, extra_events=la.events)
    run = read_run(tmp_path)
    sc = load_scenario(name)
    ref = simulate(sc)
    assert run.pos.shape == ref.pos.shape
    assert np.abs(run.pos - ref.pos).max() <= 1e-9
    got = _chain_per_step([(c["t"], tuple(c["order"]), c["agent_link"]) for c in run.chains],
                          sc.T, len(ref.t))
    want = _chain_per_step(
        [(t, tuple(f"antenna-{i}" for i in v.order),
          None if v.agent_link is None else f"antenna-{v.agent_link}") for t, v in ref.chains],
        sc.T, len(ref.t))
    assert [k for k in range(len(want)) if got[k] != want[k]] == []
    epochs = [c["epoch"] for c in run.chains]
    assert epochs == sorted(set(epochs))  # strictly increasing
    assert sum(e["kind"] == "chain_committed" for e in run.events) == len(run.chains)
    from manet_mesh.analysis.check import check_run

    agreed = check_run(tmp_path).get("chain epochs")
    assert agreed.passed and f"{len(sc.nodes)} node logs agree" in agreed.detail, agreed.detail


def test_every_process_is_gone_after_the_run(lockstep_two_walls: tuple[Path, int]) -> None:
    out, _ = lockstep_two_walls
    pids = json.loads((out / "pids.json").read_text())
    assert len([n for n in pids if n not in HELPERS]) == 9 and "zygote" in pids
    assert not [name for name, pid in pids.items() if alive(pid)]


def test_realtime_swarm_with_latency_reaches_the_goal(tmp_path: Path) -> None:
    """Real time at 4x, T_c = 50 ms; the log's guarantees all hold."""
    from manet_mesh.analysis.check import check_run

    status, la = run_launch(plan_launch(load_scenario("two-walls"), {
        "clock": "realtime", "speed": 4.0, "chain": "election", "tc": 0.05,
        "progress": "none"}), tmp_path)
    assert status == 0
    merge_run(tmp_path, extra_events=la.events)
    report = check_run(tmp_path)
    assert report.ok, report.format()
    assert report.get("goals reached in order").passed
    pids = json.loads((tmp_path / "pids.json").read_text())
    assert not [name for name, pid in pids.items() if alive(pid)]
    delays = []
    from manet_mesh.runlog.nodelog import read_node_log

    for rx in read_node_log(tmp_path / "nodes" / "agent.mcap", ["rx"]).leaf("rx"):
        if rx["delivered"]:
            delays.append(rx["delay"])
    assert delays and min(delays) == pytest.approx(0.05)  # the modelled T_c was applied
    # a normal end is not a fault: nodes leaving at the end are departures, not losses
    from manet_mesh.runlog.reader import read_run

    kinds = [e["kind"] for e in read_run(tmp_path).events]
    assert "peer_lost" not in kinds and "round_aborted" not in kinds, kinds.count("peer_lost")
    assert "peer_bye" in kinds
