"""Versioned msgpack envelope: the one codec shared by the node transport and the run logger.

Every node is a separate OS process, so everything a node learns about its peers arrives as
bytes it did not produce.  This module turns those bytes into typed, validated messages and
back, and nothing else: no zenoh, no clocks, no I/O, so it is trivially testable and the
logger can store exactly what travelled.

Wire format (one msgpack map per message; WIRE_VERSION = 1)::

    {"v": 1, "type": "pose" | "chain" | "bye", "src": <node name>, "seq": <int>,
     "t_send": <float, sim time [s]>, "p": {<payload, keys fixed per type>}}

    pose  p = {"step", "pos": [x, y], "vel": [vx, vy], "held", "done_at", "incarnation"}
    chain p = {"applies_step", "epoch", "order": [names...], "agent_link"}
    bye   p = {"reason"}

Invariants
- `decode` never raises on remote input: any buffer (random, truncated, oversized, spoofed,
  hostile) yields either a fully validated message or a `Reject` whose reason names the
  message type and the field.  Local bugs (a non-bytes argument, a negative max_nodes) raise.
- `encode` runs the same validator as `decode`, so a bad local message (NaN, negative seq,
  bool where an int belongs, an out-of-range position, ...) raises ValueError at the sender
  instead of being dropped silently by every receiver; a buffer from `encode` always decodes
  back to an equal message when its names are known and max_nodes covers its chain.
- Decoded messages hold plain Python values only (float, int, bool, str, None, tuples), all
  numbers finite and inside the physical bounds below; they are frozen.
- Per sender, seq increases strictly across all message types; `SeqFilter` enforces this on
  receipt and restarts the count when a Pose announces a new incarnation.
- `to_log_record` is the envelope itself as a JSON-friendly dict, so a log holds the wire
  content and `from_log_record` parses it with the same validator.
- Node names are 1..64-char strings; incarnation ids too; Bye.reason at most 256 chars.

Speed: well-formed traffic goes through inlined fast-path predicates (about half of decode
is msgpack itself); anything they do not accept falls back to the reference validator
`_parse`, which is also what explains a rejection.  Tests check the two agree.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import deque
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Final, TypeAlias

import msgpack

WIRE_VERSION: Final = 1
MAX_MESSAGE_BYTES: Final = 4096  # [B] larger buffers are rejected before unpacking
MAX_NAME_CHARS: Final = 64  # node names and incarnation ids
MAX_REASON_CHARS: Final = 256  # Bye.reason
MAX_T: Final = 1e9  # [s] bound on sim times (t_send, done_at): ~31 years
MAX_POS: Final = 1e6  # [m] bound on |x|, |y|
MAX_VEL: Final = 1e3  # [m/s] bound on |vx|, |vy|
SEQ_LIMIT: Final = 2**63  # seq in [0, 2**63), fits an int64 on every implementation

# Unpack limits: every container is bounded by the buffer size anyway; these stop a header
# that claims 2**32 entries from allocating before the data is found missing.  Arrays may be
# as long as the buffer so that an over-long chain order is rejected by the validator with a
# reason naming the field, not by msgpack with a generic one.
_MAX_ARRAY: Final = MAX_MESSAGE_BYTES
_MAX_MAP: Final = 32
_MAX_STR: Final = MAX_MESSAGE_BYTES
_MAX_BIN: Final = 0  # no field is binary

_ENVELOPE_KEYS: Final = frozenset({"v", "type", "src", "seq", "t_send", "p"})
_POSE_KEYS: Final = frozenset({"step", "pos", "vel", "held", "done_at", "incarnation"})
_CHAIN_KEYS: Final = frozenset({"applies_step", "epoch", "order", "agent_link"})
_BYE_KEYS: Final = frozenset({"reason"})


@dataclass(frozen=True, slots=True)
class Pose:
    """A node's state at the end of its control step: what its neighbours' tasks read."""

    TYPE: ClassVar[str] = "pose"
    src: str
    seq: int
    t_send: float  # [s] sim time at send
    step: int  # control step index k this pose closes
    pos: tuple[float, float]  # [m]
    vel: tuple[float, float]  # [m/s] commanded velocity (feed-forward for neighbours)
    held: bool  # the node was told to hold still this step
    done_at: float | None  # [s] sim time the agent finished its route, else None
    incarnation: str  # process instance id; a restarted process announces a new one


@dataclass(frozen=True, slots=True)
class ChainMsg:
    """The virtual chain (Section 3.2) the base published, to be used from `applies_step`."""

    TYPE: ClassVar[str] = "chain"
    src: str
    seq: int
    t_send: float  # [s] sim time at send
    applies_step: int  # first control step that uses this chain
    epoch: int  # increases whenever the chain changes
    order: tuple[str, ...]  # antennas from the base outward
    agent_link: str | None  # antenna the agent attaches to, None when out of reach


@dataclass(frozen=True, slots=True)
class Bye:
    """A node leaving cleanly, so peers need not wait for a liveliness timeout."""

    TYPE: ClassVar[str] = "bye"
    src: str
    seq: int
    t_send: float  # [s] sim time at send
    reason: str


Message: TypeAlias = Pose | ChainMsg | Bye
MESSAGE_TYPES: Final[Mapping[str, type[Message]]] = MappingProxyType(
    {"pose": Pose, "chain": ChainMsg, "bye": Bye}
)


@dataclass(frozen=True, slots=True)
class Reject:
    """Why a buffer or message was refused.

    `src` is the sender's name only once it was checked against the known sources (so the
    caller may count garbage per peer without trusting an arbitrary string), else None.
    """

    reason: str
    src: str | None = None


def _slot_setters(cls: type[Any], names: tuple[str, ...]) -> tuple[Callable[[Any, Any], None], ...]:
    """The slot descriptors' setters: a frozen dataclass __init__ costs ~0.25 us a field here
    (object.__setattr__ looked up per field), these ~0.12 us; decode builds one per message."""
    fields = tuple(f.name for f in dataclasses.fields(cls))
    if fields != names:  # a field added to the class must be added to the fast path too
        raise TypeError(f"{cls.__name__} fields {fields} != fast path {names}")
    return tuple(cls.__dict__[n].__set__ for n in names)


_POSE_SET: Final = _slot_setters(
    Pose, ("src", "seq", "t_send", "step", "pos", "vel", "held", "done_at", "incarnation")
)
_CHAIN_SET: Final = _slot_setters(
    ChainMsg, ("src", "seq", "t_send", "applies_step", "epoch", "order", "agent_link")
)


def _new_pose(
    src: str,
    seq: int,
    t_send: float,
    step: int,
    pos: tuple[float, float],
    vel: tuple[float, float],
    held: bool,
    done_at: float | None,
    incarnation: str,
) -> Pose:
    """Pose(...) for already validated values, without the frozen __init__ overhead."""
    o: Pose = object.__new__(Pose)
    s = _POSE_SET
    s[0](o, src)
    s[1](o, seq)
    s[2](o, t_send)
    s[3](o, step)
    s[4](o, pos)
    s[5](o, vel)
    s[6](o, held)
    s[7](o, done_at)
    s[8](o, incarnation)
    return o


def _new_chain(
    src: str,
    seq: int,
    t_send: float,
    applies_step: int,
    epoch: int,
    order: tuple[str, ...],
    agent_link: str | None,
) -> ChainMsg:
    """ChainMsg(...) for already validated values, without the frozen __init__ overhead."""
    o: ChainMsg = object.__new__(ChainMsg)
    s = _CHAIN_SET
    s[0](o, src)
    s[1](o, seq)
    s[2](o, t_send)
    s[3](o, applies_step)
    s[4](o, epoch)
    s[5](o, order)
    s[6](o, agent_link)
    return o


class _BadError(Exception):
    """Internal: a validation failure; never escapes this module's public functions."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _show(x: object) -> str:
    """A short repr for reasons: remote strings can be 4 KB and end up in logs."""
    r = repr(x)
    return r if len(r) <= 40 else r[:37] + "..."


