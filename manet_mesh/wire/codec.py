"""encode / decode and the log-record form: the one codec of transport and logger."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import msgpack

from manet_mesh.wire.fastpath import _fast, _fast_envelope
from manet_mesh.wire.messages import (
    _MAX_ARRAY,
    _MAX_BIN,
    _MAX_MAP,
    _MAX_STR,
    MAX_MESSAGE_BYTES,
    MAX_T,
    WIRE_VERSION,
    Bye,
    ChainMsg,
    Message,
    Pose,
    Reject,
)
from manet_mesh.wire.validate import _parse


def _plain(x: Any) -> Any:
    """numpy scalars -> Python scalars (a pose computed with numpy is not a bug)."""
    t = type(x)
    if t is float or t is int or t is bool or t is str or x is None:
        return x
    if t.__module__ == "numpy" and hasattr(x, "item"):
        return x.item()
    return x  # left for the validator to reject with a named reason


def _real(x: Any) -> Any:
    """A float field's value: numpy scalars and ints become float, anything else is left."""
    x = _plain(x)
    return float(x) if type(x) is int and abs(x) <= MAX_T else x


def _pair(v: Any) -> Any:
    """A 2-vector (tuple, list or numpy array) as a list of Python floats."""
    if type(v).__module__ == "numpy" and hasattr(v, "tolist"):
        v = v.tolist()
    if (type(v) is tuple or type(v) is list) and len(v) == 2:
        return [_real(v[0]), _real(v[1])]
    return v  # left for the validator to reject


def _envelope(msg: Message) -> dict[str, Any]:
    p: dict[str, Any]
    if type(msg) is Pose:
        p = {
            "step": _plain(msg.step),
            "pos": _pair(msg.pos),
            "vel": _pair(msg.vel),
            "held": _plain(msg.held),
            "done_at": _real(msg.done_at),
            "incarnation": msg.incarnation,
        }
    elif type(msg) is ChainMsg:
        p = {
            "applies_step": _plain(msg.applies_step),
            "epoch": _plain(msg.epoch),
            "order": list(msg.order) if type(msg.order) in (tuple, list) else msg.order,
            "agent_link": msg.agent_link,
        }
    elif type(msg) is Bye:
        p = {"reason": msg.reason}
    else:
        raise TypeError(f"not a wire message: {type(msg).__name__}")
    return {
        "v": WIRE_VERSION,
        "type": msg.TYPE,
        "src": msg.src,
        "seq": _plain(msg.seq),
        "t_send": _real(msg.t_send),
        "p": p,
    }


def _checked_envelope(msg: Message) -> dict[str, Any]:
    env = _envelope(msg)
    _, reason, _ = _parse(env, None, None)
    if reason is not None:
        raise ValueError(f"invalid {msg.TYPE} message from {msg.src!r}: {reason}")
    return env


def _pack(env: dict[str, Any]) -> bytes:
    # packb, not a cached per-thread Packer: ~1 us slower, but the codec keeps no state
    buf: bytes = msgpack.packb(env, use_bin_type=True)
    return buf


def encode(msg: Message) -> bytes:
    """The wire bytes of `msg`; ValueError when it is invalid or too large (a local bug)."""
    env = _fast_envelope(msg)
    if env is not None and type(msg) is Pose:
        # A valid Pose is at most ~620 B (names <= 64 chars), far below MAX_MESSAGE_BYTES.
        return _pack(env)
    buf = _pack(env if env is not None else _checked_envelope(msg))
    if len(buf) > MAX_MESSAGE_BYTES:
        raise ValueError(f"{msg.TYPE} message is {len(buf)} B > {MAX_MESSAGE_BYTES} B")
    return buf


def decode(buf: bytes, *, known_sources: Collection[str], max_nodes: int) -> Message | Reject:
    """Parse and validate one received buffer; every remote failure is a Reject.

    `known_sources` is the roster of node names (a set or frozenset: it is probed per name);
    a src, chain member or agent_link outside it is rejected, so a spoofed or stray sender
    never reaches the control code.  `max_nodes` bounds the chain order length.
    """
    if type(buf) is not bytes and not isinstance(buf, bytes | bytearray | memoryview):
        raise TypeError(f"decode expects bytes, got {type(buf).__name__}")
    if max_nodes < 0:
        raise ValueError(f"max_nodes must be >= 0, got {max_nodes}")
    n = len(buf)
    if n > MAX_MESSAGE_BYTES:
        return Reject(f"message of {n} B exceeds {MAX_MESSAGE_BYTES} B")
    try:
        obj = msgpack.unpackb(
            buf,
            raw=False,
            strict_map_key=True,
            max_array_len=_MAX_ARRAY,
            max_map_len=_MAX_MAP,
            max_str_len=_MAX_STR,
            max_bin_len=_MAX_BIN,
            max_ext_len=0,
            use_list=True,
        )
    except (ValueError, TypeError, RecursionError, msgpack.UnpackException) as e:
        # ValueError covers ExtraData, FormatError, StackError, UnicodeDecodeError and the
        # limit/incomplete-input errors; TypeError an unhashable key; RecursionError the
        # pure-Python fallback on deep nesting; UnpackException (OutOfData) completes the set.
        detail = str(e)[:80]
        return Reject(f"malformed msgpack: {type(e).__name__}{': ' + detail if detail else ''}")
    fast = _fast(obj, known_sources, max_nodes)
    if fast is not None:
        return fast
    msg, reason, src = _parse(obj, known_sources, max_nodes)
    if msg is None:
        return Reject(reason or "invalid message", src)
    return msg


def to_log_record(msg: Message) -> dict[str, Any]:
    """The envelope as a JSON-friendly dict (lists, None, finite floats) for the MCAP log.

    Raises ValueError on an invalid message, as `encode` does: a log must not hold what the
    wire would refuse (NaN, for one, is not JSON).
    """
    env = _fast_envelope(msg)
    return env if env is not None else _checked_envelope(msg)


def from_log_record(
    rec: Mapping[str, Any],
    *,
    known_sources: Collection[str] | None = None,
    max_nodes: int | None = None,
) -> Message:
    """Parse a record written by `to_log_record`; ValueError when it is not a valid one.

    A log is a local artefact, so a bad record raises instead of returning a Reject; pass
    `known_sources`/`max_nodes` to apply the receiver's roster checks too.
    """
    msg, reason, _ = _parse(dict(rec), known_sources, max_nodes)
    if msg is None:
        raise ValueError(f"invalid log record: {reason}")
    return msg
