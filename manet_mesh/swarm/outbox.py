"""The one place a node numbers and sends its messages, on both channels.

Receivers' sequence filters require one strictly increasing `seq` per sender across every
message type and channel (wire invariants), so exactly one object may hand out numbers: this
one.  It stamps the number, encodes, publishes on the right key and logs the send.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

from manet_mesh.election.codec import encode_election
from manet_mesh.election.messages import Message as ElectionMsg
from manet_mesh.swarm.bus import NodeTransport
from manet_mesh.wire import Bye, ChainMsg, Pose, encode


class TxLog(Protocol):
    def tx(self, t: float, msg_type: str, seq: int, nbytes: int) -> None: ...


class Outbox:
    def __init__(self, transport: NodeTransport, log: TxLog) -> None:
        self.tr, self.log = transport, log
        self.seq = 0  # the number the next message gets; also how many were sent [1]
        self.election_sent = 0  # of them on the election channel [1]

    def send(self, msg: Pose | ChainMsg | Bye) -> Pose | ChainMsg | Bye:
        """Number `msg` (its own seq is ignored), publish it; returns what was sent."""
        msg = replace(msg, seq=self.seq)
        data = encode(msg)
        self.tr.publish(data)
        self.log.tx(msg.t_send, type(msg).__name__.lower(), msg.seq, len(data))
        self.seq += 1
        return msg

    def send_election(self, msg: ElectionMsg, now: float) -> None:
        data = encode_election(msg, self.seq, now)
        self.tr.publish_election(data)
        self.log.tx(now, "elect-" + type(msg).__name__.lower(), self.seq, len(data))
        self.seq += 1
        self.election_sent += 1
