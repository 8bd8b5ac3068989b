"""Values of the chain election: inputs, messages, effects, decisions, parameters.

Everything here is a small frozen dataclass of plain values (str, int, float, bool, None and
tuples of those), so a wire codec can carry a message field by field and a log can store it.
Every message names its sender `src` and its addressee `to` (None: every radio neighbour).
The radio is a broadcast medium: a unicast message is heard by every node in the sender's
range, and the protocol ignores it at every node but `to`.

Units: positions and distances [m], times [sim s].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

Role = Literal["base", "antenna", "agent"]
Vec = tuple[float, float]  # [m]
# (antenna, its distance to the agent's last heard position [m], heard within `fresh`)
AgentSeen = tuple[str, float, bool]
Stage = Literal["walk", "probe"]


@dataclass(frozen=True, slots=True)
class Heard:
    """The latest position heard from a neighbour and the sim time it was sent at."""

    pos: Vec  # [m]
    t: float  # [s]


# -- messages --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Token:
    """Section 3.2 step 2: the walk's token, handed by the current tail to its choice `to`.

    `chain` already ends with `to`; `links[j]` is the length of hop j (base -> chain[0] for
    j = 0) as judged by the node that chose it; `agent` collects each visited antenna's
    distance to the agent so the base can apply step 4 without anyone seeing everyone.
    """

    src: str
    to: str
    epoch: int
    members: tuple[str, ...]  # antennas the round must chain (alive per the base)
    chain: tuple[str, ...]
    links: tuple[float, ...]  # [m]
    agent: tuple[AgentSeen, ...]
    margin: float = 0.0  # [m] this round's walk margin, set by the base (see ElectionParams)


@dataclass(frozen=True, slots=True)
class Probe:
    """Walks the previous chain (minus lost members) to judge whether it still holds."""

    src: str
    to: str
    epoch: int
    path: tuple[str, ...]  # the previous chain being checked; `to` is on it
    links: tuple[float, ...]  # [m] lengths of the hops checked so far
    agent: tuple[AgentSeen, ...]


@dataclass(frozen=True, slots=True)
class Report:
    """A walk's or probe's result, relayed hop by hop back along `route` to the base."""

    src: str
    to: str
    epoch: int
    stage: Stage
    route: tuple[str, ...]  # antennas walked, base excluded; relayed back in reverse
    links: tuple[float, ...]  # [m]
    agent: tuple[AgentSeen, ...]
    ok: bool  # probe: every hop held; walk: always True


@dataclass(frozen=True, slots=True)
class Ack:
    """Receipt of one hop of a round (Token, Probe or Report); stops the sender's resends."""

    src: str
    to: str
    epoch: int
    key: str  # the acknowledged message's key (see protocol.key_of)


@dataclass(frozen=True, slots=True)
class Commit:
    """The base's decision for `epoch`, flooded by every node that adopts it (idempotent)."""

    src: str
    to: None
    epoch: int
    order: tuple[str, ...]  # antennas from the base outward
    agent_link: str | None
    complete: bool  # the walk chained every member
    kept: bool  # the previous chain was kept (the walk was incomplete, the probe held)
    unchained: tuple[str, ...]  # members left out: they must rejoin
    links: tuple[float, ...]  # [m] judged hop lengths, base -> order[0] first
    margin: float = 0.0  # [m] walked links were judged within r_max - margin


@dataclass(frozen=True, slots=True)
class Stretched:
    """A member's base-side link of the chain in force is near or beyond r_max.

    Sent by `origin` to its predecessor and relayed toward the base along the chain of
    `epoch`; only a trigger for a new round, never a decision.
    """

    src: str
    to: str
    epoch: int  # the committed epoch whose chain holds the link
    origin: str
    pred: str
    distance: float  # [m]; inf when the predecessor is no longer heard
    broken: bool
    nonce: int  # per origin, increasing: relays forward each report once


Message: TypeAlias = Token | Probe | Report | Ack | Commit | Stretched

# -- outputs ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PersistEpoch:
    """Effect: store `epoch` durably, then call `ElectionNode.persisted(epoch, now)`."""

    epoch: int


@dataclass(frozen=True, slots=True)
class Committed:
    """A chain decision as a node adopts it (the content of a Commit)."""

    epoch: int
    order: tuple[str, ...]
    agent_link: str | None
    complete: bool
    kept: bool = False
    unchained: tuple[str, ...] = ()
    links: tuple[float, ...] = ()  # [m]
    margin: float = 0.0  # [m] walked links were judged within r_max - margin

    def to_message(self, src: str) -> Commit:
        return Commit(src, None, self.epoch, self.order, self.agent_link, self.complete,
                      self.kept, self.unchained, self.links, self.margin)

    @staticmethod
    def of(msg: Commit) -> Committed:
        return Committed(msg.epoch, msg.order, msg.agent_link, msg.complete, msg.kept,
                         msg.unchained, msg.links, msg.margin)

    def same_chain(self, other: Committed | None) -> bool:
        """Equal as a chain to follow (the epoch aside)."""
        return other is not None and (self.order, self.agent_link, self.complete,
                                      self.unchained) == (other.order, other.agent_link,
                                                          other.complete, other.unchained)


