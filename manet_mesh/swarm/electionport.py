"""The election side of one node process: the sans-IO protocol wired to the radio and the log.

`manet_mesh.election` decides; this module carries its decisions out (docs/election.md,
"Integrating"): it persists the base's epoch with fsync before anything of that epoch leaves
(in blocks: one write reserves EPOCH_BLOCK epochs, see `_persist`),
sends election messages through the node's outbox (one sequence with its poses) on
`manet/<run>/elect/<name>`, judges received ones by the same link model as poses, hands them
to the protocol when the link delivers them, and tells the node which chain to follow.
It owns no state of the node process: positions, neighbour tables and the liveliness set are
passed in, and a commit is handed back through the `follow` callback.

Timing differs by clock:
- realtime: a message is handed over at t_send + delay, between control steps too (a round
  is 3n + 1 hops; one hop per control step would take seconds), and a commit is followed at
  once;
- virtual: as real time, but at exact event keys (release_key, next_key; docs/virtual-time.md);
- lockstep: messages of step k wait until this node has ticked step k and are judged by the
  link model on the positions of step k, so the outcome does not depend on which process ran
  first; the base keeps its decision (`elected`) for the step marker of the next step.
"""

from __future__ import annotations

import heapq
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Literal

from manet_mesh.control.policy import Heard
from manet_mesh.election.codec import Elect, decode_election, peek_head
from manet_mesh.election.messages import Committed, ElectionParams, Output
from manet_mesh.election.messages import Heard as ElectionHeard
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.network.link import LinkModel
from manet_mesh.node import ChainView
from manet_mesh.runlog.nodelog import NodeLogWriter
from manet_mesh.scenario import Scenario
from manet_mesh.swarm.options import RunOptions
from manet_mesh.swarm.outbox import Outbox
from manet_mesh.wire import EPOCH_LIMIT, Reject, SeqFilter

Vec = tuple[float, float]
# Real time: what a node's loop may add to a hop before it hands a delivered message over
# (it wakes for each inbound item and at the election's next delivery or timer; this is the
# allowance for being scheduled), so a hop's round trip is two link delays plus twice this.
PUMP_WAIT = 0.01  # [wall s]
# Real time: the wall time a loaded host may add to a pose's delivery (scheduling, the
# middleware), beyond the link delay; measured p99 120 ms of middleware delay beside a
# CPU hog, pauses of 225 ms and more [wall s].
HOST_ALLOWANCE = 0.25
# The base makes an epoch durable by writing a ceiling EPOCH_BLOCK above it: the epochs up to
# the ceiling need no write of their own, and a restarted base starts above the ceiling, so
# no epoch is used twice (I2).  A round starts every step in lockstep and an fsync costs
# 8-12 ms on this machine kind, which was most of a 10-antenna step's wait before its walk.
# A restart skips at most this many epochs, far inside core.EPOCH_JUMP (2**20).
EPOCH_BLOCK = 1024  # [1]


def walk_margin(sc: Scenario, lockstep: bool, hop: float) -> float:
    """How far inside r_max a walk picks a new link [m] (ElectionParams.margin).

    The drift the two ends can make before the new chain is in force: a step in lockstep
    (the supervisor's margin, so that both decide alike), a step and a round, (3n + 1) hops
    of `hop` [s], on the other clocks.  Capped at the comfort band r_max - d_max: a walk
    must be able to pick a link as long as the ones the controller keeps (d_max), or a
    stretched chain could never be walked again, not even along its own links, and the
    robot stalls with a partial chain (at T_c = 0.25 s the uncapped bound, 17.4 m on
    two-walls, left a reach of 6.6 m).  Above the cap the margin no longer covers the
    worst-case drift; a link that drifted out of range is reported broken by its member and
    starts an urgent round (docs/election.md, "Transition").
    """
    v_max = max(nd.v_max for nd in sc.nodes)  # [m/s]
    drift = 2.0 * v_max * (sc.T if lockstep else sc.T + (3 * sc.n_antennas + 1) * hop)  # [m]
    band = min((nd.r_max - nd.d_max for nd in sc.nodes if nd.kind == "antenna"),
               default=0.0)  # [m]
    return min(drift, max(0.0, band))


