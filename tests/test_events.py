"""The event registry: the doc's table equals it, the code emits only its kinds, and writers
and readers validate and carry structured fields (old logs without fields still read)."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import Writer

import manet_mesh
from manet_mesh.analysis.check import check_run
from manet_mesh.events import (
    FIELD_TYPES,
    SPECS,
    Event,
    EventKind,
    FieldSpec,
    doc_table,
    make_event,
    validate_fields,
)
from manet_mesh.runlog import RunLogWriter, read_run
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.runlog.schemas import EVENT_SCHEMA, validate

ROOT = Path(manet_mesh.__file__).parent
DOC = ROOT.parent / "docs" / "run-log-v1.md"
MARKER = "<!-- event kinds: kept equal to manet_mesh/events.py by tests/test_events.py -->"
SAMPLE: dict[str, Any] = {"int": 3, "float": 1.5, "str": "antenna-2", "bool": False,
                          "list[str]": ["antenna-1", "antenna-2"]}
NAMES = ("base", "antenna-1", "agent")


# -- the doc -------------------------------------------------------------------------------------


def doc_kinds() -> dict[str, tuple[list[FieldSpec], str]]:
    """kind -> (fields, meaning), parsed from the table after MARKER in docs/run-log-v1.md."""
    text = DOC.read_text()
    assert text.count(MARKER) == 1, "the kinds table marker is missing from the doc"
    lines = text[text.index(MARKER) + len(MARKER):].strip().splitlines()
    assert lines[:2] == ["| kind | fields | meaning |", "|---|---|---|"], lines[:2]
    out: dict[str, tuple[list[FieldSpec], str]] = {}
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        m = re.fullmatch(r"\| `(\w+)` \| (.*?) \| (.*) \|", line)
        assert m, f"bad row in the doc's kinds table: {line!r}"
        kind, cell, meaning = m.groups()
        fields = [FieldSpec(n, t, bool(o)) for n, t, o in re.findall(  # type: ignore[arg-type]
            r"`(\w+)` (int|float|str|bool|list\[str\])( \(optional\))?", cell)]
        shown = ", ".join(f"`{f.name}` {f.type}" + (" (optional)" if f.optional else "")
                          for f in fields) or "none"
        assert shown == cell, f"{kind}: cannot read its fields cell {cell!r}"
        assert kind not in out, f"{kind} is listed twice in the doc"
        out[kind] = (fields, meaning)
    return out


def test_doc_table_equals_the_registry() -> None:
    doc = doc_kinds()
    registry = {str(k): (list(s.fields), s.description) for k, s in SPECS.items()}
    missing, extra = set(registry) - set(doc), set(doc) - set(registry)
    assert not missing and not extra, (
        f"docs/run-log-v1.md lacks {sorted(missing)} and lists unregistered {sorted(extra)}; "
        f"paste manet_mesh.events.doc_table():\n{doc_table()}")
    for kind, (fields, meaning) in registry.items():
        assert doc[kind] == (fields, meaning), f"{kind}: doc {doc[kind]} != registry"
    assert list(doc) == list(registry)  # same order, so the doc reads like the registry


def test_registry_is_complete_and_well_formed() -> None:
    assert set(SPECS) == set(EventKind)
    for kind, spec in SPECS.items():
        assert spec.description and "\n" not in spec.description, kind
        names = [f.name for f in spec.fields]
        assert len(set(names)) == len(names), kind
        assert all(f.type in FIELD_TYPES for f in spec.fields), kind
        assert not {"t", "node", "kind", "detail"} & set(names), kind  # writer arguments


# -- the code emits only registered kinds --------------------------------------------------------

KIND_ARG = {"event": 2, "Event": 2, "make_event": 2}  # callee -> index of its kind argument


def _strings(expr: ast.expr | None) -> list[ast.Constant]:
    if isinstance(expr, ast.Constant) and isinstance(expr.value, str):
        return [expr]
    if isinstance(expr, ast.IfExp):
        return _strings(expr.body) + _strings(expr.orelse)
    return []


def kind_uses(tree: ast.AST) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """(line, literal) passed as an event kind, and (line, name) of every EventKind.<name>."""
    literals: list[ast.Constant] = []
    members: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in KIND_ARG and (name != "event" or isinstance(func, ast.Attribute)):
                i = KIND_ARG[name]
                arg = node.args[i] if len(node.args) > i else next(
                    (k.value for k in node.keywords if k.arg == "kind"), None)
                literals += _strings(arg)
            elif (name == "append" and isinstance(func, ast.Attribute)
                  and isinstance(func.value, ast.Attribute) and func.value.attr == "events"
                  and node.args and isinstance(node.args[0], ast.Tuple)):
                literals += _strings(node.args[0].elts[0])  # the election's (kind, detail)
        elif isinstance(node, ast.Dict):
            keys = [k.value for k in node.keys if isinstance(k, ast.Constant)]
            if "kind" in keys and "node" in keys:
                literals += _strings(node.values[keys.index("kind")])
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
              and node.value.id == "EventKind"):
            members.append((node.lineno, node.attr))
    return [(c.lineno, c.value) for c in literals], members


def test_scanner_catches_a_typo() -> None:
    code = '''
log.event(t, "agent", "goal_reachd", "x")
log.event(t, "agent", "reconnected" if ok else "disconected")
make_event(t, "a", kind="chain_change")
events.append({"t": t, "node": n, "kind": "node_lots", "detail": ""})
out.events.append(("round_begun", "epoch 1"))
Event(t, "a", EventKind.GOAL_REACHD)
{"name": "x", "kind": "robot"}
'''
    literals, members = kind_uses(ast.parse(code))
    assert sorted(literals) == [(2, "goal_reachd"), (3, "disconected"), (3, "reconnected"),
                                (4, "chain_change"), (5, "node_lots"), (6, "round_begun")]
    assert members == [(7, "GOAL_REACHD")]


def test_every_kind_in_the_code_is_registered() -> None:
    known, bad, used = set(EventKind), [], set()
    members = set(EventKind.__members__)
    files = sorted(ROOT.rglob("*.py"))
    for path in files:
        literals, attrs = kind_uses(ast.parse(path.read_text(), str(path)))
        where = path.relative_to(ROOT.parent)
        bad += [f"{where}:{line}: kind {k!r}" for line, k in literals if k not in known]
        bad += [f"{where}:{line}: EventKind.{a}" for line, a in attrs if a not in members]
        used |= {k for _, k in literals} | {str(EventKind[a]) for _, a in attrs if a in members}
    assert not bad, "unregistered event kinds (add them to manet_mesh/events.py):\n" + \
        "\n".join(bad)
    assert len(files) > 30 and len(used) >= 15, (len(files), used)  # the scan saw the code


def test_every_registered_kind_appears_in_the_code() -> None:
    """The doc lists what can be emitted: a kind nobody emits any more must leave the registry.
    Looser than the scan above: any string constant or EventKind member outside events.py."""
    seen: set[str] = set()
    for path in ROOT.rglob("*.py"):
        if path.name == "events.py" and path.parent == ROOT:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                seen.add(node.value)
            elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                  and node.value.id == "EventKind" and node.attr in EventKind.__members__):
                seen.add(str(EventKind[node.attr]))
    assert {str(k) for k in EventKind} - seen == set()


# -- validation ----------------------------------------------------------------------------------


def test_unknown_kind_undeclared_missing_and_mistyped_fields_raise() -> None:
    with pytest.raises(ValueError, match="event kind 'goal_reachd' is not registered"):
        make_event(1.0, "agent", "goal_reachd")
    with pytest.raises(ValueError, match=r"event goal_reached: required field 'y' is missing"):
        make_event(1.0, "agent", "goal_reached", index=0, x=1.0)
    with pytest.raises(ValueError, match=r"event goal_reached: field 'z' is not declared"):
        make_event(1.0, "agent", "goal_reached", index=0, x=1.0, y=2.0, z=3.0)
    with pytest.raises(TypeError, match=r"event goal_reached: field 'index': must be int"):
        make_event(1.0, "agent", "goal_reached", index=0.0, x=1.0, y=2.0)
    with pytest.raises(TypeError, match=r"event node_lost: field 'exit_status': must be int"):
        make_event(1.0, "antenna-1", "node_lost", exit_status=True)  # a bool is no int
    with pytest.raises(TypeError, match=r"field 'order': must be list\[str\]"):
        make_event(1.0, "base", "chain_epoch_not_rising", epoch=1, order=[1], after_epoch=0)
    with pytest.raises(ValueError, match=r"event agent_resumed: field 'speed': must be a fin"):
        make_event(1.0, "agent", "agent_resumed", speed=float("nan"))
    with pytest.raises(ValueError, match="node must be a non-empty name"):
        make_event(1.0, "", "timeout")
    with pytest.raises(ValueError, match="event kind 'goal_reachd'"):
        Event(1.0, "agent", "goal_reachd")  # type: ignore[arg-type]


def test_event_is_immutable_and_normalised() -> None:
    given: dict[str, Any] = {"epoch": 2, "order": ["antenna-1"], "after_epoch": 2}
    ev = make_event(3, "base", "chain_epoch_not_rising", "x", **given)
    given["order"].append("antenna-2")  # the caller's list is not the event's
    assert ev.kind is EventKind.CHAIN_EPOCH_NOT_RISING and ev.kind == "chain_epoch_not_rising"
    assert ev.t == 3.0 and isinstance(ev.t, float)
    assert ev.fields == {"epoch": 2, "order": ("antenna-1",), "after_epoch": 2}
    with pytest.raises(TypeError):
        ev.fields["epoch"] = 3  # type: ignore[index]
    assert ev == Event.from_record(json.loads(json.dumps(ev.record())))
    assert make_event(0, "agent", "agent_resumed", speed=1).fields["speed"] == 1.0
    assert validate_fields("agent_waiting", {}) == {}  # optional fields may be left out


def test_every_kind_round_trips_through_the_writer_and_the_schema(tmp_path: Path) -> None:
    samples = {k: {f.name: SAMPLE[f.type] for f in s.fields} for k, s in SPECS.items()}
    with RunLogWriter(tmp_path) as w:
        w.scenario(scenario())
        for i, (kind, fields) in enumerate(samples.items()):
            w.event(0.1 * i, "antenna-1", kind, f"sample {kind}", **fields)
    run = read_run(tmp_path)
    assert [(e["kind"], e["fields"]) for e in run.events] == list(samples.items())
    for rec in run.events:
        validate(rec, EVENT_SCHEMA, "/events")
        validate(rec["fields"], EVENT_SCHEMA["$defs"][rec["kind"]], f"fields of {rec['kind']}")
    assert set(EVENT_SCHEMA["$defs"]) == {str(k) for k in EventKind}


# -- old logs ------------------------------------------------------------------------------------


def scenario() -> dict[str, Any]:
    def node(name: str, kind: str, v_max: float) -> dict[str, Any]:
        return {"name": name, "kind": kind, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0,
                "v_max": v_max}

    return {"name": "trio", "seed": 3, "T": 0.3,
            "nodes": [node("base", "base", 0.0), node("antenna-1", "antenna", 1.5),
                      node("agent", "agent", 1.0)],
            "obstacles": [], "agent": {"kind": "robot", "goals": [{"pos": [26.0, 0.0],
                                                                   "kind": "goal"}],
                                       "clearance": 10.0, "goal_tolerance": 1.0}}


def write_old_log(path: Path) -> None:
    """A log as manet-mesh wrote it before events had fields, plus a kind from the future."""
    records: list[tuple[str, dict[str, Any]]] = [("/scenario", scenario())]
    for k in range(2):
        for name, kind, x in zip(NAMES, ("base", "antenna", "agent"), (0.0, 12.0, 20.0),
                                 strict=True):
            records.append((f"/nodes/{name}/state", {"t": 0.3 * k, "step": k, "name": name,
                                                     "kind": kind, "pos": [x, 0.0],
                                                     "vel": [0.0, 0.0]}))
    records.append(("/events", {"t": 0.3, "node": "agent", "kind": "goal_reached",
                                "detail": "goal 0 at [26, 0]"}))
    records.append(("/events", {"t": 0.3, "node": "agent", "kind": "dust_storm",
                                "detail": "a newer writer's kind", "fields": {"m": 2}}))
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="manet-mesh 0.0.9")
        w.add_metadata("manet-mesh", {"run_log_version": "1", "writer": "manet-mesh 0.0.9"})
        w.add_metadata("manet-mesh-node", {"name": "agent", "run_id": "old"})
        sid = w.register_schema("any", "jsonschema", b'{"type": "object"}')
        channels: dict[str, int] = {}
        for topic, rec in records:
            cid = channels.setdefault(topic, w.register_channel(topic, "json", sid))
            ns = round(rec.get("t", 0.0) * 1e9)
            w.add_message(cid, log_time=ns, publish_time=ns, data=json.dumps(rec).encode())
        w.finish()


def test_old_records_without_fields_and_unknown_kinds_still_read(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_old_log(path)
    run = read_run(path)
    assert [(e["kind"], e["fields"]) for e in run.events] == [("goal_reached", {}),
                                                              ("dust_storm", {"m": 2})]
    assert [e["fields"] for e in read_node_log(path).events] == [{}, {"m": 2}]
    info = check_run(run).get("events")
    assert info.extra["unknown_kinds"] == ["dust_storm"] and "dust_storm" in info.detail
    with pytest.raises(ValueError, match="required field 'index' is missing"):
        Event.from_record(run.events[0])  # the strict form (merge) refuses it
