"""JSON Schemas of run log v1 and the small validator that enforces them.

The schemas are embedded in every run.mcap (schema encoding `jsonschema`), so a reader that
has never seen this package can still discover the fields.  They allow additional properties
everywhere: v1 readers must ignore fields they do not know, which is how v1 grows without a
version bump.

The validator covers only the JSON Schema keywords these schemas (and Foxglove's) use.  It is
here because the writer validates the scenario once at the start of a run (a bad scenario
should fail with the field's name, not as a puzzling plot afterwards) and because the tests
check every record against its embedded schema; pulling in `jsonschema` for that is not worth
a dependency.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Final

from manet_mesh.events import SPECS

RUN_LOG_VERSION: Final = "1"
METADATA_NAME: Final = "manet-mesh"
NODE_KINDS: Final = ("base", "antenna", "agent")
AGENT_KINDS: Final = ("robot", "human")
GOAL_KINDS: Final = ("goal", "via")
TOPIC_SCENARIO: Final = "/scenario"
TOPIC_CHAIN: Final = "/chain"
TOPIC_EVENTS: Final = "/events"
TOPIC_SCENE: Final = "/scene"
STATE_PREFIX: Final = "/nodes/"
STATE_SUFFIX: Final = "/state"

_DRAFT: Final = "https://json-schema.org/draft/2020-12/schema"


def _point(description: str) -> dict[str, Any]:
    return {
        "type": "array",
        "items": {"type": "number"},
        "minItems": 2,
        "maxItems": 2,
        "description": description,
    }


def _time_field() -> dict[str, Any]:
    return {"type": "number", "minimum": 0, "description": "simulation time [s]"}


_NODE: Final[dict[str, Any]] = {
    "type": "object",
    "required": ["name", "kind", "r_max", "d_max", "d_min", "v_max"],
    "properties": {
        "name": {"type": "string", "minLength": 1, "description": "base, antenna-<k> or agent"},
        "kind": {"enum": list(NODE_KINDS)},
        "r_max": {"type": "number", "minimum": 0, "description": "radio range r_max [m]"},
        "d_max": {"type": "number", "minimum": 0, "description": "comfort radius d_max [m]"},
        "d_min": {"type": "number", "minimum": 0, "description": "collision radius d_min [m]"},
        "v_max": {"type": "number", "minimum": 0, "description": "speed limit [m/s]"},
    },
    "additionalProperties": True,
}

SCENARIO_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.Scenario",
    "description": "The resolved scenario of a run (run log v1, topic /scenario).",
    "type": "object",
    "required": ["name", "seed", "T", "nodes", "obstacles", "agent"],
    "properties": {
        "name": {"type": "string"},
        "seed": {"type": "integer", "description": "seed of every random draw of the run"},
        "T": {"type": "number", "exclusiveMinimum": 0, "description": "control period [s]"},
        "nodes": {
            "type": "array",
            "minItems": 2,
            "items": _NODE,
            "description": "base first, then antenna-1..antenna-n, agent last",
        },
        "obstacles": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["segment"],
                "properties": {
                    "segment": {
                        "type": "array",
                        "items": _point("wall end point [m]"),
                        "minItems": 2,
                        "maxItems": 2,
                    }
                },
                "additionalProperties": True,
            },
        },
        "agent": {
            "type": "object",
            "required": ["kind", "goals", "clearance", "goal_tolerance"],
            "properties": {
                "kind": {"enum": list(AGENT_KINDS)},
                "goals": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["pos", "kind"],
                        "properties": {
                            "pos": _point("goal position [m]"),
                            "kind": {"enum": list(GOAL_KINDS)},
                        },
                        "additionalProperties": True,
                    },
                    "description": "visited in this order",
                },
                "clearance": {"type": "number", "minimum": 0, "description": "from walls [m]"},
                "goal_tolerance": {"type": "number", "minimum": 0, "description": "[m]"},
            },
            "additionalProperties": True,
        },
    },
    "additionalProperties": True,
}

STATE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.NodeState",
    "description": "One node at one control step (topic /nodes/<name>/state).",
    "type": "object",
    "required": ["t", "step", "name", "kind", "pos", "vel"],
    "properties": {
        "t": _time_field(),
        "step": {"type": "integer", "minimum": 0, "description": "control step index"},
        "name": {"type": "string"},
        "kind": {"enum": list(NODE_KINDS)},
        "pos": _point("position [m]"),
        "vel": _point("velocity commanded at this step [m/s]"),
        "active": {
            "type": "array",
            "items": {"type": "string"},
            "description": "names of the tasks active at this step, highest priority first",
        },
    },
    "additionalProperties": True,
}

CHAIN_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.Chain",
    "description": "The virtual chain (Section 3.2), at start and on every change.",
    "type": "object",
    "required": ["t", "epoch", "order", "agent_link"],
    "properties": {
        "t": _time_field(),
        "epoch": {"type": "integer", "minimum": 0, "description": "bumped on every change"},
        "order": {
            "type": "array",
            "items": {"type": "string"},
            "description": "antenna names from the base outward (k_1..k_n)",
        },
        "agent_link": {
            "type": ["string", "null"],
            "description": "antenna the agent is attached to, null when none",
        },
    },
    "additionalProperties": True,
}

_JSON_TYPES: Final = {"int": "integer", "float": "number", "str": "string", "bool": "boolean"}


def _field_schema(type_: str) -> dict[str, Any]:
    if type_ == "list[str]":
        return {"type": "array", "items": {"type": "string"}}
    return {"type": _JSON_TYPES[type_]}


EVENT_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.Event",
    "description": "Something that happened. `kind` is one of $defs (manet_mesh/events.py); "
    "readers must accept other kinds too. `fields` holds the kind's structured fields, as in "
    "$defs; a record without `fields` (an older log) has none.",
    "type": "object",
    "required": ["t", "node", "kind", "detail"],
    "properties": {
        "t": _time_field(),
        "node": {"type": "string", "description": "the node it happened to"},
        "kind": {"type": "string", "minLength": 1},
        "detail": {"type": "string", "description": "free text for humans"},
        "fields": {
            "type": "object",
            "description": "structured fields of the kind (see $defs)",
            "additionalProperties": {"type": ["number", "string", "boolean", "array"],
                                     "items": {"type": "string"}},
        },
    },
    "additionalProperties": True,
    "$defs": {
        str(kind): {
            "description": spec.description,
            "type": "object",
            "properties": {f.name: _field_schema(f.type) for f in spec.fields},
            "required": [f.name for f in spec.fields if not f.optional],
            "additionalProperties": False,
        }
        for kind, spec in SPECS.items()
    },
}


class SchemaError(ValueError):
    """A value does not match its schema; the message starts with the offending field."""


_TYPES: Final[dict[str, tuple[type, ...]]] = {
    "object": (dict,),
    "array": (list, tuple),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
}


def _is_type(value: Any, name: str) -> bool:
    if name == "number":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if name == "integer":
        if isinstance(value, bool):
            return False
        return isinstance(value, int) or (isinstance(value, float) and value.is_integer())
    return isinstance(value, _TYPES[name])


def validate(value: Any, schema: Mapping[str, Any], where: str = "$") -> None:
    """Raise SchemaError naming the first field of `value` that breaks `schema`."""
    kind = schema.get("type")
    if kind is not None:
        names = [kind] if isinstance(kind, str) else list(kind)
        if not any(_is_type(value, n) for n in names):
            raise SchemaError(f"{where}: expected {' or '.join(names)}, got {value!r}")
    if "const" in schema and value != schema["const"]:
        raise SchemaError(f"{where}: expected {schema['const']!r}, got {value!r}")
    if "enum" in schema and value not in schema["enum"]:
        raise SchemaError(f"{where}: expected one of {schema['enum']}, got {value!r}")
    if "oneOf" in schema:
        matches = 0
        for option in schema["oneOf"]:
            try:
                validate(value, option, where)
            except SchemaError:
                continue
            matches += 1
        if matches != 1:
            raise SchemaError(f"{where}: {value!r} matches {matches} of the oneOf options")
    if isinstance(value, int | float) and not isinstance(value, bool):
        _check_number(float(value), schema, where)
    if isinstance(value, str) and len(value) < schema.get("minLength", 0):
        raise SchemaError(f"{where}: shorter than {schema['minLength']} characters")
    if isinstance(value, list | tuple):
        if len(value) < schema.get("minItems", 0):
            raise SchemaError(f"{where}: needs at least {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise SchemaError(f"{where}: allows at most {schema['maxItems']} items")
        items = schema.get("items")
        if items is not None:
            for i, item in enumerate(value):
                validate(item, items, f"{where}[{i}]")
    if isinstance(value, dict):
        _check_object(value, schema, where)


def _check_number(x: float, schema: Mapping[str, Any], where: str) -> None:
    if not math.isfinite(x):
        raise SchemaError(f"{where}: {x} is not a finite number")
    if "minimum" in schema and x < schema["minimum"]:
        raise SchemaError(f"{where}: {x} < minimum {schema['minimum']}")
    if "maximum" in schema and x > schema["maximum"]:
        raise SchemaError(f"{where}: {x} > maximum {schema['maximum']}")
    if "exclusiveMinimum" in schema and x <= schema["exclusiveMinimum"]:
        raise SchemaError(f"{where}: {x} must be > {schema['exclusiveMinimum']}")


def _check_object(value: Mapping[str, Any], schema: Mapping[str, Any], where: str) -> None:
    for key in schema.get("required", ()):
        if key not in value:
            raise SchemaError(f"{where}.{key}: missing")
    props: Mapping[str, Any] = schema.get("properties", {})
    extra = schema.get("additionalProperties", True)
    for key, item in value.items():
        if key in props:
            validate(item, props[key], f"{where}.{key}")
        elif extra is False:
            raise SchemaError(f"{where}.{key}: unexpected field")
        elif isinstance(extra, Mapping):
            validate(item, extra, f"{where}.{key}")


def check_scenario(resolved: Mapping[str, Any]) -> None:
    """Validate a resolved scenario: its schema, then the node order the analysis relies on.

    Node order is the paper's indexing (0 the base, 1..n the antennas, n+1 the agent), which
    eq. (13) and every array of a RunData use; names must be unique because they key topics.
    """
    validate(resolved, SCENARIO_SCHEMA, "scenario")
    nodes = resolved["nodes"]
    names = [str(n["name"]) for n in nodes]
    kinds = [str(n["kind"]) for n in nodes]
    if len(set(names)) != len(names):
        raise SchemaError(f"scenario.nodes: node names are not unique: {names}")
    if kinds[0] != "base" or names[0] != "base":
        raise SchemaError("scenario.nodes[0]: must be the node named 'base' of kind 'base'")
    last = len(nodes) - 1
    if kinds[-1] != "agent" or names[-1] != "agent":
        raise SchemaError(f"scenario.nodes[{last}]: must be the node named 'agent' of kind 'agent'")
    for i, kind in enumerate(kinds[1:-1], start=1):
        if kind != "antenna":
            raise SchemaError(f"scenario.nodes[{i}].kind: expected 'antenna', got {kind!r}")
    for i, name in enumerate(names):
        if "/" in name:
            raise SchemaError(f"scenario.nodes[{i}].name: {name!r} must not contain '/'")


def state_topic(name: str) -> str:
    """The topic of a node's state records."""
    return f"{STATE_PREFIX}{name}{STATE_SUFFIX}"


