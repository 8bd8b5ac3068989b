"""Scenario files (TOML) -> validated, resolved dataclasses.

A scenario is refused before anything runs: every wrong, missing or unknown field raises
ScenarioError naming the file, the field path and what was expected.  Built-in scenarios live
in manet_mesh/scenarios/*.toml; a user passes a name or a path to their own file.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from manet_mesh.geometry import Segment

Vec = tuple[float, float]
BUILTIN_DIR = Path(__file__).parent / "scenarios"


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message names file, field and expectation."""

    def __init__(self, source: str, field: str, expected: str) -> None:
        super().__init__(f"{source}: field '{field}': {expected}")
        self.source, self.field, self.expected = source, field, expected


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


class _Fields:
    """Typed access to one TOML table that remembers what was read, to reject unknown keys."""

    def __init__(self, source: str, table: Any, path: str) -> None:
        if not isinstance(table, dict):
            raise ScenarioError(source, path or "<top>", "expected a table")
        self.source, self.table, self.path, self.seen = source, table, path, set[str]()

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def err(self, key: str, expected: str) -> ScenarioError:
        return ScenarioError(self.source, self._name(key), expected)

    def has(self, key: str) -> bool:
        return key in self.table

    def raw(self, key: str, default: Any = ...) -> Any:
        self.seen.add(key)
        if key not in self.table:
            if default is ...:
                raise self.err(key, "required field is missing")
            return default
        return self.table[key]

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, strict_lo: bool = False) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.err(key, f"expected a finite number, got {v!r}")
        if lo is not None and (v <= lo if strict_lo else v < lo):
            raise self.err(key, f"expected a number {'>' if strict_lo else '>='} {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.err(key, f"expected a number <= {hi}, got {v}")
        return float(v)

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"expected an integer, got {v!r}")
        if lo is not None and v < lo:
            raise self.err(key, f"expected an integer >= {lo}, got {v}")
        return v

    def string(self, key: str, default: Any = ..., *, choices: tuple[str, ...] = ()) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.err(key, f"expected a string, got {v!r}")
        if choices and v not in choices:
            raise self.err(key, f"expected one of {', '.join(choices)}, got {v!r}")
        return v

    def point(self, key: str, default: Any = ...) -> Vec:
        return as_point(self.source, self._name(key), self.raw(key, default))

    def points(self, key: str, *, min_len: int = 0) -> tuple[Vec, ...]:
        v = self.raw(key)
        if not isinstance(v, list) or len(v) < min_len:
            raise self.err(key, f"expected a list of at least {min_len} [x, y] points")
        return tuple(as_point(self.source, f"{self._name(key)}[{i}]", p) for i, p in enumerate(v))

    def table_list(self, key: str) -> list[_Fields]:
        v = self.raw(key, [])
        if not isinstance(v, list):
            raise self.err(key, "expected an array of tables")
        return [_Fields(self.source, t, f"{self._name(key)}[{i}]") for i, t in enumerate(v)]

    def sub(self, key: str, *, required: bool = True) -> _Fields:
        return _Fields(self.source, self.raw(key) if required else self.raw(key, {}),
                       self._name(key))

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.seen)
        if unknown:
            raise self.err(unknown[0], "unknown field (check its spelling)")


def as_point(source: str, field: str, v: Any) -> Vec:
    if (
        not isinstance(v, list) or len(v) != 2
        or any(isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c)
               for c in v)
    ):
        raise ScenarioError(source, field, f"expected a point [x, y] of finite numbers, got {v!r}")
    return float(v[0]), float(v[1])


def _limits(f: _Fields, base: dict[str, float] | None) -> dict[str, float]:
    """r_max, d_max (or delta), d_min, v_max of a node table, falling back to `base`."""
    dflt: dict[str, Any] = base or {}
    r_max = f.number("r_max", dflt.get("r_max", ...), lo=0.0, strict_lo=True)
    if f.has("d_max") and f.has("delta"):
        raise f.err("delta", "give either d_max or delta, not both")
    if f.has("delta"):
        delta = f.number("delta", lo=0.0, hi=1.0, strict_lo=True)
        if delta >= 1.0:
            raise f.err("delta", f"expected 0 < delta < 1, got {delta}")
        d_max = (1.0 - delta) * r_max
    elif f.has("d_max") or "d_max" not in dflt:
        d_max = f.number("d_max", lo=0.0, strict_lo=True)
    else:  # inherit Delta, not the absolute radius, when only r_max is overridden
        d_max = dflt["d_max"] / dflt["r_max"] * r_max
    d_min = f.number("d_min", dflt.get("d_min", ...), lo=0.0, strict_lo=True)
    v_max = f.number("v_max", dflt.get("v_max", ...), lo=0.0, strict_lo=True)
    if not d_min < d_max <= r_max:
        raise f.err("d_max", f"expected d_min < d_max <= r_max, got d_min={d_min}, "
                             f"d_max={d_max}, r_max={r_max}")
    return {"r_max": r_max, "d_max": d_max, "d_min": d_min, "v_max": v_max}


