"""The wire messages (typed, frozen) and the bounds every field is checked against."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Final, TypeAlias

WIRE_VERSION: Final = 1
MAX_MESSAGE_BYTES: Final = 4096  # [B] larger buffers are rejected before unpacking
MAX_NAME_CHARS: Final = 64  # node names and incarnation ids
MAX_REASON_CHARS: Final = 256  # Bye.reason
MAX_T: Final = 1e9  # [s] bound on sim times (t_send, done_at): ~31 years
MAX_POS: Final = 1e6  # [m] bound on |x|, |y|
MAX_VEL: Final = 1e3  # [m/s] bound on |vx|, |vy|
SEQ_LIMIT: Final = 2**63  # seq in [0, 2**63), fits an int64 on every implementation
# Epochs (and election nonces) in [0, 2**40): far below SEQ_LIMIT, so that the base's next
# epoch after any epoch a peer may send still encodes (a forged 2**63 - 1 once made the
# base's next epoch unencodable and hijacked the chain for the rest of the run).  A round
# per control step at T = 0.01 s would need ~350 years to reach it.
EPOCH_LIMIT: Final = 2**40

# Unpack limits: every container is bounded by the buffer size anyway; these stop a header
# that claims 2**32 entries from allocating before the data is found missing.  Arrays may be
# as long as the buffer so that an over-long chain order is rejected by the validator with a
# reason naming the field, not by msgpack with a generic one.
_MAX_ARRAY: Final = MAX_MESSAGE_BYTES
_MAX_MAP: Final = 32
_MAX_STR: Final = MAX_MESSAGE_BYTES
_MAX_BIN: Final = 0  # no field is binary

_ENVELOPE_KEYS: Final = frozenset({"v", "type", "src", "seq", "t_send", "p"})
_POSE_KEYS: Final = frozenset({"step", "pos", "vel", "held", "done_at", "incarnation"})
_CHAIN_KEYS: Final = frozenset({"applies_step", "epoch", "order", "agent_link"})
_BYE_KEYS: Final = frozenset({"reason"})


@dataclass(frozen=True, slots=True)
class Pose:
    """A node's state at the end of its control step: what its neighbours' tasks read."""

    TYPE: ClassVar[str] = "pose"
    src: str
    seq: int
    t_send: float  # [s] sim time at send
    step: int  # control step index k this pose closes
    pos: tuple[float, float]  # [m]
    vel: tuple[float, float]  # [m/s] commanded velocity (feed-forward for neighbours)
    held: bool  # the node was told to hold still this step
    done_at: float | None  # [s] sim time the agent finished its route, else None
    incarnation: str  # process instance id; a restarted process announces a new one


@dataclass(frozen=True, slots=True)
class ChainMsg:
    """The virtual chain (Section 3.2) the base published, to be used from `applies_step`."""

    TYPE: ClassVar[str] = "chain"
    src: str
    seq: int
    t_send: float  # [s] sim time at send
    applies_step: int  # first control step that uses this chain
    epoch: int  # increases whenever the chain changes
    order: tuple[str, ...]  # antennas from the base outward
    agent_link: str | None  # antenna the agent attaches to, None when out of reach


@dataclass(frozen=True, slots=True)
class Bye:
    """A node leaving cleanly, so peers need not wait for a liveliness timeout."""

    TYPE: ClassVar[str] = "bye"
    src: str
    seq: int
    t_send: float  # [s] sim time at send
    reason: str


Message: TypeAlias = Pose | ChainMsg | Bye
MESSAGE_TYPES: Final[Mapping[str, type[Message]]] = MappingProxyType(
    {"pose": Pose, "chain": ChainMsg, "bye": Bye}
)


@dataclass(frozen=True, slots=True)
class Reject:
    """Why a buffer or message was refused.

    `src` is the sender's name only once it was checked against the known sources (so the
    caller may count garbage per peer without trusting an arbitrary string), else None.
    """

    reason: str
    src: str | None = None


def _slot_setters(cls: type[Any], names: tuple[str, ...]) -> tuple[Callable[[Any, Any], None], ...]:
    """The slot descriptors' setters: a frozen dataclass __init__ costs ~0.25 us a field here
    (object.__setattr__ looked up per field), these ~0.12 us; decode builds one per message."""
    fields = tuple(f.name for f in dataclasses.fields(cls))
    if fields != names:  # a field added to the class must be added to the fast path too
        raise TypeError(f"{cls.__name__} fields {fields} != fast path {names}")
    return tuple(cls.__dict__[n].__set__ for n in names)


_POSE_SET: Final = _slot_setters(
    Pose, ("src", "seq", "t_send", "step", "pos", "vel", "held", "done_at", "incarnation")
)
_CHAIN_SET: Final = _slot_setters(
    ChainMsg, ("src", "seq", "t_send", "applies_step", "epoch", "order", "agent_link")
)


def _new_pose(
    src: str,
    seq: int,
    t_send: float,
    step: int,
    pos: tuple[float, float],
    vel: tuple[float, float],
    held: bool,
    done_at: float | None,
    incarnation: str,
) -> Pose:
    """Pose(...) for already validated values, without the frozen __init__ overhead."""
    o: Pose = object.__new__(Pose)
    s = _POSE_SET
    s[0](o, src)
    s[1](o, seq)
    s[2](o, t_send)
    s[3](o, step)
    s[4](o, pos)
    s[5](o, vel)
    s[6](o, held)
    s[7](o, done_at)
    s[8](o, incarnation)
    return o


def _new_chain(
    src: str,
    seq: int,
    t_send: float,
    applies_step: int,
    epoch: int,
    order: tuple[str, ...],
    agent_link: str | None,
) -> ChainMsg:
    """ChainMsg(...) for already validated values, without the frozen __init__ overhead."""
    o: ChainMsg = object.__new__(ChainMsg)
    s = _CHAIN_SET
    s[0](o, src)
    s[1](o, seq)
    s[2](o, t_send)
    s[3](o, applies_step)
    s[4](o, epoch)
    s[5](o, order)
    s[6](o, agent_link)
    return o
