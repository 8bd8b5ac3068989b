"""The four built-in scenarios end as the paper and the issue say (full runs, ~10 s total)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.events import EventKind
from manet_mesh.runlog.reader import read_run
from manet_mesh.runlog.writer import RunLogWriter
from manet_mesh.scenario import load_scenario
from manet_mesh.sim import SimResult, simulate

pytestmark = pytest.mark.slow  # whole scenarios, 5-45 s each


def run_logged(name: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[SimResult, object]:
    sc = load_scenario(name)
    out = tmp_path_factory.mktemp(name)
    with RunLogWriter(out) as log:
        log.scenario(sc.to_record())
        result = simulate(sc, recorder=log)
    return result, check_run(read_run(out))


@pytest.fixture(scope="module")
def two_walls(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimResult, object]:
    return run_logged("two-walls", tmp_path_factory)


def test_two_walls_reaches_goal_in_paper_time(two_walls: tuple[SimResult, object]) -> None:
    result, _ = two_walls
    assert result.route_done
    t_goal = result.goal_times[-1]
    assert 110.0 <= t_goal <= 140.0, t_goal
    k = int(np.argmin(np.abs(result.t - t_goal)))
    assert math.dist(result.pos[k, -1], (0.0, 110.0)) <= 1.0
    reached = [e for e in result.events if e.kind == EventKind.GOAL_REACHED]
    assert [dict(e.fields) for e in reached] == [{"index": 0, "x": 0.0, "y": 110.0}]
    changed = [e.fields for e in result.events if e.kind == EventKind.CHAIN_CHANGED]
    assert [f["epoch"] for f in changed] == [v.epoch for _, v in result.chains[1:]]
    assert all(isinstance(f["reason"], str) and f["reason"] for f in changed)


def test_two_walls_guarantees_hold_in_the_log(two_walls: tuple[SimResult, object]) -> None:
    result, report = two_walls
    assert result.bridge.all()
    assert report.ok, report.format()  # type: ignore[attr-defined]


def test_building_visits_all_goals_in_order(tmp_path_factory: pytest.TempPathFactory) -> None:
    result, report = run_logged("building", tmp_path_factory)
    assert result.route_done
    assert len(result.goal_times) == 3 and result.goal_times == sorted(result.goal_times)
    assert result.bridge.all()
    assert report.ok, report.format()  # type: ignore[attr-defined]


def test_open_field_unreachable_robot_waits_bridge_holds(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    result, report = run_logged("open-field-unreachable", tmp_path_factory)
    assert not result.route_done
    assert result.t[-1] >= 300.0 - 1e-6
    assert result.bridge.all()
    last = result.t >= result.t[-1] - 30.0
    speeds = np.hypot(*result.vel[last, -1, :].T)
    assert speeds.max() < 0.05, speeds.max()
    waiting = [e for e in result.events if e.kind == EventKind.AGENT_WAITING]
    assert waiting
    for ev in waiting:  # held by the antenna the chain in force links the agent to
        view = [v for tc, v in result.chains if tc <= ev.t + 1e-9][-1]
        assert view.agent_link is not None
        assert ev.fields["antenna"] == result.scenario.nodes[view.agent_link].name
    failing = {c.name for c in report.checks if not c.passed and not c.informational}  # type: ignore[attr-defined]
    assert failing == {"goals reached in order"}, failing


def test_human_walkaway_disconnects_and_reconnects_chain_intact(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    result, report = run_logged("human-walkaway", tmp_path_factory)
    kinds = [e.kind for e in result.events]
    assert "disconnected" in kinds and "reconnected" in kinds
    assert kinds.index("disconnected") < kinds.index("reconnected")
    assert report.get("antennas reach the base").passed  # type: ignore[attr-defined]
    assert report.ok, report.format()  # type: ignore[attr-defined]


def _max_base_link(result: SimResult) -> float:
    """Longest base -> k_1 link over the run [m]."""
    worst = 0.0
    chains = result.chains
    for k, t in enumerate(result.t):
        view = [c for tc, c in chains if tc <= t + 1e-9][-1]
        if view.order:
            worst = max(worst, math.dist(result.pos[k, 0], result.pos[k, view.order[0]]))
    return worst


def test_literal_paper_priorities_drag_chain_off_the_base() -> None:
    """Why docs/control-decisions.md anchors the chain (keep-prev above keep-next)."""
    from manet_mesh.control.policy import Tuning

    sc = load_scenario("open-field-unreachable")
    literal = simulate(sc, tuning=Tuning.literal())
    anchored = simulate(sc)
    d_max = sc.nodes[1].d_max
    assert _max_base_link(literal) > d_max + 1.0
    assert _max_base_link(anchored) <= d_max


def test_simulation_is_deterministic_for_a_seed() -> None:
    sc = load_scenario("two-walls")
    a = simulate(sc, seed=7)
    b = simulate(sc, seed=7)
    assert np.array_equal(a.pos, b.pos)
    assert [c.order for _, c in a.chains] == [c.order for _, c in b.chains]
