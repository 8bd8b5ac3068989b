"""Scenario files: built-ins, validation errors (file + field path, every problem at once),
initial positions."""

from __future__ import annotations

import copy
import itertools
import math
import re
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from manet_mesh import initial
from manet_mesh.geometry import as_segment_array, point_segment_distances
from manet_mesh.initial import InitialisationError, initial_positions
from manet_mesh.network.chain import greedy_chain
from manet_mesh.scenario import (
    BUILTIN_DIR,
    Scenario,
    ScenarioError,
    builtin_names,
    load_scenario,
    parse_scenario,
)
from manet_mesh.tomlfields import unknown_key_message

SRC = "x.toml"

MINIMAL: dict[str, Any] = {
    "name": "x",
    "duration": 10.0,
    "T": 0.3,
    "defaults": {"r_max": 24.0, "d_max": 16.0, "d_min": 6.0, "v_max": 1.5},
    "base": {"position": [0.0, 0.0]},
    "antennas": {"count": 3},
    "agent": {"kind": "robot", "start": [10.0, 10.0], "route": [{"goal": [0.0, 50.0]}]},
}

MINIMAL_TOML = """\
name = "x"
duration = 10.0
T = 0.3

[defaults]
r_max = 24.0
d_max = 16.0
d_min = 6.0
v_max = 1.5

[base]
position = [0.0, 0.0]

[antennas]
count = 3

[agent]
kind = "robot"
start = [10.0, 10.0]
route = [{ goal = [0.0, 50.0] }]
"""


def doc(**changes: Any) -> dict[str, Any]:
    """MINIMAL with dotted-path changes; a value of ... deletes the key."""
    d = copy.deepcopy(MINIMAL)
    for dotted, value in changes.items():
        *parents, leaf = dotted.split("__")
        t = d
        for p in parents:
            t = t.setdefault(p, {})
        if value is ...:
            del t[leaf]
        else:
            t[leaf] = value
    return d


def rejects(data: dict[str, Any], field: str, *words: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, SRC)
    err = info.value
    assert err.source == SRC
    assert err.field == field
    msg = str(err)
    assert SRC in msg and f"'{field}'" in msg
    for w in words:
        assert w in msg, msg
    return err


# -- built-ins -----------------------------------------------------------------------------


def test_minimal_document_parses() -> None:
    sc = parse_scenario(doc(), SRC)
    assert isinstance(sc, Scenario)
    assert sc.source == SRC
    assert sc.n_antennas == 3
    assert [n.name for n in sc.nodes] == ["base", "antenna-1", "antenna-2", "antenna-3", "agent"]
    assert [n.kind for n in sc.nodes] == ["base", "antenna", "antenna", "antenna", "agent"]
    assert sc.gain == 0.5 and sc.seed == 0 and sc.antenna_init == "paper"
    assert sc.agent.clearance == 10.0
    assert sc.nodes[-1].v_max == 1.0  # the agent's own default speed
    assert sc.obstacles == ()


def test_builtins_exist_and_all_load() -> None:
    names = builtin_names()
    assert names == sorted(names)
    assert {"two-walls", "building"} <= set(names)
    for name in names:
        by_name = load_scenario(name)
        by_path = load_scenario(BUILTIN_DIR / f"{name}.toml")
        assert by_name == by_path
        assert by_name.source.endswith(f"{name}.toml")
        assert by_name.gain * by_name.T < 1.0
        assert by_name.agent.route[-1].kind == "goal"
        for n in by_name.nodes:
            assert 0 < n.d_min < n.d_max <= n.r_max


@pytest.mark.parametrize(
    ("name", "count", "goals"),
    [
        ("two-walls", 7, [(0.0, 110.0)]),
        ("building", 10, [(-30.0, 97.0), (30.0, 97.0), (0.0, 55.0)]),
    ],
)
def test_paper_case_studies_use_the_papers_parameters(name: str, count: int, goals: list) -> None:
    """Section 4: r_max 24, d_max 16, d_min 6; 1.5 m/s antennas, 1 m/s robot; gains 0.5;
    robot at [10 10] and 10 m from walls; antennas uniform in a 50 m square at [0 0]."""
    sc = load_scenario(name)
    assert sc.n_antennas == count
    assert sc.gain == 0.5
    assert all((n.r_max, n.d_max, n.d_min) == (24.0, 16.0, 6.0) for n in sc.nodes)
    assert all(n.v_max == 1.5 for n in sc.nodes if n.kind == "antenna")
    assert sc.nodes[-1].v_max == 1.0 and sc.agent.kind == "robot"
    assert sc.agent.start == (10.0, 10.0) and sc.agent.clearance == 10.0
    assert (sc.antenna_init, sc.init_square, sc.init_center) == ("paper", 50.0, (0.0, 0.0))
    assert [w.pos for w in sc.agent.route if w.kind == "goal"] == goals