def _tname(x: object) -> str:
    return "null" if x is None else type(x).__name__


def _int(x: object, label: str) -> int:
    # type() is not isinstance(): bool is an int subclass and True must not pass as 1.
    if type(x) is not int:
        raise _BadError(f"{label} must be an int, got {_tname(x)}")
    if x < 0 or x >= SEQ_LIMIT:
        raise _BadError(f"{label} = {_show(x)} outside [0, 2**63)")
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
                _int(m["epoch"], "chain.epoch"),
                order,
                None if link_raw is None else _name(link_raw, "chain.agent_link", known),
            )
        else:
            m = _keys(p, _BYE_KEYS, "bye.p")
            msg = Bye(src, seq, t_send, _str(m["reason"], "bye.reason", MAX_REASON_CHARS))
    except _BadError as e:
        return None, e.reason, src_ok
    return msg, None, src_ok


# Fast paths.  `_parse` above is the reference: it explains every failure.  The predicates
# below accept a subset of what it accepts (exact float/int types only, so ints where floats
# belong take the slow path) and are what runs for well-formed traffic; whenever they say no,
# `_parse` runs and produces the reason.  A property test checks fast == reference.  Range
# checks on floats also reject NaN and inf (every comparison with NaN is False).


def _names_ok(names: list[Any] | tuple[Any, ...], known: Collection[str] | None) -> bool:
    if known is None:
        return all(type(x) is str and 0 < len(x) <= MAX_NAME_CHARS for x in names)
    return all(type(x) is str and x in known for x in names)


