"""Distributed chain election: Section 3.2 agreed by the nodes themselves.

Sans-IO: `ElectionNode` turns inputs (messages, the neighbour table, liveliness, `now`) into
outputs (messages, PersistEpoch effects, committed chains); `simnet` is the in-memory network
the tests drive it with.  See protocol.py for the rules and invariants, docs/election.md for
the sequence diagram and the safety arguments.
"""

from manet_mesh.election.messages import (
    Ack,
    Commit,
    Committed,
    ElectionParams,
    Heard,
    Message,
    Output,
    PersistEpoch,
    Probe,
    Report,
    Stretched,
    Token,
)
from manet_mesh.election.protocol import ElectionNode

__all__ = [
    "Ack",
    "Commit",
    "Committed",
    "ElectionNode",
    "ElectionParams",
    "Heard",
    "Message",
    "Output",
    "PersistEpoch",
    "Probe",
    "Report",
    "Stretched",
    "Token",
]
