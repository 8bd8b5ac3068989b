"""Trickle (RFC 6206): when a node repeats the chain it follows.

Why not a fixed period: every node repeated its latest Commit every `gossip_period`, and a
Commit floods the whole chain within a few hundred ms, so every repeat of a 50-process swarm
fell into the same 0.2 s of every second, a wave of 50 messages of 1.1 kB that each woke
several neighbours.  Those waves carried the pose latency's tail in real time (at 50
processes the slow poses came in them, docs/results.md).  Trickle spreads the repeats over
the interval, doubles the interval while the neighbourhood agrees, leaves out a repeat that
`k` neighbours already made, and shortens the interval again when a neighbour lags.

Rules (RFC 6206 section 4.2), with the interval I in [i_min, i_max]:
- at an interval's start the counter c is 0 and a point t is drawn in [I/2, I);
- a consistent transmission heard (a Commit of the epoch this node follows) adds 1 to c;
- at t the node transmits iff c < k, or the caller says someone in range still needs it
  (`tick(now, needed=True)`): suppression assumes that neighbours share their neighbours,
  and along a chain they do not (with k = 2 an antenna between two repeating ones never
  repeated, and one that came into its range alone never heard the chain);
- at the interval's end I doubles, up to i_max, and a new interval starts; while someone
  still needs the value it stays i_min (a node that lost the flood is repeated to as often
  as the fixed gossip did, not once per i_max);
- an inconsistency (here: an older Commit heard, a neighbour newly heard, a node that joined
  liveliness) sets I = i_min and starts a new interval, unless I is i_min already and its
  point has yet to come (RFC 6206 waits for the next interval's point, up to 2 i_min: a
  neighbour that came into range just after the point heard the chain only then, after
  the 0.95 s a geometry test allows; here it hears it within i_min).
Deterministic: the points come from a generator seeded with the node's name, and `now` is
passed in, so two runs fed the same events decide the same (lockstep == sim).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

TOL = 1e-9  # [s] a timer is due at its time less this, as the core's other timers


@dataclass(slots=True)
class Trickle:
    i_min: float  # [s] the shortest interval
    i_max: float  # [s] the longest
    k: int  # [1] redundancy constant: this many consistent repeats heard suppress ours
    rng: random.Random = field(repr=False)
    interval: float = math.inf  # [s] the current I; inf: stopped (nothing to repeat)
    point: float = math.inf  # [s] the current t (inf once it has fired)
    end: float = math.inf  # [s] the current interval's end
    heard: int = 0  # [1] c

    def __post_init__(self) -> None:
        if not 0.0 < self.i_min <= self.i_max or not math.isfinite(self.i_max):
            raise ValueError(f"trickle: need 0 < i_min <= i_max < inf, got {self.i_min} and "
                             f"{self.i_max}")
        if self.k < 1:
            raise ValueError(f"trickle: the redundancy constant k must be >= 1, got {self.k}")

    @classmethod
    def for_node(cls, name: str, i_min: float, doublings: int, k: int) -> Trickle:
        if doublings < 0:
            raise ValueError(f"trickle: doublings must be >= 0, got {doublings}")
        return cls(i_min, i_min * 2 ** doublings, k, random.Random(f"trickle:{name}"))

    @property
    def running(self) -> bool:
        return math.isfinite(self.interval)

    def start(self, now: float) -> None:
        """A new value to repeat (a chain adopted): begin again at i_min."""
        self._begin(now, self.i_min)

    def stop(self) -> None:
        self.interval = self.point = self.end = math.inf
        self.heard = 0

    def inconsistent(self, now: float) -> None:
        """A neighbour lags or is new: a repeat within i_min (a fresh interval of i_min,
        unless the current one is that and its point is still to come)."""
        if self.running and (self.interval > self.i_min or math.isinf(self.point)):
            self._begin(now, self.i_min)

    def consistent(self) -> None:
        """A neighbour repeated what this node follows."""
        self.heard += 1

    def due(self) -> float:
        """The next time `tick` has something to do [s] (inf when stopped)."""
        return min(self.point, self.end)

    def tick(self, now: float, needed: bool = False) -> bool:
        """Advance to `now`; True iff this node should transmit now.  `needed`: a
        neighbour has not shown that it has the value, so heard repeats do not suppress."""
        send = False
        if now + TOL >= self.point:
            self.point = math.inf
            send = needed or self.heard < self.k
        if now + TOL >= self.end:
            self._begin(now, self.i_min if needed else min(2.0 * self.interval, self.i_max))
        return send

    def _begin(self, now: float, length: float) -> None:
        self.interval, self.heard = length, 0
        self.point = now + length * (0.5 + 0.5 * self.rng.random())
        self.end = now + length
