"""Wire form of the election messages: a wire v1 envelope of type "elect".

The envelope (`v`, `type`, `src`, `seq`, `t_send`, `p`) is the one of manet_mesh.wire; the
payload is {"k": message class name, "f": {field: value}}.  Decoding validates every field
against the message's spec (types, non-negative lengths, finite except a Stretched distance,
names in the roster, no repeated name in a list, bounded lists and keys; `to` is a name, null
for a Commit), so remote garbage is a Reject naming the message and field, never an
exception.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass, fields
from typing import Any

import msgpack

from manet_mesh.election.messages import Ack, Commit, Message, Probe, Report, Stretched, Token
from manet_mesh.wire import EPOCH_LIMIT, MAX_MESSAGE_BYTES, SEQ_LIMIT, WIRE_VERSION, Reject

TYPE = "elect"
KINDS: dict[str, type[Message]] = {c.__name__: c for c in
                                   (Token, Probe, Report, Ack, Commit, Stretched)}
MAX_LIST = 256  # longest name / length list in a message [1]
MAX_KEY = 512  # longest Ack key [characters]
MAX_T_SEND = 1e9  # latest send time [s]
ENVELOPE = ("v", "type", "src", "seq", "t_send", "p")


@dataclass(frozen=True, slots=True)
class Elect:
    """A received election message with its envelope (for the sequence filter and the log)."""

    src: str
    seq: int
    t_send: float  # [s]
    msg: Message


class BadFieldError(Exception):
    pass


def _name(v: Any, roster: Collection[str], label: str) -> str:
    if type(v) is not str or v not in roster:
        raise BadFieldError(f"{label} is not a known node name")
    return v


def _int(v: Any, label: str) -> int:
    # epochs and nonces: bounded far inside int64, so that no epoch a peer sends can make
    # the base's next one unencodable (wire.EPOCH_LIMIT)
    if type(v) is not int or not 0 <= v < EPOCH_LIMIT:
        raise BadFieldError(f"{label} is not an int in [0, 2**40)")
    return v


def _seq(v: Any, label: str) -> int:
    if type(v) is not int or not 0 <= v < SEQ_LIMIT:
        raise BadFieldError(f"{label} is not an int >= 0")
    return v


def _length(v: Any, label: str, allow_inf: bool = False) -> float:
    if type(v) not in (int, float) or v < 0 or (math.isinf(v) and not allow_inf) or v != v:
        raise BadFieldError(f"{label} is not a {'' if allow_inf else 'finite '}length >= 0")
    return float(v)


def _list(v: Any, label: str) -> list[Any]:
    if type(v) is not list or len(v) > MAX_LIST:
        raise BadFieldError(f"{label} is not a list of at most {MAX_LIST}")
    return v


def _bool(v: Any, label: str) -> bool:
    if type(v) is not bool:
        raise BadFieldError(f"{label} is not a bool")
    return v


def _field(kind: str, name: str, v: Any, roster: Collection[str]) -> Any:
    label = f"elect.{kind}.{name}"
    if name in ("src", "origin", "pred"):
        return _name(v, roster, label)
    if name == "to":
        if kind == "Commit":  # a commit is flooded
            if v is not None:
                raise BadFieldError(f"{label} is not null (a commit is flooded)")
            return None
        return _name(v, roster, label)
    if name == "agent_link":
        return None if v is None else _name(v, roster, label)
    if name in ("epoch", "nonce"):
        return _int(v, label)
    if name in ("members", "chain", "path", "route", "order", "unchained"):
        items = tuple(_name(x, roster, f"{label}[]") for x in _list(v, label))
        if len(set(items)) != len(items):
            raise BadFieldError(f"{label} repeats a name")
        return items
    if name == "links":
        return tuple(_length(x, f"{label}[]") for x in _list(v, label))
    if name == "distance":
        return _length(v, label, allow_inf=True)
    if name == "margin":
        return _length(v, label)
    if name in ("complete", "kept", "ok", "broken"):
        return _bool(v, label)
    if name == "stage":
        if type(v) is not str or v not in ("walk", "probe"):
            raise BadFieldError(f"{label} is not walk or probe")
        return v
    if name == "key":
        if type(v) is not str or len(v) > MAX_KEY:
            raise BadFieldError(f"{label} is not a string of at most {MAX_KEY} characters")
        return v
    # the one field left: agent (tests/test_election_codec.py checks that no kind has another)
    out = []
    for x in _list(v, label):
        if type(x) is not list or len(x) != 3:
            raise BadFieldError(f"{label}[] is not [name, distance, fresh]")
        out.append((_name(x[0], roster, f"{label}[].name"),
                    _length(x[1], f"{label}[].distance"), _bool(x[2], f"{label}[].fresh")))
    return tuple(out)


def encode_election(msg: Message, seq: int, t_send: float) -> bytes:
    """Envelope bytes of one election message (ValueError when it exceeds MAX_MESSAGE_BYTES)."""
    kind = type(msg).__name__
    if kind not in KINDS:
        raise ValueError(f"not an election message: {kind}")
    f = {fl.name: getattr(msg, fl.name) for fl in fields(msg)}  # msgpack packs tuples as arrays
    for name in ("epoch", "nonce"):  # a local bug, never sent: every receiver would drop it
        if name in f and not 0 <= f[name] < EPOCH_LIMIT:
            raise ValueError(f"election {kind}.{name} = {f[name]} outside [0, 2**40)")
    env = {"v": WIRE_VERSION, "type": TYPE, "src": msg.src, "seq": seq, "t_send": t_send,
           "p": {"k": kind, "f": f}}
    buf: bytes = msgpack.packb(env)
    if len(buf) > MAX_MESSAGE_BYTES:
        raise ValueError(f"election {kind} is {len(buf)} B > {MAX_MESSAGE_BYTES} B")
    return buf


def peek_src_seq(buf: bytes) -> tuple[str, int] | None:
    """The envelope's (src, seq) without validating the body, None when they are not there:
    lets a receiver ask the link model first and decode only what its radio carried."""
    if len(buf) > MAX_MESSAGE_BYTES:
        return None
    try:
        env = msgpack.unpackb(buf, raw=False, max_bin_len=0, max_ext_len=0)
    except Exception:  # garbage: the full decode names what is wrong
        return None
    if type(env) is not dict:
        return None
    src, seq = env.get("src"), env.get("seq")
    return (src, seq) if type(src) is str and type(seq) is int and seq >= 0 else None


def peek_head(buf: bytes) -> tuple[str, int, float] | None:
    """As peek_src_seq, with the envelope's t_send [s] (the link model's windows need it);
    None when any of the three is not there or t_send is not a finite number."""
    if len(buf) > MAX_MESSAGE_BYTES:
        return None
    try:
        env = msgpack.unpackb(buf, raw=False, max_bin_len=0, max_ext_len=0)
    except Exception:  # garbage: the full decode names what is wrong
        return None
    if type(env) is not dict:
        return None
    src, seq, t = env.get("src"), env.get("seq"), env.get("t_send")
    if type(src) is not str or type(seq) is not int or seq < 0:
        return None
    if not isinstance(t, int | float) or isinstance(t, bool) or not math.isfinite(t):
        return None
    return src, seq, float(t)


def decode_election(buf: bytes, roster: Collection[str]) -> Elect | Reject:
    """Bytes received on an election key -> Elect, or a Reject naming what was wrong."""
    if len(buf) > MAX_MESSAGE_BYTES:
        return Reject(f"election message of {len(buf)} B exceeds {MAX_MESSAGE_BYTES} B")
    try:
        # the buffer's size bounds every container; the field checks name a list too long
        env = msgpack.unpackb(buf, raw=False, strict_map_key=True,
                              max_array_len=MAX_MESSAGE_BYTES, max_map_len=MAX_MESSAGE_BYTES,
                              max_str_len=MAX_MESSAGE_BYTES, max_bin_len=0, max_ext_len=0)
    except (ValueError, TypeError, RecursionError, msgpack.UnpackException) as exc:
        return Reject(f"malformed msgpack: {type(exc).__name__}")
    if type(env) is not dict:
        return Reject("election envelope is not a map")
    for key in ENVELOPE:
        if key not in env:
            return Reject(f"election envelope: missing key {key}")
    for key in env:
        if key not in ENVELOPE:
            return Reject(f"election envelope: unknown key {key!r:.40}")
    src = _src(env, roster)
    if type(env["v"]) is not int or env["v"] != WIRE_VERSION:
        return Reject(f"election envelope: v is {env['v']!r:.40}, not {WIRE_VERSION}", src)
    if env["type"] != TYPE:
        return Reject(f"election envelope: type is {env['type']!r:.40}, not {TYPE!r}", src)
    return parse_election(env, roster)


def _src(env: dict[str, Any], roster: Collection[str]) -> str | None:
    """The envelope's sender, only if it is a known name (for counting garbage per peer)."""
    src = env.get("src")
    return src if type(src) is str and src in roster else None


