"""Per-sender ordering of received messages: newest only, restarts by incarnation."""

from __future__ import annotations

from collections import deque

from manet_mesh.wire.messages import Message, Pose, Reject
from manet_mesh.wire.validate import _show


class SeqFilter:
    """Drops stale and duplicate messages per sender; a new Pose incarnation restarts the count.

    Why: the modelled link adds jitter, so messages from one sender can be delivered out of
    order; the control code only wants each peer's newest state.  A restarted process starts
    again at seq 0 under a new incarnation (announced in its Pose messages).  Incarnations
    seen before and replaced are remembered (the last `retired_memory` per sender) so a late
    message of a dead instance cannot flip the sender back to it.

    ChainMsg, Bye and election messages carry no incarnation (wire v1), so they are judged
    against the sender's latest seq whatever its incarnation: a restarted process therefore
    numbers from a range above every earlier one (swarm/outbox.py first_seq), and its first
    messages are heard at once instead of being dropped as stale.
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