def _pose_ok(
    src_ok: bool,
    seq: Any,
    t: Any,
    step: Any,
    pos: Any,
    vel: Any,
    held: Any,
    done: Any,
    inc: Any,
) -> bool:
    return bool(
        src_ok
        and type(seq) is int
        and 0 <= seq < SEQ_LIMIT
        and type(t) is float
        and 0.0 <= t <= MAX_T
        and type(step) is int
        and 0 <= step < SEQ_LIMIT
        and (type(pos) is tuple or type(pos) is list)
        and len(pos) == 2
        and type(pos[0]) is float
        and -MAX_POS <= pos[0] <= MAX_POS
        and type(pos[1]) is float
        and -MAX_POS <= pos[1] <= MAX_POS
        and (type(vel) is tuple or type(vel) is list)
        and len(vel) == 2
        and type(vel[0]) is float
        and -MAX_VEL <= vel[0] <= MAX_VEL
        and type(vel[1]) is float
        and -MAX_VEL <= vel[1] <= MAX_VEL
        and (held is True or held is False)
        and (done is None or (type(done) is float and 0.0 <= done <= MAX_T))
        and type(inc) is str
        and 0 < len(inc) <= MAX_NAME_CHARS
    )


def _chain_ok(
    src_ok: bool,
    seq: Any,
    t: Any,
    applies_step: Any,
    epoch: Any,
    order: Any,
    link: Any,
    known: Collection[str] | None,
    max_nodes: int | None,
) -> bool:
    return bool(
        src_ok
        and type(seq) is int
        and 0 <= seq < SEQ_LIMIT
        and type(t) is float
        and 0.0 <= t <= MAX_T
        and type(applies_step) is int
        and 0 <= applies_step < SEQ_LIMIT
        and type(epoch) is int
        and 0 <= epoch < SEQ_LIMIT
        and (type(order) is tuple or type(order) is list)
        and (max_nodes is None or len(order) <= max_nodes)
        and _names_ok(order, known)
        and len(set(order)) == len(order)
        and (link is None or _names_ok((link,), known))
    )


_ENVELOPE_ORDER: Final = ("v", "type", "src", "seq", "t_send", "p")  # as `encode` writes it
_POSE_ORDER: Final = ("step", "pos", "vel", "held", "done_at", "incarnation")
_CHAIN_ORDER: Final = ("applies_step", "epoch", "order", "agent_link")


def _fast(env: Any, known: Collection[str], max_nodes: int) -> Message | None:
    """The decoded message when `env` is well formed and in `encode`'s key order, else None.

    Matching the key tuple in order both proves the key set exact and lets the values be
    unpacked in one go; another order is legal msgpack and takes the slow path.  The pose
    checks are `_pose_ok` inlined (a call and its argument passing cost ~0.5 us here).
    """
    if type(env) is not dict or tuple(env) != _ENVELOPE_ORDER:
        return None
    v, typ, src, seq, t, p = env.values()
    if type(v) is not int or v != WIRE_VERSION or type(p) is not dict:
        return None
    if typ == "pose":
        if tuple(p) != _POSE_ORDER:
            return None
        step, pos, vel, held, done, inc = p.values()
        if not (
            type(src) is str
            and src in known
            and type(seq) is int
            and 0 <= seq < SEQ_LIMIT
            and type(t) is float
            and 0.0 <= t <= MAX_T
            and type(step) is int
            and 0 <= step < SEQ_LIMIT
            and type(pos) is list
            and len(pos) == 2
            and type(vel) is list
            and len(vel) == 2
            and (held is True or held is False)
            and (done is None or (type(done) is float and 0.0 <= done <= MAX_T))
            and type(inc) is str
            and 0 < len(inc) <= MAX_NAME_CHARS
        ):
            return None
        x, y = pos
        vx, vy = vel
        if not (
            type(x) is float
            and -MAX_POS <= x <= MAX_POS
            and type(y) is float
            and -MAX_POS <= y <= MAX_POS
            and type(vx) is float
            and -MAX_VEL <= vx <= MAX_VEL
            and type(vy) is float
            and -MAX_VEL <= vy <= MAX_VEL
        ):
            return None
        return _new_pose(src, seq, t, step, (x, y), (vx, vy), held, done, inc)
    if typ == "chain":
        if tuple(p) != _CHAIN_ORDER:
            return None
        a_step, epoch, order, link = p.values()
        src_ok = type(src) is str and src in known
        if not _chain_ok(src_ok, seq, t, a_step, epoch, order, link, known, max_nodes):
            return None
        return _new_chain(src, seq, t, a_step, epoch, tuple(order), link)
    return None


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


