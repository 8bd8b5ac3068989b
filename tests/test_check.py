"""check_run re-derives the guarantees from logged positions: good runs pass, bad ones fail."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.check import bridge_series, check_run, main_check
from manet_mesh.network.radio import bridge_holds
from manet_mesh.runlog import RunLogWriter, read_run, run_file

T = 0.3  # [s]
NAMES = ["base", "antenna-1", "antenna-2", "antenna-3", "agent"]
KINDS = ["base", "antenna", "antenna", "antenna", "agent"]
V_MAX = {"base": 0.0, "antenna": 1.5, "agent": 1.0}  # [m/s]


def scenario(
    agent_kind: str = "robot", goals: list[Any] | None = None, walls: list[Any] | None = None
) -> dict[str, Any]:
    return {
        "name": "check",
        "seed": 1,
        "T": T,
        "nodes": [
            {"name": n, "kind": k, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0, "v_max": V_MAX[k]}
            for n, k in zip(NAMES, KINDS, strict=True)
        ],
        "obstacles": [
            {"segment": s} for s in (walls if walls is not None else [[[0.0, 20.0], [60.0, 20.0]]])
        ],
        "agent": {
            "kind": agent_kind,
            "goals": goals if goals is not None else [{"pos": [50.0, 0.0], "kind": "goal"}],
            "clearance": 10.0,
            "goal_tolerance": 1.0,
        },
    }


def good_positions(steps: int = 30) -> np.ndarray:
    """Antennas static 12 m apart; the agent drives from x=44 to x=50 at 0.9 m/s."""
    pos = np.zeros((steps, 5, 2))
    pos[:, 1:4, 0] = [12.0, 24.0, 36.0]
    pos[:, 4, 0] = np.minimum(44.0 + 0.9 * T * np.arange(steps), 50.0)
    return pos


def write(tmp: Path, pos: np.ndarray, vel: np.ndarray | None = None, **kw: Any) -> Path:
    if vel is None:
        vel = np.zeros_like(pos)
        vel[:-1] = np.diff(pos, axis=0) / T
    with RunLogWriter(tmp) as w:
        w.scenario(scenario(**kw))
        w.chain(0.0, 0, ["antenna-1", "antenna-2", "antenna-3"], "antenna-3")
        for k in range(pos.shape[0]):
            for i, (name, kind) in enumerate(zip(NAMES, KINDS, strict=True)):
                if np.isnan(pos[k, i]).any():
                    continue  # absent at this step: no state record
                w.state(
                    k * T, k, name, kind, (pos[k, i, 0], pos[k, i, 1]), (vel[k, i, 0], vel[k, i, 1])
                )
    return tmp


def test_good_run_passes_every_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = check_run(write(tmp_path, good_positions()))
    failed = [c for c in report.checks if not c.passed]
    assert failed == [], report.format()
    assert report.ok
    goals = report.get("goals reached in order")
    first_within = int(np.ceil((49.0 - 44.0) / (0.9 * T)))  # goal tolerance 1 m
    assert goals.extra["reached"][0]["t"] == pytest.approx(first_within * T)
    json.dumps(report.to_dict())  # serialisable for tools
    assert main_check(tmp_path) == 0
    out = capsys.readouterr().out
    assert "bridge (eq. 13)" in out and out.strip().splitlines()[-1].startswith("OK")


def test_broken_bridge_is_flagged_with_its_time(tmp_path: Path) -> None:
    pos = good_positions(100)
    pos[:, 4, 0] = 44.0 + 0.9 * T * np.arange(100)  # keeps going past 36 + 24 = 60
    report = check_run(write(tmp_path, pos, goals=[]))
    bridge = report.get("bridge (eq. 13)")
    assert not bridge.passed and not report.ok
    first = int(np.argmax(pos[:, 4, 0] - 36.0 > 24.0))
    assert bridge.t_worst == pytest.approx(first * T)
    assert bridge.worst == pos.shape[0] - first
    assert all(c.passed for c in report.checks if c.name != "bridge (eq. 13)")


def test_wall_crossing_is_flagged(tmp_path: Path) -> None:
    pos = good_positions()
    pos[10:, 2, 1] = 0.4  # antenna-2 steps over a short wall at y=0.2 (1.33 m/s)
    wall = [[20.0, 0.2], [28.0, 0.2]]
    report = check_run(write(tmp_path, pos, walls=[wall]))
    crossing = report.get("no move crosses a wall")
    assert not crossing.passed
    assert "antenna-2" in crossing.detail and crossing.t_worst == pytest.approx(9 * T)
    assert crossing.worst == 1.0
    assert report.get("speed |dp|/T <= v_max").passed


def test_resting_nodes_beside_walls_are_not_crossings(tmp_path: Path) -> None:
    """Regression: a ~1e-15 m jitter of a resting node is not a collinear wall overlap."""
    pos = good_positions()
    pos[1::2, 1, 0] += 1e-15
    report = check_run(write(tmp_path, pos, walls=[[[-60.0, 115.0], [60.0, 115.0]]]))
    assert report.get("no move crosses a wall").passed


def test_over_speed_step_and_command_are_flagged(tmp_path: Path) -> None:
    pos = good_positions()
    pos[6:, 2, 1] += 0.6  # antenna-2 moves 0.6 m in one 0.3 s step: 2 m/s > 1.5
    vel = np.zeros_like(pos)
    vel[3, 4] = (1.0 + 1e-3, 0.0)  # commanded just above the agent's v_max
    report = check_run(write(tmp_path, pos, vel))
    speed = report.get("speed |dp|/T <= v_max")
    assert not speed.passed and "antenna-2" in speed.detail
    assert speed.worst == pytest.approx(2.0) and speed.t_worst == pytest.approx(5 * T)
    commanded = report.get("commanded |v| <= v_max")
    assert not commanded.passed and "agent" in commanded.detail
    assert commanded.t_worst == pytest.approx(3 * T)


def test_speed_exactly_at_v_max_passes(tmp_path: Path) -> None:
    pos = good_positions()
    pos[:, 3, 1] = -1.5 * T * np.arange(pos.shape[0])  # antenna-3 at exactly 1.5 m/s
    report = check_run(write(tmp_path, pos))
    assert report.get("speed |dp|/T <= v_max").passed


def test_d_min_violations_name_the_pair_and_respect_tolerance(tmp_path: Path) -> None:
    pos = good_positions()
    pos[5:, 2, 0] = 12.0 + 5.6  # antenna-2 5.6 m from antenna-1: inside tolerance (>= 5.5)
    assert check_run(write(tmp_path / "a", pos)).get("antenna-body >= d_min").passed
    pos[8:, 2, 0] = 12.0 + 5.0  # 5.0 m: too close
    body = check_run(write(tmp_path / "b", pos)).get("antenna-body >= d_min")
    assert not body.passed
    assert body.worst == pytest.approx(5.0) and body.t_worst == pytest.approx(8 * T)
    assert "antenna-1" in body.detail and "antenna-2" in body.detail
    strict = check_run(tmp_path / "a", tolerance=0.0).get("antenna-body >= d_min")
    assert not strict.passed


def test_antenna_and_agent_wall_distances(tmp_path: Path) -> None:
    wall = [[[40.0, 8.0], [60.0, 8.0]]]  # agent passes 8 m below it: < clearance 10 - 0.5
    report = check_run(write(tmp_path, good_positions(), walls=wall))
    agent = report.get("agent-wall >= clearance")
    assert not agent.passed and agent.worst == pytest.approx(8.0)
    antenna = report.get("antenna-wall >= d_min")
    assert antenna.passed and antenna.worst == pytest.approx(np.hypot(4.0, 8.0))


def test_goals_and_vias_in_order(tmp_path: Path) -> None:
    via_near = [{"pos": [46.0, 1.9], "kind": "via"}, {"pos": [50.0, 0.0], "kind": "goal"}]
    assert check_run(write(tmp_path / "a", good_positions(), goals=via_near)).ok
    wrong_order = [{"pos": [50.0, 0.0], "kind": "goal"}, {"pos": [45.0, 0.0], "kind": "goal"}]
    report = check_run(write(tmp_path / "b", good_positions(), goals=wrong_order))
    goals = report.get("goals reached in order")
    assert not goals.passed and not report.ok
    assert [r["index"] for r in goals.extra["reached"]] == [0]
    assert "1 of 2 reached" in goals.detail


def test_human_agent_goals_and_clearance_are_informational(tmp_path: Path) -> None:
    unreachable = [{"pos": [90.0, 0.0], "kind": "goal"}]
    wall = [[[40.0, 8.0], [60.0, 8.0]]]
    report = check_run(
        write(tmp_path, good_positions(), agent_kind="human", goals=unreachable, walls=wall)
    )
    assert report.ok
    for name in ("goals reached in order", "agent-wall >= clearance"):
        check = report.get(name)
        assert check.informational and not check.passed
        assert f"INFO  {name}" in report.format()


def test_truncated_log_fails_completeness(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write(tmp_path / "run", good_positions())
    data = run_file(tmp_path / "run").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) - 100])
    report = check_run(tmp_path / "cut.mcap")
    assert report.truncated and not report.get("log complete").passed and not report.ok
    assert main_check(tmp_path / "cut.mcap") == 1
    assert main_check(tmp_path / "missing") == 1
    assert "run log not found" in capsys.readouterr().err


def test_bridge_series_equals_bridge_holds(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    pos = rng.uniform(-5.0, 60.0, size=(200, 5, 2))
    pos[rng.random((200, 5)) < 0.1] = np.nan  # absent nodes
    pos[:, 0] = 0.0
    write(tmp_path, pos, vel=np.zeros_like(pos), goals=[], walls=[])
    run = read_run(tmp_path)
    r_max = run.node_param("r_max")
    expected = [bool(np.isfinite(p[-1]).all()) and bridge_holds(p, r_max) for p in run.pos]
    got = bridge_series(run)
    assert got.tolist() == expected
    assert 20 < sum(expected) < 180  # both outcomes exercised


def test_an_antenna_that_stopped_reporting_is_left_out_of_the_base_reach(tmp_path: Path) -> None:
    pos = good_positions()
    pos[10:, 3] = np.nan  # antenna-3 killed at step 10: no more state records
    still = np.zeros_like(pos)  # velocities do not matter here
    reach = check_run(write(tmp_path / "lost", pos, still)).get("antennas reach the base")
    assert reach.passed and "20 samples leave out an antenna" in reach.detail, reach.detail
    pos[12:, 2, 1] = 30.0  # antenna-2, still reporting, drifts out of antenna-1's range
    reach = check_run(write(tmp_path / "cut", pos, still)).get("antennas reach the base")
    assert not reach.passed and "first at t=3.60 s" in reach.detail, reach.detail
    pos[20:, 0] = np.nan  # and without the base nothing can be said: fail
    reach = check_run(write(tmp_path / "nobase", pos, still)).get("antennas reach the base")
    assert not reach.passed
