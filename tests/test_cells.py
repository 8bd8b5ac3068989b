"""Neighbour-only traffic (swarm/cells.py, the keys of swarm/bus.py): nothing the link model
would deliver is left unsent, and a real-time run is the same with it as without it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from manet_mesh.analysis.chains import chain_agreement
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.bus import Inbound, Keys, matches
from manet_mesh.swarm.cells import CellGrid, Scope, grid_for
from manet_mesh.swarm.inmemory import InMemorySwarm
from manet_mesh.swarm.memory import MemoryBus
from manet_mesh.swarm.options import resolve
from manet_mesh.swarm.plan import traffic_grid

coord = st.floats(-500.0, 500.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(reach=st.floats(1.0, 60.0), margin=st.floats(0.5, 10.0),
       start=st.tuples(coord, coord),
       steps=st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), min_size=1,
                      max_size=30),
       offsets=st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 2 * math.pi)),
                        min_size=1, max_size=10))
def test_every_sender_in_range_is_listened_to_even_before_the_node_resubscribes(
        reach: float, margin: float, start: tuple[float, float],
        steps: list[tuple[float, float]], offsets: list[tuple[float, float]]) -> None:
    """After each move (less than `margin` per axis) every sender within `reach` of the new
    position is in the cells listened to, and already in those held *before* the move (the
    new declarations may take a moment to reach the publishers)."""
    grid = CellGrid(reach + margin)
    scope = Scope(grid)
    p = start
    scope.move(p)
    for dx, dy in steps:
        before = scope.listening
        p = (p[0] + dx * margin * 0.999, p[1] + dy * margin * 0.999)  # (rounding: strict)
        scope.move(p)
        for frac, angle in offsets:
            s = (p[0] + frac * reach * math.cos(angle), p[1] + frac * reach * math.sin(angle))
            assert grid.cell_of(s) in scope.listening
            assert grid.cell_of(s) in before
        assert CellGrid.block(grid.cell_of(p)) <= scope.listening
        assert len(scope.listening) <= 15  # two 3 x 3 blocks at most


def test_scope_moves_add_before_drop_and_keep_the_previous_block() -> None:
    scope = Scope(CellGrid(10.0))
    add, drop = scope.move((5.0, 5.0))
    assert add == CellGrid.block((0, 0)) and not drop
    assert scope.move((6.0, 5.0)) == (frozenset(), frozenset())  # same cell: nothing
    add, drop = scope.move((15.0, 5.0))  # into (1, 0): (0, 0)'s block is kept
    assert add == {(2, -1), (2, 0), (2, 1)} and not drop
    add, drop = scope.move((25.0, 5.0))  # into (2, 0): the block of (0, 0) goes
    assert drop == {(-1, -1), (-1, 0), (-1, 1)} and add == {(3, -1), (3, 0), (3, 1)}


def test_grid_refuses_bad_sides_and_positions() -> None:
    with pytest.raises(ValueError, match="side"):
        CellGrid(0.0)
    with pytest.raises(ValueError, match="finite"):
        CellGrid(5.0).cell_of((math.nan, 0.0))
    assert grid_for([10.0, math.inf], [1.0]) is None
    assert grid_for([10.0, 15.0], [1.5, 0.2]) == CellGrid(15.0 + 3.0)  # 2 s of 1.5 m/s


def test_traffic_grid_only_in_real_time_with_neighbours() -> None:
    sc = load_scenario("two-walls")
    assert traffic_grid(sc, resolve({"clock": "realtime"})) is not None
    assert traffic_grid(sc, resolve({"clock": "realtime", "traffic": "everyone"})) is None
    assert traffic_grid(sc, resolve({"clock": "lockstep"})) is None
    assert traffic_grid(sc, resolve({"clock": "virtual"})) is None


@pytest.mark.parametrize(("key", "sender", "path", "channel"), [
    ("manet/r/msg/antenna-1", "antenna-1", "msg", "msg"),
    ("manet/r/elect/base", "base", "elect", "elect"),
    ("manet/r/cell/3/-2/pose/antenna-4", "antenna-4", "cell/pose", "msg"),
    ("manet/r/cell/0/0/elect/base", "base", "cell/elect", "elect"),
    ("manet/r/to/antenna-2/elect/base", "base", "to", "elect"),
    ("manet/r/all/pose/agent", "agent", "all/pose", "msg"),
])
def test_keys_name_sender_path_and_channel(key: str, sender: str, path: str,
                                           channel: str) -> None:
    keys = Keys("r")
    assert keys.sender_of(key) == sender
    assert keys.path_of(key) == path
    assert keys.channel_of(key) == channel


@pytest.mark.parametrize("key", ["manet/r/cell/1/pose/a", "manet/r/to/b/pose/a",
                                 "manet/other/msg/a", "manet/r/cell/1/2/3/pose/a",
                                 "manet/r/all/x/a"])
def test_keys_of_no_sender(key: str) -> None:
    assert Keys("r").sender_of(key) is None


chunk = st.sampled_from(["msg", "elect", "cell", "to", "all", "pose", "0", "-1", "7",
                         "base", "agent", "antenna-3"])


@settings(max_examples=400, deadline=None)
@given(expr=st.lists(st.one_of(chunk, st.just("*")), min_size=1, max_size=6),
       key=st.lists(chunk, min_size=1, max_size=6))
def test_matches_is_what_zenoh_decides(expr: list[str], key: list[str]) -> None:
    """The in-memory bus's matcher against Zenoh's own key-expression intersection."""
    e, k = "/".join(expr), "/".join(key)
    assert matches(e, k) == zenoh.KeyExpr(e).intersects(zenoh.KeyExpr(k))


def test_memory_bus_delivers_by_cell_addressee_and_role() -> None:
    bus = MemoryBus("r")
    grid = CellGrid(10.0)
    near = bus.transport("antenna-1", grid=grid)
    far = bus.transport("antenna-2", grid=grid)
    base = bus.transport("base", grid=grid, every_pose=True)
    agent = bus.transport("agent", grid=grid)
    for tr, pos in ((near, (5.0, 5.0)), (far, (45.0, 5.0)), (base, (0.0, 0.0)),
                    (agent, (14.0, 5.0))):
        tr.move(pos)
        while not tr.inbox.empty():
            tr.inbox.get_nowait()  # the liveliness tokens

    def heard(tr: Any) -> list[str]:
        out = []
        while not tr.inbox.empty():
            item: Inbound = tr.inbox.get_nowait()
            out.append(item.key.rsplit("/", 3)[-3] if "/to/" in item.key else
                       item.key.split("/", 2)[2])
        return out

    far.publish_pose(b"p")  # cell (4, 0): beyond antenna-1's block, not the base's poses
    assert heard(near) == [] and heard(agent) == []
    assert heard(base) == ["cell/4/0/pose/antenna-2"]
    agent.publish_pose(b"p")  # on its way: where it can be heard, like anyone's
    assert heard(near) == heard(base) == ["cell/1/0/pose/agent"] and heard(far) == []
    agent.publish_pose(b"p", everyone=True)  # carrying done_at: it ends the run everywhere
    assert heard(near) == heard(far) == heard(base) == ["all/pose/agent"]
    near.publish_election(b"e", "agent")  # unicast: the addressee only
    assert heard(agent) == ["agent"] and heard(base) == [] and heard(far) == []
    near.publish_election(b"e")  # broadcast from (0, 0): its block
    assert heard(agent) == ["cell/0/0/elect/antenna-1"]
    assert heard(base) == ["cell/0/0/elect/antenna-1"] and heard(far) == []
    near.publish(b"c")  # chains and byes: everyone
    assert heard(far) == heard(base) == heard(agent) == ["msg/antenna-1"]


def _records(out: Path, name: str, kind: str) -> list[dict[str, Any]]:
    return read_node_log(out / "nodes" / f"{name}.mcap", [kind]).leaf(kind)


def _run(sc: Any, out: Path, **options: Any) -> InMemorySwarm:
    with InMemorySwarm(sc, out, {"clock": "realtime", "speed": 1.0, "tc": 0.05, "loss": 0.1,
                                 "duration": 12.0, **options}) as sw:
        sw.run_realtime()
    return sw


def test_real_time_is_the_same_with_neighbour_only_traffic(tmp_path: Path) -> None:
    """Two-walls in real time on the fake wall clock (T_c, loss, the supervisor's chain),
    with and without cells: every state and chain record identical, every delivered pose
    logged in both, and fewer poses sent to nodes that could not hear them.

    (With the election the two runs drift apart by the harness, not by the cells: the
    in-memory harness lets every node handle its inbox at every event of any node, and the
    election messages no longer sent to non-addressees were such events; the next test.)"""
    sc = load_scenario("two-walls")
    a, b = tmp_path / "neighbours", tmp_path / "everyone"
    sw = _run(sc, a, chain="supervisor", traffic="neighbours")
    _run(sc, b, chain="supervisor", traffic="everyone")
    fewer = 0
    for name in sw.names:
        assert _records(a, name, "state") == _records(b, name, "state"), name
        assert _records(a, name, "chain") == _records(b, name, "chain"), name
        rx_a = [r | {"wall": 0} for r in _records(a, name, "rx") if r["delivered"]]
        rx_b = [r | {"wall": 0} for r in _records(b, name, "rx") if r["delivered"]]
        assert rx_a == rx_b, name  # (the wall clock's stamp is the machine's)
        fewer += len(_records(b, name, "rx")) - len(_records(a, name, "rx"))
    assert fewer > 0, "the cells kept every out-of-range pose: the test proves nothing"


def test_the_election_over_neighbour_only_traffic(tmp_path: Path) -> None:
    """Real time with the election over cells: chains committed and followed by every node,
    no message dropped by a sequence filter or as garbage; receipts from beyond range are
    counted at the end, not logged one by one."""
    sc = load_scenario("two-walls")
    sw = _run(sc, tmp_path, traffic="neighbours")
    assert chain_agreement(tmp_path / "nodes").ok
    assert len(_records(tmp_path, "base", "chain")) >= 2
    counted = 0
    for name in sw.names:
        events = read_node_log(tmp_path / "nodes" / f"{name}.mcap", []).events
        assert "malformed_message" not in {e["kind"] for e in events}, name
        counted += sum(int(e["fields"]["count"]) for e in events
                       if e["kind"] == "out_of_range_summary")
        assert all(r["reason"] != "out of range" for r in _records(tmp_path, name, "rx"))
    assert counted > 0


FAR_ANTENNA = """name = "far-antenna"
seed = 5
duration = 30.0
T = 0.3
linger = 1.5
[defaults]
r_max = 24.0
d_max = 16.0
d_min = 6.0
v_max = 1.5
[base]
position = [0.0, 0.0]
[antennas]
count = 2
init = "explicit"
positions = [[10.0, 0.0], [300.0, 0.0]]
[agent]
kind = "robot"
start = [20.0, 0.0]
route = [{ goal = [22.0, 0.0] }]
"""


def test_a_node_that_never_hears_the_agent_still_ends_with_it(tmp_path: Path) -> None:
    """The agent's poses go only to its cells until one carries its done_at, which goes to
    every node: antenna-2, 300 m away in a cell no block of the agent's reaches, still
    stops `linger` after the goal, with everyone else, not at the scenario's duration."""
    path = tmp_path / "far.toml"
    path.write_text(FAR_ANTENNA)
    sc = load_scenario(path)
    grid = traffic_grid(sc, resolve({"clock": "realtime", "traffic": "neighbours"}))
    assert grid is not None
    assert grid.cell_of((300.0, 0.0)) not in CellGrid.block(grid.cell_of((22.0, 0.0)))
    out = tmp_path / "run"
    sw = _run(sc, out, chain="supervisor", traffic="neighbours", tc=0.0, loss=0.0,
              duration=30.0)
    done = [e for e in read_node_log(out / "nodes" / "agent.mcap", []).events
            if e["kind"] == "goal_reached"]
    assert done, "the agent never reached its goal: the test proves nothing"
    end = float(done[0]["t"]) + sc.linger
    for name in sw.names:
        last = _records(out, name, "state")[-1]["t"]
        assert end - sc.T - 1e-9 <= last < end, (name, last, end)  # its last step before it
