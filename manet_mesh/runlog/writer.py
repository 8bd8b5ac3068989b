"""RunLogWriter: the only code that writes run log v1 (OUT/run.mcap).

One codec for every record (compact JSON, NaN forbidden), one clock (sim time in integer ns as
both log_time and publish_time), channels registered on first use and their ids cached so the
per-record cost is a dict lookup, a dict build and one encode.

Durability: the mcap writer buffers a chunk (`chunk_size`) in memory, and a process killed
with SIGKILL loses that chunk.  `scenario()` flushes at once so every log that has any state
also has its scenario; call `flush()` periodically (e.g. every simulated second) to bound the
loss, and finish the file on SIGTERM by leaving the `with` block.
"""

from __future__ import annotations

import json
import math
import operator
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Final

from mcap.well_known import MessageEncoding, SchemaEncoding

import manet_mesh.runlog.foxglove as foxglove
import manet_mesh.runlog.schemas as schemas
from manet_mesh import __version__
from manet_mesh.events import EventKind, FieldValue, make_event
from manet_mesh.runlog.mcapfile import McapFile

RUN_FILE: Final = "run.mcap"
_ENCODER: Final = json.JSONEncoder(separators=(",", ":"), allow_nan=False)  # = json.dumps(...)
_T_LIMIT: Final = 1.8e10  # [s] uint64 nanoseconds overflow just above this
_KINDS: Final = frozenset(schemas.NODE_KINDS)

_SCHEMAS: Final[dict[str, tuple[str, str]]] = {
    # key: (schema name, schema text)
    "scenario": ("manet_mesh.Scenario", json.dumps(schemas.SCENARIO_SCHEMA, indent=2)),
    "state": ("manet_mesh.NodeState", json.dumps(schemas.STATE_SCHEMA, indent=2)),
    "chain": ("manet_mesh.Chain", json.dumps(schemas.CHAIN_SCHEMA, indent=2)),
    "event": ("manet_mesh.Event", json.dumps(schemas.EVENT_SCHEMA, indent=2)),
    "scene": (foxglove.SCENE_UPDATE_SCHEMA_NAME, foxglove.SCENE_UPDATE_SCHEMA_TEXT),
}


def run_file(path: Path | str) -> Path:
    """The .mcap file of a run: `path` itself when it ends in .mcap, else path/run.mcap."""
    p = Path(path)
    return p if p.suffix == ".mcap" else p / RUN_FILE


def encode(topic: str, record: Mapping[str, Any]) -> bytes:
    """The one codec.  NaN/inf is a bug of the caller, reported with the topic."""
    try:
        return _ENCODER.encode(record).encode()
    except ValueError as exc:
        raise ValueError(
            f"run log {topic}: cannot log a non-finite number ({exc}): {record!r}"
        ) from None
    except TypeError as exc:
        raise ValueError(f"run log {topic}: {exc}: {record!r}") from None


def event_record(where: str, t: float, node: str, kind: EventKind | str, detail: str,
                 fields: Mapping[str, FieldValue]) -> dict[str, Any]:
    """The /events record, validated through the registry; errors start with `where`."""
    try:
        return make_event(t, node, kind, detail, **fields).record()
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{where}: {exc}") from None


def _ns(topic: str, t: float) -> int:
    if not (0.0 <= t < _T_LIMIT):  # also rejects NaN
        raise ValueError(f"run log {topic}: t must be a finite sim time >= 0 [s], got {t!r}")
    return round(t * 1e9)


