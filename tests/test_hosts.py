"""One run across hosts: what is refused before anything starts, and how the parts are merged.

plan_launch refuses a bad --nodes / --connect / --run-id / --secure naming the flag; the
merge of several hosts' output directories refuses parts of different runs and a node with
logs on two hosts, and joins the launchers' events and resource samples.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.scenario import Scenario, load_scenario
from manet_mesh.swarm.collect import EVENTS_FILE, collect, write_events
from manet_mesh.swarm.hosts import local_names
from manet_mesh.swarm.options import OptionError
from manet_mesh.swarm.plan import plan_launch

PART = {"clock": "realtime", "nodes": "base,antenna-1", "connect": "tcp/10.0.0.1:7447",
        "run_id": "field-1"}


@pytest.fixture(scope="module")
def two_walls() -> Scenario:
    return load_scenario("two-walls")


def test_a_part_runs_its_nodes_and_joins_the_router(two_walls: Scenario) -> None:
    plan = plan_launch(two_walls, PART)
    assert plan.options.topology == "router"  # --connect implies it
    assert local_names(two_walls, plan.options) == ("base", "antenna-1")
    assert local_names(two_walls, plan_launch(two_walls, {}).options) == tuple(
        n.name for n in two_walls.nodes)


@pytest.mark.parametrize(("change", "words"), [
    ({"nodes": "base,antenna-99"}, "'antenna-99' is not a node of two-walls"),
    ({"nodes": ","}, "no name is not a node"),
    ({"nodes": "base,base"}, "listed twice"),
    ({"clock": "lockstep"}, "needs --clock realtime"),
    ({"run_id": None}, "same --run-id and --connect"),
    ({"connect": None}, "same --run-id and --connect"),
    ({"run_id": "a/b"}, "--run-id: run id 'a/b'"),
    ({"connect": "10.0.0.1:7447"}, "--connect: endpoint '10.0.0.1:7447'"),
    ({"connect": "tls/10.0.0.1:7447"}, "a tls/ endpoint needs --secure"),
    ({"topology": "mesh"}, "--connect needs --topology router"),
])
def test_a_bad_part_is_refused_naming_the_flag(two_walls: Scenario, change: dict[str, Any],
                                               words: str) -> None:
    layer = {k: v for k, v in {**PART, **change}.items() if v is not None}
    with pytest.raises(OptionError, match=words.replace("(", r"\(").replace(")", r"\)")):
        plan_launch(two_walls, layer)


def test_secure_needs_every_certificate_of_this_host(two_walls: Scenario,
                                                     tmp_path: Path) -> None:
    from manet_mesh.security.certs import make_certs

    with pytest.raises(OptionError, match="no such directory"):
        plan_launch(two_walls, {"secure": str(tmp_path / "none")})
    make_certs(tmp_path, ["base", "antenna-1", "launcher"])
    part = {**PART, "connect": "tls/10.0.0.1:7447", "secure": str(tmp_path)}
    plan = plan_launch(two_walls, part)  # this host's two nodes and its launcher suffice
    assert plan.options.secure == str(tmp_path.resolve())
    with pytest.raises(OptionError, match=r"--connect tcp/10.0.0.1:7447: with --secure"):
        plan_launch(two_walls, {**part, "connect": "tcp/10.0.0.1:7447"})
    with pytest.raises(OptionError, match=r"missing .*antenna-2\.pem"):
        plan_launch(two_walls, {**part, "nodes": "base,antenna-2"})
    with pytest.raises(OptionError, match=r"missing .*router\.pem"):  # it starts a router
        plan_launch(two_walls, {"clock": "realtime", "secure": str(tmp_path)})


def _part(d: Path, run_id: str, nodes: list[str], events: list[dict[str, Any]]) -> Path:
    (d / "nodes").mkdir(parents=True)
    (d / "run.json").write_text(json.dumps({"run_id": run_id, "scenario": "two-walls",
                                            "nodes": nodes, "t0_wall": 1.0}))
    for n in nodes:
        (d / "nodes" / f"{n}.mcap").write_bytes(n.encode())
    write_events(d, events)
    (d / "resources.csv").write_text(f"wall,node\n{len(nodes)}.0,{nodes[0]}\n")
    return d


def test_the_parts_are_collected_into_one_directory(tmp_path: Path) -> None:
    lost = {"t": None, "node": "antenna-2", "kind": "node_lost", "detail": "x",
            "fields": {"exit_status": -9}}
    a = _part(tmp_path / "a", "r1", ["base", "antenna-1"], [])
    b = _part(tmp_path / "b", "r1", ["antenna-2", "agent"], [lost])
    out = tmp_path / "out"
    assert collect(out, [b, a]) == [lost]
    assert sorted(p.name for p in (out / "nodes").glob("*.mcap")) == [
        "agent.mcap", "antenna-1.mcap", "antenna-2.mcap", "base.mcap"]
    meta = json.loads((out / "run.json").read_text())
    assert meta["nodes"] == ["agent", "antenna-1", "antenna-2", "base"]
    assert meta["hosts"] == [str(b), str(a)]
    assert (out / "resources.csv").read_text().splitlines() == [
        "wall,node", "2.0,antenna-2", "2.0,base"]  # by wall time, then the order given
    assert not (out / EVENTS_FILE).exists()
    # the output may be one of the parts
    assert collect(a, [a, b]) == [lost] and (a / "nodes" / "agent.mcap").exists()


def test_parts_that_do_not_belong_together_are_refused(tmp_path: Path) -> None:
    a = _part(tmp_path / "a", "r1", ["base"], [])
    b = _part(tmp_path / "b", "r2", ["agent"], [])
    with pytest.raises(ValueError, match="parts of different runs"):
        collect(tmp_path / "out", [a, b])
    c = _part(tmp_path / "c", "r1", ["base"], [])
    with pytest.raises(ValueError, match=r"node base has logs in .*a and in .*c"):
        collect(tmp_path / "out2", [a, c])
    with pytest.raises(ValueError, match=r"no run\.json"):
        collect(tmp_path / "out3", [a, tmp_path])


def test_a_router_that_does_not_answer_stops_the_launch_before_any_node(
        two_walls: Scenario, tmp_path: Path) -> None:
    from manet_mesh.swarm.launcher import free_port, run_launch

    part = {**PART, "connect": f"tcp/127.0.0.1:{free_port()}", "duration": 3.0}
    with pytest.raises(RuntimeError, match=r"the router tcp/127\.0\.0\.1:\d+ \(--connect\) "
                                           r"does not answer"):
        run_launch(plan_launch(two_walls, part), tmp_path / "run", startup_timeout=0.5)
    assert not (tmp_path / "run" / "pids.json").exists()  # nothing was started
