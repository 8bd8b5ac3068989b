"""Run log v1: round trip, the contract's encodings and schemas, NaN, truncation, recovery."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from manet_mesh.runlog import RunLogWriter, foxglove, read_run, recover, run_file, schemas
from manet_mesh.runlog.schemas import SchemaError, validate

NAMES = ["base", "antenna-1", "antenna-2", "agent"]
KINDS = ["base", "antenna", "antenna", "agent"]


def scenario() -> dict[str, Any]:
    def node(name: str, kind: str) -> dict[str, Any]:
        v_max = {"base": 0.0, "antenna": 1.5, "agent": 1.0}[kind]
        return {
            "name": name,
            "kind": kind,
            "r_max": 24.0,
            "d_max": 16.0,
            "d_min": 6.0,
            "v_max": v_max,
        }

    return {
        "name": "tiny",
        "seed": 7,
        "T": 0.3,
        "nodes": [node(n, k) for n, k in zip(NAMES, KINDS, strict=True)],
        "obstacles": [{"segment": [[0.0, 30.0], [50.0, 30.0]]}],
        "agent": {
            "kind": "robot",
            "goals": [{"pos": [40.0, 0.0], "kind": "via"}, {"pos": [45.0, 5.0], "kind": "goal"}],
            "clearance": 10.0,
            "goal_tolerance": 1.0,
        },
        "extra_field": {"kept": True},
    }


def positions(steps: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.array([[0.0, 0.0], [12.0, 0.0], [24.0, 0.0], [34.0, 0.0]])
    drift = rng.uniform(-0.2, 0.2, size=(steps, 4, 2)).cumsum(axis=0)
    drift[:, 0] = 0.0
    return np.asarray(base[None] + drift)


def write_run(
    out: Path, steps: int = 20, chunk_size: int = 256 * 1024, flush_every: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    pos = positions(steps)
    vel = np.diff(pos, axis=0, append=pos[-1:]) / 0.3
    with RunLogWriter(out, chunk_size=chunk_size, metadata={"scenario_file": "tiny.toml"}) as w:
        w.scenario(scenario())
        w.chain(0.0, 0, ["antenna-1", "antenna-2"], "antenna-2")
        for k in range(steps):
            t = k * 0.3
            for i, (name, kind) in enumerate(zip(NAMES, KINDS, strict=True)):
                w.state(
                    t,
                    k,
                    name,
                    kind,
                    (pos[k, i, 0], pos[k, i, 1]),
                    (vel[k, i, 0], vel[k, i, 1]),
                    active=["avoid", "keep-prev"],
                )
            if k == steps // 2:
                w.chain(t, 1, ["antenna-2", "antenna-1"], None)
                w.event(t, "agent", "agent_waiting", "link at 15.9 m", antenna="antenna-2")
                w.event(t, "base", "chain_epoch_not_rising", "left out", epoch=1,
                        order=("antenna-2", "antenna-1"), after_epoch=1)
            snapshot = {n: (float(pos[k, i, 0]), float(pos[k, i, 1])) for i, n in enumerate(NAMES)}
            w.scene(t, snapshot, ["antenna-1", "antenna-2"], "antenna-2")
            if flush_every and k % flush_every == 0:
                w.flush()
    return pos, vel


def test_round_trip_is_exact(tmp_path: Path) -> None:
    pos, vel = write_run(tmp_path / "run")
    run = read_run(tmp_path / "run")
    assert run.scenario == scenario()
    assert run.names == tuple(NAMES) and run.kinds == tuple(KINDS)
    assert not run.truncated
    np.testing.assert_array_equal(run.steps, np.arange(20))
    np.testing.assert_array_equal(run.t, np.arange(20) * 0.3)
    np.testing.assert_array_equal(run.pos, pos)
    np.testing.assert_array_equal(run.vel, vel)
    assert [c["epoch"] for c in run.chains] == [0, 1]
    assert run.chains[1] == {
        "t": 10 * 0.3,
        "epoch": 1,
        "order": ["antenna-2", "antenna-1"],
        "agent_link": None,
    }
    assert run.events == [
        {"t": 3.0, "node": "agent", "kind": "agent_waiting", "detail": "link at 15.9 m",
         "fields": {"antenna": "antenna-2"}},
        {"t": 3.0, "node": "base", "kind": "chain_epoch_not_rising", "detail": "left out",
         "fields": {"epoch": 1, "order": ["antenna-2", "antenna-1"], "after_epoch": 1}},
    ]
    assert run.metadata["run_log_version"] == "1"
    assert run.metadata["scenario_file"] == "tiny.toml"
    assert run.topics["/nodes/agent/state"] == 20 and run.topics["/scene"] == 20
    assert run.chain_at(2.9) == run.chains[0] and run.chain_at(3.0) == run.chains[1]
    # A directory and its .mcap are the same run.
    np.testing.assert_array_equal(read_run(tmp_path / "run" / "run.mcap").pos, pos)


def test_contract_encodings_times_and_schemas(tmp_path: Path) -> None:
    write_run(tmp_path)
    with run_file(tmp_path).open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == ""
        metas = list(reader.iter_metadata())
        assert [m.name for m in metas] == ["manet-mesh"]
        assert metas[0].metadata["run_log_version"] == "1"
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic for ch in summary.channels.values()}
        assert topics == {"/scenario", "/chain", "/events", "/scene"} | {
            f"/nodes/{n}/state" for n in NAMES
        }
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        names = {summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert "foxglove.SceneUpdate" in names
        count = 0
        for msg_schema, channel, message in reader.iter_messages(log_time_order=False):
            assert msg_schema is not None
            record = json.loads(message.data)
            validate(record, json.loads(msg_schema.data), channel.topic)
            t = record["entities"][0]["timestamp"] if channel.topic == "/scene" else None
            expected = (
                t["sec"] * 10**9 + t["nsec"] if t is not None else round(record.get("t", 0.0) * 1e9)
            )
            assert message.log_time == message.publish_time == expected
            count += 1
        assert count == 1 + 2 + 2 + 20 * 4 + 20


def test_nan_and_bad_input_raise_naming_the_field(tmp_path: Path) -> None:
    with RunLogWriter(tmp_path) as w:
        w.scenario(scenario())
        with pytest.raises(ValueError, match="/nodes/antenna-1/state"):
            w.state(0.0, 0, "antenna-1", "antenna", (math.nan, 0.0), (0.0, 0.0))
        with pytest.raises(ValueError, match="/events: t must be a finite"):
            w.event(math.nan, "agent", "goal_reached", index=0, x=1.0, y=2.0)
        with pytest.raises(ValueError, match="/events: event kind 'goal_reachd' is not regis"):
            w.event(1.0, "agent", "goal_reachd", index=0, x=1.0, y=2.0)
        with pytest.raises(TypeError, match="/events: event goal_reached: field 'index'"):
            w.event(1.0, "agent", "goal_reached", index="0", x=1.0, y=2.0)
        with pytest.raises(ValueError, match="/scene"):
            w.scene(0.0, {"agent": (math.inf, 0.0)}, [], None)
        with pytest.raises(ValueError, match="not a node of the scenario"):
            w.state(0.0, 0, "antenna-9", "antenna", (0.0, 0.0), (0.0, 0.0))
        with pytest.raises(ValueError, match="kind 'antenna', but agent is 'agent'"):
            w.state(0.0, 0, "agent", "antenna", (0.0, 0.0), (0.0, 0.0))
        with pytest.raises(TypeError):
            w.state(0.0, 1.5, "agent", "agent", (0.0, 0.0), (0.0, 0.0))  # type: ignore[arg-type]
        w.state(0.0, 0, "agent", "agent", (1.0, 2.0), (0.0, 0.0))
    run = read_run(tmp_path)  # nothing half-written by the failed calls
    assert run.topics == {"/scenario": 1, "/nodes/agent/state": 1}
    np.testing.assert_array_equal(run.pos[0, -1], [1.0, 2.0])
    with pytest.raises(ValueError, match="already closed"):
        w.event(1.0, "agent", "goal_reached", index=0, x=1.0, y=2.0)


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda s: s["nodes"][1].__setitem__("r_max", math.nan), r"scenario\.nodes\[1\]\.r_max"),
        (lambda s: s["agent"].pop("clearance"), r"scenario\.agent\.clearance: missing"),
        (
            lambda s: s["agent"]["goals"][0].__setitem__("kind", "stop"),
            r"scenario\.agent\.goals\[0\]\.kind",
        ),
        (lambda s: s["nodes"].reverse(), r"scenario\.nodes\[0\]"),
        (lambda s: s["nodes"][2].__setitem__("name", "antenna-1"), "not unique"),
    ],
)
def test_bad_scenario_names_the_field(tmp_path: Path, mutate: Any, field: str) -> None:
    bad = scenario()
    mutate(bad)
    with RunLogWriter(tmp_path) as w, pytest.raises(SchemaError, match=field):
        w.scenario(bad)


def test_truncated_file_reads_a_prefix_and_recovers(tmp_path: Path) -> None:
    pos, _ = write_run(tmp_path / "full", steps=40, chunk_size=2048)
    full = run_file(tmp_path / "full").read_bytes()
    total = 1 + 2 + 2 + 40 * 4 + 40
    seen_lengths = set()
    for cut in np.linspace(len(full) * 0.15, len(full) - 1, 17).astype(int):
        src = tmp_path / f"cut{cut}.mcap"
        src.write_bytes(full[:cut])
        run = read_run(src)
        assert run.truncated
        s = run.pos.shape[0]
        seen_lengths.add(s)
        assert s <= 40
        np.testing.assert_array_equal(run.pos, pos[:s])
        assert np.isfinite(run.pos).all()  # a half-written last step is dropped
        dst = tmp_path / f"rec{cut}"
        n = recover(src, dst)
        assert 0 < n <= total
        with run_file(dst).open("rb") as f:
            reader = make_reader(f)
            assert sum(1 for _ in reader.iter_messages()) == n
            names = [m.name for m in reader.iter_metadata()]
            assert names == ["manet-mesh", "manet-mesh-recovery"]
        again = read_run(dst)
        assert not again.truncated
        np.testing.assert_array_equal(again.pos, run.pos)
        assert again.scenario == run.scenario
    assert len(seen_lengths) > 3  # the cuts really landed at different places
    # Recovering a finished file copies it whole.
    assert recover(tmp_path / "full", tmp_path / "copy") == total


def test_too_short_or_empty_files_fail_clearly(tmp_path: Path) -> None:
    write_run(tmp_path / "full")
    full = run_file(tmp_path / "full").read_bytes()
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(ValueError, match="empty file"):
        read_run(tmp_path / "empty.mcap")
    (tmp_path / "head.mcap").write_bytes(full[:30])
    with pytest.raises(ValueError, match=r"head\.mcap"):
        read_run(tmp_path / "head.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match="not an MCAP file"):
        read_run(tmp_path / "junk.mcap")
    with pytest.raises(FileNotFoundError, match="nowhere"):
        read_run(tmp_path / "nowhere")


def test_flush_leaves_a_readable_prefix_while_still_writing(tmp_path: Path) -> None:
    """What a SIGKILL right after flush() leaves on disk: every flushed step."""
    live = run_file(tmp_path / "live")
    with RunLogWriter(live, chunk_size=1 << 20) as w:
        w.scenario(scenario())
        (tmp_path / "at_start.mcap").write_bytes(live.read_bytes())  # scenario() flushed
        for k in range(5):
            for name, kind in zip(NAMES, KINDS, strict=True):
                w.state(k * 0.3, k, name, kind, (float(k), 0.0), (0.0, 0.0))
        w.flush()
        (tmp_path / "killed.mcap").write_bytes(live.read_bytes())
        for name, kind in zip(NAMES[:2], KINDS[:2], strict=True):
            w.state(1.5, 5, name, kind, (5.0, 0.0), (0.0, 0.0))  # half of step 5
        w.flush()
        (tmp_path / "mid_step.mcap").write_bytes(live.read_bytes())
    start = read_run(tmp_path / "at_start.mcap")
    assert start.truncated and start.scenario == scenario() and start.pos.shape == (0, 4, 2)
    killed = read_run(tmp_path / "killed.mcap")
    assert killed.truncated
    np.testing.assert_array_equal(killed.steps, np.arange(5))
    # The half-written step 5 is dropped from a truncated file ...
    mid = read_run(tmp_path / "mid_step.mcap")
    assert mid.truncated and mid.steps.tolist() == list(range(5))
    # ... but kept, with NaN for the silent nodes, in a finished one.
    done = read_run(live)
    assert not done.truncated and done.steps.tolist() == list(range(6))
    assert np.isnan(done.pos[5, 2:]).all() and np.isfinite(done.pos[5, :2]).all()


def test_scene_update_matches_foxglove_schema_and_margins(tmp_path: Path) -> None:
    with RunLogWriter(tmp_path, scene_every=3) as w:
        w.scenario(scenario())
        where = {
            "base": (0.0, 0.0),
            "antenna-1": (15.0, 0.0),
            "antenna-2": (35.0, 0.0),
            "agent": (60.0, 0.0),
        }  # links 15 (<= d_max), 20 (<= r_max), 25 (> r_max)
        for k in range(10):
            w.scene(k * 0.3, where, ["antenna-1", "antenna-2"], "antenna-2")
    with run_file(tmp_path).open("rb") as f:
        msgs = [(s, m) for s, _, m in make_reader(f).iter_messages(topics=["/scene"])]
    assert len(msgs) == 4  # calls 1, 4, 7, 10
    schema_rec, message = msgs[1]
    assert schema_rec is not None
    assert schema_rec.name == "foxglove.SceneUpdate"
    embedded = json.loads(schema_rec.data)
    assert embedded == foxglove.SCENE_UPDATE_SCHEMA
    update = json.loads(message.data)
    validate(update, embedded, "/scene")
    assert message.log_time == round(3 * 0.3 * 1e9)
    entities = {e["id"]: e for e in update["entities"]}
    assert set(entities) == {"walls", "goals", "nodes", "chain"}
    prim_keys = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
    for e in entities.values():
        assert e["frame_id"] == "map"
        assert e["timestamp"] == {"sec": 0, "nsec": 900_000_000}
        assert all(isinstance(e[key], list) for key in prim_keys)
    assert len(entities["nodes"]["spheres"]) == 4
    colors = {
        (round(s["color"]["r"], 2), round(s["color"]["b"], 2)) for s in entities["nodes"]["spheres"]
    }
    assert (0.1, 1.0) in colors and (0.9, 0.1) in colors  # agent blue, antennas red
    (walls,) = entities["walls"]["lines"]
    assert walls["type"] == 2 and len(walls["points"]) == 2
    (links,) = entities["chain"]["lines"]
    per_link = [links["colors"][i] for i in range(0, len(links["colors"]), 2)]
    expected = [foxglove.LINK_OK, foxglove.LINK_WARN, foxglove.LINK_BROKEN]
    assert [(c["r"], c["g"], c["b"], c["a"]) for c in per_link] == expected
    assert len(entities["goals"]["lines"][0]["points"]) == 2 * 2 * 2  # a cross per goal


def test_embedded_foxglove_schema_is_the_upstream_file() -> None:
    text = foxglove.SCENE_UPDATE_SCHEMA_TEXT
    assert len(text) == 42453  # foxglove/schemas schemas/jsonschema/SceneUpdate.json
    digest = hashlib.sha256(text.encode()).hexdigest()
    assert digest == "2455f10bc99a7cb3ef046c4ba4f2b8aeefaba8cfb4be21ba54f96085fdf3f79c"
    entity = foxglove.SCENE_UPDATE_SCHEMA["properties"]["entities"]["items"]
    assert entity["title"] == "foxglove.SceneEntity"
    assert list(entity["properties"])[-8:] == [
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ]


def test_validator_rejects_what_the_schemas_forbid() -> None:
    good = {"t": 0.3, "step": 1, "name": "agent", "kind": "agent", "pos": [0, 1], "vel": [0, 0]}
    validate(good, schemas.STATE_SCHEMA)
    validate({**good, "active": ["a"], "future_field": 3}, schemas.STATE_SCHEMA)
    for bad, where in [
        ({**good, "pos": [0, 1, 2]}, r"\$\.pos"),
        ({**good, "step": True}, r"\$\.step"),
        ({**good, "kind": "drone"}, r"\$\.kind"),
        ({**good, "t": -1.0}, r"\$\.t"),
        ({**good, "active": [1]}, r"\$\.active\[0\]"),
    ]:
        with pytest.raises(SchemaError, match=where):
            validate(bad, schemas.STATE_SCHEMA)
    chain = {"t": 0.0, "epoch": 0, "order": [], "agent_link": None}
    validate(chain, schemas.CHAIN_SCHEMA)
    with pytest.raises(SchemaError, match="agent_link"):
        validate({**chain, "agent_link": 3}, schemas.CHAIN_SCHEMA)
