"""`--skew NAME=+S`: parsed and refused before anything starts; the skewed node's wall clock
is off by S, its monotonic clock is not."""

from __future__ import annotations

import time

import pytest

from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.clocks import SkewedWall, SystemWall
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
