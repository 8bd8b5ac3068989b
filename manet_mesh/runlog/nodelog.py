"""NodeLogWriter: the log one node process writes (OUT/nodes/<name>.mcap), and its reader.

When every node is its own OS process, no process sees the whole run, so each node logs what
it alone knows: its state (the run log v1 record), what it sent, what it received and what the
link model decided, what its controller used at each step, the chain it follows, and its
events.  The launcher merges the node logs into run.mcap (`manet_mesh.runlog.merge`).

Same codec and schemas as RunLogWriter (imported from it, not copied), so a state record here
is byte-for-byte what the simulation writes.  log_time is sim time; publish_time is wall time,
which is what tells how late a record was written when a node fell behind.

Durability is the point of this module: a node can be SIGKILLed (by the launcher on timeout,
by the OOM killer) and must still leave its log up to about a second before its death.  The
mcap writer keeps the open chunk in memory and its stream is buffered, so nothing reaches the
OS until a flush; `maybe_flush(now_wall)`, called by the node loop every step, flushes so that
no record stays unflushed for longer than `flush_period` wall seconds.  Nothing global is
installed (no signal handlers, no atexit): the node handles SIGTERM and calls close().
"""

from __future__ import annotations

import json
import math
import operator
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Final

from mcap.well_known import MessageEncoding, SchemaEncoding

import manet_mesh.runlog.schemas as schemas
from manet_mesh import __version__
from manet_mesh.events import EventKind, FieldValue
from manet_mesh.runlog.mcapfile import McapFile
from manet_mesh.runlog.reader import _decode, _scan, event_of_message
from manet_mesh.runlog.writer import _SCHEMAS, _ns, encode, event_record

NODES_DIR: Final = "nodes"
_NODE_SCHEMAS: Final[dict[str, tuple[str, str]]] = {
    "scenario": _SCHEMAS["scenario"],
    "state": _SCHEMAS["state"],
    "chain": _SCHEMAS["chain"],
    "event": _SCHEMAS["event"],
    "tx": ("manet_mesh.NodeTx", json.dumps(schemas.TX_SCHEMA, indent=2)),
    "rx": ("manet_mesh.NodeRx", json.dumps(schemas.RX_SCHEMA, indent=2)),
    "used": ("manet_mesh.NodeUsed", json.dumps(schemas.USED_SCHEMA, indent=2)),
}


def node_log_path(run_dir: Path | str, name: str, suffix: str = "") -> Path:
    """OUT/nodes/<name><suffix>.mcap.  A restarted node needs a new file (e.g. suffix
    ".<incarnation>"): the writer truncates its path, and merge finds a node's logs by their
    metadata, not by file name."""
    return Path(run_dir) / NODES_DIR / f"{name}{suffix}.mcap"


