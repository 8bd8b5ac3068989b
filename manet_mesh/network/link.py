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
- The fate of a message depends only on (seed, src, dst, seq), its send time t_send, the two
  positions and, for burst loss, the link's earlier seqs (a chain over seqs 0..seq, itself a
  function of (seed, src, dst)): never on call order, process or platform.  Sender and
  receiver, or a re-run, agree on every drop and every delay.  The draws come from blake2b,
  not Python's salted hash() or a shared RNG.
- A delay is never negative: tc >= 0, every jitter sample is >= 0, a reorder's extra delay is
  >= 0; `min_delay()` is a lower bound of every delay `deliver` can return (the virtual
  clock's lookahead), degrade windows included.
- Link faults are windows of t_send: a message sent in [start, end) of a partition between
  two of its groups is dropped; one sent in a degrade window on a link it covers gets that
  window's tc / jitter / loss instead of the link's.  Outside every window, the model is the
  one without faults, bit for bit (same draws, same results).
- Pure: no clocks, no I/O, no zenoh; `deliver` is O(walls) and cheap enough per message.

Random stream (documented so another implementation can reproduce it): the 24-byte
blake2b digest of  b"manet-link/1" | seed as 8 bytes LE (two's complement) | len(src) as 2 B LE
| src UTF-8 | len(dst) as 2 B LE | dst UTF-8 | seq as 8 B LE  gives three little-endian 64-bit
words w0..w2 and uniforms u_k = (w_k >> 11) * 2**-53 in [0, 1).  u0 decides loss (dropped when
u0 < loss); u1 (and u2 for "normal", Box-Muller) give the jitter.

Burst loss, reordering and duplication draw from a second stream, so that runs without them
keep the first one bit for bit: the 48-byte blake2b digest of  b"manet-link-ext/1" | the same
seed, src, dst and seq fields  gives six words v0..v5, uniforms the same way:
- v0: the Gilbert-Elliott transition at seq.  The link is "good" before seq 0; at each seq k
  (0, 1, 2, ...: every seq of the sender, received or not) a good link turns bad when
  v0 < p, a bad one good when v0 < r; the state at k is then the state message k sees.
  The chain starts again, good, at every multiple of 2**48 (a restarted sender's k-th
  process numbers its messages from k << 48).
- v1: burst loss: message k is dropped when v1 < loss_bad (bad state) or < loss_good (good).
  Checked after u0's independent loss.  Long-run loss rate: p/(p+r) loss_bad + r/(p+r)
  loss_good (the chain's stationary law).
- v2, v3: reordering: a delivered message gets an extra delay reorder_delay * v3 >= 0 when
  v2 < reorder, so later messages of the same sender can overtake it.
- v4: duplication (`duplicated`): a copy when v4 < duplicate.
- v5: reserved.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Final, Literal

import numpy as np

from manet_mesh.geometry import Segment, segments_cross

JitterKind = Literal["constant", "uniform", "normal"]
JITTER_KINDS: Final = ("constant", "uniform", "normal")
NORMAL_JITTER_SIGMAS: Final = 3.0  # "max" of |N(0, jitter)| for the T > T_c check (99.7 %)

_DOMAIN: Final = b"manet-link/1"
_EXT_DOMAIN: Final = b"manet-link-ext/1"
_EXT_WORDS: Final = struct.Struct("<6Q")
_BLOCK_BITS: Final = 48  # the k-th start of a node numbers its messages from k << 48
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
    # Gilbert-Elliott burst loss per directed link (off while burst_p = 0): P(good -> bad)
    # and P(bad -> good) per message, the loss in the bad and in the good state
    burst_p: float = 0.0
    burst_r: float = 1.0
    burst_loss: float = 1.0
    burst_loss_good: float = 0.0
    reorder: float = 0.0  # share of delivered messages that get an extra delay, in [0, 1]
    reorder_delay: float = 0.0  # [s] the largest extra delay (uniform in [0, reorder_delay])
    duplicate: float = 0.0  # share of messages that reach the receiver twice, in [0, 1)

    def __post_init__(self) -> None:
        for name in ("tc", "jitter", "loss", "los_factor", "burst_p", "burst_r", "burst_loss",
                     "burst_loss_good", "reorder", "reorder_delay", "duplicate"):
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
        for name in ("burst_p", "burst_loss", "burst_loss_good", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"LinkParams.{name} must be in [0, 1], got "
                                 f"{getattr(self, name)!r}")
        if not 0.0 < self.burst_r <= 1.0:
            raise ValueError(f"LinkParams.burst_r must be in (0, 1], got {self.burst_r!r}")
        if self.reorder_delay < 0:
            raise ValueError(f"LinkParams.reorder_delay must be >= 0 [s], got "
                             f"{self.reorder_delay!r}")
        if not 0.0 <= self.duplicate < 1.0:
            raise ValueError(f"LinkParams.duplicate must be in [0, 1), got {self.duplicate!r}")

    @property
    def bursty(self) -> bool:
        return self.burst_p > 0.0

    def burst_rate(self) -> float:
        """The long-run share of messages burst loss drops (the chain's stationary law)."""
        if not self.bursty:
            return 0.0
        bad = self.burst_p / (self.burst_p + self.burst_r)
        return bad * self.burst_loss + (1.0 - bad) * self.burst_loss_good

    def worst_delay(self) -> float:
        """[s] tc plus the largest jitter sample (3 sigma for "normal", which is unbounded),
        plus the largest reorder delay when messages are reordered."""
        extra = self.reorder_delay if self.reorder > 0 else 0.0
        if self.jitter_kind == "normal":
            return self.tc + NORMAL_JITTER_SIGMAS * self.jitter + extra
        return self.tc + self.jitter + extra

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
        if self.reorder > 0 and self.reorder_delay > 0:
            what += " + reorder delay"
        return (
            f"link delay {what} = {worst:.4g} s >= control step T = {T:.4g} s: the paper "
            f"requires T > T_c; neighbours' poses will be at least a step old"
        )


@dataclass(frozen=True)
class Partition:
    """Messages between two of `groups` sent in [start, end) [s] are dropped (a cut network).
    A node in no group is not cut off from anyone."""

    start: float
    end: float
    groups: tuple[frozenset[str], ...]

    def __post_init__(self) -> None:
        _window("Partition", self.start, self.end)
        if len(self.groups) < 2 or not all(self.groups):
            raise ValueError(f"Partition needs two or more non-empty groups, got {self.groups!r}")
        seen: set[str] = set()
        for g in self.groups:
            if seen & g:
                raise ValueError(f"Partition groups overlap in {sorted(seen & g)}")
            seen |= g

    def cuts(self, src: str, dst: str) -> bool:
        """src and dst are in two different groups (whatever the time)."""
        a = next((i for i, g in enumerate(self.groups) if src in g), None)
        b = next((i for i, g in enumerate(self.groups) if dst in g), None)
        return a is not None and b is not None and a != b


@dataclass(frozen=True)
class Degrade:
    """A window [start, end) [s] of worse radio: messages sent in it on the directed `links`
    (None: every link) get the given tc / jitter / loss instead of the link's own (a field
    left None keeps the link's)."""

    start: float
    end: float
    links: frozenset[tuple[str, str]] | None = None
    tc: float | None = None  # [s]
    jitter: float | None = None  # [s]
    loss: float | None = None  # [0, 1)

    def __post_init__(self) -> None:
        _window("Degrade", self.start, self.end)
        if self.tc is None and self.jitter is None and self.loss is None:
            raise ValueError("Degrade needs at least one of tc, jitter, loss")
        # the values are checked as LinkParams would check them
        LinkParams(tc=self.tc or 0.0, jitter=self.jitter or 0.0, loss=self.loss or 0.0)

    def covers(self, src: str, dst: str) -> bool:
        return self.links is None or (src, dst) in self.links

    def apply(self, p: LinkParams) -> LinkParams:
        return replace(p, tc=p.tc if self.tc is None else self.tc,
                       jitter=p.jitter if self.jitter is None else self.jitter,
                       loss=p.loss if self.loss is None else self.loss)


def _window(what: str, start: float, end: float) -> None:
    if not all(_is_real(v) and math.isfinite(v) for v in (start, end)) or not 0 <= start < end:
        raise ValueError(f"{what} window must be finite times 0 <= start < end [s], got "
                         f"[{start!r}, {end!r})")


@dataclass(frozen=True, slots=True)
class _Compiled:
    """LinkParams pre-digested for deliver()'s hot path."""

    tc: float
    jitter: float
    kind: int  # 0 constant, 1 uniform, 2 normal
    loss: float
    los: bool
    los_factor: float
    burst_p: float
    burst_r: float
    burst_loss: float
    burst_loss_good: float
    reorder: float
    reorder_delay: float
    duplicate: float
    plain: bool  # nothing random at all: no loss, no random jitter, no burst, no reorder


def _compile(p: LinkParams) -> _Compiled:
    plain = (p.loss == 0.0 and (p.jitter == 0.0 or p.jitter_kind == "constant")
             and p.burst_p == 0.0 and p.reorder == 0.0)
    return _Compiled(p.tc, p.jitter, JITTER_KINDS.index(p.jitter_kind), p.loss, p.los,
                     p.los_factor, p.burst_p, p.burst_r, p.burst_loss, p.burst_loss_good,
                     p.reorder, p.reorder_delay, p.duplicate, plain)


class LinkModel:
    """Decides, for each (directed) message, whether it arrives and after what delay.

    `r_max` maps every node name to its radio range [m]; `walls` are segments (ax, ay, bx, by)
    [m]; `overrides[(src, dst)]` replaces `params` for messages from src to dst only (set both
    directions for a symmetric link).  `partitions` and `degrades` are the link faults: windows
    of the messages' send time (module doc).
    """

    def __init__(
        self,
        params: LinkParams,
        seed: int,
        r_max: Mapping[str, float],
        walls: Sequence[tuple[float, float, float, float]] = (),
        overrides: Mapping[tuple[str, str], LinkParams] = {},  # never mutated
        *,
        partitions: Sequence[Partition] = (),
        degrades: Sequence[Degrade] = (),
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
        self.partitions: tuple[Partition, ...] = tuple(partitions)
        self.degrades: tuple[Degrade, ...] = tuple(degrades)
        for cut in self.partitions:
            if not isinstance(cut, Partition):
                raise ValueError(f"partitions must be Partition, got {type(cut).__name__}")
            for g in cut.groups:
                for end in g:
                    if end not in self._r_max:
                        raise ValueError(f"partition names {end!r}, which has no r_max")
        for d in self.degrades:
            if not isinstance(d, Degrade):
                raise ValueError(f"degrades must be Degrade, got {type(d).__name__}")
            for key in d.links or ():
                for end in key:
                    if end not in self._r_max:
                        raise ValueError(f"degrade link {key!r} names {end!r}, which has no "
                                         "r_max")
        self._timed = bool(self.partitions or self.degrades)
        self._default = _compile(params)
        self._compiled = {k: _compile(p) for k, p in self.overrides.items()}
        self._degraded: dict[tuple[int, str, str], _Compiled] = {}  # (window, src, dst)
        self._prefix: dict[tuple[str, str], bytes] = {}  # hash input up to seq, per link
        self._ext_prefix: dict[tuple[str, str], bytes] = {}
        # Gilbert-Elliott state per seq, per link and block of 2**48 seqs
        self._bursts: dict[tuple[str, str, int], bytearray] = {}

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

    def _key_prefix(self, domain: bytes, src: str, dst: str) -> bytes:
        s, d = src.encode(), dst.encode()
        return b"".join((domain, self._seed_bytes, len(s).to_bytes(2, "little"), s,
                         len(d).to_bytes(2, "little"), d))

    def ext_draws(self, src: str, dst: str, seq: int) -> tuple[float, ...]:
        """The six uniforms v0..v5 of the second stream (burst, reorder, duplicate)."""
        key = (src, dst)
        prefix = self._ext_prefix.get(key)
        if prefix is None:
            prefix = self._ext_prefix[key] = self._key_prefix(_EXT_DOMAIN, src, dst)
        digest = hashlib.blake2b(prefix + seq.to_bytes(8, "little"), digest_size=48).digest()
        return tuple((w >> 11) * _U53 for w in _EXT_WORDS.unpack(digest))

    def burst_bad(self, src: str, dst: str, seq: int) -> bool:
        """The Gilbert-Elliott state message `seq` on src -> dst sees (True: bad), from the
        chain over seqs 0..seq (module doc), computed once per link and seq and cached."""
        p = self._compiled.get((src, dst), self._default)
        if p.burst_p == 0.0:
            return False
        first = seq >> _BLOCK_BITS << _BLOCK_BITS  # a restarted sender numbers from here
        states = self._bursts.setdefault((src, dst, first), bytearray())
        bad = bool(states[-1]) if states else False
        for k in range(first + len(states), seq + 1):
            v0 = self.ext_draws(src, dst, k)[0]
            bad = v0 >= p.burst_r if bad else v0 < p.burst_p
            states.append(bad)
        return bool(states[seq - first])

    def duplicated(self, src: str, dst: str, seq: int) -> bool:
        """Message `seq` from src reaches dst twice (the copy right behind the original)."""
        p = self._compiled.get((src, dst), self._default)
        return p.duplicate > 0.0 and self.ext_draws(src, dst, seq)[4] < p.duplicate

    def partitioned(self, src: str, dst: str, t_send: float) -> bool:
        """A partition drops messages src -> dst sent at t_send [s]."""
        return any(w.start <= t_send < w.end and w.cuts(src, dst) for w in self.partitions)

    def cut_links(self, t: float) -> list[tuple[str, str]]:
        """Every directed link a partition cuts at sim time t [s] (for the bridge monitor)."""
        names = sorted(self._r_max)
        return [(a, b) for a in names for b in names
                if a != b and self.partitioned(a, b, t)]

    def min_delay(self) -> float:
        """[s] a lower bound of every delay deliver() can return: the smallest tc of the
        default, the overrides and the degrade windows (jitter and reorder only add)."""
        tcs = [self.params.tc] + [p.tc for p in self.overrides.values()]
        tcs += [d.tc for d in self.degrades if d.tc is not None]
        return float(min(tcs))

    def _params_at(self, src: str, dst: str, t_send: float) -> _Compiled:
        p = self._compiled.get((src, dst), self._default)
        for i, d in enumerate(self.degrades):
            if d.start <= t_send < d.end and d.covers(src, dst):
                key = (i, src, dst)
                c = self._degraded.get(key)
                if c is None:
                    c = self._degraded[key] = _compile(d.apply(self.params_for(src, dst)))
                return c
        return p

    def draws(self, src: str, dst: str, seq: int) -> tuple[float, float, float]:
        """The three uniforms in [0, 1) that decide this message's fate (see module doc)."""
        key = (src, dst)
        prefix = self._prefix.get(key)
        if prefix is None:
            prefix = self._prefix[key] = self._key_prefix(_DOMAIN, src, dst)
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
        *,
        t_send: float,
    ) -> float | None:
        """The delay [s] after which the message src -> dst number `seq`, sent at `t_send`
        [sim s], arrives, or None.

        None when the receiver is outside the sender's radio range (attenuated by walls when
        `los`), a partition cuts the link at t_send, or the message is lost (independent or
        burst loss).  `sender_pos` is where the sender was at t_send (a Pose carries it; for
        other messages use its last known pose).  Unknown names, a negative or non-int seq
        and NaN positions are local bugs and raise ValueError.
        """
        if type(seq) is not int or not 0 <= seq <= _MASK64:
            raise ValueError(f"seq must be an int in [0, 2**64), got {seq!r}")
        if self._timed:
            p = self._params_at(src, dst, t_send)
            if not self._reach(p, src, dst, sender_pos, receiver_pos):
                return None
            if self.partitions and self.partitioned(src, dst, t_send):
                return None
        else:
            p = self._compiled.get((src, dst), self._default)
            if not self._reach(p, src, dst, sender_pos, receiver_pos):
                return None
        if p.plain:
            return p.tc + p.jitter  # nothing random: skip the hash
        u0, u1, u2 = self.draws(src, dst, seq)
        if u0 < p.loss:
            return None
        ext: tuple[float, ...] | None = None
        if p.burst_p > 0.0:
            ext = self.ext_draws(src, dst, seq)
            bad = self.burst_bad(src, dst, seq)
            if ext[1] < (p.burst_loss if bad else p.burst_loss_good):
                return None
        if p.kind == 0 or p.jitter == 0.0:
            delay = p.tc + p.jitter
        elif p.kind == 1:
            delay = p.tc + p.jitter * u1
        else:
            # |N(0, 1)| by Box-Muller; 1 - u1 in (0, 1] keeps the log finite.
            z = math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)
            delay = p.tc + p.jitter * abs(z)
        if p.reorder > 0.0:
            if ext is None:
                ext = self.ext_draws(src, dst, seq)
            if ext[2] < p.reorder:
                delay += p.reorder_delay * ext[3]
        return delay

    def why_not(self, src: str, dst: str, sender_pos: tuple[float, float],
                receiver_pos: tuple[float, float], t_send: float) -> str:
        """Why deliver() gave None: "out of range", "partitioned" or "lost"."""
        p = self._params_at(src, dst, t_send) if self._timed else self._compiled.get(
            (src, dst), self._default)
        if not self._reach(p, src, dst, sender_pos, receiver_pos):
            return "out of range"
        if self.partitions and self.partitioned(src, dst, t_send):
            return "partitioned"
        return "lost"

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

