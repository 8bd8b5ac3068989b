"""The election side of one node process: the sans-IO protocol wired to the radio and the log.

`manet_mesh.election` decides; this module carries its decisions out (docs/election.md,
"Integrating"): it persists the base's epoch with fsync before anything of that epoch leaves,
sends election messages on `manet/<run>/elect/<name>` through the same link model as poses,
hands received ones to the protocol when the link delivers them, and makes the node follow
the committed chain.

Timing differs by clock:
- realtime: a message is handed over at t_send + delay, between control steps too (a round
  is 3n + 1 hops; one hop per control step would take seconds), and a commit is followed at
  once;
- lockstep: messages of step k wait until this node has ticked step k and are judged by the
  link model on the positions of step k, so the outcome does not depend on which process ran
  first; the base keeps its decision (`elected`) for the step marker of the next step.
"""

from __future__ import annotations

import heapq
import math
import os
from typing import TYPE_CHECKING

from manet_mesh.election import Committed, ElectionNode, ElectionParams, Output
from manet_mesh.election import Heard as ElectionHeard
from manet_mesh.election.codec import Elect, decode_election, encode_election
from manet_mesh.node import ChainView
from manet_mesh.swarm.transport import Inbound
from manet_mesh.wire import Reject, SeqFilter

if TYPE_CHECKING:
    from manet_mesh.swarm.process import NodeProcess

# In real time the node waits at most this long for inbound traffic before it looks at the
# election's timers again, so a hop's round trip is two link delays plus twice this [wall s].
PUMP_WAIT = 0.01


