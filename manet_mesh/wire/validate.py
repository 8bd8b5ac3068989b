"""The reference validator: explains every rejection, naming the message type and field."""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

from manet_mesh.wire.messages import (
    _BYE_KEYS,
    _CHAIN_KEYS,
    _ENVELOPE_KEYS,
    _POSE_KEYS,
    EPOCH_LIMIT,
    MAX_NAME_CHARS,
    MAX_POS,
    MAX_REASON_CHARS,
    MAX_T,
    MAX_VEL,
    MESSAGE_TYPES,
    SEQ_LIMIT,
    WIRE_VERSION,
    Bye,
    ChainMsg,
    Message,
    Pose,
)


class _BadError(Exception):
    """Internal: a validation failure; never escapes the package's public functions."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _show(x: object) -> str:
    """A short repr for reasons: remote strings can be 4 KB and end up in logs."""
    r = repr(x)
    return r if len(r) <= 40 else r[:37] + "..."


def _tname(x: object) -> str:
    return "null" if x is None else type(x).__name__


def _int(x: object, label: str, limit: int = SEQ_LIMIT) -> int:
    # type() is not isinstance(): bool is an int subclass and True must not pass as 1.
    if type(x) is not int:
        raise _BadError(f"{label} must be an int, got {_tname(x)}")
    if x < 0 or x >= limit:
        raise _BadError(f"{label} = {_show(x)} outside [0, 2**{limit.bit_length() - 1})")
    return x


def _num(x: object, label: str, lo: float, hi: float) -> float:
    t = type(x)
    if t is float:
        v: float = x  # type: ignore[assignment]
        if not math.isfinite(v):
            raise _BadError(f"{label} is not finite")
    elif t is int:
        iv: int = x  # type: ignore[assignment]
        if not lo <= iv <= hi:  # before float(): a huge JSON int would overflow it
            raise _BadError(f"{label} = {_show(x)} outside [{lo:g}, {hi:g}]")
        v = float(iv)
    else:
        raise _BadError(f"{label} must be a number, got {_tname(x)}")
    if not lo <= v <= hi:
        raise _BadError(f"{label} = {v!r} outside [{lo:g}, {hi:g}]")
    return v


def _vec2(x: object, label: str, bound: float) -> tuple[float, float]:
    if type(x) is not list and type(x) is not tuple:
        raise _BadError(f"{label} must be an array of 2 numbers, got {_tname(x)}")
    xs: list[object] | tuple[object, ...] = x
    if len(xs) != 2:
        raise _BadError(f"{label} must have 2 entries, got {len(xs)}")
    return (
        _num(xs[0], f"{label}[0]", -bound, bound),
        _num(xs[1], f"{label}[1]", -bound, bound),
    )


def _str(x: object, label: str, max_chars: int, min_chars: int = 0) -> str:
    if type(x) is not str:
        raise _BadError(f"{label} must be a string, got {_tname(x)}")
    if not min_chars <= len(x) <= max_chars:
        raise _BadError(f"{label} has {len(x)} chars, allowed {min_chars}..{max_chars}")
    return x


def _name(x: object, label: str, known: Collection[str] | None) -> str:
    """A node name: any short non-empty string locally, a known source on receipt."""
    if type(x) is not str:
        raise _BadError(f"{label} must be a string, got {_tname(x)}")
    if known is None:
        return _str(x, label, MAX_NAME_CHARS, 1)
    if x not in known:
        raise _BadError(f"{label}: unknown node {_show(x)}")
    return x


def _keys(d: object, expected: frozenset[str], label: str) -> dict[str, Any]:
    if type(d) is not dict:
        raise _BadError(f"{label} must be a map, got {_tname(d)}")
    m: dict[str, Any] = d
    if m.keys() != expected:
        missing = sorted(expected - m.keys())
        extra = sorted(_show(k) for k in m.keys() - expected)
        parts = []
        if missing:
            parts.append(f"missing keys {missing}")
        if extra:
            parts.append(f"unexpected keys [{', '.join(extra)}]")
        raise _BadError(f"{label}: {'; '.join(parts)}")
    return m


def _parse(
    obj: object, known: Collection[str] | None, max_nodes: int | None
) -> tuple[Message | None, str | None, str | None]:
    """Validate a decoded envelope: (message, None, src) or (None, reason, src-if-known).

    `known`/`max_nodes` None skip the checks that need the receiver's roster (encode side).
    """
    if type(obj) is not dict:
        return None, f"envelope must be a map, got {_tname(obj)}", None
    env: dict[str, Any] = obj
    # Version first: a future version may use other keys, and "unsupported version" says more.
    if "v" in env:
        v = env["v"]
        if type(v) is not int:
            return None, f"envelope.v must be an int, got {_tname(v)}", None
        if v != WIRE_VERSION:
            return None, f"unsupported version {_show(v)}", None
    typ = env.get("type")
    label = typ if type(typ) is str and typ in MESSAGE_TYPES else "envelope"
    src_ok: str | None = None
    try:
        _keys(env, _ENVELOPE_KEYS, label)
        if label == "envelope":
            raise _BadError(f"unknown message type {_show(typ)}")
        src = env["src"]
        if known is not None and type(src) is str and src not in known:
            raise _BadError(f"{label}: unknown src {_show(src)}")
        src = _name(src, f"{label}.src", known)
        if known is not None:
            src_ok = src
        seq = _int(env["seq"], f"{label}.seq")
        t_send = _num(env["t_send"], f"{label}.t_send", 0.0, MAX_T)
        p = env["p"]
        msg: Message
        if label == "pose":
            m = _keys(p, _POSE_KEYS, "pose.p")
            done_raw = m["done_at"]
            held = m["held"]
            if type(held) is not bool:
                raise _BadError(f"pose.held must be a bool, got {_tname(held)}")
            msg = Pose(
                src,
                seq,
                t_send,
                _int(m["step"], "pose.step"),
                _vec2(m["pos"], "pose.pos", MAX_POS),
                _vec2(m["vel"], "pose.vel", MAX_VEL),
                held,
                None if done_raw is None else _num(done_raw, "pose.done_at", 0.0, MAX_T),
                _str(m["incarnation"], "pose.incarnation", MAX_NAME_CHARS, 1),
            )
        elif label == "chain":
            m = _keys(p, _CHAIN_KEYS, "chain.p")
            order_raw = m["order"]
            if type(order_raw) is not list and type(order_raw) is not tuple:
                raise _BadError(f"chain.order must be an array, got {_tname(order_raw)}")
            if max_nodes is not None and len(order_raw) > max_nodes:
                raise _BadError(f"chain.order has {len(order_raw)} entries > max_nodes {max_nodes}")
            order = tuple(_name(x, f"chain.order[{i}]", known) for i, x in enumerate(order_raw))
            if len(set(order)) != len(order):
                dup = next(x for i, x in enumerate(order) if x in order[:i])
                raise _BadError(f"chain.order lists {_show(dup)} twice")
            link_raw = m["agent_link"]
            msg = ChainMsg(
                src,
                seq,
                t_send,
                _int(m["applies_step"], "chain.applies_step"),
                _int(m["epoch"], "chain.epoch", EPOCH_LIMIT),
                order,
                None if link_raw is None else _name(link_raw, "chain.agent_link", known),
            )
        else:
            m = _keys(p, _BYE_KEYS, "bye.p")
            msg = Bye(src, seq, t_send, _str(m["reason"], "bye.reason", MAX_REASON_CHARS))
    except _BadError as e:
        return None, e.reason, src_ok
    return msg, None, src_ok
