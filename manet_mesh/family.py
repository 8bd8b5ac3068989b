"""A family of scenarios beyond the paper's two, generated from a few parameters (pure).

`manet-mesh scenario KIND [--width W] [--length L] [--antennas N] ... [--out FILE]` writes
one as a scenario file; `deploy/scenarios/` and the built-ins hold the defaults of each kind.
Every kind starts in the same hall (a square room of side `hall`, the base at its centre,
the antennas drawn by the paper's rule in a square that keeps d_min from the hall's walls),
and leaves it through its top wall:

- `u-turn`: up one leg of a corridor, around the free end of a divider wall of `length`,
  down the other leg to a goal at its bottom.  The chain must bend around the wall's end
  (physically with --los, where walls attenuate the radio).
- `zigzag`: a corridor of `width` with `baffles` walls from alternating sides, each leaving
  a `gap`, `spacing` apart; the goal beyond the last one.
- `room`: through a door of width `door` in the hall's top wall into a room of side `room`,
  to a goal in its far corner: the antennas must file through the door (a door narrower than
  2 d_min lets the robot through and no antenna: refused).
- `corridor`: a straight corridor of `length` whose end lies beyond what the antennas can
  bridge ((n + 1) d_max): the robot must rest with the bridge kept.

The other kinds are meant to be completed: one whose route leaves the chain's straight-line
reach ((n + 1) d_max from the base) is refused naming --antennas.  Within it a route may still
need more antennas around its bends (the check's "goals reached" tells).

Units: metres and seconds; the radio and motion limits are the paper's (r_max 24, d_max 16,
d_min 6, v_max 1.5 m/s for antennas, 1 m/s for the robot).  A parameter that makes the
geometry impossible (a gap the robot cannot pass, a corridor no antenna fits in) is refused
naming the flag, before any file is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

KINDS = ("u-turn", "zigzag", "room", "corridor")
R_MAX, D_MAX, D_MIN, V_ANT, V_ROBOT = 24.0, 16.0, 6.0, 1.5, 1.0  # the paper's [m], [m/s]

Point = tuple[float, float]


@dataclass(frozen=True)
class FamilySpec:
    kind: str
    width: float = 20.0  # [m] corridor width
    length: float = 50.0  # [m] u-turn divider, corridor length
    antennas: int = 9  # [1]
    hall: float = 40.0  # [m] side of the starting hall
    clearance: float = 4.0  # [m] the robot's distance to walls
    baffles: int = 3  # zigzag: walls across the corridor [1]
    gap: float = 14.0  # [m] zigzag: the opening each baffle leaves
    spacing: float = 24.0  # [m] zigzag: between baffles
    door: float = 13.0  # [m] room: door width
    room: float = 40.0  # [m] room: side
    seed: int = 1  # the paper's random start
    duration: float | None = None  # [s]; None: from the route's length

    def name(self) -> str:
        base = {"u-turn": "u-turn", "zigzag": "zigzag", "room": "room-door",
                "corridor": "long-corridor"}[self.kind]
        changed = [f"{f.name}-{getattr(self, f.name):g}" for f in fields(self)
                   if f.name not in ("kind", "seed", "duration")
                   and getattr(self, f.name) != getattr(DEFAULTS[self.kind], f.name)]
        return "_".join([base, *changed])


DEFAULTS: dict[str, FamilySpec] = {
    "u-turn": FamilySpec("u-turn"),
    "zigzag": FamilySpec("zigzag", width=24.0, antennas=8),
    "room": FamilySpec("room", antennas=7),
    "corridor": FamilySpec("corridor", length=180.0, antennas=7),
}


def spec_of(kind: str, **values: Any) -> FamilySpec:
    """The kind's defaults with `values` (None: keep the default); ValueError naming the
    flag for an impossible geometry."""
    if kind not in DEFAULTS:
        raise ValueError(f"scenario kind {kind!r}: expected one of {', '.join(KINDS)}")
    spec = replace(DEFAULTS[kind], **{k: v for k, v in values.items() if v is not None})
    _validate(spec)
    return spec


def _validate(s: FamilySpec) -> None:
    def need(ok: bool, flag: str, why: str) -> None:
        if not ok:
            raise ValueError(f"--{flag} {getattr(s, flag.replace('-', '_')):g}: {why}")

    need(s.antennas >= 1, "antennas", "at least one antenna")
    need(s.hall >= 2 * D_MIN + 12.0, "hall", f"the hall must be at least {2 * D_MIN + 12:g} m "
         "wide (the antennas start d_min from its walls)")
    need(s.clearance > 0, "clearance", "must be > 0")
    need(s.width >= 2 * D_MIN + 1.0, "width", f"an antenna keeps d_min = {D_MIN:g} m from "
         f"both walls: the corridor must be wider than {2 * D_MIN + 1:g} m")
    need(s.width >= 2 * s.clearance + 1.0, "width", "the robot cannot pass")
    need(s.width <= s.hall, "width", f"wider than the hall ({s.hall:g} m)")
    need(s.length > 0, "length", "must be > 0")
    if s.kind == "u-turn":
        need(2 * s.width <= s.hall, "width", f"the two legs ({2 * s.width:g} m) must fit the "
             f"hall's top wall ({s.hall:g} m)")
    if s.kind == "zigzag":
        need(s.baffles >= 1, "baffles", "at least one")
        need(s.gap >= 2 * s.clearance + 1.0, "gap", "the robot cannot pass")
        need(s.gap < s.width, "gap", f"must be narrower than the corridor ({s.width:g} m)")
        need(s.spacing >= 2 * s.clearance + 2.0, "spacing", "the robot cannot turn between "
             "two baffles")
    if s.kind == "room":
        need(s.door >= 2 * D_MIN + 0.5, "door", f"narrower than 2 d_min = {2 * D_MIN:g} m: "
             "no antenna can follow the robot into the room")
        need(s.door >= 2 * s.clearance + 1.0, "door", "the robot cannot pass")
        need(s.room >= s.door + 2.0 and s.room >= 2 * s.clearance + 6.0, "room", "too small")
    reach = (s.antennas + 1) * D_MAX  # [m] n + 1 links of d_max in a straight line
    if s.kind == "corridor":
        need(s.length + s.hall / 2 > reach + 10.0, "length", f"the end must lie beyond the "
             f"chain's reach ({s.antennas} antennas: {reach:g} m); use u-turn or zigzag for "
             "a reachable corridor")
    else:  # every waypoint within the straight-line reach: necessary, not sufficient
        doc = build(s)
        base = doc["base"]["position"]
        far = max(math.dist(p, base) for leg in doc["agent"]["route"] for p in leg.values())
        plural = "s" if s.antennas != 1 else ""
        need(far <= reach, "antennas", f"the route's farthest point lies {far:.1f} m from "
             f"the base, beyond what {s.antennas} antenna{plural} bridge ((n + 1) d_max = "
             f"{reach:g} m): at least {math.ceil(far / D_MAX) - 1} for this route")


def build(s: FamilySpec) -> dict[str, Any]:
    """The scenario as the dict a scenario file holds (manet_mesh.scenario's format)."""
    h = s.hall / 2
    walls: list[list[Point]]
    route: list[tuple[str, Point]]
    if s.kind == "u-turn":
        w, top = s.width, h + s.length
        walls = [_hall(h, -w, 0.0),
                 [(-w, h), (-w, top + w), (w, top + w), (w, h)],  # outer walls
                 [(0.0, h), (0.0, top)]]  # the divider, free at its top end
        route = [("via", (-w / 2, h + w / 2)), ("via", (-w / 2, top + w / 2)),
                 ("via", (w / 2, top + w / 2)),
                 ("goal", (w / 2, h + max(s.clearance + 2.0, w / 2)))]
    elif s.kind == "zigzag":
        w = s.width
        end = h + (s.baffles + 1) * s.spacing
        walls = [_hall(h, -w / 2, w / 2), [(-w / 2, h), (-w / 2, end)],
                 [(w / 2, h), (w / 2, end)], [(-w / 2, end), (w / 2, end)]]
        route = []
        for i in range(s.baffles):
            y = h + (i + 1) * s.spacing
            left = i % 2 == 0  # the wall grows from the left; the opening is on the right
            walls.append([(-w / 2, y), (w / 2 - s.gap, y)] if left
                         else [(-w / 2 + s.gap, y), (w / 2, y)])
            route.append(("via", (w / 2 - s.gap / 2 if left else -w / 2 + s.gap / 2, y)))
        route.append(("goal", (0.0, end - max(s.clearance + 2.0, s.spacing / 2))))
    elif s.kind == "room":
        r, d = s.room, s.door
        walls = [_hall(h, -d / 2, d / 2),
                 [(-r / 2, h), (-r / 2, h + r), (r / 2, h + r), (r / 2, h)]]
        if r / 2 > h:  # the room is wider than the hall: its bottom wall beyond the hall's
            walls += [[(-r / 2, h), (-h, h)], [(h, h), (r / 2, h)]]
        corner = max(s.clearance + 2.0, 8.0)
        route = [("via", (0.0, h + corner)), ("goal", (r / 2 - corner, h + r - corner))]
    else:
        w, end = s.width, h + s.length
        walls = [_hall(h, -w / 2, w / 2), [(-w / 2, h), (-w / 2, end), (w / 2, end),
                                           (w / 2, h)]]
        route = [("goal", (0.0, end - max(s.clearance + 2.0, 8.0)))]
    start = (0.0, -h + max(s.clearance + 2.0, 8.0))
    square = s.hall - 2 * D_MIN - 2.0
    path = sum(math.dist(a, b) for a, b in zip([start] + [p for _, p in route[:-1]],
                                                [p for _, p in route], strict=True))
    duration = s.duration if s.duration is not None else float(
        10 * math.ceil((2.5 * path / V_ROBOT + 60.0) / 10))
    return {
        "name": s.name(), "seed": s.seed, "duration": duration, "T": 0.3, "gain": 0.5,
        "defaults": {"r_max": R_MAX, "d_max": D_MAX, "d_min": D_MIN, "v_max": V_ANT},
        "base": {"position": [0.0, 0.0]},
        "antennas": {"count": s.antennas, "init": "paper", "square": square,
                     "center": [0.0, 0.0]},
        "agent": {"kind": "robot", "start": list(start), "v_max": V_ROBOT,
                  "clearance": s.clearance,
                  "route": [{k: [p[0], p[1]]} for k, p in route]},
        "obstacles": [{"polyline": [[x, y] for x, y in line]} for line in walls],
    }


def _hall(h: float, open_from: float, open_to: float) -> list[Point]:
    """The hall's walls, open on its top side between x = open_from and open_to (a wall
    of zero length where the opening reaches a corner is left out)."""
    pts = [(open_from, h), (-h, h), (-h, -h), (h, -h), (h, h), (open_to, h)]
    return [p for i, p in enumerate(pts) if i == 0 or math.dist(p, pts[i - 1]) > 1e-9]


def to_toml(s: FamilySpec) -> str:
    """The scenario file's text, with the command that makes it in its first lines."""
    sc = build(s)
    args = " ".join(f"--{f.name} {getattr(s, f.name):g}" for f in fields(s)
                    if f.name != "kind" and getattr(s, f.name) is not None
                    and getattr(s, f.name) != getattr(DEFAULTS[s.kind], f.name))
    out = [f"# {s.kind}: generated by `manet-mesh scenario {s.kind}{' ' + args if args else ''}`",
           "# (manet_mesh/family.py); edit freely, or generate a variant.",
           f'name = "{sc["name"]}"', f"seed = {sc['seed']}", f"duration = {sc['duration']:g}",
           f"T = {sc['T']:g}", f"gain = {sc['gain']:g}", "", "[defaults]"]
    out += [f"{k} = {v:g}" for k, v in sc["defaults"].items()]
    out += ["", "[base]", f"position = {_pt(sc['base']['position'])}", "", "[antennas]"]
    a = sc["antennas"]
    out += [f"count = {a['count']}", f'init = "{a["init"]}"', f"square = {a['square']:g}",
            f"center = {_pt(a['center'])}", "", "[agent]"]
    g = sc["agent"]
    out += [f'kind = "{g["kind"]}"', f"start = {_pt(g['start'])}", f"v_max = {g['v_max']:g}",
            f"clearance = {g['clearance']:g}", "route = ["]
    out += [f"  {{ {k} = {_pt(p)} }}," for leg in g["route"] for k, p in leg.items()]
    out += ["]"]
    for ob in sc["obstacles"]:
        out += ["", "[[obstacles]]",
                "polyline = [" + ", ".join(_pt(p) for p in ob["polyline"]) + "]"]
    return "\n".join(out) + "\n"


def _pt(p: list[float] | tuple[float, float]) -> str:
    return f"[{float(p[0]):g}, {float(p[1]):g}]"


def add_parser(sub: Any) -> None:
    """`manet-mesh scenario KIND ...`: the argparse edge of this module."""
    p = sub.add_parser("scenario", help="write a scenario of the family (u-turn, zigzag, "
                                        "room, corridor) with your own dimensions")
    p.add_argument("kind", choices=KINDS)
    for f in fields(FamilySpec):
        if f.name in ("kind", "duration"):
            continue
        kind = int if f.name in ("antennas", "baffles", "seed") else float
        per_kind = ", ".join(f"{k} {getattr(d, f.name):g}" for k, d in DEFAULTS.items())
        p.add_argument(f"--{f.name}", type=kind, default=None,
                       help=f"default per kind: {per_kind}")
    p.add_argument("--duration", type=float, default=None,
                   help="[s] default: 2.5 x the route's length at the robot's speed + 60 s")
    p.add_argument("--out", help="file to write (default: print it)")
    p.set_defaults(func=main_scenario)


def main_scenario(args: Any) -> int:
    values = {f.name: getattr(args, f.name) for f in fields(FamilySpec) if f.name != "kind"}
    try:
        spec = spec_of(args.kind, **values)
    except ValueError as exc:
        import sys

        print(f"manet-mesh scenario: bad input: {exc}", file=sys.stderr)
        return 2
    text = to_toml(spec)
    if args.out is None:
        print(text, end="")
        return 0
    from pathlib import Path

    Path(args.out).write_text(text)
    print(f"wrote {args.out} ({spec.name()}): manet-mesh launch {args.out}")
    return 0
