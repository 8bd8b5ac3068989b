"""The one place a node numbers and sends its messages, on both channels.

Receivers' sequence filters require one strictly increasing `seq` per sender across every
message type and channel (wire invariants), so exactly one object may hand out numbers: this
one.  It stamps the number, encodes, publishes on the right key and logs the send.

A restarted node (`--restart`, a new process) must not reuse its predecessor's numbers, or
every receiver's filter would drop its messages as stale until it caught up: its k-th start
numbers from k << START_SEQ_BITS (2**48 messages per start, 2**15 starts below the wire's
2**63), a range no earlier start can have reached.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Protocol

from manet_mesh.election.codec import encode_election
from manet_mesh.election.messages import Message as ElectionMsg
from manet_mesh.swarm.bus import NodeTransport
from manet_mesh.wire import Bye, ChainMsg, Pose, encode


class TxLog(Protocol):
    def tx(self, t: float, msg_type: str, seq: int, nbytes: int,
           wall: float | None = None) -> None: ...


START_SEQ_BITS = 48


def first_seq(start_number: int) -> int:
    """The first seq of a node's `start_number`-th start (0: its first process)."""
    if not 0 <= start_number < 2 ** (63 - START_SEQ_BITS):
        raise ValueError(f"start number {start_number} out of range")
    return start_number << START_SEQ_BITS


class Outbox:
    def __init__(self, transport: NodeTransport, log: TxLog, *, start_number: int = 0) -> None:
        self.tr, self.log = transport, log
        self.seq = first_seq(start_number)  # the number the next message gets [1]
        self._end = self.seq + (1 << START_SEQ_BITS)  # the next start's first number [1]
        self.election_sent = 0  # of them on the election channel [1]

    def _check(self) -> None:
        if self.seq >= self._end:  # 2**48 messages: never, but never silently either
            raise RuntimeError(f"outbox: {self.seq} would enter the next start's numbers")

    def send(self, msg: Pose | ChainMsg | Bye) -> Pose | ChainMsg | Bye:
        """Number `msg` (its own seq is ignored), publish it; returns what was sent."""
        self._check()
        msg = replace(msg, seq=self.seq)
        data = encode(msg)
        self.seq += 1
        # logged first, so that nothing runs between the put and the node's next wait
        self.log.tx(msg.t_send, type(msg).__name__.lower(), msg.seq, len(data), time.time())
        if isinstance(msg, Pose):
            # A pose with the agent's done_at sets the run's end for every node (sim.stop_now),
            # so it goes to all; before that the agent's poses go only where they can be heard.
            self.tr.publish_pose(data, everyone=msg.done_at is not None)
        else:
            self.tr.publish(data)
        return msg

    def send_election(self, msg: ElectionMsg, now: float) -> None:
        self._check()
        data = encode_election(msg, self.seq, now)
        self.log.tx(now, "elect-" + type(msg).__name__.lower(), self.seq, len(data),
                    time.time())
        self.seq += 1
        self.election_sent += 1
        self.tr.publish_election(data, msg.to)
