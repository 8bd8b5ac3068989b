"""The virtual clock's control messages: a Grant from the coordinator, a Done from each node.

They travel on their own keys (`manet/<run>/vt/grant`, `manet/<run>/vt/done/<name>`), never
through the link model: they are the simulator's control plane, like the lockstep barrier,
not radio traffic.  One msgpack codec for both; every message carries `v` (VT_VERSION).
Remote garbage is survived: `decode_grant` / `decode_done` return a reason string instead of
raising, and the receiver counts, logs and drops it.

An event key is (t, micro): sim time [s] and, among events at the same t, the order of the
zero-delay hops that led to it (docs/virtual-time.md).  Keys compare lexicographically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgpack

VT_VERSION = 1
MAX_VT_BYTES = 64 * 1024  # a grant names every node once or twice [B]
Key = tuple[float, int]  # (sim time [s], micro [1])
INF_KEY: Key = (math.inf, 0)


@dataclass(frozen=True)
class Grant:
    """Window `window`: every node handles what it received, then its events with keys in
    [key, until) (`until` None: at `key` only, i.e. until = (key.t, key.micro + 1)).

    `expect[name]` is how many messages `name` had sent (both channels) when it reported
    the previous window: a node handles nothing before it has received that many from each.
    `lost` vanished at this key (killed, or a pause outlived the liveliness lease), `back`
    reappeared, `left` ended their run (they said Bye); `kill` are to die now, `paused` are
    frozen through this window.  `end`: the run is over, finish.
    """

    window: int
    key: Key
    expect: dict[str, int] = field(default_factory=dict)
    lost: tuple[str, ...] = ()
    back: tuple[str, ...] = ()
    left: tuple[str, ...] = ()
    kill: tuple[str, ...] = ()
    paused: tuple[str, ...] = ()
    end: bool = False
    until: Key | None = None

    @property
    def bound(self) -> Key:
        """The exclusive upper key of the window."""
        return self.until if self.until is not None else (self.key[0], self.key[1] + 1)


@dataclass(frozen=True)
class Done:
    """Node `name` has handled window `window` (-1: it is ready for the first grant).

    `sent`: messages it has sent so far [1]; `next`: the earliest key at which anything can
    happen to it that it knows of, or that a message it sent in this window can cause (a
    conservative bound, never later than the truth).  `dying`: it was killed by the grant,
    `finished`: its run is over (it said Bye).
    """

    window: int
    name: str
    sent: int
    next: Key
    dying: bool = False
    finished: bool = False


def encode_grant(g: Grant) -> bytes:
    return bytes(msgpack.packb({
        "v": VT_VERSION, "type": "grant", "window": g.window, "t": g.key[0], "m": g.key[1],
        "expect": g.expect, "lost": list(g.lost), "back": list(g.back), "left": list(g.left),
        "kill": list(g.kill), "paused": list(g.paused), "end": g.end,
        "ut": g.bound[0], "um": g.bound[1]}))


def encode_done(d: Done) -> bytes:
    return bytes(msgpack.packb({
        "v": VT_VERSION, "type": "done", "window": d.window, "name": d.name, "sent": d.sent,
        "t": d.next[0], "m": d.next[1], "dying": d.dying, "finished": d.finished}))


def _envelope(buf: bytes, kind: str) -> dict[str, Any] | str:
    if len(buf) > MAX_VT_BYTES:
        return f"{kind} of {len(buf)} B exceeds {MAX_VT_BYTES} B"
    try:
        env = msgpack.unpackb(buf, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types for garbage
        return f"{kind}: not msgpack ({type(exc).__name__})"
    if not isinstance(env, dict):
        return f"{kind}: expected a map, got {type(env).__name__}"
    if type(env.get("v")) is not int or env["v"] != VT_VERSION:  # True == 1 in Python
        return f"{kind}.v: expected {VT_VERSION}, got {env.get('v')!r}"
    if env.get("type") != kind:
        return f"{kind}.type: expected {kind!r}, got {env.get('type')!r}"
    return env


def _int(env: dict[str, Any], name: str, kind: str, lo: int = 0) -> int | str:
    v = env.get(name)
    if type(v) is not int or v < lo:
        return f"{kind}.{name}: expected an integer >= {lo}, got {v!r}"
    return v


def _key(env: dict[str, Any], kind: str, inf_ok: bool) -> Key | str:
    t, m = env.get("t"), env.get("m")
    if type(t) is not float or math.isnan(t) or (math.isinf(t) and not (inf_ok and t > 0)) \
            or t < 0:
        return f"{kind}.t: expected a sim time >= 0 [s], got {t!r}"
    if type(m) is not int or m < 0:
        return f"{kind}.m: expected an integer >= 0, got {m!r}"
    return (t, m)


def _names(env: dict[str, Any], name: str, kind: str, roster: frozenset[str]
           ) -> tuple[str, ...] | str:
    v = env.get(name)
    if not isinstance(v, list) or not all(isinstance(n, str) and n in roster for n in v):
        return f"{kind}.{name}: expected a list of node names, got {v!r}"
    return tuple(v)


def _bool(env: dict[str, Any], name: str, kind: str) -> bool | str:
    v = env.get(name)
    if type(v) is not bool:
        return f"{kind}.{name}: expected true or false, got {v!r}"
    return v


def decode_grant(buf: bytes, roster: frozenset[str]) -> Grant | str:
    """Bytes from the grant key -> Grant, or the reason they are not one."""
    env = _envelope(buf, "grant")
    if isinstance(env, str):
        return env
    window = _int(env, "window", "grant")
    key = _key(env, "grant", inf_ok=False)
    expect = env.get("expect")
    if not isinstance(expect, dict) or not all(
            isinstance(n, str) and n in roster and type(c) is int and c >= 0
            for n, c in expect.items()):
        return f"grant.expect: expected a map of node name to count, got {expect!r}"
    lists = {n: _names(env, n, "grant", roster)
             for n in ("lost", "back", "left", "kill", "paused")}
    end = _bool(env, "end", "grant")
    until = _key({"t": env.get("ut"), "m": env.get("um")}, "grant.until", inf_ok=False)
    for v in (window, key, *lists.values(), end, until):
        if isinstance(v, str):
            return v
    assert isinstance(window, int) and isinstance(key, tuple) and isinstance(end, bool)
    assert isinstance(until, tuple)
    if until <= key:
        return f"grant.until: {until} is not after the key {key}"
    names = {n: v for n, v in lists.items() if isinstance(v, tuple)}
    return Grant(window, key, dict(expect), lost=names["lost"], back=names["back"],
                 left=names["left"], kill=names["kill"], paused=names["paused"], end=end,
                 until=until)


def decode_done(buf: bytes, roster: frozenset[str]) -> Done | str:
    """Bytes from a done key -> Done, or the reason they are not one."""
    env = _envelope(buf, "done")
    if isinstance(env, str):
        return env
    window = _int(env, "window", "done", lo=-1)
    sent = _int(env, "sent", "done")
    key = _key(env, "done", inf_ok=True)
    name = env.get("name")
    if not isinstance(name, str) or name not in roster:
        return f"done.name: expected a node of the run, got {name!r}"
    dying, finished = _bool(env, "dying", "done"), _bool(env, "finished", "done")
    for v in (window, sent, key, dying, finished):
        if isinstance(v, str):
            return v
    assert isinstance(window, int) and isinstance(sent, int) and isinstance(key, tuple)
    return Done(window, name, sent, key, bool(dying), bool(finished))
