"""Versioned msgpack envelope: the one codec shared by the node transport and the run logger.

Every node is a separate OS process, so everything a node learns about its peers arrives as
bytes it did not produce.  This module turns those bytes into typed, validated messages and
back, and nothing else: no zenoh, no clocks, no I/O, so it is trivially testable and the
logger can store exactly what travelled.

Wire format (one msgpack map per message; WIRE_VERSION = 1)::

    {"v": 1, "type": "pose" | "chain" | "bye", "src": <node name>, "seq": <int>,
     "t_send": <float, sim time [s]>, "p": {<payload, keys fixed per type>}}

    pose  p = {"step", "pos": [x, y], "vel": [vx, vy], "held", "done_at", "incarnation"}
    chain p = {"applies_step", "epoch", "order": [names...], "agent_link"}
    bye   p = {"reason"}

Invariants
- `decode` never raises on remote input: any buffer (random, truncated, oversized, spoofed,
  hostile) yields either a fully validated message or a `Reject` whose reason names the
  message type and the field.  Local bugs (a non-bytes argument, a negative max_nodes) raise.
- `encode` runs the same validator as `decode`, so a bad local message (NaN, negative seq,
  bool where an int belongs, an out-of-range position, ...) raises ValueError at the sender
  instead of being dropped silently by every receiver; a buffer from `encode` always decodes
  back to an equal message when its names are known and max_nodes covers its chain.
- Decoded messages hold plain Python values only (float, int, bool, str, None, tuples), all
  numbers finite and inside the physical bounds below; they are frozen.
- Per sender, seq increases strictly across all message types; `SeqFilter` enforces this on
  receipt and restarts the count when a Pose announces a new incarnation.
- `to_log_record` is the envelope itself as a JSON-friendly dict, so a log holds the wire
  content and `from_log_record` parses it with the same validator.
- Node names are 1..64-char strings; incarnation ids too; Bye.reason at most 256 chars.

Speed: well-formed traffic goes through inlined fast-path predicates (about half of decode
is msgpack itself); anything they do not accept falls back to the reference validator
`_parse`, which is also what explains a rejection.  Tests check the two agree.

Modules: `messages` (the dataclasses and bounds), `validate` (the reference validator),
`fastpath` (what runs for well-formed traffic), `codec` (encode, decode, log records),
`seqfilter` (per-sender ordering).
"""

from manet_mesh.wire.codec import decode, encode, from_log_record, to_log_record
from manet_mesh.wire.messages import (
    EPOCH_LIMIT,
    MAX_MESSAGE_BYTES,
    MAX_NAME_CHARS,
    MAX_POS,
    MAX_REASON_CHARS,
    MAX_T,
    MAX_VEL,
    MESSAGE_TYPES,
    SEQ_LIMIT,
    WIRE_VERSION,
    Bye,
    ChainMsg,
    Message,
    Pose,
    Reject,
)
from manet_mesh.wire.seqfilter import SeqFilter

__all__ = [
    "EPOCH_LIMIT", "MAX_MESSAGE_BYTES", "MAX_NAME_CHARS", "MAX_POS", "MAX_REASON_CHARS",
    "MAX_T", "MAX_VEL",
    "MESSAGE_TYPES", "SEQ_LIMIT", "WIRE_VERSION", "Bye", "ChainMsg", "Message", "Pose",
    "Reject", "SeqFilter", "decode", "encode", "from_log_record", "to_log_record",
]
