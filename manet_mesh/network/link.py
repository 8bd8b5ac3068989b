"""The modelled radio link, applied by the receiver to every message it gets over Zenoh.

Zenoh on loopback delivers everything in well under a millisecond, so the radio of Section 3
(a disk of radius r_max around each sender, eq. 11's g_ij) and the communication time T_c of
Section 4 ("it is required that T > T_c") have to be imposed on top: the receiver asks
`LinkModel.deliver` whether a message reaches it and how long it was in the air, then holds
it until t_send + delay (sim time) or drops it.

Invariants
- Range is the sender's: a message from i reaches j iff ||p_j - p_i|| <= r_max[i] (touching the
  disk counts), bit for bit `radio.radio_graph`'s g_ij (same hypot near the circle), so links
  are asymmetric when radii differ.
  With `los`, r_max[i] is multiplied by `los_factor` once when any wall segment touches the
  straight line between the two (several walls do not compound).
- The fate of a message depends only on (seed, src, dst, seq) and the two positions: never on
  call order, process or platform.  Sender and receiver, or a re-run, agree on every drop and
  every delay.  The draws come from blake2b, not Python's salted hash() or a shared RNG.
- A delay is never negative: tc >= 0 and every jitter sample is >= 0.
- Pure: no clocks, no I/O, no zenoh; `deliver` is O(walls) and cheap enough per message.

Random stream (documented so another implementation can reproduce it): the 24-byte
blake2b digest of  b"manet-link/1" | seed as 8 bytes LE (two's complement) | len(src) as 2 B LE
| src UTF-8 | len(dst) as 2 B LE | dst UTF-8 | seq as 8 B LE  gives three little-endian 64-bit
words w0..w2 and uniforms u_k = (w_k >> 11) * 2**-53 in [0, 1).  u0 decides loss (dropped when
u0 < loss); u1 (and u2 for "normal", Box-Muller) give the jitter.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np

from manet_mesh.geometry import Segment, segments_cross

JitterKind = Literal["constant", "uniform", "normal"]
JITTER_KINDS: Final = ("constant", "uniform", "normal")
NORMAL_JITTER_SIGMAS: Final = 3.0  # "max" of |N(0, jitter)| for the T > T_c check (99.7 %)

_DOMAIN: Final = b"manet-link/1"
_U53: Final = 2.0**-53
_MASK64: Final = (1 << 64) - 1
_WORDS: Final = struct.Struct("<3Q")  # the digest as three little-endian uint64
# math.hypot and numpy's (libm) hypot differ by up to 1 ulp (measured: 0.7 % of random pairs,
# and then the in-range decision flips for points on the circle).  Within this relative band
# of r_max the distance is recomputed exactly as radio_graph does, so the two always agree.
_HYPOT_BAND: Final = 8 * 2.0**-52


def _is_real(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


@dataclass(frozen=True)
class LinkParams:
    """How one directed link behaves; the model's default or a per-link override."""

    tc: float = 0.0  # [s] latency T_c
    jitter: float = 0.0  # [s] scale of the extra delay (see jitter_kind)
    # constant: exactly +jitter; uniform: U[0, jitter]; normal: |N(0, jitter)| (half-normal)
    jitter_kind: JitterKind = "uniform"
    loss: float = 0.0  # drop probability [0, 1)
    los: bool = False  # line-of-sight attenuation by walls
    los_factor: float = 0.5  # r_max multiplier when a wall cuts the line, in [0, 1]

    def __post_init__(self) -> None:
        for name in ("tc", "jitter", "loss", "los_factor"):
            value = getattr(self, name)
            if not _is_real(value) or not math.isfinite(value):
                raise ValueError(f"LinkParams.{name} must be a finite number, got {value!r}")
        if self.tc < 0:
            raise ValueError(f"LinkParams.tc must be >= 0 [s], got {self.tc!r}")
        if self.jitter < 0:
            raise ValueError(f"LinkParams.jitter must be >= 0 [s], got {self.jitter!r}")
        if self.jitter_kind not in JITTER_KINDS:
            raise ValueError(
                f"LinkParams.jitter_kind must be one of {JITTER_KINDS}, got {self.jitter_kind!r}"
            )
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"LinkParams.loss must be in [0, 1), got {self.loss!r}")
        if not isinstance(self.los, bool):
            raise ValueError(f"LinkParams.los must be a bool, got {self.los!r}")
        if not 0.0 <= self.los_factor <= 1.0:
            raise ValueError(f"LinkParams.los_factor must be in [0, 1], got {self.los_factor!r}")

    def worst_delay(self) -> float:
        """[s] tc plus the largest jitter sample (3 sigma for "normal", which is unbounded)."""
        if self.jitter_kind == "normal":
            return self.tc + NORMAL_JITTER_SIGMAS * self.jitter
        return self.tc + self.jitter

    def warn_if_tc_exceeds(self, T: float) -> str | None:
        """A warning when the link is not faster than the control step T [s] (paper: T > T_c)."""
        if not _is_real(T) or not math.isfinite(T) or T <= 0:
            raise ValueError(f"control step T must be a finite number > 0 [s], got {T!r}")
        worst = self.worst_delay()
        if worst < T:
            return None
        what = "tc" if self.jitter == 0 else f"tc + {self.jitter_kind} jitter"
        if self.jitter_kind == "normal" and self.jitter > 0:
            what += f" ({NORMAL_JITTER_SIGMAS:g} sigma)"
        return (
            f"link delay {what} = {worst:.4g} s >= control step T = {T:.4g} s: the paper "
            f"requires T > T_c; neighbours' poses will be at least a step old"
        )