class RunLogWriter:
    """Writes one run to `path` (a run directory, or a file ending in .mcap).

    Use as a context manager; leaving the block finishes the file, also on an exception, so
    a failed run still leaves a complete, readable log of what happened before the failure.
    `scene_every` decimates /scene: only every k-th `scene()` call is written (e.g. k = 1/T
    for 1 Hz), since a SceneUpdate is ~20x the size of a state record.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        chunk_size: int = 256 * 1024,
        metadata: dict[str, str] | None = None,
        scene_every: int = 1,
    ) -> None:
        if scene_every < 1:
            raise ValueError(f"RunLogWriter: scene_every must be >= 1, got {scene_every}")
        info = {"run_log_version": schemas.RUN_LOG_VERSION, "writer": f"manet-mesh {__version__}"}
        for key, value in (metadata or {}).items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise ValueError(f"RunLogWriter metadata {key!r}: keys and values must be str")
            if key == "run_log_version" and value != schemas.RUN_LOG_VERSION:
                raise ValueError(
                    f"RunLogWriter metadata run_log_version: this writer writes "
                    f"{schemas.RUN_LOG_VERSION!r}, not {value!r}"
                )
            info[key] = value
        self.path = run_file(path)
        self._file = McapFile(self.path, chunk_size=chunk_size,
                              metadata={schemas.METADATA_NAME: info})
        self._mcap = self._file.writer
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._state_channels: dict[str, tuple[int, str, str]] = {}  # name -> (id, topic, kind)
        self._view: foxglove.SceneView | None = None
        self._scene_every = scene_every
        self._scene_calls = 0

    # -- lifecycle ---------------------------------------------------------------------------

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def _closed(self) -> bool:
        return self._file.closed

    def close(self) -> None:
        """Finish the file (summary, footer) and close it; idempotent."""
        self._file.close()

    def flush(self) -> None:
        """Write the open chunk and flush the stream, so a SIGKILL loses nothing before here."""
        self._file.flush()

    # -- channels ----------------------------------------------------------------------------

    def _channel(self, topic: str, schema_key: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            if self._closed:
                raise ValueError(f"run log {topic}: writer for {self.path} is already closed")
            sid = self._schema_ids.get(schema_key)
            if sid is None:
                name, text = _SCHEMAS[schema_key]
                sid = self._mcap.register_schema(name, SchemaEncoding.JSONSchema, text.encode())
                self._schema_ids[schema_key] = sid
            cid = self._mcap.register_channel(topic, MessageEncoding.JSON, sid)
            self._channels[topic] = cid
        return cid

    def _write(self, cid: int, topic: str, t: float, record: Mapping[str, Any]) -> None:
        if self._closed:
            raise ValueError(f"run log {topic}: writer for {self.path} is already closed")
        ns = _ns(topic, t)
        self._mcap.add_message(cid, log_time=ns, data=encode(topic, record), publish_time=ns)

    # -- records -----------------------------------------------------------------------------

    def scenario(self, resolved: dict[str, Any]) -> None:
        """Log the resolved scenario (once, at t = 0) and remember it for /scene."""
        if self._view is not None:
            raise ValueError(f"run log {schemas.TOPIC_SCENARIO}: scenario() called twice")
        schemas.check_scenario(resolved)
        topic = schemas.TOPIC_SCENARIO
        self._write(self._channel(topic, "scenario"), topic, 0.0, resolved)
        self._view = foxglove.SceneView.from_scenario(resolved)
        self.flush()

    def state(
        self,
        t: float,
        step: int,
        name: str,
        kind: str,
        pos: tuple[float, float],
        vel: tuple[float, float],
        active: Sequence[str] | None = None,
    ) -> None:
        """One node at one control step: position [m] and commanded velocity [m/s]."""
        entry = self._state_channels.get(name)
        if entry is None:
            entry = self._register_state(name, kind)
        cid, topic, expected_kind = entry
        if kind != expected_kind:
            raise ValueError(f"run log {topic}: kind {kind!r}, but {name} is {expected_kind!r}")
        record: dict[str, Any] = {
            "t": float(t),
            "step": operator.index(step),
            "name": name,
            "kind": kind,
            "pos": [float(pos[0]), float(pos[1])],
            "vel": [float(vel[0]), float(vel[1])],
        }
        if active is not None:
            record["active"] = [str(a) for a in active]
        self._write(cid, topic, t, record)

    def _register_state(self, name: str, kind: str) -> tuple[int, str, str]:
        topic = schemas.state_topic(name)
        if not name or "/" in name:
            raise ValueError(f"run log {topic}: bad node name {name!r}")
        if kind not in _KINDS:
            raise ValueError(
                f"run log {topic}: kind must be one of {schemas.NODE_KINDS}, got {kind!r}"
            )
        if self._view is not None:
            known = self._view.kinds.get(name)
            if known is None:
                raise ValueError(f"run log {topic}: {name!r} is not a node of the scenario")
            kind = known
        entry = (self._channel(topic, "state"), topic, kind)
        self._state_channels[name] = entry
        return entry

    def chain(self, t: float, epoch: int, order: Sequence[str], agent_link: str | None) -> None:
        """The virtual chain k (antenna names from the base outward) and the agent's link."""
        topic = schemas.TOPIC_CHAIN
        record = {
            "t": float(t),
            "epoch": operator.index(epoch),
            "order": [str(o) for o in order],
            "agent_link": None if agent_link is None else str(agent_link),
        }
        self._write(self._channel(topic, "chain"), topic, t, record)

    def event(self, t: float, node: str, kind: EventKind | str, detail: str = "", /,
              **fields: FieldValue) -> None:
        """Something that happened to `node`: a registered kind (manet_mesh/events.py) with
        its declared fields as keywords; anything else is the caller's bug and raises."""
        topic = schemas.TOPIC_EVENTS
        record = event_record(f"run log {topic}", t, node, kind, detail, fields)
        self._write(self._channel(topic, "event"), topic, t, record)

    def scene(
        self,
        t: float,
        positions: Mapping[str, tuple[float, float]],
        order: Sequence[str],
        agent_link: str | None,
    ) -> None:
        """A foxglove.SceneUpdate of the remembered scenario at t; every `scene_every`-th call."""
        topic = schemas.TOPIC_SCENE
        if self._view is None:
            raise ValueError(f"run log {topic}: scene() needs scenario() first")
        self._scene_calls += 1
        if (self._scene_calls - 1) % self._scene_every:
            return
        for name, (x, y) in positions.items():
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"run log {topic}: position of {name} is not finite: {(x, y)}")
        pts = {n: (float(p[0]), float(p[1])) for n, p in positions.items()}
        update = foxglove.scene_update(self._view, t, pts, order, agent_link)
        self._write(self._channel(topic, "scene"), topic, t, update)