def fresh_window(sc: Scenario, options: RunOptions, hop: float, pump: float) -> float:
    """How old a neighbour's pose may be and still count as in range [sim s]
    (ElectionParams.fresh): three control periods, plus, off lockstep, the link delay every
    pose arrives with (at T_c = 0.8 s every pose was older than 3T on arrival) and, in real
    time, the two ends' pump waits and HOST_ALLOWANCE of wall time for the host (under a
    CPU hog a node's poses paused for more than 3T = 0.9 s of sim time, 225 ms of wall time
    at 4x: the base judged its first link broken, walked alone, and committed an empty
    chain; the chain kept after it left the robot 47 m short)."""
    base = 3.0 * sc.T  # [sim s]
    if options.clock == "lockstep":  # a pose is heard at the step it was sent in
        return base
    if options.clock == "virtual":
        return base + hop
    return base + hop + pump + HOST_ALLOWANCE * options.speed


def election_params(names: Sequence[str], scenario: Scenario, options: RunOptions
                    ) -> ElectionParams:
    """The protocol's timing and margins for this run (both clocks)."""
    sc, lk = scenario, options.link()
    lockstep = options.clock == "lockstep"
    # virtual time has no pump: a node handles a delivery at its exact sim time
    pump = 0.0 if options.clock == "virtual" else 2.0 * PUMP_WAIT * options.speed  # [sim s]
    hop = lk.tc + lk.jitter  # [s]
    n = sc.n_antennas
    return ElectionParams(
        base="base", antennas=tuple(names[1:-1]), agent="agent",
        r_max={nd.name: nd.r_max for nd in sc.nodes},
        margin=walk_margin(sc, lockstep, hop),
        fresh=fresh_window(sc, options, hop, pump),
        # real time: the nodes start within a few ms of an agreed instant and their first
        # poses take a link delay and the middleware's; in lockstep and virtual time every
        # pose of an instant is handed over at the same key, so there is no race
        settle=(3.0 * sc.T + 2.0 * hop + pump) if options.clock == "realtime" else 0.0,
        # lockstep: a round at every step, like the supervisor's decision per step
        period=sc.T if lockstep else 1.0,
        min_gap=0.0 if lockstep else sc.T,
        # lockstep hands messages over once per step; in real time a hop's round trip is two
        # link delays and the two ends' pump waits (the floor spares a loaded CPU needless
        # resends)
        resend=(max(sc.T, 2.5 * hop) if lockstep
                else max(0.1, 2.5 * hop + pump)),
        # a round is 3n + 1 hops; each costs its link delay and, off lockstep, at least the
        # two ends' pump allowance (98 antennas in real time took > 2 s with T_c = 0)
        round_timeout=max(2.0, 3.0 * (3 * n + 1) * hop
                          + (0.0 if lockstep else (3 * n + 1) * pump)),
        gossip_period=1.0,
        # only real time has delays the link model does not know (the host's)
        measured_timers=options.clock == "realtime",
        walls=tuple(sc.obstacles) if lk.los else (),
        los_factor=lk.los_factor if lk.los else 1.0)


