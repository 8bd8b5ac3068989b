"""Scenario files (TOML) -> validated, resolved dataclasses.

A scenario is refused before anything runs, with every mistake in the file at once: each wrong,
missing or unknown field is one problem naming the field path and what was expected, and all of
a file's problems go into one ScenarioError naming the file, so the user fixes them in one
round instead of one per run.  Checking goes on past a bad field; only a check built on a value
that is already known to be bad is skipped, since it could only repeat that mistake.  Built-in
scenarios live in manet_mesh/scenarios/*.toml; a user passes a name or a path to their own file.
"""

from __future__ import annotations

import itertools
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, TypeVar

from manet_mesh.geometry import Segment
from manet_mesh.tomlfields import Fields, Problem, Vec, point_problem

BUILTIN_DIR = Path(__file__).parent / "scenarios"
_V = TypeVar("_V")


class ScenarioError(ValueError):
    """An input file that cannot be used: one or more problems, each a field and expectation.

    `field` and `expected` are those of the first problem, so code written when there was only
    ever one keeps working; `problems` holds them all, in the order they were found.
    """

    def __init__(self, source: str, field: str, expected: str, *,
                 problems: Sequence[Problem] = ()) -> None:
        self.source, self.field, self.expected = source, field, expected
        self.problems: list[Problem] = list(problems) or [(field, expected)]
        if len(self.problems) == 1:
            message = f"{source}: field '{field}': {expected}"
        else:
            message = f"{source}: {len(self.problems)} problems:" + "".join(
                f"\n  field '{f}': {e}" for f, e in self.problems)
        super().__init__(message)

    @classmethod
    def from_problems(cls, source: str, problems: Sequence[Problem]) -> ScenarioError:
        """One error for all of a file's problems (at least one), for any loader to raise."""
        if not problems:
            raise ValueError("a ScenarioError needs at least one problem")
        field, expected = problems[0]
        return cls(source, field, expected, problems=problems)


@dataclass(frozen=True)
class NodeSpec:
    """Radio and motion limits of one node (eq. 10: d_max = (1 - Delta) r_max)."""

    name: str  # base | antenna-<i> | agent
    kind: Literal["base", "antenna", "agent"]
    r_max: float  # radio range [m]
    d_max: float  # comfort-zone outer radius [m]
    d_min: float  # minimum distance to any other body [m]
    v_max: float  # speed limit [m/s]


@dataclass(frozen=True)
class Waypoint:
    pos: Vec  # [m]
    kind: Literal["goal", "via"]


@dataclass(frozen=True)
class AgentSpec:
    kind: Literal["robot", "human"]
    start: Vec  # [m]
    clearance: float  # minimum distance to walls [m]
    goal_tolerance: float  # a goal is reached within this distance [m]
    via_tolerance: float  # a via-point is passed within this distance [m]
    route: tuple[Waypoint, ...]


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str  # file the scenario came from
    seed: int
    duration: float  # maximum sim time [s]
    T: float  # control period [s]
    gain: float  # CLIK gain Lambda for every task [1/s]
    linger: float  # sim time kept after the last goal is reached [s]
    nodes: tuple[NodeSpec, ...]  # base, antenna-1..n, agent (the paper's indices 0..n+1)
    base: Vec  # [m]
    antenna_init: Literal["paper", "explicit"]
    antenna_positions: tuple[Vec, ...]  # explicit initial positions (empty for "paper") [m]
    init_square: float  # side of the paper's uniform initialisation square [m]
    init_center: Vec  # its centre [m]
    agent: AgentSpec
    obstacles: tuple[Segment, ...]  # wall segments [m]

    @property
    def n_antennas(self) -> int:
        return len(self.nodes) - 2

    def with_seed(self, seed: int) -> Scenario:
        return replace(self, seed=seed)

    def to_record(self) -> dict[str, Any]:
        """The /scenario record of run log v1."""
        return {
            "name": self.name,
            "seed": self.seed,
            "T": self.T,
            "nodes": [
                {"name": n.name, "kind": n.kind, "r_max": n.r_max, "d_max": n.d_max,
                 "d_min": n.d_min, "v_max": n.v_max}
                for n in self.nodes
            ],
            "obstacles": [{"segment": [[s[0], s[1]], [s[2], s[3]]]} for s in self.obstacles],
            "agent": {
                "kind": self.agent.kind,
                "goals": [{"pos": list(w.pos), "kind": w.kind} for w in self.agent.route],
                "clearance": self.agent.clearance,
                "goal_tolerance": self.agent.goal_tolerance,
                "via_tolerance": self.agent.via_tolerance,
            },
        }


