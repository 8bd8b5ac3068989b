"""Foxglove's `foxglove.SceneUpdate` JSON schema and the scene we draw with it.

Foxglove decodes a json channel as one of its own types only when the schema name is exactly
`foxglove.SceneUpdate`; the schema body is embedded too so any JSON Schema tool can read it.
The body is rebuilt here, key for key, from foxglove/schemas `schemas/jsonschema/
SceneUpdate.json` (the generated file: SceneEntity with arrows, cubes, spheres, cylinders,
lines, triangles, texts, models; times as {sec, nsec}); `SCENE_UPDATE_SCHEMA_TEXT` is
`json.dumps(..., indent=2) + "\\n"`, the same formatting as the upstream file (42453 chars).
Building it from its repeated parts keeps this file readable instead of 1800 lines of JSON.

The scene: walls as grey LINE_LIST, goals as crosses, nodes as spheres (base dark red,
antennas red, agent blue) with name labels, chain links coloured by margin. All in frame
`map`, z = 0; every update carries every entity (stable ids), so seeking needs no history.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

SCENE_UPDATE_SCHEMA_NAME: Final = "foxglove.SceneUpdate"
FRAME_ID: Final = "map"

J = dict[str, Any]


def _obj(title: str, description: str, properties: J) -> J:
    return {"title": title, "description": description, "type": "object", "properties": properties}


def _typed(kind: str, description: str) -> J:
    return {"type": kind, "description": description}


def _array(items: J, description: str) -> J:
    return {"type": "array", "items": items, "description": description}


def _enum(title: str, description: str, options: Sequence[tuple[str, int, str]]) -> J:
    one_of = [{"title": t, "const": c, "description": d} for t, c, d in options]
    return {"title": title, "description": description, "oneOf": one_of}


def _xyz(title: str, description: str, what: str, w: bool = False) -> J:
    axes = ("x", "y", "z", "w") if w else ("x", "y", "z")
    return _obj(title, description, {a: _typed("number", f"{a} {what}") for a in axes})


def _vector3(description: str) -> J:
    return _xyz("foxglove.Vector3", description, "coordinate length")


def _point3() -> J:
    desc = "A point representing a position in 3D space"
    return _xyz("foxglove.Point3", desc, "coordinate position")


def _pose(description: str) -> J:
    quat = "Quaternion denoting orientation in 3D space"
    return _obj(
        "foxglove.Pose",
        description,
        {
            "position": _vector3("Point denoting position in 3D space"),
            "orientation": _xyz("foxglove.Quaternion", quat, "value", w=True),
        },
    )


def _color(description: str) -> J:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    props = {k: _typed("number", f"{v} value between 0 and 1") for k, v in names.items()}
    return _obj("foxglove.Color", description, props)


def _time(title: str, description: str, signed_sec: bool = False) -> J:
    sec: J = {"type": "integer"} if signed_sec else {"type": "integer", "minimum": 0}
    nsec: J = {"type": "integer", "minimum": 0, "maximum": 999999999}
    props = {"sec": sec, "nsec": nsec}
    return {"type": "object", "title": title, "properties": props, "description": description}


_INDICES: Final = (
    "Indices into the `points` and `colors` attribute arrays, which can be used to avoid "
    "duplicating attribute data.\n\nIf omitted or empty, indexing will not be used. This "
    "default behavior is equivalent to specifying [0, 1, ..., N-1] for the indices (where N "
    "is the number of `points` provided)."
)
_ONE_OF_COLOR: Final = "One of `color` or `colors` must be provided."
_SCALE_INV: Final = (
    "Indicates whether `{}` is a fixed size in screen pixels (true), or specified in world "
    "coordinates and scales with distance from the camera (false)"
)


def _shape(title: str, description: str, pose: str, size: str, color: str) -> J:
    props = {"pose": _pose(pose), "size": _vector3(size), "color": _color(color)}
    return _obj(title, description, props)


def _per_point(points: str, solid: str, per: str) -> J:
    indices = {"type": "array", "items": {"type": "integer", "minimum": 0}}
    return {
        "points": _array(_point3(), points),
        "color": _color(f"Solid color to use for the whole {solid}. {_ONE_OF_COLOR}"),
        "colors": _array(
            _color("A color in RGBA format"),
            f"Per-{per} colors (if specified, must have the same length as `points`). "
            + _ONE_OF_COLOR,
        ),
        "indices": {**indices, "description": _INDICES},
    }


def _primitives() -> J:
    arrow = _obj(
        "foxglove.ArrowPrimitive",
        "A primitive representing an arrow",
        {
            "pose": _pose(
                "Position of the arrow's tail and orientation of the arrow. Identity "
                "orientation means the arrow points in the +x direction."
            ),
            "shaft_length": _typed("number", "Length of the arrow shaft"),
            "shaft_diameter": _typed("number", "Diameter of the arrow shaft"),
            "head_length": _typed("number", "Length of the arrow head"),
            "head_diameter": _typed("number", "Diameter of the arrow head"),
            "color": _color("Color of the arrow"),
        },
    )
    cube = _shape(
        "foxglove.CubePrimitive",
        "A primitive representing a cube or rectangular prism",
        "Position of the center of the cube and orientation of the cube",
        "Size of the cube along each axis",
        "Color of the cube",
    )
    sphere = _shape(
        "foxglove.SpherePrimitive",
        "A primitive representing a sphere or ellipsoid",
        "Position of the center of the sphere and orientation of the sphere",
        "Size (diameter) of the sphere along each axis",
        "Color of the sphere",
    )
    cyl_pose = (
        "Position of the center of the cylinder and orientation of the cylinder. The flat "
        "face(s) are perpendicular to the z-axis."
    )
    ratio = (
        "0-1, ratio of the diameter of the cylinder's {} face ({} z) to the {} of the bounding box"
    )
    cylinder = _obj(
        "foxglove.CylinderPrimitive",
        "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
        {
            "pose": _pose(cyl_pose),
            "size": _vector3("Size of the cylinder's bounding box"),
            "bottom_scale": _typed("number", ratio.format("bottom", "min", "bottom")),
            "top_scale": _typed("number", ratio.format("top", "max", "top")),
            "color": _color("Color of the cylinder"),
        },
    )
    line_type = _enum(
        "foxglove.LineType",
        "Drawing primitive to use for lines",
        [
            ("LINE_STRIP", 0, "Connected line segments: 0-1, 1-2, ..., (n-1)-n"),
            ("LINE_LOOP", 1, "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0"),
            ("LINE_LIST", 2, "Individual line segments: 0-1, 2-3, 4-5, ..."),
        ],
    )
    line = _obj(
        "foxglove.LinePrimitive",
        "A primitive representing a series of points connected by lines",
        {
            "type": line_type,
            "pose": _pose("Origin of lines relative to reference frame"),
            "thickness": _typed("number", "Line thickness"),
            "scale_invariant": _typed("boolean", _SCALE_INV.format("thickness")),
            **_per_point("Points along the line", "line", "point"),
        },
    )
    triangles = _obj(
        "foxglove.TriangleListPrimitive",
        "A primitive representing a set of triangles or a surface tiled by triangles",
        {
            "pose": _pose("Origin of triangles relative to reference frame"),
            **_per_point(
                "Vertices to use for triangles, interpreted as a list of triples "
                "(0-1-2, 3-4-5, ...)",
                "shape",
                "vertex",
            ),
        },
    )
    text = _obj(
        "foxglove.TextPrimitive",
        "A primitive representing a text label",
        {
            "pose": _pose(
                "Position of the center of the text box and orientation of the text. Identity "
                "orientation means the text is oriented in the xy-plane and flows from -x to +x."
            ),
            "billboard": _typed(
                "boolean",
                "Whether the text should respect `pose.orientation` (false) or always face "
                "the camera (true)",
            ),
            "font_size": _typed("number", "Font size (height of one line of text)"),
            "scale_invariant": _typed("boolean", _SCALE_INV.format("font_size")),
            "color": _color("Color of the text"),
            "text": _typed("string", "Text"),
        },
    )
    model = _obj(
        "foxglove.ModelPrimitive",
        "A primitive representing a 3D model file loaded from an external URL or embedded data",
        {
            "pose": _pose("Origin of model relative to reference frame"),
            "scale": _vector3("Scale factor to apply to the model along each axis"),
            "color": _color("Solid color to use for the whole model if `override_color` is true."),
            "override_color": _typed(
                "boolean",
                "Whether to use the color specified in `color` instead of any materials "
                "embedded in the original model.",
            ),
            "url": _typed(
                "string", "URL pointing to model file. One of `url` or `data` should be provided."
            ),
            "media_type": _typed(
                "string",
                "[Media type](https://developer.mozilla.org/en-US/docs/Web/HTTP/Basics_of_HTTP/"
                "MIME_types) of embedded model (e.g. `model/gltf-binary`). Required if `data` is "
                "provided instead of `url`. Overrides the inferred media type if `url` is "
                "provided.",
            ),
            "data": {
                "type": "string",
                "contentEncoding": "base64",
                "description": "Embedded model. One of `url` or `data` should be provided. If "
                "`data` is provided, `media_type` must be set to indicate the type of the data.",
            },
        },
    )
    return {
        "arrows": _array(arrow, "Arrow primitives"),
        "cubes": _array(cube, "Cube primitives"),
        "spheres": _array(sphere, "Sphere primitives"),
        "cylinders": _array(cylinder, "Cylinder primitives"),
        "lines": _array(line, "Line primitives"),
        "triangles": _array(triangles, "Triangle list primitives"),
        "texts": _array(text, "Text primitives"),
        "models": _array(model, "Model primitives"),
    }


def _scene_update_schema() -> J:
    deletion = _obj(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        {
            "timestamp": _time(
                "time",
                "Timestamp of the deletion. Only matching entities earlier than this timestamp "
                "will be deleted.",
            ),
            "type": _enum(
                "foxglove.SceneEntityDeletionType",
                "Type of deletion action to perform",
                [
                    (
                        "MATCHING_ID",
                        0,
                        "Delete the existing entity on the same topic that has the provided `id`",
                    ),
                    ("ALL", 1, "Delete all existing entities on the same topic"),
                ],
            ),
            "id": _typed("string", "Identifier which must match if `type` is `MATCHING_ID`."),
        },
    )
    kv = _obj(
        "foxglove.KeyValuePair",
        "A key with its associated value",
        {"key": _typed("string", "Key"), "value": _typed("string", "Value")},
    )
    entity = _obj(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene. An entity may be composed of multiple primitives "
        "which all share the same frame of reference.",
        {
            "timestamp": _time("time", "Timestamp of the entity"),
            "frame_id": _typed("string", "Frame of reference"),
            "id": _typed(
                "string",
                "Identifier for the entity. A entity will replace any prior entity on the same "
                "topic with the same `id`.",
            ),
            "lifetime": _time(
                "duration",
                "Length of time (relative to `timestamp`) after which the entity should be "
                "automatically removed. Zero value indicates the entity should remain visible "
                "until it is replaced or deleted.",
                signed_sec=True,
            ),
            "frame_locked": _typed(
                "boolean",
                "Whether the entity should keep its location in the fixed frame (false) or "
                "follow the frame specified in `frame_id` as it moves relative to the fixed "
                "frame (true)",
            ),
            "metadata": _array(
                kv,
                "Additional user-provided metadata associated with the entity. Keys must be "
                "unique.",
            ),
            **_primitives(),
        },
    )
    return {
        "title": SCENE_UPDATE_SCHEMA_NAME,
        "description": "An update to the entities displayed in a 3D scene",
        "$comment": "Generated by https://github.com/foxglove/schemas",
        "type": "object",
        "properties": {
            "deletions": _array(deletion, "Scene entities to delete"),
            "entities": _array(entity, "Scene entities to add or replace"),
        },
    }


SCENE_UPDATE_SCHEMA: Final[J] = _scene_update_schema()
SCENE_UPDATE_SCHEMA_TEXT: Final = json.dumps(SCENE_UPDATE_SCHEMA, indent=2) + "\n"


# --- the scene ---------------------------------------------------------------------------

Rgba = tuple[float, float, float, float]
WALL: Final[Rgba] = (0.6, 0.6, 0.6, 1.0)
GOAL: Final[Rgba] = (1.0, 0.6, 0.0, 1.0)
VIA: Final[Rgba] = (0.8, 0.8, 0.2, 1.0)
NODE_COLORS: Final[dict[str, Rgba]] = {
    "base": (0.55, 0.0, 0.0, 1.0),
    "antenna": (0.9, 0.1, 0.1, 1.0),
    "agent": (0.1, 0.35, 1.0, 1.0),
}
NODE_SIZES: Final[dict[str, float]] = {"base": 2.0, "antenna": 1.2, "agent": 1.2}  # [m]
LINK_OK: Final[Rgba] = (0.1, 0.8, 0.1, 1.0)  # length <= d_max
LINK_WARN: Final[Rgba] = (1.0, 0.85, 0.0, 1.0)  # d_max < length <= r_max
LINK_BROKEN: Final[Rgba] = (1.0, 0.0, 0.0, 1.0)  # length > r_max
_CROSS: Final = 0.8  # half-width of a goal cross [m]
_IDENTITY: Final[J] = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}


@dataclass(frozen=True)
class SceneView:
    """What the scene needs from the resolved scenario, extracted once per run."""

    walls: tuple[tuple[float, float, float, float], ...]  # (x1, y1, x2, y2) [m]
    goals: tuple[tuple[float, float, str], ...]  # (x, y, "goal" | "via") [m]
    kinds: Mapping[str, str]
    r_max: Mapping[str, float]  # [m]
    d_max: Mapping[str, float]  # [m]

    @classmethod
    def from_scenario(cls, resolved: Mapping[str, Any]) -> SceneView:
        walls = tuple(
            (float(a[0]), float(a[1]), float(b[0]), float(b[1]))
            for a, b in (o["segment"] for o in resolved["obstacles"])
        )
        goals = tuple(
            (float(g["pos"][0]), float(g["pos"][1]), str(g["kind"]))
            for g in resolved["agent"]["goals"]
        )
        nodes = resolved["nodes"]
        return cls(
            walls=walls,
            goals=goals,
            kinds={n["name"]: n["kind"] for n in nodes},
            r_max={n["name"]: float(n["r_max"]) for n in nodes},
            d_max={n["name"]: float(n["d_max"]) for n in nodes},
        )


def stamp(t: float) -> J:
    """Sim time [s] as Foxglove's {sec, nsec}, from the same integer ns as the log_time."""
    sec, nsec = divmod(round(t * 1e9), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _rgba(c: Rgba) -> J:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _p(x: float, y: float, z: float = 0.0) -> J:
    return {"x": x, "y": y, "z": z}


def _pose_at(x: float, y: float, z: float = 0.0) -> J:
    return {"position": _p(x, y, z), "orientation": _IDENTITY["orientation"]}


def _entity(ts: J, entity_id: str, **primitives: list[J]) -> J:
    out: J = {
        "timestamp": ts,
        "frame_id": FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for key in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts"):
        out[key] = primitives.get(key, [])
    out["models"] = []
    return out


def _line_list(points: list[J], colors: list[J], thickness: float) -> J:
    return {
        "type": 2,  # LINE_LIST
        "pose": _IDENTITY,
        "thickness": thickness,  # [m]
        "scale_invariant": False,
        "points": points,
        "color": _rgba(WALL),
        "colors": colors,
        "indices": [],
    }


def link_color(view: SceneView, a: str, b: str, length: float) -> Rgba:
    """Margin colour of the link a-b: both ends must hear each other, so the tighter radii count."""
    if length <= min(view.d_max[a], view.d_max[b]):
        return LINK_OK
    if length <= min(view.r_max[a], view.r_max[b]):
        return LINK_WARN
    return LINK_BROKEN


def scene_update(
    view: SceneView,
    t: float,
    positions: Mapping[str, tuple[float, float]],
    order: Sequence[str],
    agent_link: str | None,
) -> J:
    """A complete foxglove.SceneUpdate of the run at time t [s].

    Nodes missing from `positions` are not drawn, nor are links to them.
    """
    ts = stamp(t)
    wall_pts = [p for x1, y1, x2, y2 in view.walls for p in (_p(x1, y1), _p(x2, y2))]
    walls = _line_list(wall_pts, [_rgba(WALL)] * len(wall_pts), 0.3)
    goal_pts: list[J] = []
    goal_cols: list[J] = []
    for gx, gy, kind in view.goals:
        c = _rgba(GOAL if kind == "goal" else VIA)
        for dx, dy in ((_CROSS, _CROSS), (_CROSS, -_CROSS)):
            goal_pts += [_p(gx - dx, gy - dy), _p(gx + dx, gy + dy)]
            goal_cols += [c, c]
    spheres: list[J] = []
    texts: list[J] = []
    for name, (x, y) in positions.items():
        kind = view.kinds.get(name, "antenna")
        size = NODE_SIZES[kind]
        color = _rgba(NODE_COLORS[kind])
        spheres.append({"pose": _pose_at(x, y), "size": _p(size, size, size), "color": color})
        texts.append(
            {
                "pose": _pose_at(x, y, size),
                "billboard": True,
                "font_size": 14.0,  # [px]
                "scale_invariant": True,
                "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                "text": name,
            }
        )
    pairs = list(zip(["base", *order[:-1]], order, strict=True)) if order else []
    if agent_link is not None:
        pairs.append((agent_link, "agent"))
    link_pts: list[J] = []
    link_cols: list[J] = []
    for a, b in pairs:
        if a not in positions or b not in positions or a not in view.r_max or b not in view.r_max:
            continue
        (ax, ay), (bx, by) = positions[a], positions[b]
        c = _rgba(link_color(view, a, b, math.hypot(bx - ax, by - ay)))
        link_pts += [_p(ax, ay), _p(bx, by)]
        link_cols += [c, c]
    return {
        "deletions": [],
        "entities": [
            _entity(ts, "walls", lines=[walls] if wall_pts else []),
            _entity(ts, "goals", lines=[_line_list(goal_pts, goal_cols, 0.25)] if goal_pts else []),
            _entity(ts, "nodes", spheres=spheres, texts=texts),
            _entity(ts, "chain", lines=[_line_list(link_pts, link_cols, 0.2)] if link_pts else []),
        ],
    }