def _obstacles(top: _Fields) -> tuple[Segment, ...]:
    segs: list[Segment] = []
    for ob in top.table_list("obstacles"):
        if ob.has("segment") == ob.has("polyline"):
            raise ob.err("segment", "each obstacle needs exactly one of segment or polyline")
        pts = ob.points("segment", min_len=2) if ob.has("segment") else ob.points(
            "polyline", min_len=2)
        if ob.has("segment") and len(pts) != 2:
            raise ob.err("segment", "expected exactly two points [[x1, y1], [x2, y2]]")
        ob.done()
        segs.extend((a[0], a[1], b[0], b[1]) for a, b in itertools.pairwise(pts))
    return tuple(segs)


def _agent(top: _Fields, defaults: dict[str, float]) -> tuple[AgentSpec, dict[str, float]]:
    ag = top.sub("agent")
    kind = ag.string("kind", choices=("robot", "human"))
    limits = _limits(ag, {**defaults, "v_max": 1.0})
    route: list[Waypoint] = []
    for i, w in enumerate(ag.table_list("route")):
        if w.has("goal") == w.has("via"):
            raise w.err("goal", "each route entry needs exactly one of goal = [x, y] "
                                "or via = [x, y]")
        wk: Literal["goal", "via"] = "goal" if w.has("goal") else "via"
        route.append(Waypoint(w.point(wk), wk))
        w.done()
        del i
    if not route:
        raise ag.err("route", "expected at least one goal, e.g. route = [{ goal = [0, 110] }]")
    if route[-1].kind != "goal":
        raise ag.err("route", "the last route entry must be a goal, not a via-point")
    spec = AgentSpec(
        kind="robot" if kind == "robot" else "human",
        start=ag.point("start"),
        clearance=ag.number("clearance", 10.0, lo=0.0),
        goal_tolerance=ag.number("goal_tolerance", 1.0, lo=0.0, strict_lo=True),
        via_tolerance=ag.number("via_tolerance", 2.0, lo=0.0, strict_lo=True),
        route=tuple(route),
    )
    ag.done()
    return spec, limits


def parse_scenario(data: dict[str, Any], source: str) -> Scenario:
    """Validate a decoded TOML document and resolve defaults and overrides."""
    top = _Fields(source, data, "")
    name = top.string("name")
    dflt = top.sub("defaults")
    defaults = _limits(dflt, None)
    dflt.done()
    base_t = top.sub("base")
    base = base_t.point("position")
    base_limits = _limits(base_t, {**defaults, "v_max": defaults["v_max"]})
    base_t.done()
    ant = top.sub("antennas")
    count = ant.integer("count", lo=1)
    init = ant.string("init", "paper", choices=("paper", "explicit"))
    positions: tuple[Vec, ...] = ()
    if init == "explicit":
        positions = ant.points("positions")
        if len(positions) != count:
            raise ant.err("positions", f"expected {count} points (antennas.count), "
                                       f"got {len(positions)}")
    elif ant.has("positions"):
        raise ant.err("positions", "only allowed with init = \"explicit\"")
    square = ant.number("square", 50.0, lo=0.0, strict_lo=True)
    center = ant.point("center", [0.0, 0.0])
    per_antenna = [dict(defaults) for _ in range(count)]
    overridden: set[int] = set()
    for ov in ant.table_list("override"):
        idx = ov.integer("index", lo=1)
        if idx > count:
            raise ov.err("index", f"expected an antenna index 1..{count}, got {idx}")
        if idx in overridden:
            raise ov.err("index", f"antenna {idx} is overridden twice; merge the two tables")
        overridden.add(idx)
        per_antenna[idx - 1] = _limits(ov, defaults)
        ov.done()
    ant.done()
    agent, agent_limits = _agent(top, defaults)
    nodes = (
        NodeSpec("base", "base", **base_limits),
        *(NodeSpec(f"antenna-{i + 1}", "antenna", **lim) for i, lim in enumerate(per_antenna)),
        NodeSpec("agent", "agent", **agent_limits),
    )
    T = top.number("T", lo=0.0, strict_lo=True)
    scenario = Scenario(
        name=name,
        source=source,
        seed=top.integer("seed", 0, lo=0),
        duration=top.number("duration", lo=0.0, strict_lo=True),
        T=T,
        gain=top.number("gain", 0.5, lo=0.0, strict_lo=True),
        linger=top.number("linger", 5.0, lo=0.0),
        nodes=nodes,
        base=base,
        antenna_init=init,  # type: ignore[arg-type]
        antenna_positions=positions,
        init_square=square,
        init_center=center,
        agent=agent,
        obstacles=_obstacles(top),
    )
    if scenario.gain * T >= 1.0:
        raise top.err("gain", f"gain * T must be < 1 for a stable discrete CLIK, got "
                              f"{scenario.gain} * {T}")
    top.done()
    return scenario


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
