"""Reading run log v1 back: arrays for analysis, and recovery of truncated files.

A run killed mid-write leaves an MCAP without summary or footer, which the indexed reader
refuses.  So everything here streams records in file order (`StreamReader`) and stops at the
first incomplete one: a truncated file reads back as the prefix that made it to disk, flagged
`truncated`.  The stream is wrapped so a short read always raises `EndOfFile`; the stock
reader would otherwise hit a struct/decompression error on a record cut mid-way.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from numpy.typing import NDArray

import manet_mesh.runlog.schemas as schemas
from manet_mesh.runlog.writer import run_file

FloatArray = NDArray[np.float64]


class _ExactBytes(io.BytesIO):
    """BytesIO whose read(n) returns n bytes or raises EndOfFile (a truncated record)."""

    def read(self, size: int | None = -1, /) -> bytes:
        data = super().read(size)
        if size is not None and size >= 0 and len(data) < size:
            raise EndOfFile()
        return data


@dataclass
class _Scan:
    """Every complete record of an MCAP file, in file order."""

    profile: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    truncated: bool = False


def _scan(path: Path) -> _Scan:
    with path.open("rb") as f:
        data = f.read()
    if not data:
        raise ValueError(f"{path}: empty file (the writer died before its first flush)")
    out = _Scan()
    in_summary = False
    try:
        for rec in StreamReader(_ExactBytes(data), validate_crcs=True).records:
            if isinstance(rec, Message):
                out.messages.append(rec)
            elif isinstance(rec, Channel):
                out.channels.setdefault(rec.id, rec)
            elif isinstance(rec, Schema):
                out.schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Metadata) and not in_summary:
                out.metadata.append(rec)
            elif isinstance(rec, Attachment) and not in_summary:
                out.attachments.append(rec)
            elif isinstance(rec, Header):
                out.profile = rec.profile
            elif isinstance(rec, DataEnd | Footer):
                in_summary = True
    except EndOfFile:
        out.truncated = True
    except InvalidMagic as exc:
        raise ValueError(f"{path}: not an MCAP file ({exc})") from None
    except (McapError, ValueError) as exc:
        raise ValueError(f"{path}: corrupt MCAP after {len(out.messages)} messages: {exc}") from exc
    return out


@dataclass(frozen=True)
class RunData:
    """A run as arrays: one row per logged control step, one column per node."""

    scenario: dict[str, Any]
    names: tuple[str, ...]  # node names in /scenario order (base, antennas, agent)
    t: FloatArray  # (S,) sim time of each step [s]
    pos: FloatArray  # (S, N, 2) positions [m], NaN where a node has no state at that step
    vel: FloatArray  # (S, N, 2) commanded velocities [m/s], NaN likewise
    chains: list[dict[str, Any]]  # /chain records in order
    events: list[dict[str, Any]]  # /events records in order, each with its `fields` ({})
    truncated: bool = False  # the file ended mid-write; this is the complete prefix
    steps: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    kinds: tuple[str, ...] = ()  # node kinds, like names
    metadata: dict[str, str] = field(default_factory=dict)  # the "manet-mesh" record
    topics: dict[str, int] = field(default_factory=dict)  # message count per topic
    path: Path | None = None

    def index(self, name: str) -> int:
        """Column of node `name`."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no node {name!r} in this run (nodes: {self.names})") from None

    def node_param(self, key: str) -> FloatArray:
        """A per-node scenario number (r_max, d_max, d_min, v_max) in `names` order."""
        return np.array([float(n[key]) for n in self.scenario["nodes"]], dtype=np.float64)

    def chain_at(self, t: float) -> dict[str, Any] | None:
        """The latest /chain record at or before time t [s] (None before the first)."""
        best: dict[str, Any] | None = None
        for c in self.chains:
            if c["t"] <= t + 1e-9:
                best = c
            else:
                break
        return best