# -- missing / wrong fields ----------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    [
        "name",
        "T",
        "duration",
        "defaults",
        "defaults__r_max",
        "defaults__d_min",
        "defaults__v_max",
        "defaults__d_max",
        "base",
        "base__position",
        "antennas",
        "antennas__count",
        "agent",
        "agent__start",
        "agent__kind",
    ],
)
def test_missing_required_field_is_named(path: str) -> None:
    rejects(doc(**{path: ...}), path.replace("__", "."), "missing")


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        ("T", "0.3", "T"),
        ("duration", [10], "duration"),
        ("seed", True, "seed"),
        ("seed", 1.5, "seed"),
        ("name", 3, "name"),
        ("antennas__count", 2.5, "antennas.count"),
        ("antennas__count", "3", "antennas.count"),
        ("defaults__r_max", math.nan, "defaults.r_max"),
        ("defaults__v_max", math.inf, "defaults.v_max"),
        ("base__position", [0.0, "a"], "base.position"),
        ("base__position", [0.0, 1.0, 2.0], "base.position"),
        ("agent__start", [True, 1.0], "agent.start"),
        ("agent__kind", "drone", "agent.kind"),
        ("antennas__init", "random", "antennas.init"),
        ("defaults", [1, 2], "defaults"),
        ("agent__route", {"goal": [0, 1]}, "agent.route"),
    ],
)
def test_wrong_type_is_named(path: str, value: Any, field: str) -> None:
    rejects(doc(**{path: value}), field, "expected")


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("T", -0.3),
        ("T", 0.0),
        ("duration", -1.0),
        ("gain", 0.0),
        ("gain", -0.5),
        ("seed", -1),
        ("linger", -1.0),
        ("antennas__count", 0),
        ("defaults__r_max", -24.0),
        ("defaults__d_min", 0.0),
        ("defaults__v_max", 0.0),
        ("antennas__square", 0.0),
        ("agent__goal_tolerance", 0.0),
        ("agent__clearance", -1.0),
    ],
)
def test_out_of_range_numbers_are_rejected(path: str, value: float) -> None:
    rejects(doc(**{path: value}), path.replace("__", "."), "expected")


@pytest.mark.parametrize(
    ("path", "field"),
    [
        ("durration", "durration"),
        ("defaults__v_maxx", "defaults.v_maxx"),
        ("base__positon", "base.positon"),
        ("antennas__cuont", "antennas.cuont"),
        ("agent__clearence", "agent.clearence"),
    ],
)
def test_unknown_key_is_rejected_by_name(path: str, field: str) -> None:
    rejects(doc(**{path: 1.0}), field, "unknown")


def test_unknown_key_in_nested_arrays_of_tables() -> None:
    rejects(
        doc(agent__route=[{"goal": [0, 50], "tolerance": 1}]), "agent.route[0].tolerance", "unknown"
    )
    rejects(
        doc(obstacles=[{"segment": [[0, 0], [1, 1]], "thickness": 1}]),
        "obstacles[0].thickness",
        "unknown",
    )
    rejects(
        doc(antennas__override=[{"index": 1, "r_mx": 30.0}]), "antennas.override[0].r_mx", "unknown"
    )


# -- limits: d_min < d_max <= r_max, delta (eq. 10), overrides -----------------------------


@pytest.mark.parametrize(
    ("d_min", "d_max", "r_max"),
    [
        (16.0, 16.0, 24.0),
        (17.0, 16.0, 24.0),
        (6.0, 25.0, 24.0),
    ],
)
def test_inconsistent_radii_are_rejected(d_min: float, d_max: float, r_max: float) -> None:
    rejects(
        doc(defaults__d_min=d_min, defaults__d_max=d_max, defaults__r_max=r_max),
        "defaults.d_max",
        "d_min < d_max <= r_max",
    )


