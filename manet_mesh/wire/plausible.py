"""Plausibility of a peer's well-formed message against what that peer sent before.

Why: the validator (validate.py) refuses garbage, and the sequence filter keeps each peer's
newest message; but a *well-formed* lie passes both, and one with a raised seq poisons the
filter: tried from an outside client (issue 14), a forged Pose of antenna-3 at (900, 900)
with its seq raised made every real antenna-3 pose "stale" for 1.6 s, the base's bridge
monitor judged the bridge on (900, 900), and the election left antenna-3 out.  Nothing a
receiver holds can tell a forged message from a real one (that is what `--secure` is for:
docs/security.md), but a real sender is bound by physics and by its own rate, so a message
that breaks those bounds is dropped before it can move anything, and logged as suspicious:

- its seq is further into its start's range than any sender could have numbered by its
  t_send (SEQ_SLACK + SEQ_PER_STEP per control period since t = 0), which also bounds the
  first message heard from a sender;
- its seq runs ahead of the last one heard from that sender by more than the sender could
  have sent since (SEQ_SLACK + SEQ_PER_STEP per control period of t_send), unless it is
  one of the first messages of a later start (outbox.first_seq: a restart numbers from
  k << 48) and not a Pose of the incarnation already known (a restart's poses announce a
  new one);
- its t_send is ahead of the receiver's own clock by more than FUTURE_SLACK (the skew the
  protocol tolerates between hosts, docs/multihost.md);
- a Pose whose position is farther from the sender's last one than its speed limit allows
  over the t_send between them (POS_FACTOR, POS_SLACK for rounding and saturation per axis).

Invariants
- Honest traffic is never judged suspicious: the bounds are orders of magnitude above what
  the outbox, the clocks and the integrator produce (tests drive every scenario through it).
- Judging is per sender, over every channel (one outbox numbers them all); only a message
  newer than the sender's newest moves its track, so a late or reordered honest message is
  left to the sequence filter, and a suspicious one moves nothing.
- A new incarnation (a restart, proven by its liveliness token: process.py) starts a fresh
  track.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

START_SEQ_BITS = 48  # outbox.first_seq: the k-th start numbers from k << 48
SEQ_SLACK = 1024  # [1] messages a sender may send beyond its rate bound
SEQ_PER_STEP = 256  # [1 / control period] far above pose + chain + election traffic
FUTURE_SLACK = 10.0  # [s, sim] how far a t_send may be ahead of the receiver's clock
POS_FACTOR = 1.5  # [1] on v_max * dt: per-axis saturation reaches sqrt(2) v_max
POS_SLACK = 1.0  # [m]


@dataclass(slots=True)
class _Track:
    seq: int
    t_send: float  # [s]
    pos: tuple[float, float] | None  # [m] of the newest Pose, None before one
    pos_t: float  # [s] its t_send
    incarnation: str | None


class PlausibilityGuard:
    """One receiver's judge of every peer's messages (sans-IO: `now` is passed in)."""

    def __init__(self, T: float, v_max: Mapping[str, float]) -> None:
        if not T > 0:
            raise ValueError(f"T must be > 0, got {T}")
        self.T = T  # [s] control period
        self.v_max = dict(v_max)  # [m/s] by node name
        self._tracks: dict[str, _Track] = {}
        self.suspicious = 0  # [1] messages judged suspicious

    def judge(self, src: str, seq: int, t_send: float, now: float, *,
              pos: tuple[float, float] | None = None,
              incarnation: str | None = None) -> str | None:
        """None when the message is plausible (and newer ones move the track); else why not."""
        why = self._why(src, seq, t_send, now, pos, incarnation)
        if why is not None:
            self.suspicious += 1
        return why

    def _why(self, src: str, seq: int, t_send: float, now: float,
             pos: tuple[float, float] | None, incarnation: str | None) -> str | None:
        if t_send > now + FUTURE_SLACK:
            return (f"t_send {t_send:.3f} s is {t_send - now:.1f} s ahead of this node's "
                    f"clock (tolerated: {FUTURE_SLACK:g} s)")
        since_start = seq & ((1 << START_SEQ_BITS) - 1)  # [1] messages since its start
        most = SEQ_SLACK + SEQ_PER_STEP * max(0.0, t_send) / self.T
        if since_start > most:
            return (f"seq {seq} is {since_start} messages into a start, more than {src} "
                    f"can have sent by t_send {t_send:.2f} s ({most:.0f})")
        tr = self._tracks.get(src)
        # a track begun by election traffic has no incarnation yet: a Pose of a later start
        # is then the restart's, although no Pose of the earlier one was heard (all lost)
        if tr is None or (incarnation is not None and incarnation != tr.incarnation and (
                tr.incarnation is not None or seq >> START_SEQ_BITS > tr.seq >> START_SEQ_BITS)):
            self._tracks[src] = _Track(seq, t_send, pos, t_send, incarnation)
            return None
        if seq <= tr.seq:
            return None  # stale or duplicate: the sequence filter's to judge
        dt = t_send - tr.t_send  # [s]
        allowed = SEQ_SLACK + SEQ_PER_STEP * max(0.0, dt) / self.T
        # a later start's first messages: a Pose of the same incarnation is never one (a
        # restart announces a new incarnation, and that resets the track above)
        restart = (pos is None and seq >> START_SEQ_BITS > tr.seq >> START_SEQ_BITS
                   and since_start < SEQ_SLACK)
        if seq - tr.seq > allowed and not restart:
            return (f"seq {seq} jumps {seq - tr.seq} past {src}'s last {tr.seq} "
                    f"(at most {allowed:.0f} in {max(0.0, dt):.2f} s)")
        if pos is not None and tr.pos is not None and not restart:
            v = self.v_max.get(src, math.inf)
            dt_pos = abs(t_send - tr.pos_t)  # [s] since its last Pose
            reach = POS_FACTOR * v * dt_pos + POS_SLACK
            d = math.hypot(pos[0] - tr.pos[0], pos[1] - tr.pos[1])
            if d > reach:
                return (f"pose of {src} moved {d:.1f} m in {dt_pos:.2f} s (its v_max "
                        f"{v:g} m/s allows {reach:.1f} m)")
        tr.seq, tr.t_send = seq, max(t_send, tr.t_send)
        if pos is not None:
            tr.pos, tr.pos_t = pos, t_send
        if incarnation is not None:
            tr.incarnation = incarnation
        return None

    def forget(self, src: str) -> None:
        """Drop the track of `src` (it left, and may come back as anything)."""
        self._tracks.pop(src, None)