@dataclass(frozen=True, slots=True)
class _Compiled:
    """LinkParams pre-digested for deliver()'s hot path."""

    tc: float
    jitter: float
    kind: int  # 0 constant, 1 uniform, 2 normal
    loss: float
    los: bool
    los_factor: float


def _compile(p: LinkParams) -> _Compiled:
    return _Compiled(p.tc, p.jitter, JITTER_KINDS.index(p.jitter_kind), p.loss, p.los, p.los_factor)


class LinkModel:
    """Decides, for each (directed) message, whether it arrives and after what delay.

    `r_max` maps every node name to its radio range [m]; `walls` are segments (ax, ay, bx, by)
    [m]; `overrides[(src, dst)]` replaces `params` for messages from src to dst only (set both
    directions for a symmetric link).
    """

    def __init__(
        self,
        params: LinkParams,
        seed: int,
        r_max: Mapping[str, float],
        walls: Sequence[tuple[float, float, float, float]] = (),
        overrides: Mapping[tuple[str, str], LinkParams] = {},  # never mutated
    ) -> None:
        if not isinstance(params, LinkParams):
            raise ValueError(f"params must be LinkParams, got {type(params).__name__}")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ValueError(f"seed must be an int, got {seed!r}")
        self.params = params
        self.seed = seed
        self._seed_bytes = (seed & _MASK64).to_bytes(8, "little")
        self._r_max: dict[str, float] = {}
        for name, r in r_max.items():
            if not isinstance(name, str) or not name:
                raise ValueError(f"r_max keys must be node names, got {name!r}")
            if not _is_real(r) or not math.isfinite(r) or r < 0:
                raise ValueError(f"r_max[{name!r}] must be a finite number >= 0 [m], got {r!r}")
            self._r_max[name] = float(r)
        self._walls: list[Segment] = []
        self._boxes: list[tuple[float, float, float, float]] = []
        for i, w in enumerate(walls):
            if len(w) != 4 or not all(_is_real(c) and math.isfinite(c) for c in w):
                raise ValueError(f"walls[{i}] must be 4 finite numbers (ax, ay, bx, by), got {w!r}")
            ax, ay, bx, by = (float(c) for c in w)
            self._walls.append((ax, ay, bx, by))
            self._boxes.append((min(ax, bx), min(ay, by), max(ax, bx), max(ay, by)))
        self.overrides: dict[tuple[str, str], LinkParams] = {}
        for key, p in overrides.items():
            if not (isinstance(key, tuple) and len(key) == 2):
                raise ValueError(f"override keys must be (src, dst) pairs, got {key!r}")
            for end in key:
                if end not in self._r_max:
                    raise ValueError(f"override {key!r} names {end!r}, which has no r_max")
            if not isinstance(p, LinkParams):
                raise ValueError(f"overrides[{key!r}] must be LinkParams, got {type(p).__name__}")
            self.overrides[key] = p
        self._default = _compile(params)
        self._compiled = {k: _compile(p) for k, p in self.overrides.items()}
        self._prefix: dict[tuple[str, str], bytes] = {}  # hash input up to seq, per link

    @property
    def walls(self) -> tuple[Segment, ...]:
        return tuple(self._walls)

    def r_max(self, name: str) -> float:
        """[m] the radio range of `name` (ValueError for an unknown node)."""
        try:
            return self._r_max[name]
        except KeyError:
            raise ValueError(f"unknown node {name!r} (no r_max)") from None

    def params_for(self, src: str, dst: str) -> LinkParams:
        """The LinkParams that apply to messages from src to dst."""
        return self.overrides.get((src, dst), self.params)

    def draws(self, src: str, dst: str, seq: int) -> tuple[float, float, float]:
        """The three uniforms in [0, 1) that decide this message's fate (see module doc)."""
        key = (src, dst)
        prefix = self._prefix.get(key)
        if prefix is None:
            s, d = src.encode(), dst.encode()
            prefix = b"".join(
                (_DOMAIN, self._seed_bytes, len(s).to_bytes(2, "little"), s,
                 len(d).to_bytes(2, "little"), d)
            )  # fmt: skip
            self._prefix[key] = prefix
        digest = hashlib.blake2b(prefix + seq.to_bytes(8, "little"), digest_size=24).digest()
        w0, w1, w2 = _WORDS.unpack(digest)
        return (w0 >> 11) * _U53, (w1 >> 11) * _U53, (w2 >> 11) * _U53

    def in_range(
        self,
        src: str,
        dst: str,
        sender_pos: tuple[float, float],
        receiver_pos: tuple[float, float],
    ) -> bool:
        """The geometric part of `deliver`: inside the sender's (attenuated) disk."""
        p = self._compiled.get((src, dst), self._default)
        return self._reach(p, src, dst, sender_pos, receiver_pos)

    def _reach(
        self,
        p: _Compiled,
        src: str,
        dst: str,
        sender_pos: tuple[float, float],
        receiver_pos: tuple[float, float],
    ) -> bool:
        r_max = self._r_max
        r = r_max.get(src)
        if r is None or dst not in r_max:
            bad = src if r is None else dst
            raise ValueError(f"unknown node {bad!r} (no r_max)")
        sx, sy = sender_pos
        rx, ry = receiver_pos
        d = math.hypot(sx - rx, sy - ry)
        if d != d:
            raise ValueError(f"position is NaN: sender {sender_pos!r}, receiver {receiver_pos!r}")
        if abs(d - r) <= _HYPOT_BAND * r:
            d = float(np.hypot(sx - rx, sy - ry))  # radio_graph's g_ij, bit for bit
        if d > r:
            return False
        if not p.los or d <= r * p.los_factor or not self._walls:
            return True
        # Only links in the band (r * los_factor, r] depend on the walls.
        lo_x, hi_x = (sx, rx) if sx <= rx else (rx, sx)
        lo_y, hi_y = (sy, ry) if sy <= ry else (ry, sy)
        line = (sx, sy, rx, ry)
        for wall, (wx0, wy0, wx1, wy1) in zip(self._walls, self._boxes, strict=True):
            if wx1 < lo_x or wx0 > hi_x or wy1 < lo_y or wy0 > hi_y:
                continue  # bounding boxes apart: cannot touch
            if segments_cross(line, wall):
                return False
        return True

    def deliver(
        self,
        src: str,
        dst: str,
        seq: int,
        sender_pos: tuple[float, float],
        receiver_pos: tuple[float, float],
    ) -> float | None:
        """The delay [s] after which the message src -> dst number `seq` arrives, or None.

        None when the receiver is outside the sender's radio range (attenuated by walls when
        `los`) or the message is lost.  `sender_pos` is where the sender was at t_send (a Pose
        carries it; for other messages use its last known pose).  Unknown names, a negative or
        non-int seq and NaN positions are local bugs and raise ValueError.
        """
        if type(seq) is not int or not 0 <= seq <= _MASK64:
            raise ValueError(f"seq must be an int in [0, 2**64), got {seq!r}")
        p = self._compiled.get((src, dst), self._default)
        if not self._reach(p, src, dst, sender_pos, receiver_pos):
            return None
        if p.loss == 0.0 and (p.jitter == 0.0 or p.kind == 0):
            return p.tc + p.jitter  # nothing random: skip the hash
        u0, u1, u2 = self.draws(src, dst, seq)
        if u0 < p.loss:
            return None
        if p.kind == 0:
            return p.tc + p.jitter
        if p.kind == 1:
            return p.tc + p.jitter * u1
        # |N(0, 1)| by Box-Muller; 1 - u1 in (0, 1] keeps the log finite.
        z = math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)
        return p.tc + p.jitter * abs(z)

    def warn_if_tc_exceeds(self, T: float) -> str | None:
        """Warnings for the default params and every override that is not faster than T [s]."""
        msgs: list[str] = []
        default = self.params.warn_if_tc_exceeds(T)
        if default is not None:
            msgs.append(default)
        for (src, dst), p in sorted(self.overrides.items()):
            w = p.warn_if_tc_exceeds(T)
            if w is not None:
                msgs.append(f"{src} -> {dst}: {w}")
        return "; ".join(msgs) if msgs else None