def test_delta_gives_d_max_as_in_eq_10() -> None:
    sc = parse_scenario(doc(defaults__d_max=..., defaults__delta=0.25), SRC)
    assert all(n.d_max == pytest.approx(0.75 * 24.0) for n in sc.nodes)


@pytest.mark.parametrize("delta", [0.0, 1.0, -0.1, 1.5])
def test_delta_outside_open_unit_interval_is_rejected(delta: float) -> None:
    rejects(doc(defaults__d_max=..., defaults__delta=delta), "defaults.delta")


def test_delta_and_d_max_together_are_rejected() -> None:
    rejects(doc(defaults__delta=0.25), "defaults.delta", "either")


def test_delta_too_large_for_d_min_is_rejected() -> None:
    # (1 - 0.8) * 24 = 4.8 m <= d_min = 6 m
    rejects(doc(defaults__d_max=..., defaults__delta=0.8), "defaults.d_max")


def test_per_antenna_override() -> None:
    sc = parse_scenario(
        doc(
            antennas__override=[
                {"index": 2, "r_max": 30.0},  # Delta inherited: d_max scales with r_max
                {"index": 3, "d_min": 4.0, "v_max": 2.0, "d_max": 10.0},
            ]
        ),
        SRC,
    )
    a1, a2, a3 = sc.nodes[1:4]
    assert (a1.r_max, a1.d_max, a1.d_min, a1.v_max) == (24.0, 16.0, 6.0, 1.5)
    assert a2.r_max == 30.0 and a2.d_max == pytest.approx(20.0)
    assert (a2.d_min, a2.v_max) == (6.0, 1.5)
    assert (a3.r_max, a3.d_max, a3.d_min, a3.v_max) == (24.0, 10.0, 4.0, 2.0)
    assert (sc.nodes[0].r_max, sc.nodes[-1].r_max) == (24.0, 24.0)  # base, agent untouched


@pytest.mark.parametrize("index", [0, 4, -1])
def test_override_index_out_of_range(index: int) -> None:
    rejects(doc(antennas__override=[{"index": index, "r_max": 30.0}]), "antennas.override[0].index")


def test_duplicate_override_index_is_rejected() -> None:
    """Two override tables for one antenna: the first would be silently discarded (antenna 2
    would run with r_max 24, not 30), so the file must be refused, naming the second."""
    data = doc(
        antennas__override=[{"index": 2, "r_max": 30.0}, {"index": 2, "d_min": 4.0}],
    )
    rejects(data, "antennas.override[1].index")


def test_override_must_stay_consistent() -> None:
    rejects(doc(antennas__override=[{"index": 1, "d_min": 20.0}]), "antennas.override[0].d_max")


def test_node_tables_override_defaults() -> None:
    sc = parse_scenario(doc(base__r_max=40.0, agent__v_max=0.8, agent__delta=0.5), SRC)
    assert sc.nodes[0].r_max == 40.0 and sc.nodes[0].d_max == pytest.approx(40.0 * 16 / 24)
    assert sc.nodes[-1].v_max == 0.8 and sc.nodes[-1].d_max == pytest.approx(12.0)


# -- antennas, route, obstacles, gain ------------------------------------------------------


def test_explicit_positions() -> None:
    pts = [[5.0, 0.0], [10.0, 0.0], [15.0, 0.0]]
    sc = parse_scenario(doc(antennas__init="explicit", antennas__positions=pts), SRC)
    assert sc.antenna_positions == ((5.0, 0.0), (10.0, 0.0), (15.0, 0.0))
    pos = initial_positions(sc)
    assert pos.tolist() == [[0.0, 0.0], *pts, [10.0, 10.0]]


def test_explicit_positions_count_mismatch() -> None:
    rejects(
        doc(antennas__init="explicit", antennas__positions=[[5.0, 0.0], [10.0, 0.0]]),
        "antennas.positions",
        "3",
        "2",
    )


def test_explicit_positions_missing_or_malformed() -> None:
    rejects(doc(antennas__init="explicit"), "antennas.positions", "missing")
    rejects(
        doc(antennas__init="explicit", antennas__positions=[[5.0, 0.0], [1.0], [2, 2]]),
        "antennas.positions[1]",
    )