def node_of_state_topic(topic: str) -> str | None:
    """The node name of a /nodes/<name>/state topic, None for any other topic."""
    if topic.startswith(STATE_PREFIX) and topic.endswith(STATE_SUFFIX):
        name = topic[len(STATE_PREFIX) : -len(STATE_SUFFIX)]
        return name or None
    return None


# -- Per-node logs (OUT/nodes/<name>.mcap, docs/run-log-v1.md "Per-node logs") ----------------
# Each node process writes its own log; the launcher merges them into run.mcap.  A node log
# reuses the v1 records (/scenario, /nodes/<name>/state, /events; its chain records use
# CHAIN_SCHEMA) and adds what only the node knows: what it sent, what it received and what the
# link model decided, and what its controller used at each step.

NODE_LOG_VERSION: Final = "1"
NODE_METADATA_NAME: Final = "manet-mesh-node"
NODE_LEAVES: Final = ("state", "tx", "rx", "used", "chain")  # /nodes/<name>/<leaf>


def node_topic(name: str, leaf: str) -> str:
    """/nodes/<name>/<leaf> of a node log (leaf one of NODE_LEAVES)."""
    return f"{STATE_PREFIX}{name}/{leaf}"


TX_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.NodeTx",
    "description": "A message the node published (topic /nodes/<name>/tx of a node log).",
    "type": "object",
    "required": ["t", "type", "seq", "bytes"],
    "properties": {
        "t": _time_field(),
        "type": {"type": "string", "minLength": 1, "description": "message type, e.g. pose"},
        "seq": {"type": "integer", "minimum": 0, "description": "sender's sequence number"},
        "bytes": {"type": "integer", "minimum": 0, "description": "encoded size [B]"},
        "wall": {"type": "number", "description": "when it was handed to the transport, "
                 "just before the put [wall s]"},
    },
    "additionalProperties": True,
}

