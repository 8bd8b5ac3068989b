"""The one registry of event kinds: what can happen in a run, and the fields each one carries.

Events used to be free text in three shapes (a dataclass, (kind, detail) tuples, dicts), and
whoever wanted a number back parsed `detail`.  Here every kind is declared once with a line
saying why a user cares and its structured fields; every writer (RunLogWriter, NodeLogWriter,
merge) and every emitter builds its events through `make_event`, so a misspelt kind, an
undeclared field or a field of the wrong type is a LOCAL BUG that raises at the emitter, not a
puzzle in a log someone opens a week later.  docs/run-log-v1.md lists the same table, and
tests/test_events.py keeps the two equal and scans the code for kinds not declared here.

Reading stays lenient: a run log v1 reader must accept kinds it does not know (a later v1
writer may add some) and records without `fields` (written before fields existed).

Pure on purpose: no runtime, zenoh, mcap or files, so the sim, the node processes, the
election port and the log writers can all import it.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Final, Literal, TypeAlias, get_args

FieldType: TypeAlias = Literal["int", "float", "str", "bool", "list[str]"]
FieldValue: TypeAlias = bool | int | float | str | tuple[str, ...] | list[str]
FIELD_TYPES: Final = get_args(FieldType)


class EventKind(enum.StrEnum):
    """Every kind manet-mesh can emit (a str: compares equal to its value)."""

    CHAIN_CHANGED = "chain_changed"
    DISCONNECTED = "disconnected"
    RECONNECTED = "reconnected"
    GOAL_REACHED = "goal_reached"
    VIA_REACHED = "via_reached"
    AGENT_WAITING = "agent_waiting"
    AGENT_RESUMED = "agent_resumed"
    MALFORMED_MESSAGE = "malformed_message"
    MALFORMED_SUMMARY = "malformed_summary"
    SUSPICIOUS_MESSAGE = "suspicious_message"
    OUT_OF_RANGE_SUMMARY = "out_of_range_summary"
    INBOX_OVERFLOW = "inbox_overflow"
    PEER_LOST = "peer_lost"
    PEER_BYE = "peer_bye"
    LATE_START = "late_start"
    TIMEOUT = "timeout"
    STEPS_SKIPPED = "steps_skipped"
    FAULT_INJECTED = "fault_injected"
    FAULT_ENDED = "fault_ended"
    FAULT_NOT_INJECTED = "fault_not_injected"
    NODE_LOST = "node_lost"
    ROUTER_LOST = "router_lost"
    NODE_RESTARTED = "node_restarted"
    NODE_REJOINED = "node_rejoined"
    LOG_TRUNCATED = "log_truncated"
    CHAIN_EPOCH_NOT_RISING = "chain_epoch_not_rising"
    ROUND_STARTED = "round_started"
    ROUND_ABORTED = "round_aborted"
    ROUND_UNCHANGED = "round_unchanged"
    CHAIN_COMMITTED = "chain_committed"
    HOP_ABANDONED = "hop_abandoned"


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: FieldType
    optional: bool = False


@dataclass(frozen=True)
class KindSpec:
    description: str  # one line: why a user cares
    fields: tuple[FieldSpec, ...]

    def field_spec(self, name: str) -> FieldSpec | None:
        return next((f for f in self.fields if f.name == name), None)


def _spec(description: str, **fields: str) -> KindSpec:
    """`name="int"` declares a required field, `name="int?"` an optional one."""
    out = []
    for name, text in fields.items():
        tag = text.removesuffix("?")
        if tag not in FIELD_TYPES:
            raise ValueError(f"events registry: field {name!r}: unknown type {text!r}")
        out.append(FieldSpec(name, tag, text.endswith("?")))  # type: ignore[arg-type]
    return KindSpec(description, tuple(out))


# The election's kinds (manet_mesh/election/ emits (kind, detail) tuples) have optional fields
# until its port logs them with fields.
K = EventKind
SPECS: Final[Mapping[EventKind, KindSpec]] = MappingProxyType({
    K.CHAIN_CHANGED: _spec("the base adopted virtual chain `epoch`, for `reason`: antennas "
                           "re-target their neighbours from then on", epoch="int", reason="str"),
    K.DISCONNECTED: _spec("the bridge base <-> agent (eq. 13) broke: the agent is out of reach"),
    K.RECONNECTED: _spec("the bridge base <-> agent (eq. 13) holds again"),
    K.GOAL_REACHED: _spec("the agent reached goal `index` of its route, at [x, y] [m]",
                          index="int", x="float", y="float"),
    K.VIA_REACHED: _spec("the agent passed via point `index` of its route, at [x, y] [m]",
                         index="int", x="float", y="float"),
    K.AGENT_WAITING: _spec("the robot is held still by its comfort zone to `antenna`: the chain "
                           "cannot stretch further (absent: no antenna link)", antenna="str?"),
    K.AGENT_RESUMED: _spec("the waiting robot moves again, at `speed` [m/s]", speed="float"),
    K.MALFORMED_MESSAGE: _spec("a received message was dropped as garbage or spoofed, for "
                               "`reason` (`src` absent when it named no sender)",
                               src="str?", reason="str"),
    K.SUSPICIOUS_MESSAGE: _spec("a well-formed message was dropped because its sender cannot "
                                "have sent it (a seq or position jump beyond its rate or speed, "
                                "a t_send ahead of the clock; wire/plausible.py), for `reason`",
                                src="str", reason="str", epoch="int?"),
    K.MALFORMED_SUMMARY: _spec("at the end of a node's run: `count` malformed messages dropped "
                               "in all (only the first ones are logged one by one)", count="int"),
    K.OUT_OF_RANGE_SUMMARY: _spec(
        "at the end of a real-time node's run with neighbour-only traffic: `count` poses "
        "received from beyond radio range (a neighbouring cell's), which the link model "
        "dropped and which are not logged one by one as rx records", count="int"),
    K.INBOX_OVERFLOW: _spec("the node loop was too slow: `count` inbound items were dropped",
                            count="int"),
    K.PEER_LOST: _spec("the liveliness token of `peer` (`incarnation`) vanished without a Bye: "
                       "crashed, killed or stalled", peer="str", incarnation="str"),
    K.PEER_BYE: _spec("`peer` announced a clean exit (a Bye) for `reason`", peer="str",
                      reason="str"),
    K.LATE_START: _spec("real time: every node was alive only `late_s` [s wall] after the agreed "
                        "sim t = 0", late_s="float"),
    K.TIMEOUT: _spec("the node gave up waiting (detail says for what) and ended its run"),
    K.STEPS_SKIPPED: _spec("real time: the node woke late and held still through `count` steps "
                           "from `first_step` instead of replaying them",
                           first_step="int", count="int"),
    K.FAULT_INJECTED: _spec("a scheduled fault (`fault` as on the command line) started: carried "
                            "out by `signal` (process faults; `sent` false: the process had "
                            "already ended) or by the link model on `nodes` (link faults)",
                            fault="str", signal="str?", sent="bool?", nodes="list[str]?"),
    K.FAULT_ENDED: _spec("a scheduled fault healed: a pause by `signal` (SIGCONT), a link fault "
                         "(on `nodes`) when its window closed", fault="str", signal="str?",
                         sent="bool?", nodes="list[str]?"),
    K.FAULT_NOT_INJECTED: _spec("the run ended before the scheduled `fault` (its `signal`, for a "
                                "process fault) was due", fault="str", signal="str?"),
    K.NODE_LOST: _spec("the launcher saw the node's process end with `exit_status` (negative: "
                       "killed by that signal)", exit_status="int"),
    K.ROUTER_LOST: _spec("the launcher saw the swarm's Zenoh router (`--topology router`) end "
                         "with `exit_status` before the run did: the nodes lost each other",
                         exit_status="int"),
    K.NODE_RESTARTED: _spec("the launcher started the node again (`fault`, its `restart`-th "
                            "start) as process `pid`", fault="str", restart="int", pid="int"),
    K.NODE_REJOINED: _spec("a restarted node (its `restart`-th start) joined the running swarm "
                           "and steps from here", restart="int"),
    K.LOG_TRUNCATED: _spec("merge: the node log `file` ends mid-write after `records` records "
                           "(the node died); merged up to the cut", file="str", records="int"),
    K.CHAIN_EPOCH_NOT_RISING: _spec("merge: a chain record of `epoch` (`order`) after "
                                    "`after_epoch` was left out of /chain; `check` fails the run",
                                    epoch="int", order="list[str]", after_epoch="int"),
    K.ROUND_STARTED: _spec("election: the base started a round for a new epoch, for `reason`",
                           epoch="int?", reason="str?"),
    K.ROUND_ABORTED: _spec("election: the round in progress was abandoned (e.g. a member lost)",
                           epoch="int?", reason="str?"),
    K.ROUND_UNCHANGED: _spec("election: a round elected the chain already committed (no new epoch)",
                             epoch="int?", reason="str?"),
    K.CHAIN_COMMITTED: _spec("election: the base committed the elected chain of `epoch`",
                             epoch="int?", reason="str?"),
    K.HOP_ABANDONED: _spec("election: a hop message `hop` of `epoch` to `to` went unacknowledged "
                           "after every resend", epoch="int?", hop="str?", to="str?"),
})
del K
if set(SPECS) != set(EventKind):  # pragma: no cover - a registry edit missed a kind
    raise ImportError(f"events registry: no spec for {set(EventKind) - set(SPECS)}")


def kind_of(kind: EventKind | str) -> EventKind:
    """The registered kind; ValueError naming the registry when it is not one."""
    try:
        return EventKind(kind)
    except ValueError:
        raise ValueError(f"event kind {kind!r} is not registered in manet_mesh/events.py "
                         f"(known: {', '.join(EventKind)})") from None


def _value(kind: EventKind, spec: FieldSpec, value: Any) -> FieldValue:
    where = f"event {kind}: field {spec.name!r}"
    ok: bool
    if spec.type == "bool":
        ok = isinstance(value, bool)
    elif spec.type == "int":
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif spec.type == "float":
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            raise ValueError(f"{where}: must be a finite float, got {value!r}")
        value = float(value) if ok else value
    elif spec.type == "str":
        ok = isinstance(value, str)
    else:  # list[str]
        ok = isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)
        value = tuple(value) if ok else value
    if not ok:
        raise TypeError(f"{where}: must be {spec.type}, got {type(value).__name__} {value!r}")
    return value  # type: ignore[no-any-return]


def validate_fields(kind: EventKind | str, fields: Mapping[str, Any]) -> dict[str, FieldValue]:
    """The fields of `kind` checked against the registry (floats as float, lists as tuples)."""
    k = kind_of(kind)
    spec = SPECS[k]
    out: dict[str, FieldValue] = {}
    for name, value in fields.items():
        fs = spec.field_spec(name)
        if fs is None:
            declared = ", ".join(f.name for f in spec.fields) or "none"
            raise ValueError(f"event {k}: field {name!r} is not declared for this kind "
                             f"(declared: {declared})")
        out[name] = _value(k, fs, value)
    missing = [f.name for f in spec.fields if not f.optional and f.name not in out]
    if missing:
        raise ValueError(f"event {k}: required field {missing[0]!r} is missing")
    return out


@dataclass(frozen=True)
class Event:
    """Something that happened to `node` at sim time `t` [s].

    `detail` is text for humans; `fields` are what tools read (a read-only mapping, checked
    against the registry on construction: constructing an invalid Event raises).
    """

    t: float  # [s]
    node: str
    kind: EventKind
    detail: str = ""
    fields: Mapping[str, FieldValue] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        if isinstance(self.t, bool) or not isinstance(self.t, int | float):
            raise TypeError(f"event {self.kind}: t must be a sim time [s], got {self.t!r}")
        if not isinstance(self.node, str) or not self.node:
            raise ValueError(f"event {self.kind}: node must be a non-empty name, "
                             f"got {self.node!r}")
        if not isinstance(self.detail, str):
            raise TypeError(f"event {self.kind}: detail must be str, got {self.detail!r}")
        checked = validate_fields(self.kind, self.fields)
        object.__setattr__(self, "t", float(self.t))
        object.__setattr__(self, "kind", kind_of(self.kind))
        object.__setattr__(self, "fields", MappingProxyType(checked))

    def record(self) -> dict[str, Any]:
        """The /events record (JSON-ready: lists for list[str] fields)."""
        fields = {k: list(v) if isinstance(v, tuple) else v for k, v in self.fields.items()}
        return {"t": self.t, "node": self.node, "kind": str(self.kind), "detail": self.detail,
                "fields": fields}

    @classmethod
    def from_record(cls, rec: Mapping[str, Any]) -> Event:
        """A record read back, validated (strict: for a log this version wrote, e.g. merge)."""
        fields = rec.get("fields", {})
        if not isinstance(fields, Mapping):
            raise TypeError(f"event {rec.get('kind')!r}: fields must be an object, "
                            f"got {fields!r}")
        return make_event(rec["t"], rec["node"], rec["kind"], rec.get("detail", ""), **fields)


def make_event(t: float, node: str, kind: EventKind | str, detail: str = "",
               **fields: Any) -> Event:
    """An Event of a registered `kind` (str accepted) with its declared `fields`."""
    return Event(t, node, kind_of(kind), detail, fields)


def doc_table() -> str:
    """The kinds as the markdown table of docs/run-log-v1.md (paste it there after an edit)."""
    rows = ["| kind | fields | meaning |", "|---|---|---|"]
    for kind, spec in SPECS.items():
        cells = ", ".join(f"`{f.name}` {f.type}" + (" (optional)" if f.optional else "")
                          for f in spec.fields) or "none"
        rows.append(f"| `{kind}` | {cells} | {spec.description} |")
    return "\n".join(rows)