class ElectionPort:
    def __init__(self, proc: NodeProcess) -> None:
        self.proc = proc
        cfg = proc.cfg
        self.lockstep = cfg.clock == "lockstep"
        self.epoch_file = cfg.run_dir / "nodes" / "base.epoch"
        self.filter = SeqFilter()
        self.pending: list[tuple[float, int, Elect]] = []  # (release time, order, message)
        self.elected: Committed | None = None  # lockstep base: the decision of this step
        self.ticked_t = -math.inf  # sim time of the last tick [s]
        self.tick_pos = proc.node.pos  # own position then [m]
        self.tick_alive: frozenset[str] = frozenset()  # the liveliness set then
        self.tick_poses: dict[str, tuple[float, float]] = {}  # everyone's, lockstep [m]
        self.node = self._new_node()

    def _new_node(self) -> ElectionNode:
        proc = self.proc
        sc, lk = proc.cfg.scenario, proc.cfg.link
        v_max = max(n.v_max for n in sc.nodes)  # [m/s]
        hop = lk.tc + lk.jitter  # [s]
        n = sc.n_antennas
        params = ElectionParams(
            base="base", antennas=tuple(proc.names[1:-1]), agent="agent",
            r_max={nd.name: nd.r_max for nd in sc.nodes},
            # a new chain's links stay clear of r_max by what the two ends can drift before
            # it is in force: a step in lockstep (the supervisor's margin, so that both
            # decide alike), a step and a round in real time; the run's first chain is
            # walked at r_max, as the supervisor's (ElectionParams.margin)
            margin=2.0 * v_max * (sc.T if self.lockstep else sc.T + (3 * n + 1) * hop),
            fresh=3.0 * sc.T,
            # lockstep: a round at every step, like the supervisor's decision per step
            period=sc.T if self.lockstep else 1.0,
            min_gap=0.0 if self.lockstep else sc.T,
            # lockstep hands messages over once per step; in real time a hop's round trip
            # is two link delays and the two ends' pump waits (the floor spares a loaded CPU
            # needless resends)
            resend=(max(sc.T, 2.5 * hop) if self.lockstep
                    else max(0.1, 2.5 * hop + 2.0 * PUMP_WAIT * proc.cfg.speed)),
            round_timeout=max(2.0, 3.0 * (3 * n + 1) * hop),
            gossip_period=1.0)
        persisted = 0
        if proc.node.kind == "base" and self.epoch_file.exists():
            persisted = int(self.epoch_file.read_text().strip() or 0)
        return ElectionNode(proc.cfg.name, proc.node.kind, params=params,
                            persisted_epoch=persisted)

    def _persist(self, epoch: int) -> None:
        tmp = self.epoch_file.with_suffix(".tmp")
        with tmp.open("w") as fh:
            fh.write(str(epoch))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.epoch_file)

    def carry_out(self, out: Output, now: float) -> None:
        """Carry out an Output in order: effects, messages, decision, events."""
        proc = self.proc
        for eff in out.effects:  # persist before anything of that epoch leaves this node
            self._persist(eff.epoch)
            self.carry_out(self.node.persisted(eff.epoch, now), now)
        for msg in out.messages:
            data = encode_election(msg, proc.seq, now)
            proc.tr.publish_election(data)
            proc.log.tx(now, "elect-" + type(msg).__name__.lower(), proc.seq, len(data))
            proc.seq += 1
        if out.decision is not None:
            if not self.lockstep:
                self.follow(out.decision)
            elif proc.is_base:  # lockstep: it applies at the next step, via the step marker
                self.elected = out.decision
        for kind, detail in out.events:
            proc.log.event(now, proc.cfg.name, kind, detail)

    def view_of(self, d: Committed) -> ChainView:
        names = self.proc.names
        return ChainView(d.epoch, tuple(names.index(a) for a in d.order),
                         None if d.agent_link is None else names.index(d.agent_link))

    @staticmethod
    def how(d: Committed) -> str:
        return ("complete" if d.complete else "partial") + (", kept" if d.kept else "")

    def follow(self, d: Committed) -> None:
        """Real time: a committed chain is followed from the moment it arrives."""
        proc = self.proc
        view = self.view_of(d)
        if proc.view is None or view != proc.view:
            proc.log.chain(proc.node_t(), d.epoch, list(d.order), d.agent_link)
            if proc.is_base:
                proc.log.event(proc.node_t(), "base", "chain_changed",
                               f"epoch {d.epoch}: elected ({self.how(d)})")
        proc.view = view

    def release(self, now: float) -> None:
        """Hand the protocol every election message the link model has delivered by now."""
        proc = self.proc
        while self.pending and self.pending[0][0] <= now + 1e-9:
            _, _, e = heapq.heappop(self.pending)
            if self.lockstep:
                sender = self.tick_poses.get(e.src)
                if sender is None or proc.link.deliver(
                        e.src, proc.cfg.name, e.seq, sender, self.tick_pos) is None:
                    continue
            self.carry_out(self.node.on_message(e.msg, now), now)

    def _alive(self) -> frozenset[str]:
        proc = self.proc
        return frozenset(n for n in proc.live if n in proc.roster) | {proc.cfg.name}

    def between(self, now: float) -> None:
        """Real time, between control steps: hand over what the link delivered, and tick
        again at once when a timer is due or liveliness changed, so that a lost hop costs
        `resend` and a lost member is acted on within the pump's wait, not at the next step.
        The neighbour table stays that of the last step."""
        if self.ticked_t == -math.inf:
            return  # before the first control step: nothing to time yet
        now = max(now, self.ticked_t)  # the protocol's clock never goes back
        self.release(now)
        if now + 1e-9 >= self.node.next_due() or self._alive() != self.tick_alive:
            self.tick(now)

    def next_wake(self) -> float:
        """Real time: when `between` next has work, a delivery or a timer [sim s]."""
        if self.ticked_t == -math.inf:
            return math.inf
        return min(self.pending[0][0] if self.pending else math.inf, self.node.next_due())

    def tick(self, now: float) -> None:
        """One protocol tick with the latest neighbour table and liveliness set."""
        proc = self.proc
        if not self.lockstep:
            now = max(now, self.ticked_t)
            self.release(now)
        neighbours = {proc.names[j]: ElectionHeard(h.pos, h.t)
                      for j, h in proc.node.known.items()}
        self.ticked_t, self.tick_pos = now, proc.node.pos
        alive = self.tick_alive = self._alive()
        self.carry_out(self.node.on_tick(now, proc.node.pos, neighbours, alive), now)
        if self.lockstep:  # messages of this step that came early
            self.release(now)

    def on_inbound(self, item: Inbound) -> None:
        """An election message from the transport: validate, then queue it on the link."""
        proc = self.proc
        key_src = proc.tr.sender_of(item.key)
        e = decode_election(item.payload, proc.roster)
        if isinstance(e, Reject):
            proc.reject(e.reason, e.src or key_src)
            return
        if e.src != key_src:
            proc.reject(f"election src {e.src!r} on the key of {key_src!r}", key_src)
            return
        if e.src == proc.cfg.name:
            return
        stale = self.filter.accept(e)  # type: ignore[arg-type]
        if stale is not None:
            proc.reject(stale.reason, e.src)
            return
        if self.lockstep:
            heapq.heappush(self.pending, (e.t_send, proc.next_order(), e))
            if e.t_send <= self.ticked_t + 1e-9:  # this node has ticked that step
                self.release(self.ticked_t)
            return
        sender = proc.latest.get(e.src)
        if sender is None:  # no pose yet: we cannot place the sender, the radio drops it
            return
        delay = proc.link.deliver(e.src, proc.cfg.name, e.seq, sender.pos, proc.node.pos)
        if delay is None:
            return
        heapq.heappush(self.pending, (e.t_send + delay, proc.next_order(), e))