def as_point(source: str, field: str, v: Any) -> Vec:
    """`v` as a point, for a caller that wants the first problem raised at once."""
    why = point_problem(v)
    if why is not None:
        raise ScenarioError(source, field, why)
    return float(v[0]), float(v[1])


def _sure(value: _V | None) -> _V:
    """A value parsed with no problem recorded in the file, which is therefore not None."""
    if value is None:
        raise AssertionError("a value is unusable but no problem was recorded")
    return value


Limits = dict[str, float | None]  # r_max, d_max, d_min, v_max; None: unusable (reported)
_NO_LIMITS: Limits = dict.fromkeys(("r_max", "d_max", "d_min", "v_max"))


def _limits(f: Fields, base: Limits | None) -> Limits:
    """r_max, d_max (or delta), d_min, v_max of a node table, falling back to `base`.

    When they contradict each other all four are unusable: a table that inherits them must
    not report the same contradiction again."""
    dflt: Limits = base or {}
    r_max = f.number("r_max", dflt.get("r_max", ...), lo=0.0, strict_lo=True)
    d_max: float | None = None
    if f.has("d_max") and f.has("delta"):
        f.problem("delta", "give either d_max or delta, not both")
    elif f.has("delta"):
        delta = f.number("delta", lo=0.0, hi=1.0, strict_lo=True)
        if delta is not None and delta >= 1.0:
            f.problem("delta", f"expected 0 < delta < 1, got {delta}")
        elif delta is not None and r_max is not None:
            d_max = (1.0 - delta) * r_max
    elif f.has("d_max") or "d_max" not in dflt:
        d_max = f.number("d_max", lo=0.0, strict_lo=True)
    else:  # inherit Delta, not the absolute radius, when only r_max is overridden
        base_d, base_r = dflt["d_max"], dflt["r_max"]
        if base_d is not None and base_r is not None and r_max is not None:
            d_max = base_d / base_r * r_max
    d_min = f.number("d_min", dflt.get("d_min", ...), lo=0.0, strict_lo=True)
    v_max = f.number("v_max", dflt.get("v_max", ...), lo=0.0, strict_lo=True)
    if r_max is not None and d_max is not None and d_min is not None and not (
            d_min < d_max <= r_max):
        f.problem("d_max", f"expected d_min < d_max <= r_max, got d_min={d_min}, "
                           f"d_max={d_max}, r_max={r_max}")
        return dict(_NO_LIMITS)
    return {"r_max": r_max, "d_max": d_max, "d_min": d_min, "v_max": v_max}


def _node(name: str, kind: Literal["base", "antenna", "agent"], limits: Limits) -> NodeSpec:
    return NodeSpec(name, kind, **{k: _sure(v) for k, v in limits.items()})


def _obstacles(top: Fields) -> tuple[Segment, ...] | None:
    """The wall segments, or None if any obstacle is unusable."""
    tables = top.table_list("obstacles")
    if tables is None:
        return None
    segs: list[Segment] = []
    usable = True
    for ob in tables:
        pts: tuple[Vec, ...] | None = None
        if ob.has("segment") == ob.has("polyline"):
            ob.problem("segment", "each obstacle needs exactly one of segment or polyline")
        elif ob.has("segment"):
            pts = ob.points("segment", min_len=2)
            if pts is not None and len(pts) != 2:
                ob.problem("segment", "expected exactly two points [[x1, y1], [x2, y2]]")
                pts = None
        else:
            pts = ob.points("polyline", min_len=2)
        ob.done()
        if pts is None:
            usable = False
        else:
            segs.extend((a[0], a[1], b[0], b[1]) for a, b in itertools.pairwise(pts))
    return tuple(segs) if usable else None


def _route(ag: Fields) -> tuple[Waypoint, ...] | None:
    """The agent's waypoints, or None if any entry is unusable."""
    entries = ag.table_list("route")
    if entries is None:
        return None
    route: list[Waypoint] = []
    last: str | None = None  # kind of the last entry, None when it has none
    for w in entries:
        last = None
        if w.has("goal") == w.has("via"):
            w.problem("goal", "each route entry needs exactly one of goal = [x, y] "
                              "or via = [x, y]")
        else:
            wk: Literal["goal", "via"] = "goal" if w.has("goal") else "via"
            last, pos = wk, w.point(wk)
            if pos is not None:
                route.append(Waypoint(pos, wk))
        w.done()
    if not entries:
        ag.problem("route", "expected at least one goal, e.g. route = [{ goal = [0, 110] }]")
    elif last == "via":
        ag.problem("route", "the last route entry must be a goal, not a via-point")
    return tuple(route) if len(route) == len(entries) else None


