"""Waits with slack (issue 12, item 1): the robot stood still while the chain had length to
give.  Synthetic logs with known geometry: the figures are computed by hand."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.analysis.slack import (
    SLACK_M,
    STALL_S,
    TAUT_M,
    chain_slack,
    slack_waits,
    waiting_mask,
)
from manet_mesh.runlog import RunLogWriter, read_run

T = 0.3  # [s]
NAMES = ["base", "antenna-1", "antenna-2", "agent"]
KINDS = ["base", "antenna", "antenna", "agent"]
D_MAX = 16.0  # [m]


def write(out: Path, gaps: tuple[float, float, float], *, steps: int = 100,
          stop: float | None = None, events: Sequence[tuple[float, str, dict[str, Any]]] = (),
          agent_kind: str = "robot", goal_x: float = 200.0, dither: float = 0.0,
          obstacles: Sequence[dict[str, Any]] = ()) -> Path:
    """A line base - antenna-1 - antenna-2 - agent with the three link lengths `gaps` [m];
    the line moves at 1 m/s along x until `stop` [s], then stands still (or, with `dither`,
    the agent steps `dither` [m] forth and back every step)."""
    sc = {"name": "slack", "seed": 1, "T": T, "obstacles": list(obstacles),
          "nodes": [{"name": n, "kind": k, "r_max": 24.0, "d_max": D_MAX, "d_min": 6.0,
                     "v_max": 1.5} for n, k in zip(NAMES, KINDS, strict=True)],
          "agent": {"kind": agent_kind, "clearance": 6.0, "goal_tolerance": 1.0,
                    "goals": [{"pos": [goal_x, 0.0], "kind": "goal"}]}}
    with RunLogWriter(out) as w:
        w.scenario(sc)
        w.chain(0.0, 1, ["antenna-1", "antenna-2"], "antenna-2")
        for t, kind, fields in events:
            w.event(t, "agent", kind, "", **fields)
        for k in range(steps):
            t = k * T
            moved = min(t, stop) if stop is not None else t  # [m] at 1 m/s
            xs = np.cumsum([0.0, *gaps]) + moved  # all move together: the links keep lengths
            if stop is not None and t > stop:
                xs[-1] += dither * (k % 2)
            for name, kind, x in zip(NAMES, KINDS, xs, strict=True):
                w.state(t, k, name, kind, (float(x), 0.0), (0.0, 0.0))
    return out


def test_the_chain_slack_is_the_sum_of_each_links_room_below_d_max(tmp_path: Path) -> None:
    run = read_run(write(tmp_path, (10.0, 15.8, 12.0), steps=3))
    total, per = chain_slack(run)
    want = (D_MAX - TAUT_M - 10.0) + 0.0 + (D_MAX - TAUT_M - 12.0)  # 15.8 m is taut
    assert total == pytest.approx([want] * 3)
    assert per[0] == pytest.approx({"base - antenna-1": 5.5, "antenna-2 - agent": 3.5})


@pytest.mark.parametrize("los", [False, True])
def test_with_los_a_link_through_a_wall_has_the_attenuated_limit(tmp_path: Path,
                                                                  los: bool) -> None:
    """A wall across antenna-1 - antenna-2 (7 m): with `--los` its range, and so its limit,
    is los_factor x d_max = 8 m, so only 0.5 m of it is slack; without, 8.5 m."""
    wall = [{"segment": [[13.5, -5.0], [13.5, 5.0]]}]
    out = write(tmp_path / "run", (10.0, 7.0, 12.0), steps=3, obstacles=wall)
    (out / "run.json").write_text(json.dumps({"options": {"los": los,
                                                          "los_factor": 0.5}}))
    run = read_run(out)
    _, per = chain_slack(run)
    through = (0.5 * D_MAX if los else D_MAX) - TAUT_M - 7.0
    assert per[0]["antenna-1 - antenna-2"] == pytest.approx(through)
    assert per[0]["base - antenna-1"] == pytest.approx(D_MAX - TAUT_M - 10.0)  # no wall


def test_a_robot_standing_still_with_spare_chain_fails_check(tmp_path: Path) -> None:
    """Still from 6 s to the end (30 s) with 9 m of slack: one wait of 24 s."""
    run = read_run(write(tmp_path, (10.0, 15.8, 12.0), stop=6.0))
    waits = slack_waits(run)
    assert len(waits) == 1
    w = waits[0]
    assert w.start == pytest.approx(6.0) and w.end == pytest.approx(99 * T)
    assert w.slack_max_m == pytest.approx(9.0)
    assert [name for name, _ in w.links] == ["base - antenna-1", "antenna-2 - agent"]
    c = check_run(run).get("robot stalled with spare chain")
    assert not c.passed and c.worst == pytest.approx(99 * T - 6.0)
    assert "base - antenna-1 5.5 m" in c.detail and f"longer than {STALL_S:g} s" in c.detail
    assert check_run(run).outcomes["slack_wait_s"] == pytest.approx(99 * T - 6.0)


def test_a_robot_dithering_in_place_with_spare_chain_fails_check(tmp_path: Path) -> None:
    """Forth and back 3 cm per step (0.1 m/s, above the still speed) from 6 s: no net
    progress is a wait too (room-door seed 402 dithered 140 s and went unreported)."""
    run = read_run(write(tmp_path, (10.0, 15.0, 12.0), stop=6.0, dither=0.03))
    assert float(np.hypot(*np.diff(run.pos[-5:, -1, :], axis=0).T).max()) / T > 0.05
    waits = slack_waits(run)
    assert len(waits) == 1 and waits[0].duration > STALL_S
    assert not check_run(run).get("robot stalled with spare chain").passed


@pytest.mark.parametrize(("gaps", "why"), [
    ((15.7, 15.8, 15.6), "a taut chain: the robot waits for a reason"),
    ((15.0, 15.0, 15.0), f"3 x 0.5 m = 1.5 m, not above {SLACK_M:g} m"),
])
def test_a_wait_with_a_taut_chain_passes(tmp_path: Path, gaps: tuple[float, float, float],
                                         why: str) -> None:
    run = read_run(write(tmp_path, gaps, stop=6.0))
    assert waiting_mask(run).any(), "it did stand still"
    assert slack_waits(run) == [], why
    assert check_run(run).get("robot stalled with spare chain").passed


def test_a_short_wait_is_reported_but_passes_and_moving_is_no_wait(tmp_path: Path) -> None:
    """agent_waiting at 3 s, resumed at 9 s, driving throughout (an event-only wait): 6 s."""
    run = read_run(write(tmp_path, (10.0, 10.0, 10.0), events=[
        (3.0, "agent_waiting", {}), (9.0, "agent_resumed", {"speed": 1.0})]))
    [w] = slack_waits(run)
    assert w.start == pytest.approx(3.0) and w.end == pytest.approx(9.0 - T)
    c = check_run(run).get("robot stalled with spare chain")
    assert c.passed and "1 wait(s)" in c.detail
    moving = read_run(write(tmp_path / "moving", (10.0, 10.0, 10.0)))
    assert not waiting_mask(moving).any() and slack_waits(moving) == []


def test_after_the_last_goal_and_for_a_human_nothing_is_a_wait(tmp_path: Path) -> None:
    done = read_run(write(tmp_path / "done", (10.0, 10.0, 10.0), stop=6.0, goal_x=36.0 + 6.0,
                          events=[(6.0, "goal_reached", {"index": 0, "x": 42.0, "y": 0.0})]))
    assert slack_waits(done) == []
    human = read_run(write(tmp_path / "human", (10.0, 10.0, 10.0), stop=6.0,
                           agent_kind="human"))
    assert not waiting_mask(human).any()
    assert check_run(human).get("robot stalled with spare chain").informational


def test_the_summary_lists_the_waits_with_slack(tmp_path: Path) -> None:
    from manet_mesh.runner import summarise_run

    run = read_run(write(tmp_path, (10.0, 15.8, 12.0), stop=6.0))
    summary = summarise_run(run, check_run(run))
    [w] = summary["slack_waits"]
    assert w["start_s"] == pytest.approx(6.0) and w["slack_max_m"] == pytest.approx(9.0)
    assert w["links"][0] == {"link": "base - antenna-1", "slack_m": pytest.approx(5.5)}
