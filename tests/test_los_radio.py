"""The radio a `--los` run is judged by is the one its messages went through (network/link.py).

`check`, the summary and the recovery figures rebuild G from the logged positions; with walls
attenuating the radio they must drop the same edges the LinkModel dropped, or a run whose
chain links crossed walls would be reported as bridged when its nodes heard nothing.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from manet_mesh.analysis.series import bridge_series, chain_holds_series
from manet_mesh.control.policy import Tuning, link_bound
from manet_mesh.election.knowledge import View, attenuation, link_holds, pick_next
from manet_mesh.election.messages import ElectionParams, Heard
from manet_mesh.network.link import LinkModel, LinkParams
from manet_mesh.network.radio import radio_graph
from manet_mesh.runlog import RunData, RunLogWriter, read_run

WALLS = ((0.0, -10.0, 0.0, 30.0), (-20.0, 30.0, 20.0, 30.0), (5.0, 0.0, 15.0, 5.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-30, 30), st.floats(-20, 40)), min_size=2, max_size=8),
       st.sampled_from([0.0, 0.3, 0.5, 0.9]), st.floats(10.0, 30.0))
def test_radio_graph_with_walls_drops_exactly_the_links_the_link_model_drops(
        pts: list[tuple[float, float]], factor: float, r: float) -> None:
    names = [f"n{i}" for i in range(len(pts))]
    r_max = {n: r + 2.0 * i for i, n in enumerate(names)}  # unequal radii: G asymmetric
    link = LinkModel(LinkParams(los=True, los_factor=factor), 0, r_max, WALLS)
    g = radio_graph(np.array(pts), np.array([r_max[n] for n in names]), np.array(WALLS),
                    factor)
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if i != j:
                got = link.deliver(a, b, 0, pts[i], pts[j], t_send=0.0) is not None
                assert g[i, j] == got, (a, b, pts[i], pts[j])


def test_without_walls_or_attenuation_the_graph_is_the_plain_one() -> None:
    pts = np.array([[-5.0, 0.0], [5.0, -5.0], [20.0, -5.0]])
    plain = radio_graph(pts, np.full(3, 24.0))
    assert np.array_equal(radio_graph(pts, np.full(3, 24.0), np.array(WALLS), 1.0), plain)
    cut = radio_graph(pts, np.full(3, 24.0), np.array(WALLS), 0.3)  # the wall x = 0 between
    assert plain[0, 1] and not cut[0, 1] and not cut[1, 0] and cut[1, 2]


def _wall_run(out: Path, los: bool | None) -> RunData:
    """Base, one antenna and the agent on a line, a wall between the base and the antenna."""
    nodes = [{"name": n, "kind": k, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0, "v_max": 1.0}
             for n, k in (("base", "base"), ("antenna-1", "antenna"), ("agent", "agent"))]
    scenario = {"name": "wall", "seed": 0, "T": 0.3, "nodes": nodes,
                "obstacles": [{"segment": [[6.0, -10.0], [6.0, 10.0]]}],
                "agent": {"kind": "robot", "goals": [], "clearance": 1.0,
                          "goal_tolerance": 1.0}}
    with RunLogWriter(out) as w:
        w.scenario(scenario)
        w.chain(0.0, 1, ["antenna-1"], "antenna-1")
        for k, x in enumerate((10.0, 14.0)):  # 10 m: inside 0.5 r_max; 14 m: beyond
            for name, kind, xy in (("base", "base", (0.0, 0.0)),
                                   ("antenna-1", "antenna", (x, 0.0)),
                                   ("agent", "agent", (x + 10.0, 0.0))):
                w.state(0.3 * k, k, name, kind, xy, (0.0, 0.0))
    if los is not None:
        (out / "run.json").write_text(json.dumps({"options": {"los": los, "los_factor": 0.5}}))
    return read_run(out)


@pytest.mark.parametrize(("los", "bridged"), [(None, [True, True]), (False, [True, True]),
                                              (True, [True, False])])
def test_the_bridge_and_the_chain_are_judged_through_the_walls_of_a_los_run(
        tmp_path: Path, los: bool | None, bridged: list[bool]) -> None:
    run = _wall_run(tmp_path, los)
    assert bridge_series(run).tolist() == bridged
    assert chain_holds_series(run).tolist() == bridged


# -- the controller and the election know the attenuated radio ------------------------------

WALL = ((0.0, -10.0, 0.0, 10.0),)


def test_a_comfort_bound_through_a_wall_shrinks_with_the_radio() -> None:
    los = Tuning(los_factor=0.5)
    assert link_bound((-4.0, 0.0), (4.0, 0.0), 16.0, WALL, los) == 8.0  # the wall between
    assert link_bound((-4.0, 12.0), (4.0, 12.0), 16.0, WALL, los) == 16.0  # past its end
    # 0.5 m past the end, inside los_guard: one step of either end can put the wall between
    assert link_bound((-4.0, 10.5), (4.0, 10.5), 16.0, WALL, los) == 8.0
    assert link_bound((-4.0, 0.0), (4.0, 0.0), 16.0, WALL, Tuning()) == 16.0  # no --los
    assert link_bound((-4.0, 0.0), None, 16.0, WALL, los) == 16.0  # nothing heard


def test_the_walk_and_the_probe_judge_a_link_through_a_wall_at_the_attenuated_range() -> None:
    ants = ("antenna-1", "antenna-2")
    plain = ElectionParams(base="base", antennas=ants, agent="agent",
                           r_max={m: 24.0 for m in ("base", *ants, "agent")})
    los = dataclasses.replace(plain, walls=WALL, los_factor=0.5)
    heard = {"antenna-1": Heard((7.0, 0.0), 0.0),  # 15 m away, through the wall
             "antenna-2": Heard((-8.0, 16.0), 0.0)}  # 16.1 m, in plain sight
    view = View(0.0, (-8.0, 0.0), heard, frozenset(heard))
    rank = {a: i for i, a in enumerate(ants)}
    assert pick_next(plain, rank, "base", view, ants, (), 0.0, 0.0) == ("antenna-1", 15.0)
    got = pick_next(los, rank, "base", view, ants, (), 0.0, 0.0)
    assert got is not None and got[0] == "antenna-2"
    assert attenuation(los, view, "antenna-1") == 0.5 and attenuation(plain, view, "antenna-1") == 1
    assert link_holds(los, "base", "antenna-1", 15.0) and not link_holds(
        los, "base", "antenna-1", 15.0, attenuation(los, view, "antenna-1"))
