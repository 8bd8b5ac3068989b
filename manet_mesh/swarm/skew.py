"""`--skew NAME=+S`: a real-time node whose wall clock runs S seconds off the others'.

Real-time nodes agree on sim t = 0 as a wall time (run.json `t0_wall`) and stamp every
message with their own sim time, so the swarm assumes synchronised clocks (NTP on one host:
microseconds; across hosts: milliseconds).  A skewed node steps S early (S > 0) or late, and
its `t_send` stamps are off by S x speed sim seconds: a receiver's link model holds its poses
until t_send + delay by the receiver's clock, so a node ahead looks fresher than it is and is
held back, and a node behind looks old, and past `stale_after` its poses are ignored by
the controller as if it were out of range.  This shows what the protocol's timers assume.

Pure: parsing and validation; the node applies its own offset (clocks.SkewedWall).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence

MAX_SKEW = 60.0  # [wall s] larger offsets are typing mistakes, not clock errors


def parse_skew(text: str) -> tuple[str, float]:
    """`NAME=+S` or `NAME=-S` [wall s]; ValueError naming the option otherwise."""
    name, sep, value = text.partition("=")
    if not sep or not name or not value:
        raise ValueError(f"--skew {text!r}: expected NAME=+S or NAME=-S (wall seconds)")
    try:
        s = float(value)
    except ValueError:
        raise ValueError(f"--skew {text!r}: {value!r} is not a number of seconds") from None
    if not math.isfinite(s) or abs(s) > MAX_SKEW:
        raise ValueError(f"--skew {text!r}: the offset must be finite and at most "
                         f"{MAX_SKEW:g} s either way, got {value}")
    return name, s


def skews(texts: Sequence[str]) -> dict[str, float]:
    """Each node's offset [wall s]; ValueError for a node given twice."""
    out: dict[str, float] = {}
    for text in texts:
        name, s = parse_skew(text)
        if name in out:
            raise ValueError(f"--skew {text!r}: {name} is skewed twice")
        out[name] = s
    return out


def validate_skews(texts: Sequence[str], names: Collection[str], *, clock: str) -> None:
    """Refuse skews that cannot be carried out, before any process starts."""
    for name in skews(texts):
        if name not in names:
            raise ValueError(f"--skew {name}=...: {name!r} is not a node of the scenario "
                             f"({', '.join(names)})")
    if texts and clock != "realtime":
        raise ValueError(f"--skew {texts[0]}: needs --clock realtime (lockstep and virtual "
                         "time have no wall clock to be off)")