RX_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.NodeRx",
    "description": "A message the node received and the link model's decision on it "
    "(topic /nodes/<name>/rx of a node log).",
    "type": "object",
    "required": ["t", "src", "type", "seq", "t_send", "delivered", "reason", "delay"],
    "properties": {
        "t": _time_field(),
        "src": {"type": "string", "description": "sending node"},
        "type": {"type": "string", "minLength": 1},
        "seq": {"type": "integer", "minimum": 0},
        "t_send": {"type": "number", "description": "sender's sim time at sending [s]"},
        "delivered": {"type": "boolean", "description": "the link model let it through"},
        "reason": {"type": "string", "description": "in range, out of range, lost, stale seq"},
        "delay": {"type": ["number", "null"], "description": "link delay [s]; null if dropped"},
        "wall": {"type": "number", "description": "when the node loop handled it [wall s]"},
        "arrived": {"type": ["number", "null"],
                    "description": "when the transport's callback got it [wall s]; null "
                    "off Zenoh"},
    },
    "additionalProperties": True,
}

USED_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "title": "manet_mesh.NodeUsed",
    "description": "What the node's controller used at one step "
    "(topic /nodes/<name>/used of a node log).",
    "type": "object",
    "required": ["t", "step", "neighbours", "active", "compute_us", "deadline_missed"],
    "properties": {
        "t": _time_field(),
        "step": {"type": "integer", "minimum": 0},
        "neighbours": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["name", "age"],
                "properties": {
                    "name": {"type": "string"},
                    "age": {"type": "number", "description": "age of the pose used [s]"},
                },
                "additionalProperties": True,
            },
            "description": "the neighbour poses the step used",
        },
        "active": {"type": "array", "items": {"type": "string"}, "description": "task names"},
        "compute_us": {"type": "number", "minimum": 0, "description": "step compute [us]"},
        "deadline_missed": {"type": "boolean", "description": "the step overran its period"},
    },
    "additionalProperties": True,
}