def test_positions_need_explicit_init() -> None:
    rejects(doc(antennas__positions=[[5.0, 0.0]] * 3), "antennas.positions", "explicit")


def test_route_must_end_with_a_goal() -> None:
    rejects(doc(agent__route=[{"goal": [0, 50]}, {"via": [10, 10]}]), "agent.route", "goal")
    rejects(doc(agent__route=[]), "agent.route", "at least one goal")
    rejects(doc(agent__route=[{"goal": [0, 1], "via": [1, 1]}]), "agent.route[0].goal")
    rejects(doc(agent__route=[{"goal": [0, "y"]}]), "agent.route[0].goal")
    sc = parse_scenario(doc(agent__route=[{"via": [0, 5]}, {"goal": [0, 9]}]), SRC)
    assert [(w.kind, w.pos) for w in sc.agent.route] == [("via", (0.0, 5.0)), ("goal", (0.0, 9.0))]


def test_obstacles_segments_and_polylines() -> None:
    sc = parse_scenario(
        doc(
            obstacles=[
                {"segment": [[0, 0], [1, 0]]},
                {"polyline": [[0, 5], [5, 5], [5, 0]]},
            ]
        ),
        SRC,
    )
    assert sc.obstacles == ((0.0, 0.0, 1.0, 0.0), (0.0, 5.0, 5.0, 5.0), (5.0, 5.0, 5.0, 0.0))
    rejects(doc(obstacles=[{"segment": [[0, 0], [1, 0], [2, 0]]}]), "obstacles[0].segment")
    rejects(doc(obstacles=[{"segment": [[0, 0]]}]), "obstacles[0].segment")
    rejects(doc(obstacles=[{}]), "obstacles[0].segment")
    rejects(
        doc(obstacles=[{"segment": [[0, 0], [1, 0]], "polyline": [[0, 0], [1, 0]]}]),
        "obstacles[0].segment",
    )


@pytest.mark.parametrize(("gain", "T"), [(4.0, 0.3), (2.0, 0.5), (1.0, 1.0), (10.0, 0.2)])
def test_unstable_clik_gain_is_rejected(gain: float, T: float) -> None:
    rejects(doc(gain=gain, T=T), "gain", "< 1")


def test_stable_clik_gain_is_accepted() -> None:
    sc = parse_scenario(doc(gain=3.0, T=0.33), SRC)
    assert sc.gain * sc.T < 1.0


# -- files ---------------------------------------------------------------------------------


def test_load_from_file(tmp_path: Path) -> None:
    f = tmp_path / "mine.toml"
    f.write_text(MINIMAL_TOML)
    sc = load_scenario(f)
    assert sc == parse_scenario(doc(), str(f))
    assert load_scenario(str(f)) == sc