def _agent(top: Fields, defaults: Limits) -> tuple[AgentSpec | None, Limits]:
    ag = top.sub("agent")
    kind = ag.string("kind", choices=("robot", "human"))
    limits = _limits(ag, {**defaults, "v_max": 1.0})
    route = _route(ag)
    start = ag.point("start")
    clearance = ag.number("clearance", 10.0, lo=0.0)
    goal_tolerance = ag.number("goal_tolerance", 1.0, lo=0.0, strict_lo=True)
    via_tolerance = ag.number("via_tolerance", 2.0, lo=0.0, strict_lo=True)
    ag.done()
    if (kind is None or route is None or start is None or clearance is None
            or goal_tolerance is None or via_tolerance is None):
        return None, limits
    spec = AgentSpec(
        kind="robot" if kind == "robot" else "human",
        start=start,
        clearance=clearance,
        goal_tolerance=goal_tolerance,
        via_tolerance=via_tolerance,
        route=route,
    )
    return spec, limits


def parse_scenario(data: dict[str, Any], source: str) -> Scenario:
    """Validate a decoded TOML document and resolve defaults and overrides; a ScenarioError
    lists every problem found."""
    problems: list[Problem] = []
    top = Fields(problems, data, "")
    name = top.string("name")
    dflt = top.sub("defaults")
    defaults = _limits(dflt, None)
    dflt.done()
    base_t = top.sub("base")
    base = base_t.point("position")
    base_limits = _limits(base_t, defaults)
    base_t.done()
    ant = top.sub("antennas")
    count = ant.integer("count", lo=1)
    init = ant.string("init", "paper", choices=("paper", "explicit"))
    positions: tuple[Vec, ...] | None = ()
    if init == "explicit":
        positions = ant.points("positions")
        if positions is not None and count is not None and len(positions) != count:
            ant.problem("positions", f"expected {count} points (antennas.count), "
                                     f"got {len(positions)}")
    elif ant.has("positions") and init is not None:
        ant.problem("positions", "only allowed with init = \"explicit\"")
    square = ant.number("square", 50.0, lo=0.0, strict_lo=True)
    center = ant.point("center", [0.0, 0.0])
    per_antenna = [dict(defaults) for _ in range(count or 0)]
    overridden: set[int] = set()
    for ov in ant.table_list("override") or []:
        idx = ov.integer("index", lo=1)
        if idx is not None and count is not None and idx > count:
            ov.problem("index", f"expected an antenna index 1..{count}, got {idx}")
            idx = None
        elif idx is not None and idx in overridden:
            ov.problem("index", f"antenna {idx} is overridden twice; merge the two tables")
            idx = None
        limits = _limits(ov, defaults)  # checked even when the antenna it is for is unknown
        if idx is not None:
            overridden.add(idx)
            if idx <= len(per_antenna):  # per_antenna is empty when count is unusable
                per_antenna[idx - 1] = limits
        ov.done()
    ant.done()
    agent, agent_limits = _agent(top, defaults)
    T = top.number("T", lo=0.0, strict_lo=True)
    seed = top.integer("seed", 0, lo=0)
    duration = top.number("duration", lo=0.0, strict_lo=True)
    gain = top.number("gain", 0.5, lo=0.0, strict_lo=True)
    linger = top.number("linger", 5.0, lo=0.0)
    obstacles = _obstacles(top)
    if gain is not None and T is not None and gain * T >= 1.0:
        top.problem("gain", f"gain * T must be < 1 for a stable discrete CLIK, got "
                            f"{gain} * {T}")
    top.done()
    if problems:
        raise ScenarioError.from_problems(source, problems)
    return Scenario(
        name=_sure(name),
        source=source,
        seed=_sure(seed),
        duration=_sure(duration),
        T=_sure(T),
        gain=_sure(gain),
        linger=_sure(linger),
        nodes=(
            _node("base", "base", base_limits),
            *(_node(f"antenna-{i + 1}", "antenna", lim) for i, lim in enumerate(per_antenna)),
            _node("agent", "agent", agent_limits),
        ),
        base=_sure(base),
        antenna_init="explicit" if init == "explicit" else "paper",
        antenna_positions=_sure(positions),
        init_square=_sure(square),
        init_center=_sure(center),
        agent=_sure(agent),
        obstacles=_sure(obstacles),
    )


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a TOML file by path."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = BUILTIN_DIR / f"{name_or_path}.toml"
        if not path.exists():
            raise ScenarioError(str(name_or_path), "<file>",
                                f"no such scenario; built-in ones: {', '.join(builtin_names())}")
    return parse_scenario(read_toml(path), str(path))


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file's document; a missing or unparsable file is a ScenarioError naming it."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(str(path), "<file>", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "<file>", f"not valid TOML: {exc}") from None