def _decode(path: Path, topic: str, msg: Message) -> dict[str, Any]:
    try:
        value = json.loads(msg.data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: {topic} at log_time {msg.log_time}: bad JSON: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {topic} at log_time {msg.log_time}: not a JSON object")
    return value


def event_of_message(path: Path, topic: str, msg: Message) -> dict[str, Any]:
    """An /events record with `fields` always present: a record of an older log, written
    before events had fields, reads as having none.  Kinds are not checked: a v1 reader must
    accept kinds it does not know (manet_mesh.events.Event.from_record is the strict form)."""
    rec = _decode(path, topic, msg)
    fields = rec.setdefault("fields", {})
    if not isinstance(fields, dict):
        raise ValueError(f"{path}: {topic} at log_time {msg.log_time}: fields is not a JSON "
                         f"object: {fields!r}")
    return rec


def read_run(path: Path | str) -> RunData:
    """Read a run directory (or its .mcap file) into arrays; tolerates a truncated file.

    When truncated, a last step that fewer nodes reported than the busiest step is dropped
    (it was being written when the process died), so every kept step is as complete as the
    run made it.
    """
    src = run_file(path)
    if not src.is_file():
        raise FileNotFoundError(f"run log not found: {src}")
    scan = _scan(src)
    meta = next((m.metadata for m in scan.metadata if m.name == schemas.METADATA_NAME), None)
    if meta is None:
        raise ValueError(f"{src}: no {schemas.METADATA_NAME!r} metadata record; not a run log")
    version = meta.get("run_log_version")
    if version != schemas.RUN_LOG_VERSION:
        raise ValueError(
            f"{src}: run_log_version {version!r}; this reader reads {schemas.RUN_LOG_VERSION!r}"
        )
    scenario: dict[str, Any] | None = None
    chains: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    states: list[tuple[str, dict[str, Any]]] = []
    topics: dict[str, int] = {}
    for msg in scan.messages:
        channel = scan.channels.get(msg.channel_id)
        if channel is None:
            raise ValueError(f"{src}: message on unknown channel id {msg.channel_id}")
        topic = channel.topic
        topics[topic] = topics.get(topic, 0) + 1
        if topic == schemas.TOPIC_SCENE:
            continue  # for Foxglove; nothing here that the other topics do not hold
        if topic == schemas.TOPIC_SCENARIO:
            scenario = _decode(src, topic, msg)
        elif topic == schemas.TOPIC_CHAIN:
            chains.append(_decode(src, topic, msg))
        elif topic == schemas.TOPIC_EVENTS:
            events.append(event_of_message(src, topic, msg))
        elif schemas.node_of_state_topic(topic) is not None:
            states.append((topic, _decode(src, topic, msg)))
    if scenario is None:
        raise ValueError(f"{src}: no {schemas.TOPIC_SCENARIO} message")
    try:
        schemas.check_scenario(scenario)
    except ValueError as exc:
        raise ValueError(f"{src}: {exc}") from None
    names = tuple(str(n["name"]) for n in scenario["nodes"])
    kinds = tuple(str(n["kind"]) for n in scenario["nodes"])
    steps, t, pos, vel = _state_arrays(src, names, states, scan.truncated)
    return RunData(
        scenario=scenario,
        names=names,
        t=t,
        pos=pos,
        vel=vel,
        chains=chains,
        events=events,
        truncated=scan.truncated,
        steps=steps,
        kinds=kinds,
        metadata=dict(meta),
        topics=topics,
        path=src,
    )


def _state_arrays(
    src: Path, names: tuple[str, ...], states: list[tuple[str, dict[str, Any]]], truncated: bool
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]:
    column = {name: i for i, name in enumerate(names)}
    m = len(states)
    step_of = np.empty(m, dtype=np.int64)
    t_of = np.empty(m, dtype=np.float64)
    col_of = np.empty(m, dtype=np.int64)
    pv = np.empty((m, 4), dtype=np.float64)
    for k, (topic, rec) in enumerate(states):
        col = column.get(rec.get("name"))  # type: ignore[arg-type]
        if col is None:
            raise ValueError(f"{src}: {topic}: node {rec.get('name')!r} is not in /scenario")
        try:
            col_of[k] = col
            step_of[k] = int(rec["step"])
            t_of[k] = float(rec["t"])
            pv[k] = (rec["pos"][0], rec["pos"][1], rec["vel"][0], rec["vel"][1])
        except KeyError as exc:
            raise ValueError(f"{src}: {topic} record {k}: missing field {exc}") from None
        except (TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"{src}: {topic} record {k}: bad field: {exc}") from None
    steps, first, row_of = np.unique(step_of, return_index=True, return_inverse=True)
    n_steps, n_nodes = steps.shape[0], len(names)
    pos = np.full((n_steps, n_nodes, 2), np.nan)
    vel = np.full((n_steps, n_nodes, 2), np.nan)
    pos[row_of, col_of] = pv[:, 0:2]
    vel[row_of, col_of] = pv[:, 2:4]
    t = t_of[first]
    if truncated and n_steps > 1:
        reported = np.isfinite(pos[:, :, 0]).sum(axis=1)
        if reported[-1] < reported.max():
            steps, t, pos, vel = steps[:-1], t[:-1], pos[:-1], vel[:-1]
    return steps.astype(np.int64), t, pos, vel


def recover(src: Path, dst: Path) -> int:
    """Copy every complete record of a (possibly truncated) run log into a finished file.

    Returns the number of messages written.  `src` may be a run directory; `dst` a run
    directory or a .mcap path.  The "manet-mesh" metadata is kept and a
    "manet-mesh-recovery" record says where the file came from.
    """
    src_file, dst_file = run_file(src), run_file(dst)
    if not src_file.is_file():
        raise FileNotFoundError(f"run log not found: {src_file}")
    if dst_file.resolve() == src_file.resolve():
        raise ValueError(f"recover: destination {dst_file} is the source")
    scan = _scan(src_file)
    dst_file.parent.mkdir(parents=True, exist_ok=True)
    with dst_file.open("wb") as out:
        writer = Writer(out)
        writer.start(profile=scan.profile, library="manet-mesh recover")
        for meta in scan.metadata:
            writer.add_metadata(meta.name, dict(meta.metadata))
        writer.add_metadata(
            "manet-mesh-recovery",
            {
                "source": str(src_file),
                "source_truncated": str(scan.truncated).lower(),
                "messages": str(len(scan.messages)),
            },
        )
        for att in scan.attachments:
            writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        schema_ids = {0: 0}
        for sid, schema in scan.schemas.items():
            schema_ids[sid] = writer.register_schema(schema.name, schema.encoding, schema.data)
        channel_ids: dict[int, int] = {}
        for cid, ch in scan.channels.items():
            channel_ids[cid] = writer.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata)
            )
        for msg in scan.messages:
            if msg.channel_id not in channel_ids:
                raise ValueError(f"{src_file}: message on unknown channel id {msg.channel_id}")
            writer.add_message(
                channel_ids[msg.channel_id],
                log_time=msg.log_time,
                data=msg.data,
                publish_time=msg.publish_time,
                sequence=msg.sequence,
            )
        writer.finish()  # type: ignore[no-untyped-call]
    return len(scan.messages)