def test_file_errors_name_the_file_and_field(tmp_path: Path) -> None:
    f = tmp_path / "typo.toml"
    f.write_text(MINIMAL_TOML.replace("start = [10.0, 10.0]", "strat = [10.0, 10.0]"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert info.value.field == "agent.start"
    assert str(f) in str(info.value) and "'agent.start'" in str(info.value)


def test_bad_toml_syntax(tmp_path: Path) -> None:
    f = tmp_path / "broken.toml"
    f.write_text(MINIMAL_TOML.replace("T = 0.3", "T = = 0.3"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert info.value.field == "<file>"
    assert str(f) in str(info.value) and "TOML" in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert info.value.field == "<file>"
    assert str(f) in str(info.value) and "not found" in str(info.value)


def test_unknown_builtin_lists_the_builtins() -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("no-such-scenario")
    assert "no-such-scenario" in str(info.value)
    assert all(n in str(info.value) for n in builtin_names())


# -- every problem at once ----------------------------------------------------------------


def problems_of(data: dict[str, Any]) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, SRC)
    err = info.value
    assert (err.field, err.expected) == err.problems[0]
    return err.problems


def test_three_independent_mistakes_are_reported_together(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(
        MINIMAL_TOML.replace("T = 0.3", "T = -0.3")
        .replace("count = 3", 'count = "3"')
        .replace('kind = "robot"', 'kind = "drone"')
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    err = info.value
    assert [field for field, _ in err.problems] == ["antennas.count", "agent.kind", "T"]
    assert (err.source, err.field) == (str(f), "antennas.count")
    lines = str(err).splitlines()
    assert lines[0] == f"{f}: 3 problems:"
    assert lines[1:] == [
        "  field 'antennas.count': expected an integer, got '3'",
        "  field 'agent.kind': expected one of robot, human, got 'drone'",
        "  field 'T': expected a number > 0.0, got -0.3",
    ]


def test_misspelt_required_key_names_both_spellings(tmp_path: Path) -> None:
    f = tmp_path / "typo.toml"
    f.write_text(MINIMAL_TOML.replace("d_min = 6.0", "dmin = 6.0"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert info.value.problems == [
        ("defaults.d_min", "required field is missing (is 'dmin' a misspelling of it?)"),
        ("defaults.dmin", "unknown field; did you mean 'd_min'?"),
    ]
    assert "'defaults.dmin'" in str(info.value) and "'defaults.d_min'" in str(info.value)


def test_a_single_mistake_keeps_the_one_line_message() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc(T=-0.3), SRC)
    err = info.value
    assert str(err) == "x.toml: field 'T': expected a number > 0.0, got -0.3"
    assert err.problems == [("T", "expected a number > 0.0, got -0.3")]


def test_scenario_error_api() -> None:
    one = ScenarioError("a.toml", "x", "bad")
    assert (one.source, one.field, one.expected, one.problems) == ("a.toml", "x", "bad",
                                                                    [("x", "bad")])
    assert str(one) == "a.toml: field 'x': bad"
    assert str(ScenarioError.from_problems("a.toml", [("x", "bad")])) == str(one)
    two = ScenarioError.from_problems("a.toml", [("x", "bad"), ("y.z", "worse")])
    assert isinstance(two, ValueError) and (two.field, two.expected) == ("x", "bad")
    assert str(two) == "a.toml: 2 problems:\n  field 'x': bad\n  field 'y.z': worse"
    with pytest.raises(ValueError, match="at least one"):
        ScenarioError.from_problems("a.toml", [])


def test_unknown_key_message() -> None:
    assert unknown_key_message("dmin", ["r_max", "d_max", "d_min"]) == (
        "unknown field; did you mean 'd_min'?")
    assert unknown_key_message("t", ["T", "seed"]) == "unknown field; did you mean 'T'?"
    assert unknown_key_message("colour", ["seed", "T"]) == (
        "unknown field; expected one of T, seed")
    assert unknown_key_message("clok", ("clock", "speed"), noun="option") == (
        "unknown option; did you mean 'clock'?")


def test_unknown_keys_get_a_did_you_mean_or_the_choices() -> None:
    assert problems_of(doc(defaults__v_maxx=1.0, defaults__rmax=2.0)) == [
        ("defaults.rmax", "unknown field; did you mean 'r_max'?"),
        ("defaults.v_maxx", "unknown field; did you mean 'v_max'?"),
    ]
    assert problems_of(doc(agent__route=[{"goal": [0, 50], "tolerance": 1}])) == [
        ("agent.route[0].tolerance", "unknown field; expected one of goal, via")]


def test_bad_points_route_entries_and_obstacles_are_all_reported() -> None:
    data = doc(
        antennas__init="explicit",
        antennas__positions=[[5.0, "a"], [1.0], [2.0, 2.0]],
        agent__route=[{"goal": [0, "y"]}, {"goal": [0, 1], "via": [1, 1]}, {"goal": [0, 9]}],
        obstacles=[{"segment": [[0, 0]]}, {}, {"polyline": [[0, 0], [1, math.nan]]}],
    )
    assert [field for field, _ in problems_of(data)] == [
        "antennas.positions[0]",
        "antennas.positions[1]",
        "agent.route[0].goal",
        "agent.route[1].goal",
        "obstacles[0].segment",
        "obstacles[1].segment",
        "obstacles[2].polyline[1]",
    ]


def test_a_bad_limit_is_reported_once_not_by_every_node_inheriting_it() -> None:
    """The d_min < d_max <= r_max check needs all three: without r_max it is skipped, and a
    contradiction in [defaults] is not repeated for base, antennas and agent."""
    assert problems_of(doc(defaults__r_max=..., defaults__d_min=20.0)) == [
        ("defaults.r_max", "required field is missing")]
    assert [f for f, _ in problems_of(doc(defaults__d_min=20.0))] == ["defaults.d_max"]
    assert [f for f, _ in problems_of(doc(defaults__r_max="24", base__r_max=-1.0))] == [
        "defaults.r_max", "base.r_max"]


def test_checks_that_need_the_antenna_count_wait_for_a_usable_one() -> None:
    data = doc(antennas__count="3", antennas__init="explicit",
               antennas__positions=[[5.0, 0.0]], antennas__override=[{"index": 9, "v_max": 0}])
    assert problems_of(data) == [
        ("antennas.count", "expected an integer, got '3'"),
        ("antennas.override[0].v_max", "expected a number > 0.0, got 0"),
    ]


def test_a_missing_table_is_one_problem() -> None:
    assert problems_of(doc(defaults=...)) == [("defaults", "required field is missing")]
    assert problems_of(doc(agent=[1])) == [("agent", "expected a table")]
    # an entry that is not a table is one problem, not also one for its missing goal/segment
    assert problems_of(doc(agent__route=[1, {"goal": [0, 9]}], obstacles=[{"segment": 2}, 3])) == [
        ("agent.route[0]", "expected a table"),
        ("obstacles[1]", "expected a table"),  # found as the array is read, as before
        ("obstacles[0].segment", "expected a list of at least 2 [x, y] points"),
    ]


# Every key of every built-in scenario, removed or misspelt, must be refused by name.
OPTIONAL = {"seed", "gain", "linger", "antennas.init", "antennas.square", "antennas.center",
            "agent.v_max", "agent.clearance", "agent.goal_tolerance", "agent.via_tolerance",
            "obstacles"}
# Absent, these break a rule of their own rather than being reported as missing.
OWN_RULE = {"agent.route", "agent.route[].goal", "agent.route[].via", "obstacles[].segment",
            "obstacles[].polyline"}


def key_paths(table: dict[str, Any], prefix: tuple[str | int, ...] = ()
              ) -> Iterator[tuple[str | int, ...]]:
    for key, value in table.items():
        yield (*prefix, key)
        items = [value] if isinstance(value, dict) else value if isinstance(value, list) else []
        for i, item in enumerate(items):
            if isinstance(item, dict):
                yield from key_paths(item, (*prefix, key) if item is value else (*prefix, key, i))


def dotted(steps: tuple[str | int, ...]) -> str:
    return "".join(f"[{s}]" if isinstance(s, int) else f".{s}" for s in steps).lstrip(".")


def builtin_doc(name: str) -> dict[str, Any]:
    with (BUILTIN_DIR / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)


BUILTIN_KEYS = [(name, steps) for name in builtin_names() for steps in key_paths(builtin_doc(name))]
BUILTIN_IDS = [f"{name}:{dotted(steps)}" for name, steps in BUILTIN_KEYS]


def parent_of(data: dict[str, Any], steps: tuple[str | int, ...]) -> dict[str, Any]:
    t: Any = data
    for s in steps[:-1]:
        t = t[s]
    assert isinstance(t, dict)
    return t


@pytest.mark.parametrize(("name", "steps"), BUILTIN_KEYS, ids=BUILTIN_IDS)
def test_removing_any_key_of_a_builtin_is_refused_by_name(
        name: str, steps: tuple[str | int, ...]) -> None:
    data = builtin_doc(name)
    del parent_of(data, steps)[steps[-1]]
    path, kind = dotted(steps), re.sub(r"\[\d+\]", "[]", dotted(steps))
    if kind in OPTIONAL:
        parse_scenario(data, SRC)  # its default takes its place
        return
    problems = problems_of(data)
    if kind in OWN_RULE:  # e.g. an empty route entry, reported at its goal, naming via
        parent, leaf = path.rpartition(".")[0], str(steps[-1])
        assert len(problems) == 1
        assert problems[0][0].startswith(parent) and leaf in problems[0][1], problems
    else:
        assert problems == [(path, "required field is missing")]


@pytest.mark.parametrize(("name", "steps"), BUILTIN_KEYS, ids=BUILTIN_IDS)
def test_misspelling_any_key_of_a_builtin_is_refused_naming_both(
        name: str, steps: tuple[str | int, ...]) -> None:
    data = builtin_doc(name)
    parent, key = parent_of(data, steps), str(steps[-1])
    typo = key + key[-1]
    parent[typo] = parent.pop(key)
    path, kind = dotted(steps), re.sub(r"\[\d+\]", "[]", dotted(steps))
    problems = problems_of(data)
    assert (f"{path}{key[-1]}", f"unknown field; did you mean '{key}'?") in problems
    assert len(problems) == (1 if kind in OPTIONAL else 2), problems
    if kind not in OPTIONAL | OWN_RULE:
        assert (path, f"required field is missing (is '{typo}' a misspelling of it?)") in problems


VALID_KEYS = {str(steps[-1]) for _, steps in BUILTIN_KEYS} | {
    "linger", "delta", "positions", "center", "override", "index", "goal_tolerance",
    "via_tolerance", "polyline", "via", "goal", "square", "seed", "gain"}


@given(
    st.sampled_from(BUILTIN_KEYS),
    st.text("abcdefghijklmnopqrstuvwxyz_TX0", min_size=1, max_size=12),
)
def test_any_renamed_key_is_reported_as_unknown(
        key: tuple[str, tuple[str | int, ...]], new_name: str) -> None:
    name, steps = key
    assume(new_name not in VALID_KEYS)
    data = builtin_doc(name)
    parent = parent_of(data, steps)
    parent[new_name] = parent.pop(str(steps[-1]))
    bad_path = dotted((*steps[:-1], new_name))
    assert any(f == bad_path and e.startswith("unknown field")
               for f, e in problems_of(data)), bad_path


# -- initial positions (Section 4) ---------------------------------------------------------

PAPER_BUILTINS = [n for n in builtin_names() if load_scenario(n).antenna_init == "paper"]


def _check_placement(sc: Scenario, pos: np.ndarray) -> None:
    n = sc.n_antennas
    assert pos.shape == (n + 2, 2)
    assert tuple(pos[0]) == sc.base and tuple(pos[-1]) == sc.agent.start
    r_max = np.array([s.r_max for s in sc.nodes])
    d_min = np.array([s.d_min for s in sc.nodes])
    assert len(greedy_chain(pos, r_max)) == n  # the virtual chain is formed
    half = sc.init_square / 2
    assert np.all(np.abs(pos[1:-1] - np.asarray(sc.init_center)) <= half)
    for i, j in itertools.combinations(range(n + 2), 2):
        if i == 0 and j == n + 1:
            continue  # base and agent are given, not drawn
        assert math.dist(pos[i], pos[j]) >= max(d_min[i], d_min[j]), (i, j)
    if sc.obstacles:
        d = point_segment_distances(pos[1:-1], as_segment_array(sc.obstacles))
        assert np.all(d.min(axis=1) >= d_min[1:-1])


@pytest.mark.parametrize("name", PAPER_BUILTINS)
def test_paper_initialisation_forms_a_chain_and_keeps_d_min(name: str) -> None:
    sc = load_scenario(name)
    for seed in (None, 0, 1, 2, 7):
        _check_placement(sc, initial_positions(sc, seed))


@pytest.mark.parametrize("name", PAPER_BUILTINS)
def test_paper_initialisation_is_deterministic_per_seed(name: str) -> None:
    sc = load_scenario(name)
    assert np.array_equal(initial_positions(sc, 3), initial_positions(sc, 3))
    assert np.array_equal(initial_positions(sc), initial_positions(sc, sc.seed))
    assert np.array_equal(initial_positions(sc.with_seed(5)), initial_positions(sc, 5))
    assert not np.array_equal(initial_positions(sc, 3), initial_positions(sc, 4))
    draws = {initial_positions(sc, s).tobytes() for s in range(6)}
    assert len(draws) == 6


def test_paper_initialisation_with_walls_near_the_base() -> None:
    walls = [{"segment": [[-25, 8], [25, 8]]}, {"segment": [[-8, -25], [-8, 25]]}]
    sc = parse_scenario(doc(obstacles=walls, agent__start=[10.0, -5.0]), SRC)
    for seed in range(5):
        _check_placement(sc, initial_positions(sc, seed))


def test_impossible_initialisation_raises_naming_the_file(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(initial, "MAX_DRAWS", 200)  # keep the failing search short
    sc = parse_scenario(doc(antennas__square=2.0), SRC)  # 3 bodies 6 m apart in a 2 m box
    with pytest.raises(InitialisationError, match=SRC):
        initial_positions(sc, 0)
