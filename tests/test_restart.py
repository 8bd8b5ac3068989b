"""`--restart NAME@T`: parsing and refusal before anything starts, the schedule, a fresh
sequence range per start, and (slow) a real-time run in which a killed antenna comes back
and is elected into the chain again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from manet_mesh.runlog.merge import merge_run
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.faults import Fault
from manet_mesh.swarm.options import OptionError
from manet_mesh.swarm.outbox import START_SEQ_BITS, first_seq
from manet_mesh.swarm.plan import plan_launch
from manet_mesh.swarm.restart import (
    Restart,
    RestartSchedule,
    parse_restart,
    validate_restarts,
)
from manet_mesh.wire import ChainMsg, SeqFilter
from tests.procs import alive

NAMES = ["base", "antenna-1", "antenna-2", "agent"]


def test_parse() -> None:
    assert parse_restart("antenna-2@45") == Restart("antenna-2", 45.0)
    assert parse_restart("base@33.5").spec() == "--restart base@33.5"
    for bad, says in [("antenna-2", "NAME@T"), ("@4", "NAME@T"), ("a@x", "not a number"),
                      ("a@-1", ">= 0"), ("a@4+2", "NAME@T"), ("a@inf", "finite")]:
        with pytest.raises(ValueError, match=says) as info:
            parse_restart(bad)
        assert "--restart" in str(info.value)


@pytest.mark.parametrize(("restarts", "faults", "clock", "says"), [
    ([Restart("antenna-9", 10)], [], "realtime", "not a node"),
    ([Restart("antenna-1", 10)], [], "lockstep", "needs --clock realtime"),
    ([Restart("antenna-1", 10)], [], "virtual", "needs --clock realtime"),
    ([Restart("antenna-1", 0)], [], "realtime", "inside the run"),
    ([Restart("antenna-1", 100)], [], "realtime", "inside the run"),
    ([Restart("antenna-1", 10), Restart("antenna-1", 10)], [], "realtime", "twice"),
    ([Restart("antenna-1", 12)], [Fault("pause", "antenna-1", 10, 5)], "realtime", "paused"),
    ([Restart("antenna-1", 10)], [Fault("kill", "antenna-1", 10)], "realtime", "same time"),
])
def test_impossible_restarts_are_refused(restarts: list[Restart], faults: list[Fault],
                                         clock: str, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        validate_restarts(restarts, faults, NAMES, clock=clock, duration=100.0)


def test_possible_restarts_are_accepted() -> None:
    validate_restarts([Restart("antenna-1", 45), Restart("base", 33)],
                      [Fault("kill", "antenna-1", 30), Fault("kill", "base", 30)], NAMES,
                      clock="realtime", duration=100.0)


def test_plan_refuses_before_anything_starts() -> None:
    sc = load_scenario("two-walls")
    plan = plan_launch(sc, {"clock": "realtime", "kill": ("antenna-4@30",),
                            "restart": ("antenna-4@45",)})
    assert plan.restarts == (Restart("antenna-4", 45.0),)
    with pytest.raises(OptionError, match="needs --clock realtime"):
        plan_launch(sc, {"restart": ("antenna-4@45",)})


def test_the_schedule_gives_each_restart_once_in_time_order() -> None:
    s = RestartSchedule([Restart("b", 20), Restart("a", 10), Restart("c", 20)])
    assert s.due(5) == [] and s.pending == 3
    assert s.due(10) == [Restart("a", 10)]
    assert s.due(30) == [Restart("b", 20), Restart("c", 20)]
    assert s.due(40) == [] and s.pending == 0 and s.left_over() == []


def test_each_start_numbers_above_every_earlier_start() -> None:
    assert first_seq(0) == 0 and first_seq(1) == 1 << START_SEQ_BITS
    assert first_seq(2 ** (63 - START_SEQ_BITS) - 1) < 2**63  # the wire's limit
    with pytest.raises(ValueError):
        first_seq(2 ** (63 - START_SEQ_BITS))
    # chain and election messages carry no incarnation (wire v1): without a fresh range,
    # a restarted sender's would be judged against its predecessor's seqs, and dropped
    f = SeqFilter()
    assert f.accept(ChainMsg("base", 10_000, 30.0, 101, 7, ("base", "agent"), None)) is None
    assert f.accept(ChainMsg("base", 5, 45.0, 151, 8, ("base", "agent"), None)) is not None
    fresh = ChainMsg("base", first_seq(1), 45.0, 151, 8, ("base", "agent"), None)
    assert f.accept(fresh) is None  # the restarted process is heard at once


@pytest.mark.slow
def test_a_killed_antenna_restarts_and_is_elected_into_the_chain_again(tmp_path: Path) -> None:
    from manet_mesh.runlog.reader import read_run
    from manet_mesh.swarm.launcher import run_launch

    plan = plan_launch(load_scenario("two-walls"), {
        "clock": "realtime", "speed": 4.0, "tc": 0.05, "duration": 80.0, "progress": "none",
        "kill": ("antenna-4@30",), "restart": ("antenna-4@45",)})
    status, la = run_launch(plan, tmp_path)
    assert status == 0
    assert (tmp_path / "nodes" / "antenna-4.r1.mcap").exists()
    merge_run(tmp_path, extra_events=la.events)
    run = read_run(tmp_path)
    kinds = [(e["kind"], e["node"]) for e in run.events]
    assert ("node_restarted", "antenna-4") in kinds and ("node_rejoined", "antenna-4") in kinds
    # the chains in force from 7 s after the kill to the restart: the one committed last
    # before (usually within a second of the kill; a round that times out in its probe takes
    # 5 s more) and any committed after it
    before = [c for c in run.chains if c["t"] <= 37.0][-1:] + [
        c for c in run.chains if 37.0 < c["t"] < 45.0]
    after = [c for c in run.chains if c["t"] > 45.0]
    assert before and before[0]["t"] > 30.0, [(c["t"], c["order"]) for c in before]
    assert all("antenna-4" not in c["order"] for c in before)
    assert any("antenna-4" in c["order"] for c in after), [(c["t"], c["order"]) for c in after]
    # the restarted process was heard: nobody dropped its poses as stale
    stale = [e for e in run.events if e["kind"] == "malformed_message"
             and "antenna-4" in e["detail"] and "stale" in e["detail"]]
    assert not stale
    pids = json.loads((tmp_path / "pids.json").read_text())
    assert pids["antenna-4"] == la.current("antenna-4").proc.pid
    assert not [c.proc.pid for c in la.children if alive(c.proc.pid)]


@pytest.mark.slow
def test_a_restarted_base_commits_above_every_epoch_before_it(tmp_path: Path) -> None:
    from manet_mesh.runlog.nodelog import read_node_log
    from manet_mesh.swarm.launcher import run_launch

    plan = plan_launch(load_scenario("two-walls"), {
        "clock": "realtime", "speed": 4.0, "tc": 0.05, "duration": 70.0, "progress": "none",
        "kill": ("base@30",), "restart": ("base@33",)})
    status, la = run_launch(plan, tmp_path)
    assert status == 0
    def epochs(log: str, kind: str) -> list[int]:
        events = read_node_log(tmp_path / "nodes" / log).events
        return [int(e["fields"]["epoch"]) for e in events if e["kind"] == kind
                and e.get("fields", {}).get("epoch") is not None]

    before = epochs("base.mcap", "round_started") + epochs("base.mcap", "chain_committed")
    rounds_after = epochs("base.r1.mcap", "round_started")
    assert before and rounds_after
    # the persisted epoch carried over: every epoch the new incarnation used is above every
    # one before; it commits its first decision even when the chain in force (learnt from
    # the nodes' gossip, under its predecessor's epoch) is the same
    assert min(rounds_after) > max(before)
    commits_after = epochs("base.r1.mcap", "chain_committed")
    assert commits_after and min(commits_after) > max(before)
    # and it follows a chain of its own again
    chains = read_node_log(tmp_path / "nodes" / "base.r1.mcap", ["chain"]).leaf("chain")
    assert chains and chains[-1]["order"], chains[-1:] if chains else "no chain followed"
    assert int((tmp_path / "nodes" / "base.epoch").read_text()) >= max(rounds_after)
    assert not [c.proc.pid for c in la.children if alive(c.proc.pid)]