class ElectionPort:
    def __init__(self, *, name: str, kind: Literal["base", "antenna", "agent"],
                 names: Sequence[str], scenario: Scenario,
                 options: RunOptions, epoch_file: Path, link: LinkModel, outbox: Outbox,
                 log: NodeLogWriter, reject: Callable[[str, str | None], None],
                 order: Callable[[], int],
                 follow: Callable[[ChainView, str], None],
                 plausible: Callable[[str, int, float], bool] | None = None) -> None:
        self.name, self.names = name, list(names)
        self.roster = frozenset(names)
        self.lockstep = options.clock == "lockstep"
        self.virtual = options.clock == "virtual"  # deliveries by exact key (release_key)
        self.epoch_file = epoch_file
        self.link, self.outbox, self.log = link, outbox, log
        self.reject, self.order, self.follow = reject, order, follow
        self.plausible = plausible  # (src, seq, t_send): False drops it (logged by the caller)
        self.is_base = kind == "base"
        self.filters: dict[str, SeqFilter] = {}  # by subscription path (Keys.path_of)
        # (release time [s], micro step (virtual time, else 0), order, message)
        self.pending: list[tuple[float, int, int, Elect]] = []
        self.elected: Committed | None = None  # lockstep base: the decision of this step
        self.ticked_t = -math.inf  # sim time of the last tick [s]
        self.tick_pos: Vec = (math.nan, math.nan)  # own position then [m]
        self.tick_alive: frozenset[str] = frozenset()  # the liveliness set then
        self.tick_poses: dict[str, Vec] = {}  # everyone's, lockstep [m]
        persisted = 0
        if self.is_base and epoch_file.exists():
            persisted = int(epoch_file.read_text().strip() or 0)
        self.persisted_epoch = persisted  # [1] a restarted base's memory of its epochs
        self.reserved = persisted  # [1] the durable ceiling: epochs up to it may be used
        self.epoch_writes = 0  # [1] fsynced writes of the epoch file
        self.node = ElectionNode(name, kind, params=election_params(names, scenario, options),
                                 persisted_epoch=persisted)

    def _persist(self, epoch: int) -> None:
        """Make `epoch` durable: a no-op while it is within the reserved block, else write
        and fsync a new ceiling `epoch + EPOCH_BLOCK - 1` (the hi/lo scheme of sequence
        allocators).  The file always holds a bound on every epoch used, which is all a
        restarted base needs (it starts above it)."""
        if epoch <= self.reserved:
            return
        ceiling = max(epoch, min(epoch + EPOCH_BLOCK - 1, EPOCH_LIMIT - 1))  # encodable
        tmp = self.epoch_file.with_suffix(".tmp")
        with tmp.open("w") as fh:
            fh.write(str(ceiling))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.epoch_file)
        self.reserved = ceiling
        self.epoch_writes += 1

    def carry_out(self, out: Output, now: float) -> None:
        """Carry out an Output in order: effects, messages, decision, events."""
        for eff in out.effects:  # persist before anything of that epoch leaves this node
            self._persist(eff.epoch)
            self.carry_out(self.node.persisted(eff.epoch, now), now)
        for msg in out.messages:
            self.outbox.send_election(msg, now)
        if out.decision is not None:
            if not self.lockstep:
                self.follow(self.view_of(out.decision), self.how(out.decision))
            elif self.is_base:  # lockstep: it applies at the next step, via the step marker
                self.elected = out.decision
        for note in out.events:
            self.log.event(now, self.name, note.kind, note.detail, **note.fields())

    def view_of(self, d: Committed) -> ChainView:
        names = self.names
        return ChainView(d.epoch, tuple(names.index(a) for a in d.order),
                         None if d.agent_link is None else names.index(d.agent_link))

    @staticmethod
    def how(d: Committed) -> str:
        return ("complete" if d.complete else "partial") + (", kept" if d.kept else "")

    def at_step(self, positions: Mapping[str, Vec]) -> None:
        """Lockstep: everyone's position at the step being run, by which this step's
        election messages are judged [m]."""
        self.tick_poses = dict(positions)

    def release(self, now: float) -> None:
        """Hand the protocol every election message the link model has delivered by now."""
        while self.pending and self.pending[0][0] <= now + 1e-9:
            _, _, _, e = heapq.heappop(self.pending)
            if self.lockstep:
                sender = self.tick_poses.get(e.src)
                if sender is None or self.link.deliver(
                        e.src, self.name, e.seq, sender, self.tick_pos,
                        t_send=e.t_send) is None:
                    continue
            self.carry_out(self.node.on_message(e.msg, now), now)

    def release_key(self, key: tuple[float, int]) -> None:
        """Virtual time: hand over every message due at or before event key (t [s], micro),
        in key order, at the key's time (late ones, after a pause, at that time too)."""
        while self.pending and self.pending[0][:2] <= key:
            _, _, _, e = heapq.heappop(self.pending)
            self.carry_out(self.node.on_message(e.msg, key[0]), key[0])

    def next_key(self) -> tuple[float, int]:
        """Virtual time: the key of the next delivery, (inf, 0) when none is queued."""
        return self.pending[0][:2] if self.pending else (math.inf, 0)

    def between(self, now: float, pos: Vec, known: Mapping[int, Heard],
                alive: frozenset[str]) -> None:
        """Real time, between control steps: hand over what the link delivered, and tick
        again at once when a timer is due or liveliness changed, so that a lost hop costs
        `resend` and a lost member is acted on within the pump's wait, not at the next step.
        The neighbour table stays that of the last step."""
        if self.ticked_t == -math.inf:
            return  # before the first control step: nothing to time yet
        now = max(now, self.ticked_t)  # the protocol's clock never goes back
        self.release(now)
        if now + 1e-9 >= self.node.next_due() or alive != self.tick_alive:
            self.tick(now, pos, known, alive)

    def peer_restarted(self, name: str, now: float) -> None:
        """A new incarnation of `name` joined: it follows no chain until told."""
        self.node.on_peer_restart(name, max(now, self.ticked_t))

    def next_wake(self) -> float:
        """Real time: when `between` next has work, a delivery or a timer [sim s]."""
        if self.ticked_t == -math.inf:
            return math.inf
        return min(self.pending[0][0] if self.pending else math.inf, self.node.next_due())

    def tick(self, now: float, pos: Vec, known: Mapping[int, Heard],
             alive: frozenset[str]) -> None:
        """One protocol tick with this node's position, neighbour table and liveliness set."""
        if not self.lockstep:
            now = max(now, self.ticked_t)
            if not self.virtual:  # virtual: the agenda released everything due by this key
                self.release(now)
        neighbours = {self.names[j]: ElectionHeard(h.pos, h.t) for j, h in known.items()}
        self.ticked_t, self.tick_pos, self.tick_alive = now, pos, alive
        self.carry_out(self.node.on_tick(now, pos, neighbours, alive), now)
        if self.lockstep:  # messages of this step that came early
            self.release(now)

    def on_inbound(self, payload: bytes, key_src: str | None, sender_pos: Vec | None,
                   own_pos: Vec, sent_key: tuple[float, int] | None = None,
                   path: str = "elect") -> None:
        """An election message from the transport: validate, then queue it on the link.
        `sender_pos` is the sender's latest pose (real time judges the link on it).
        `path`: the subscription it came on (Keys.path_of), whose sequence filter judges it.
        `sent_key` (virtual time): the event key of the window it was sent in; it is due at
        t_send + delay, and after that key even when the delay is zero.
        Real and virtual time ask the link model first: what the radio did not carry was
        never heard, so it is not decoded (most of a chain is out of any one node's range)."""
        delay: float | None = None
        if not self.lockstep:
            head = peek_head(payload)
            if head is not None and head[0] == key_src and head[0] in self.roster \
                    and head[0] != self.name:
                if sender_pos is None:  # no pose yet: the sender cannot be placed
                    return
                delay = self.link.deliver(head[0], self.name, head[1], sender_pos, own_pos,
                                          t_send=head[2])
                if delay is None:
                    return
        e = decode_election(payload, self.roster)
        if isinstance(e, Reject):
            self.reject(e.reason, e.src or key_src)
            return
        if e.src != key_src:
            self.reject(f"election src {e.src!r} on the key of {key_src!r}", key_src)
            return
        if e.src == self.name:
            return
        if self.plausible is not None and not self.plausible(e.src, e.seq, e.t_send):
            return
        filt = self.filters.get(path)
        if filt is None:
            filt = self.filters[path] = SeqFilter()
        stale = filt.accept(e)  # type: ignore[arg-type]
        if stale is not None:
            self.reject(stale.reason, e.src)
            return
        # --duplicate: the copy meets the filter right behind the original (not in lockstep,
        # where when a message is taken from the transport is not deterministic)
        if not self.lockstep and self.link.duplicated(e.src, self.name, e.seq):
            copy = filt.accept(e)  # type: ignore[arg-type]
            if copy is not None:
                self.reject(copy.reason, e.src)
        if self.lockstep:
            heapq.heappush(self.pending, (e.t_send, 0, self.order(), e))
            if e.t_send <= self.ticked_t + 1e-9:  # this node has ticked that step
                self.release(self.ticked_t)
            return
        if sender_pos is None:  # no pose yet: we cannot place the sender, the radio drops it
            return
        if delay is None:
            delay = self.link.deliver(e.src, self.name, e.seq, sender_pos, own_pos,
                                      t_send=e.t_send)
        if delay is None:
            return
        due = (e.t_send + delay, 0)
        if sent_key is not None:
            due = max(due, (sent_key[0], sent_key[1] + 1))
        heapq.heappush(self.pending, (due[0], due[1], self.order(), e))

    def decide_for_next_step(self, k: int, t: float, pos: Vec, known: Mapping[int, Heard],
                             alive: Callable[[], frozenset[str]],
                             pump: Callable[[Callable[[], bool]], None]) -> Committed:
        """Lockstep base: run this step's round to its end (pumping the transport while it
        runs); a member lost meanwhile restarts the round without it (I6).  The decision."""
        election = self.node
        self.tick(t, pos, known, alive())

        def lost_member() -> bool:  # a member of the round in progress left the mesh
            return election.round is not None and any(
                m not in alive() for m in election.round.members)

        for _ in range(len(self.names)):  # each retry drops a lost member: bounded
            pump(lambda: election.round is None or lost_member())
            if election.round is None or not lost_member():
                break
            self.tick(t, pos, known, alive())  # abandon, and start one without it
        if election.round is not None:
            raise TimeoutError(f"base: election round of step {k} did not end")
        if self.elected is None:
            raise TimeoutError(f"base: no chain elected at step {k}")
        return self.elected
