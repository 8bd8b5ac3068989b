"""The scenario family (issue 12, item 2): generated files load, start inside their hall,
keep every waypoint reachable, and refuse impossible parameters naming the flag."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from manet_mesh.cli import main
from manet_mesh.family import D_MAX, D_MIN, DEFAULTS, KINDS, spec_of, to_toml
from manet_mesh.geometry import point_segment_distances
from manet_mesh.initial import initial_positions
from manet_mesh.scenario import BUILTIN_DIR, load_scenario, parse_scenario


def _load(text: str, tmp_path: Path, name: str = "gen.toml"):  # type: ignore[no-untyped-def]
    path = tmp_path / name
    path.write_text(text)
    return load_scenario(path)


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_loads_and_its_route_keeps_the_robots_clearance(kind: str,
                                                                 tmp_path: Path) -> None:
    sc = _load(to_toml(spec_of(kind)), tmp_path)
    walls = np.array(sc.obstacles, dtype=np.float64)
    for wp in sc.agent.route:
        assert point_segment_distances(np.array(wp.pos), walls).min() >= sc.agent.clearance
    assert point_segment_distances(np.array(sc.agent.start), walls).min() >= sc.agent.clearance
    pos = initial_positions(sc)  # the paper's start: a chain, d_min from every wall
    for p in pos[1:-1]:
        assert point_segment_distances(p, walls).min() >= D_MIN
        assert max(abs(p[0]), abs(p[1])) < DEFAULTS[kind].hall / 2  # inside the hall


def test_the_shipped_builtins_are_the_generated_defaults() -> None:
    for kind in KINDS:
        spec = spec_of(kind)
        assert (BUILTIN_DIR / f"{spec.name()}.toml").read_text() == to_toml(spec), kind


def test_the_long_corridor_ends_beyond_the_chains_reach() -> None:
    sc = load_scenario("long-corridor")
    goal = sc.agent.route[-1].pos
    assert math.dist(goal, sc.base) > (sc.n_antennas + 1) * D_MAX + 10.0


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(KINDS), st.floats(13.0, 20.0), st.floats(20.0, 120.0),
       st.integers(3, 12))
def test_variants_load_or_are_refused_naming_a_flag(kind: str, width: float, length: float,
                                                    antennas: int) -> None:
    try:
        spec = spec_of(kind, width=round(width, 1), length=round(length, 1), antennas=antennas)
    except ValueError as exc:
        assert str(exc).startswith("--"), exc
        return
    doc = parse_scenario(tomllib.loads(to_toml(spec)), "variant.toml")
    assert doc.n_antennas == antennas and doc.name == spec.name()
    if kind != "corridor":  # a kind meant to be completed: no waypoint beyond the reach
        reach = (antennas + 1) * D_MAX
        assert all(math.dist(wp.pos, doc.base) <= reach for wp in doc.agent.route)


@pytest.mark.parametrize(("kind", "values", "says"), [
    ("u-turn", {"width": 10.0}, "--width 10: an antenna keeps d_min"),
    ("zigzag", {"gap": 7.0}, "--gap 7: the robot cannot pass"),
    ("room", {"door": 11.0}, "--door 11: narrower than 2 d_min"),
    ("corridor", {"length": 60.0}, "--length 60: the end must lie beyond the chain's reach"),
    ("u-turn", {"width": 25.0}, "--width 25: the two legs"),
    # 5 antennas bridge 96 m; the zigzag's goal is 104 m out (a robustness sweep found the
    # robot stuck short of it, in the centralized sim too)
    ("zigzag", {"antennas": 5}, r"--antennas 5: the route's farthest point lies 104.0 m from "
                                r"the base, beyond what 5 antennas bridge \(\(n \+ 1\) d_max = "
                                r"96 m\): at least 6"),
    ("room", {"antennas": 1}, "--antennas 1: .* beyond what 1 antenna bridge"),
])
def test_impossible_geometry_is_refused_naming_the_flag(kind: str, values: dict[str, float],
                                                         says: str) -> None:
    with pytest.raises(ValueError, match=says):
        spec_of(kind, **values)


def test_the_command_writes_a_file_launch_accepts(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "z.toml"
    assert main(["scenario", "zigzag", "--baffles", "2", "--gap", "15", "--out", str(out)]) == 0
    sc = load_scenario(out)
    assert sc.name == "zigzag_baffles-2_gap-15" and len(sc.agent.route) == 3
    assert "manet-mesh scenario zigzag --baffles 2 --gap 15" in out.read_text()
    assert main(["scenario", "room", "--door", "8"]) == 2
    assert "--door 8" in capsys.readouterr().err
