"""`--skew NAME=+S`: parsed and refused before anything starts; the skewed node's wall clock
is off by S, its monotonic clock is not; a clock that runs ahead kills nobody at the start."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.clocks import SkewedWall, SystemWall
from manet_mesh.swarm.launcher import run_launch
from manet_mesh.swarm.options import OptionError
from manet_mesh.swarm.plan import plan_launch
from manet_mesh.swarm.skew import parse_skew, skews


def test_parse() -> None:
    assert parse_skew("antenna-3=+0.05") == ("antenna-3", 0.05)
    assert parse_skew("base=-2") == ("base", -2.0)
    assert skews(["a=1", "b=-0.5"]) == {"a": 1.0, "b": -0.5}
    for bad, says in [("antenna-3", "NAME=\\+S"), ("=1", "NAME=\\+S"), ("a=x", "not a number"),
                      ("a=nan", "finite"), ("a=61", "at most 60")]:
        with pytest.raises(ValueError, match=says) as info:
            parse_skew(bad)
        assert "--skew" in str(info.value)
    with pytest.raises(ValueError, match="twice"):
        skews(["a=1", "a=2"])


def test_plan_refuses_before_anything_starts() -> None:
    sc = load_scenario("two-walls")
    assert plan_launch(sc, {"clock": "realtime", "skew": ("antenna-3=+0.05",)}).options.skew
    with pytest.raises(OptionError, match="not a node"):
        plan_launch(sc, {"clock": "realtime", "skew": ("antenna-9=+0.05",)})
    with pytest.raises(OptionError, match="needs --clock realtime"):
        plan_launch(sc, {"clock": "lockstep", "skew": ("antenna-3=+0.05",)})


def test_the_skewed_wall_is_off_by_the_offset_and_monotonic_is_not() -> None:
    w, s = SkewedWall(-3.5), SystemWall()
    before = s.time()
    got = w.time()
    after = s.time()
    assert before - 3.5 <= got <= after - 3.5
    m0 = time.monotonic()
    assert m0 <= w.monotonic() <= time.monotonic()


@pytest.mark.slow
def test_a_node_whose_clock_runs_ahead_kills_nobody_at_the_start(tmp_path: Path) -> None:
    """Real time at 4x with antenna-3's clock 50 ms ahead: it steps before the others' t0,
    and its first poses reach them before their start.  Their receipts are stamped at sim
    t = 0 (NodeProcess.arrival_t); before, the stamp was negative, the log refused it, and
    base, agent and antenna-1 died at the start (status 1)."""
    status, _ = run_launch(plan_launch(load_scenario("two-walls"), {
        "clock": "realtime", "speed": 4.0, "skew": ("antenna-3=+0.05",), "duration": 10.0,
        "progress": "none"}), tmp_path)
    assert status == 0
    names = [n.name for n in load_scenario("two-walls").nodes]
    for name in names:
        assert "Traceback" not in (tmp_path / "nodes" / f"{name}.stderr").read_text(), name
    early = 0  # receipts of poses that came before the receiver's start [1]
    for name in names:
        rx = read_node_log(tmp_path / "nodes" / f"{name}.mcap", ["rx"]).leaf("rx")
        assert all(r["t"] >= 0.0 for r in rx), name
        early += sum(r["t"] == 0.0 and r["src"] == "antenna-3" for r in rx)
    assert early >= 1  # the case this test is about did happen