_tls = threading.local()  # one Packer per thread: Packer.pack is ~1 us cheaper than packb


def _pack(env: dict[str, Any]) -> bytes:
    try:
        packer = _tls.packer
    except AttributeError:
        packer = _tls.packer = msgpack.Packer(use_bin_type=True, autoreset=True)
    buf: bytes = packer.pack(env)
    return buf


def _fast_envelope(msg: Message) -> dict[str, Any] | None:
    """The envelope of a message made of exact Python types and valid, else None (slow path).

    Names are checked locally (1..64 chars), the roster only on receipt.
    """
    if type(msg) is not Pose and type(msg) is not ChainMsg:
        return None
    src = msg.src
    src_ok = type(src) is str and 0 < len(src) <= MAX_NAME_CHARS
    if type(msg) is Pose:
        pos, vel = msg.pos, msg.vel
        if not _pose_ok(
            src_ok, msg.seq, msg.t_send, msg.step, pos, vel, msg.held, msg.done_at, msg.incarnation
        ):
            return None
        p: dict[str, Any] = {
            "step": msg.step,
            "pos": [pos[0], pos[1]],
            "vel": [vel[0], vel[1]],
            "held": msg.held,
            "done_at": msg.done_at,
            "incarnation": msg.incarnation,
        }
    elif type(msg) is ChainMsg:
        order, link = msg.order, msg.agent_link
        if not _chain_ok(
            src_ok, msg.seq, msg.t_send, msg.applies_step, msg.epoch, order, link, None, None
        ):
            return None
        p = {"applies_step": msg.applies_step, "epoch": msg.epoch, "order": list(order),
             "agent_link": link}  # fmt: skip
    else:  # pragma: no cover - excluded by the guard above
        return None
    return {"v": WIRE_VERSION, "type": msg.TYPE, "src": src, "seq": msg.seq,
            "t_send": msg.t_send, "p": p}  # fmt: skip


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


class SeqFilter:
    """Drops stale and duplicate messages per sender; a new Pose incarnation restarts the count.

    Why: the modelled link adds jitter, so messages from one sender can be delivered out of
    order; the control code only wants each peer's newest state.  A restarted process starts
    again at seq 0 under a new incarnation (announced in its Pose messages).  Incarnations
    seen before and replaced are remembered (the last `retired_memory` per sender) so a late
    message of a dead instance cannot flip the sender back to it.

    Known limit (wire v1): ChainMsg and Bye carry no incarnation, so they are judged against
    the sender's current incarnation; a restarted sender's chain messages are dropped as stale
    until its first Pose arrives.
    """

    def __init__(self, retired_memory: int = 8) -> None:
        if retired_memory < 0:
            raise ValueError(f"retired_memory must be >= 0, got {retired_memory}")
        self._retired_memory = retired_memory
        self._last: dict[str, int] = {}
        self._incarnation: dict[str, str] = {}
        self._retired: dict[str, deque[str]] = {}

    def accept(self, msg: Message) -> Reject | None:
        """None when `msg` is newer than anything seen from its sender (and record it)."""
        src, seq = msg.src, msg.seq
        if type(msg) is Pose:
            inc = msg.incarnation
            current = self._incarnation.get(src)
            if current != inc:
                retired = self._retired.get(src)
                if retired is not None and inc in retired:
                    return Reject(f"retired incarnation {_show(inc)} from {src}", src)
                if current is not None:
                    if src not in self._retired:
                        self._retired[src] = deque(maxlen=self._retired_memory)
                    self._retired[src].append(current)
                # First Pose or a restart: this incarnation's seq starts afresh.
                self._incarnation[src] = inc
                self._last[src] = seq
                return None
        last = self._last.get(src)
        if last is not None and seq <= last:
            if seq == last:
                return Reject(f"duplicate seq {seq} from {src}", src)
            return Reject(f"stale seq {seq} <= {last} from {src}", src)
        self._last[src] = seq
        return None

    def last_seq(self, src: str) -> int | None:
        """The newest accepted seq from `src`, None before its first message."""
        return self._last.get(src)

    def incarnation(self, src: str) -> str | None:
        """The incarnation of `src` as last announced by its Pose, None before the first."""
        return self._incarnation.get(src)

    def forget(self, src: str) -> None:
        """Drop everything known about `src` (e.g. after it left and was removed)."""
        self._last.pop(src, None)
        self._incarnation.pop(src, None)
        self._retired.pop(src, None)