class NodeLogWriter:
    """Writes the log of node `name` to `path` (a .mcap file, or a run directory: then
    path/nodes/<name>.mcap).  Context manager; leaving the block finishes the file.

    `clock` names the node's clock ("lockstep", "realtime"); `incarnation` tells apart two
    runs of the same node in one run (both land in the "manet-mesh-node" metadata record).
    """

    def __init__(
        self, path: Path | str, *, name: str, run_id: str, incarnation: str | int, clock: str,
        flush_period: float = 1.0, chunk_size: int = 16 * 1024,
    ) -> None:
        if not name or "/" in name:
            raise ValueError(f"node log: bad node name {name!r}")
        if not flush_period > 0.0:
            raise ValueError(f"node log: flush_period must be > 0 [s], got {flush_period!r}")
        p = Path(path)
        self.path = p if p.suffix == ".mcap" else node_log_path(p, name)
        self.name = name
        self._rx_topic = schemas.node_topic(name, "rx")
        self.flush_period = flush_period
        self._file = McapFile(self.path, chunk_size=chunk_size, metadata={
            # The v1 record too, so read_run() opens a node log as a one-node run.
            schemas.METADATA_NAME: {
                "run_log_version": schemas.RUN_LOG_VERSION,
                "writer": f"manet-mesh {__version__}", "log": "node", "run_id": str(run_id)},
            schemas.NODE_METADATA_NAME: {
                "name": name, "run_id": str(run_id), "incarnation": str(incarnation),
                "clock": str(clock), "node_log_version": schemas.NODE_LOG_VERSION}})
        self._mcap = self._file.writer
        self._file.flush()  # the metadata is on disk before the first record
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._kind: str | None = None
        self._kinds: dict[str, str] | None = None  # from /scenario
        self._last_flush: float | None = None  # wall time of the last maybe_flush flush
        self._last_call: float | None = None
        self._dirty = False
        self.records = 0  # written so far
        self.flushed = 0  # of which on disk (as far as a SIGKILL is concerned)

    def __enter__(self) -> NodeLogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def _closed(self) -> bool:
        return self._file.closed

    def close(self) -> None:
        """Finish the file (summary, footer) and close it; idempotent."""
        if self._closed:
            return
        self._file.close()
        self.flushed = self.records

    def flush(self) -> None:
        """Write the open chunk and flush the stream: a SIGKILL loses nothing before here."""
        if not self._closed:
            self._file.flush()
            self.flushed = self.records
            self._dirty = False

    def maybe_flush(self, now_wall: float) -> bool:
        """Flush if the next call would come too late; call once per node step.

        `now_wall` is any wall clock in seconds (time.monotonic()), the same one every call.
        Flushing only when `flush_period` has passed would let records wait up to one period
        plus one step; instead this flushes when the period would be exceeded by the next call,
        assuming it comes after the same gap as this one.  Returns True when it flushed.
        """
        gap = 0.0 if self._last_call is None else max(0.0, now_wall - self._last_call)
        self._last_call = now_wall
        due = self._last_flush is None or now_wall - self._last_flush + gap >= self.flush_period
        if not due:
            return False
        self._last_flush = now_wall
        if self._dirty:
            self.flush()
            return True
        return False

    def _write(self, topic: str, schema_key: str, t: float, record: Mapping[str, Any],
               data: bytes | None = None) -> None:
        """`data`: the record already encoded (the hot records' fast path), else encoded."""
        if self._closed:
            raise ValueError(f"node log {topic}: writer for {self.path} is already closed")
        log_time = _ns(topic, t)
        if data is None:
            data = encode(topic, record)
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema_ids.get(schema_key)
            if sid is None:
                sname, text = _NODE_SCHEMAS[schema_key]
                sid = self._mcap.register_schema(sname, SchemaEncoding.JSONSchema, text.encode())
                self._schema_ids[schema_key] = sid
            cid = self._mcap.register_channel(topic, MessageEncoding.JSON, sid)
            self._channels[topic] = cid
        self._mcap.add_message(cid, log_time=log_time, data=data, publish_time=time.time_ns())
        self.records += 1
        self._dirty = True

    # -- records -----------------------------------------------------------------------------

    def scenario(self, resolved: dict[str, Any]) -> None:
        """The resolved scenario (once), so the node log is self-describing; flushed at once."""
        topic = schemas.TOPIC_SCENARIO
        if self._kinds is not None:
            raise ValueError(f"node log {topic}: scenario() called twice")
        schemas.check_scenario(resolved)
        kinds = {str(n["name"]): str(n["kind"]) for n in resolved["nodes"]}
        if self.name not in kinds:
            raise ValueError(f"node log {topic}: {self.name!r} is not a node of the scenario")
        self._write(topic, "scenario", 0.0, resolved)
        self._kinds = kinds
        self.flush()

    def state(
        self, t: float, step: int, name: str, kind: str, pos: tuple[float, float],
        vel: tuple[float, float], active: Sequence[str] | None = None,
    ) -> None:
        """This node at one control step: the run log v1 state record (RunLogWriter.state)."""
        topic = schemas.state_topic(self.name)
        if name != self.name:
            raise ValueError(f"node log {topic}: state of {name!r} in the log of {self.name!r}")
        expected = self._kind or (self._kinds or {}).get(name)
        if expected is None and kind not in schemas.NODE_KINDS:
            raise ValueError(f"node log {topic}: kind must be one of {schemas.NODE_KINDS}")
        if expected is not None and kind != expected:
            raise ValueError(f"node log {topic}: kind {kind!r}, but {name} is {expected!r}")
        record: dict[str, Any] = {
            "t": float(t), "step": operator.index(step), "name": name, "kind": kind,
            "pos": [float(pos[0]), float(pos[1])], "vel": [float(vel[0]), float(vel[1])],
        }
        if active is not None:
            record["active"] = [str(a) for a in active]
        self._write(topic, "state", t, record)
        self._kind = kind

    def tx(self, t: float, msg_type: str, seq: int, nbytes: int,
           wall: float | None = None) -> None:
        """A message this node published: its type, sequence number and encoded size [B];
        `wall`: when it was handed to the transport [s since epoch] (default: now)."""
        record = {"t": float(t), "type": str(msg_type), "seq": operator.index(seq),
                  "bytes": operator.index(nbytes),
                  "wall": time.time() if wall is None else float(wall)}  # [s since epoch]
        self._write(schemas.node_topic(self.name, "tx"), "tx", t, record)

    def rx(
        self, t: float, src: str, msg_type: str, seq: int, t_send: float,
        delivered: bool, reason: str, delay: float | None, arrived: float | None = None,
    ) -> None:
        """A message received from `src` and the link model's decision (reason, delay [s]);
        `arrived`: when the transport got it [wall s since epoch], None if not measured."""
        record = {
            "t": float(t), "src": str(src), "type": str(msg_type), "seq": operator.index(seq),
            "t_send": float(t_send), "delivered": bool(delivered), "reason": str(reason),
            "delay": None if delay is None else float(delay),
            "wall": time.time(),  # when the node loop took it from the queue [s since epoch]
            "arrived": None if arrived is None else float(arrived),  # [s since epoch]
        }
        self._write(self._rx_topic, "rx", t, record, _rx_json(record))

    def used(
        self, t: float, step: int, neighbours: Mapping[str, float] | Iterable[tuple[str, float]],
        active: Sequence[str], compute_us: float, deadline_missed: bool,
    ) -> None:
        """What step `step` used: neighbour poses (name -> age [s]), tasks, compute [us]."""
        pairs = neighbours.items() if isinstance(neighbours, Mapping) else neighbours
        record = {
            "t": float(t), "step": operator.index(step),
            "neighbours": [{"name": str(n), "age": float(a)} for n, a in pairs],
            "active": [str(a) for a in active], "compute_us": float(compute_us),
            "deadline_missed": bool(deadline_missed),
        }
        self._write(schemas.node_topic(self.name, "used"), "used", t, record)

    def chain(self, t: float, epoch: int, order: Sequence[str], agent_link: str | None) -> None:
        """The chain this node follows, when it changes (the run's /chain comes from these)."""
        record = {
            "t": float(t), "epoch": operator.index(epoch), "order": [str(o) for o in order],
            "agent_link": None if agent_link is None else str(agent_link),
        }
        self._write(schemas.node_topic(self.name, "chain"), "chain", t, record)

    def event(self, t: float, node: str, kind: EventKind | str, detail: str = "", /,
              **fields: FieldValue) -> None:
        """A run log v1 event (`node` is the node it happened to, not always this one): a
        registered kind with its declared fields as keywords (RunLogWriter.event)."""
        topic = schemas.TOPIC_EVENTS
        self._write(topic, "event", t, event_record(f"node log {topic}", t, node, kind, detail,
                                                    fields))


