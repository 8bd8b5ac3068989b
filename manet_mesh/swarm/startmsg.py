"""The real-time start handshake: the launcher announces the wall time of sim t = 0.

Why: a fixed start (launch + 10 s + 1 s per node) is either too long (110 s for 100 nodes,
most of it idle) or too short on a loaded machine.  Instead every node declares its
liveliness token once it is ready (imports done, log open, subscriptions declared), the
launcher waits until it sees every token, then announces t0 = now + a short margin and
repeats the announcement until t0 has passed.  A node that misses it still starts at t0 if
the announcement arrives late, and logs `late_start` (as before) when it was not ready.

Wire: msgpack {"v": 1, "t0": <float, wall s since the epoch>} on `manet/<run>/start`.
"""

from __future__ import annotations

import math

import msgpack

VERSION = 1
MARGIN = 1.0  # between the announcement and t0 [wall s]
MARGIN_PER_NODE = 0.01  # more for larger swarms: every node must hear it in time [wall s]
REPEAT = 0.25  # the announcement is sent again this often until t0 [wall s]


def margin(nodes: int) -> float:
    """How far ahead of now t0 is announced for a swarm of `nodes` processes [wall s]."""
    return MARGIN + MARGIN_PER_NODE * nodes


def encode_start(t0: float) -> bytes:
    if not math.isfinite(t0):
        raise ValueError(f"t0 must be finite, got {t0!r}")
    return bytes(msgpack.packb({"v": VERSION, "t0": float(t0)}))


def decode_start(payload: bytes) -> float | str:
    """t0 [wall s], or the reason the payload is not a start announcement."""
    try:
        msg = msgpack.unpackb(payload, raw=False)
    except Exception as exc:  # msgpack raises several types for garbage
        return f"start: not msgpack ({type(exc).__name__})"
    if not isinstance(msg, dict):
        return f"start: expected a map, got {type(msg).__name__}"
    if msg.get("v") != VERSION:
        return f"start.v: expected {VERSION}, got {msg.get('v')!r}"
    t0 = msg.get("t0")
    if type(t0) is not float or not math.isfinite(t0) or t0 <= 0.0:
        return f"start.t0: expected a positive finite float, got {t0!r}"
    if set(msg) != {"v", "t0"}:
        return f"start: unexpected keys {sorted(set(msg) - {'v', 't0'})}"
    return t0