def parse_election(env: dict[str, Any], roster: Collection[str]) -> Elect | Reject:
    """An "elect" envelope (already unpacked, version and keys checked) -> Elect or Reject."""
    src = _src(env, roster)
    try:
        p = env["p"]
        if type(p) is not dict or set(p) != {"k", "f"}:
            raise BadFieldError("elect.p is not a map of k and f")
        kind = p["k"]
        if type(kind) is not str or kind not in KINDS:
            raise BadFieldError("elect.k is not a message kind")
        cls = KINDS[kind]
        names = [fl.name for fl in fields(cls)]
        got = p["f"]
        if type(got) is not dict:
            raise BadFieldError(f"elect.{kind}.f is not a map of fields")
        for n in names:
            if n not in got:
                raise BadFieldError(f"elect.{kind}.{n}: missing field")
        for n in got:
            if n not in names:
                raise BadFieldError(f"elect.{kind}.{n!r:.40}: unknown field")
        values = {n: _field(kind, n, got[n], roster) for n in names}
        if values["src"] != env["src"]:
            raise BadFieldError(f"elect.{kind}.src differs from the envelope's")
        seq = _seq(env["seq"], "elect.seq")
        t = env["t_send"]
        if type(t) not in (int, float) or not 0 <= t <= MAX_T_SEND:
            raise BadFieldError(f"elect.t_send is not a time in [0, {MAX_T_SEND:g}]")
        build: Callable[..., Message] = cls
        return Elect(values["src"], seq, float(t), build(**values))
    except BadFieldError as exc:
        return Reject(str(exc), src)