def _plain_str(s: str) -> bool:
    """JSON needs no escape for it (the encoder's ensure_ascii output is the text itself)."""
    return s.isascii() and s.isprintable() and '"' not in s and "\\" not in s


def _rx_json(r: Mapping[str, Any]) -> bytes | None:
    """An rx record encoded as `encode` would, byte for byte, about 4x faster (one is
    written per message received); None (the general encoder) for anything unusual."""
    t, ts, w, d, a = r["t"], r["t_send"], r["wall"], r["delay"], r["arrived"]
    if not (math.isfinite(t) and math.isfinite(ts) and math.isfinite(w)
            and (d is None or math.isfinite(d)) and (a is None or math.isfinite(a))
            and _plain_str(r["src"]) and _plain_str(r["type"]) and _plain_str(r["reason"])):
        return None
    return (f'{{"t":{t!r},"src":"{r["src"]}","type":"{r["type"]}","seq":{r["seq"]},'
            f'"t_send":{ts!r},"delivered":{"true" if r["delivered"] else "false"},'
            f'"reason":"{r["reason"]}","delay":{"null" if d is None else repr(d)},'
            f'"wall":{w!r},"arrived":{"null" if a is None else repr(a)}}}').encode()


@dataclass
class NodeLog:
    """A node log read back: records decoded per topic, in file order."""

    path: Path
    name: str
    metadata: dict[str, str]  # the "manet-mesh-node" record
    scenario: dict[str, Any] | None
    records: dict[str, list[dict[str, Any]]] = field(default_factory=dict)  # leaf -> records
    events: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False
    messages: int = 0  # complete messages in the file, every topic
    first_wall_ns: int | None = None  # publish_time (wall) of the first and last message
    last_wall_ns: int | None = None

    def leaf(self, leaf: str) -> list[dict[str, Any]]:
        """The records of /nodes/<name>/<leaf> (empty when none or not decoded)."""
        return self.records.get(leaf, [])


def read_node_log(path: Path | str, leaves: Iterable[str] | None = None) -> NodeLog:
    """Read a (possibly truncated) node log; decode only `leaves` (default: all) of its node
    topics, since rx records can outnumber everything else and merge needs none of them."""
    src = Path(path)
    scan = _scan(src)  # the truncation-tolerant stream scan of read_run
    meta = next((m.metadata for m in scan.metadata if m.name == schemas.NODE_METADATA_NAME), None)
    if meta is None or not meta.get("name"):
        raise ValueError(f"{src}: no {schemas.NODE_METADATA_NAME!r} metadata; not a node log")
    name = meta["name"]
    wanted = set(schemas.NODE_LEAVES if leaves is None else leaves)
    by_topic = {schemas.node_topic(name, leaf): leaf for leaf in wanted}
    out = NodeLog(src, name, dict(meta), None, {leaf: [] for leaf in wanted},
                  truncated=scan.truncated, messages=len(scan.messages))
    if scan.messages:
        out.first_wall_ns = scan.messages[0].publish_time
        out.last_wall_ns = scan.messages[-1].publish_time
    for msg in scan.messages:
        channel = scan.channels.get(msg.channel_id)
        if channel is None:
            raise ValueError(f"{src}: message on unknown channel id {msg.channel_id}")
        topic = channel.topic
        leaf = by_topic.get(topic)
        if leaf is not None:
            out.records[leaf].append(_decode(src, topic, msg))
        elif topic == schemas.TOPIC_EVENTS:
            out.events.append(event_of_message(src, topic, msg))
        elif topic == schemas.TOPIC_SCENARIO and out.scenario is None:
            out.scenario = _decode(src, topic, msg)
    return out
