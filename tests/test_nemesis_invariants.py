"""Issue 11, item 7: a seeded nemesis campaign on real processes (kill, pause, partition and
an antenna's restart), plus a base restart, and
the election's invariants judged from the logs alone: epochs strictly increase across the
base's restart, every node follows one chain per epoch and never an epoch older than one it
followed (analysis/chains.py), and no process is left at the end.  Bounded: 120 s of sim time
at 4x (about a minute of wall time)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from manet_mesh.analysis.chains import chain_agreement
from manet_mesh.analysis.check import check_run
from manet_mesh.runlog.merge import merge_run
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.launcher import run_launch
from manet_mesh.swarm.plan import plan_launch
from tests.procs import alive

pytestmark = pytest.mark.slow

NEMESIS = "kinds=kill+pause+partition+restart,interval=15,target=one,seed=3"


def test_a_nemesis_campaign_keeps_the_election_invariants(tmp_path: Path) -> None:
    plan = plan_launch(load_scenario("two-walls"), {
        "clock": "realtime", "speed": 4.0, "tc": 0.05, "duration": 120.0, "progress": "none",
        "nemesis": NEMESIS, "kill": ("base@50",), "restart": ("base@53",)})
    kinds = {f.kind for f in plan.faults}
    assert {"kill", "pause", "partition"} <= kinds  # the campaign drew every kind
    revived = [r.node for r in plan.restarts if r.node != "base"]
    assert revived  # ... and a restart of an antenna
    status, la = run_launch(plan, tmp_path)
    assert status == 0
    merge_run(tmp_path, extra_events=la.events)
    # the merged log and every node log: one chain per epoch, epochs only rising
    report = check_run(tmp_path)
    assert report.get("chain epochs").passed, report.get("chain epochs").detail
    agree = chain_agreement(tmp_path / "nodes", json.loads(
        (tmp_path / "run.json").read_text())["run_id"])
    assert not agree.regressions and not agree.conflicts
    assert agree.logs >= 10  # 9 nodes and the restarted base

    def commits(log: str) -> list[int]:
        return [int(e["fields"]["epoch"]) for e in read_node_log(tmp_path / "nodes" / log).events
                if e["kind"] == "chain_committed" and e.get("fields", {}).get("epoch") is not None]

    for name in revived:  # the restarted antenna came back as a new incarnation
        assert (tmp_path / "nodes" / f"{name}.r1.mcap").exists()
        assert any(e["kind"] == "node_rejoined" and e["node"] == name
                   for e in read_node_log(tmp_path / "nodes" / f"{name}.r1.mcap").events)
    before, after = commits("base.mcap"), commits("base.r1.mcap")
    assert before and after and min(after) > max(before)
    injected = [e for e in report.get("events").extra["counts"] if e == "fault_injected"]
    assert injected
    assert not [c.proc.pid for c in la.children if alive(c.proc.pid)]
