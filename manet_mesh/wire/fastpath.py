"""Fast paths for well-formed traffic, in both directions (see `validate._parse`)."""

from __future__ import annotations

from collections.abc import Collection
from typing import Any, Final

from manet_mesh.wire.messages import (
    EPOCH_LIMIT,
    MAX_NAME_CHARS,
    MAX_POS,
    MAX_T,
    MAX_VEL,
    SEQ_LIMIT,
    WIRE_VERSION,
    ChainMsg,
    Message,
    Pose,
    _new_chain,
    _new_pose,
)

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
        and 0 <= epoch < EPOCH_LIMIT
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