@dataclass(frozen=True, slots=True)
class Note:
    """Something the protocol did, for the node's log: an event kind of manet_mesh.events
    (round_started, round_aborted, round_unchanged, chain_committed, hop_abandoned) with its
    structured fields, and the human text."""

    kind: str
    epoch: int
    reason: str = ""  # why (rounds and commits)
    hop: str | None = None  # hop_abandoned: the key of the message given up on
    to: str | None = None  # hop_abandoned: the node it was for
    src: str | None = None  # suspicious_message: the sender

    @property
    def detail(self) -> str:
        if self.kind == "hop_abandoned":
            return f"epoch {self.epoch} {self.hop} to {self.to}"
        return f"epoch {self.epoch}: {self.reason}"

    def fields(self) -> dict[str, str | int]:
        out: dict[str, str | int] = {"epoch": self.epoch}
        if self.reason:
            out["reason"] = self.reason
        if self.hop is not None:
            out["hop"] = self.hop
        if self.to is not None:
            out["to"] = self.to
        if self.src is not None:
            out["src"] = self.src
        return out

    def pair(self) -> tuple[str, str]:
        """(kind, detail), as tests and logs of text read it."""
        return self.kind, self.detail


@dataclass(slots=True)
class Output:
    """What one input produced, to be handled by the caller in this order."""

    messages: list[Message] = field(default_factory=list)
    effects: list[PersistEpoch] = field(default_factory=list)
    decision: Committed | None = None  # a newly adopted chain (at most one per input)
    events: list[Note] = field(default_factory=list)  # for the log

    def extend(self, other: Output) -> None:
        self.messages.extend(other.messages)
        self.effects.extend(other.effects)
        self.events.extend(other.events)
        if other.decision is not None:
            self.decision = other.decision


@dataclass(frozen=True)
class ElectionParams:
    """The swarm's roster and the protocol's timing; the same at every node.

    Choose `resend` above a hop's round trip (2 (T_c + jitter)) and `round_timeout` above a
    whole round, about 3 (n + 1) hops; see docs/election.md.
    """

    base: str
    antennas: tuple[str, ...]  # in the paper's index order: ties on distance go to the first
    agent: str | None
    r_max: Mapping[str, float]  # radio range per node [m]
    # Links chosen by a walk must be this much below r_max [m], as the supervisor's changes
    # of chain; the run's first chain (no epoch persisted before, none committed) is walked
    # at r_max, as the supervisor's first one: the start formed it (Section 3.1).
    margin: float = 0.0
    stretch_margin: float = 1.0  # a chain link beyond r_max - this is reported [m]
    fresh: float = 1.0  # a neighbour heard longer ago than this is not in range [s]
    # The base's first round (of the run or of a restarted base) waits this long after its
    # first tick [s], so that the first walk does not miss a neighbour whose first pose is
    # still on its way: an antenna left out of the first chain stays out while the kept
    # chain holds (a partial first chain stalled the robot 8 m short at T_c = 0.25 s).
    settle: float = 0.0
    period: float = 1.0  # the base starts a round at least this often [s]
    min_gap: float = 0.2  # ... and at most this often, whatever triggers it [s]
    round_timeout: float = 2.0  # a round not decided by then is abandoned [s]
    resend: float = 0.1  # an unacknowledged hop is sent again after this [s]
    max_resends: int = 15  # ... at most this many times [1]
    report_period: float = 0.5  # a member reports a stretched link at most this often [s]
    # Every node repeats its latest commit on a Trickle timer (RFC 6206, election/trickle.py):
    # intervals from gossip_period up to gossip_period * 2**gossip_doublings, a repeat left out
    # when gossip_redundancy neighbours made theirs first in the interval.
    gossip_period: float = 1.0  # the shortest interval, Trickle's I_min [s]
    gossip_doublings: int = 2  # the longest is I_min * 2**this [1]
    gossip_redundancy: int = 2  # Trickle's k [1]
    # Lengthen `resend` and `round_timeout` to the hop round trips measured from Acks
    # (election/rtt.py): real time, where the host adds delay the link model does not know.
    measured_timers: bool = False
    # The radio with `--los`: a wall touching the line between two nodes cuts their range to
    # los_factor x r_max; every range judged here (walk, probe, link watch) applies it.
    walls: tuple[tuple[float, float, float, float], ...] = ()  # [m]
    los_factor: float = 1.0

    def rank(self, name: str) -> int:
        return self.antennas.index(name) if name in self.antennas else len(self.antennas)
