"""The chain election: Section 3.2 run hop by hop with local knowledge only (sans-IO).

One `ElectionNode` per node.  Inputs: `on_tick(now, own_pos, neighbours, alive)`,
`on_message(msg, now)` and, at the base, `persisted(epoch, now)`.  Each returns an `Output`:
messages to broadcast (each names its `to`, or None), effects (`PersistEpoch`), at most one
newly adopted chain, and log events.  The caller must carry out effects before it hands the
node anything else; nothing inside reads a clock or does I/O.

A round of epoch e (docs/election.md has the sequence diagram):
1. the base picks e = seen + 1, emits PersistEpoch(e) and sends nothing of e before
   `persisted(e)`; the round's members are the antennas alive per liveliness;
2. walk: the current tail (first the base) hands a Token to its closest un-chained member
   inside its own disk, heard fresh (step 2); every antenna adds its distance to the agent;
3. the last tail sends the walk back hop by hop as a Report; the base commits it if it
   chained every member (step 3);
4. else, if a previous chain exists, a Probe walks it (lost members dropped) and each node
   judges its next link; the kept chain is committed if every link holds (the paper keeps
   k(t_k-1)), else the partial walk (the kept chain is broken; un-chained members listed);
   a partial walk that chains more antennas than the kept chain is committed either way
   (the kept chain was partial itself: as the supervisor, network/chain.virtual_chain),
   and so is one that carries the bridge with more antennas (from the base up to the
   agent's antenna, which must hear the agent) than the kept chain
   (network/chain.carries_more);
   a round started by a loss or a broken link sends its Probe beside the walk, so that a
   partial walk costs no second pass (the decision is the same; only its time differs);
5. the agent's link is the chained antenna closest to it (step 4); a decision equal to the
   chain in force is not committed again (the epoch is spent, nothing changes), unless that
   chain was committed by a previous incarnation of the base;
6. a Commit is flooded: every node adopting it broadcasts it at once and again after
   `resend`, then repeats its latest on a Trickle timer (election/trickle.py, RFC 6206):
   intervals from `gossip_period` doubling while its neighbourhood agrees, a repeat left
   out when enough neighbours made theirs, back to `gossip_period` when one lags or is new.
Rounds start every `period`, or sooner (not within `min_gap`) on a membership change, a
stretched or broken link reported along the chain, or an abandoned round; a round not
decided within `round_timeout` is abandoned and retried with a higher epoch.

Invariants (checked after every event by manet_mesh.election.simnet.Checker):
- I1 epochs: `seen` never decreases; round traffic of an epoch below `seen` is rejected.
- I2 durable epochs: the base sends nothing of epoch e before the caller persisted e, and a
  restarted base starts from the persisted epoch, so no epoch is ever used twice.
- I3 one chain per epoch: only the base decides, at most once per epoch it started in this
  incarnation; every other node only adopts what it is told.
- I4 monotone commits: a node adopts a Commit iff its epoch exceeds the one it follows, so
  its committed epoch never decreases and duplicates change nothing (idempotent).
- I5 connected chains: every link of a committed chain was judged by the node at its base
  end from a fresh entry: within r_max - margin for a walked link (margin 0 only for the
  run's first chain, as the supervisor's), within r_max of both ends for a kept one; the
  base rechecks the reported lengths before committing.
- I6 liveliness and timeouts only start rounds; they never decide what is committed (a
  stalled peer that looks dead can only cost a round), with one exception that can only
  take links out: a hop unanswered through every resend counts as a link that does not
  hold (a Probe reports the kept chain broken there, a Token goes to the next closest
  member), so it can cost the kept chain or one walk step, never add a link to a chain.
- I7 timers: after any tick, `next_due()` lies in the future, so a caller that ticks when
  it is due (the real-time port, between control steps) never spins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from manet_mesh.election.core import NodeCore
from manet_mesh.election.knowledge import (
    attenuation,
    choose_agent_link,
    distance_to,
    kept_links_ok,
    walk_links_ok,
)
from manet_mesh.election.messages import (
    AgentSeen,
    Committed,
    ElectionParams,
    Note,
    Output,
    PersistEpoch,
    Probe,
    Report,
    Role,
)
from manet_mesh.wire.messages import EPOCH_LIMIT

Phase = Literal["persist", "walk", "probe"]


@dataclass(slots=True)
class _Round:
    epoch: int
    start: float  # [s]
    members: tuple[str, ...]
    phase: Phase = "persist"
    walk: tuple[tuple[str, ...], tuple[float, ...], tuple[AgentSeen, ...]] | None = None
    path: tuple[str, ...] = ()  # the previous chain being probed
    margin: float = 0.0  # [m] the walk's margin (0 only for the run's first chain)
    urgent: bool = False  # started by a loss or a broken link: probe beside the walk
    probing: bool = False  # a Probe of `path` is out
    probed: Report | None = None  # its report, when it came before the walk's


class ElectionNode(NodeCore):
    """A base, antenna or agent of the election; the base also runs the rounds."""

    def __init__(self, name: str, role: Role, *, params: ElectionParams,
                 persisted_epoch: int = 0) -> None:
        super().__init__(name, role, params=params, persisted_epoch=persisted_epoch)
        if role == "base" and name != params.base:
            raise ValueError(f"the base is {params.base!r}, not {name!r}")
        self.durable = persisted_epoch  # highest epoch the caller confirmed persisted
        self._persisted_at_start = persisted_epoch  # 0: this is the run's first base
        self.round: _Round | None = None
        self._last_start = -math.inf  # [s]
        self._reason: str | None = "first round"  # a pending urgent trigger
        self._soft: str | None = None  # a pending trigger that may wait (a stretched link)
        self._alive_members: frozenset[str] | None = None
        self._first_tick: float | None = None  # [s]

    @property
    def chained(self) -> bool | None:
        """Whether this node is on the chain it follows (None: no chain heard yet)."""
        c = self.committed
        if c is None:
            return None
        return self.role == "base" or self.name in c.order or self.name == self.params.agent

    def status(self, now: float) -> Literal["none", "chained", "unchained", "cut off"]:
        """What the controller should do: follow the chain, or rejoin it.

        "cut off": on the chain, but the base-side neighbour (the agent: its antenna) has not
        been heard within `fresh`; a flood that cannot reach a node cannot tell it it was left
        out, so it rejoins on its own, like an un-chained antenna, until a commit arrives.
        """
        c = self.committed
        if c is None:
            return "none"
        if self.role == "antenna" and self.name not in c.order:
            return "unchained"
        pred = self._chain_pred()
        if pred is not None and distance_to(self.params, self.view, pred, now) is None:
            return "cut off"
        return "chained"

    def persisted(self, epoch: int, now: float) -> Output:
        """Base: the caller stored `epoch` durably; the round of that epoch may start."""
        out = Output()
        self.durable = max(self.durable, epoch)
        r = self.round
        if r is not None and r.epoch == epoch and r.phase == "persist":
            r.phase = "walk"
            if r.urgent:  # the walk may well come back partial: have the probe's answer
                self._start_probe(r, self._probe_path(r), now, out)
            self._walk_step(epoch, r.members, (), (), (), r.margin, now, out)
        return out

    # -- when rounds start and end ---------------------------------------------------------
    def _trigger(self, reason: str, now: float, urgent: bool = True) -> None:
        """Ask for a round: soon (`min_gap`) if urgent, else not within `report_period`."""
        if self.role != "base":
            return
        if urgent:
            self._reason = self._reason or reason
        else:
            self._soft = self._soft or reason

    def _tick_rounds(self, now: float, out: Output) -> None:
        if self.role != "base":
            return
        alive = frozenset(a for a in self.params.antennas if a in self.view.alive)
        known = self._alive_members
        if known is not None and alive != known:
            lost, joined = sorted(known - alive), sorted(alive - known)
            why = ", ".join([*(f"lost {a}" for a in lost), *(f"joined {a}" for a in joined)])
            if self.round is not None and set(lost) & set(self.round.members):
                self._abort(f"member {why}", out)
            self._trigger(why, now)
        self._alive_members = alive
        c = self.committed
        if c is not None and c.order:
            d = distance_to(self.params, self.view, c.order[0], now)
            limit = min(self.params.r_max[self.name], self.params.r_max[c.order[0]]) * (
                attenuation(self.params, self.view, c.order[0]))
            if d is None or d > limit:
                self._trigger(f"broken link {self.name}-{c.order[0]}", now)
            elif d > limit - self.params.stretch_margin:
                self._trigger(f"stretched link {self.name}-{c.order[0]}", now, urgent=False)
        r = self.round
        if r is not None and now - r.start >= self.round_timeout() - 1e-9:
            self._abort(f"timeout in phase {r.phase}", out)
            self._trigger("retry after timeout", now)
        if self.round is not None:
            return
        if self._first_tick is None:
            self._first_tick = now
        waited = now - self._first_tick
        if (waited < self.params.settle - 1e-9
                or (not self.view.table and waited < self.params.fresh - 1e-9)):
            return  # start-up: give the neighbours' first poses a chance to arrive
        since = now - self._last_start
        if (since >= self.params.period - 1e-9
                or (self._reason is not None and since >= self.params.min_gap - 1e-9)
                or (self._soft is not None and since >= self.params.report_period - 1e-9)):
            self._start(now, self._reason or self._soft or "period", out)

    def round_timeout(self) -> float:
        """When a round is abandoned [s]: the configured timeout, lengthened when
        `measured_timers` to 3 (3n + 1) one-way hops of the measured round trip (half the
        resend interval: srtt / 2 + 2 rttvar), the same formula the configured value uses
        with the modelled T_c + jitter (swarm/electionport.py)."""
        configured = self.params.round_timeout
        if not self.params.measured_timers or self.rtt.srtt is None:
            return configured
        hops = 3 * len(self.params.antennas) + 1
        return max(configured, 3.0 * hops * self.rtt.rto(0.0) / 2.0)

    def _rounds_due(self) -> float:
        if self.role != "base":
            return math.inf
        r = self.round
        if r is not None:
            return r.start + self.round_timeout()
        if self._first_tick is None:
            return -math.inf  # not ticked yet
        due = self._last_start + self.params.period
        if self._reason is not None:
            due = min(due, self._last_start + self.params.min_gap)
        if self._soft is not None:
            due = min(due, self._last_start + self.params.report_period)
        settle = self._first_tick + self.params.settle
        return max(due, settle, self._first_tick + self.params.fresh) if not self.view.table \
            else max(due, settle)

    def _start(self, now: float, reason: str, out: Output) -> None:
        epoch = self._next_epoch()
        if epoch >= EPOCH_LIMIT:  # only forged epochs, each within EPOCH_JUMP, get here
            self._last_start, self._reason, self._soft = now, None, None
            out.events.append(Note("round_aborted", self.seen, (
                f"no epoch left below 2**40 after {self.seen}: no round can start")))
            return
        self._advance(epoch, now, out)
        members = tuple(a for a in self.params.antennas if a in self.view.alive)
        first = self.committed is None and self._persisted_at_start == 0
        self.round = _Round(epoch, now, members, margin=0.0 if first else self.params.margin,
                            urgent=self._reason is not None)
        self._last_start, self._reason, self._soft = now, None, None
        out.effects.append(PersistEpoch(epoch))
        out.events.append(Note("round_started", epoch, reason))

    def _next_epoch(self) -> int:
        return self.seen + 1

    def _abort(self, reason: str, out: Output) -> None:
        if self.round is not None:
            out.events.append(Note("round_aborted", self.round.epoch, reason))
            self.round = None
            self._pending.clear()

    def _advance(self, epoch: int, now: float, out: Output) -> None:
        if self.round is not None and self.round.epoch < epoch:
            self._abort(f"epoch {epoch} seen", out)
        super()._advance(epoch, now, out)

    # -- decisions ---------------------------------------------------------------------------
    def _report_at_base(self, msg: Report, now: float, out: Output) -> None:
        r = self.round
        if r is None or msg.epoch != r.epoch:
            return  # a round this incarnation did not start, or one already decided
        if msg.stage == "walk" and r.phase == "walk":
            self._walk_done(msg.route, msg.links, msg.agent, now, out)
        elif msg.stage == "probe" and r.phase == "probe":
            self._probe_done(r, msg, now, out)
        elif msg.stage == "probe" and r.phase == "walk" and r.probing:
            r.probed = msg  # judged once the walk is back, and only if it is partial

    def _probe_done(self, r: _Round, msg: Report, now: float, out: Output) -> None:
        if not msg.ok or not kept_links_ok(self.params, msg.route, msg.links):
            self._decide_walk(r, "previous chain broken: partial chain", now, out)
        elif msg.route != r.path:
            self._abort("probe report of another path", out)
        elif r.walk is not None and len(r.walk[0]) > len(r.path):
            # the kept chain is partial and the walk chained more: as the supervisor does
            self._decide_walk(r, "a longer partial chain", now, out)
        elif r.walk is not None and self._carries_more(r, msg.agent):
            self._decide_walk(r, "a partial chain carrying more of the bridge", now, out)
        else:
            prev = self.committed.agent_link if self.committed is not None else None
            link = choose_agent_link(msg.agent, r.path, prev, self.rank)
            self._commit(r, r.path, link, msg.links, False, True, "kept previous", out, now)

    def _carries_more(self, r: _Round, kept_agent: tuple[AgentSeen, ...]) -> bool:
        """The partial walk carries the bridge with more antennas than the kept chain
        `r.path`: more of them from the base up to the agent's antenna, which must have
        heard the agent fresh within r_max - the walk's margin, or the chain carries nothing
        (network/chain.carries_more, the supervisor's rule)."""
        assert r.walk is not None
        chain, _, agent = r.walk
        return self._carried(chain, agent, r.margin) > self._carried(r.path, kept_agent,
                                                                       r.margin)

    def _carried(self, chain: tuple[str, ...], agent: tuple[AgentSeen, ...],
                 margin: float) -> int:
        prev = self.committed.agent_link if self.committed is not None else None
        link = choose_agent_link(agent, chain, prev, self.rank)
        if link is None:
            return 0
        reach = min((d for name, d, fresh in agent if name == link and fresh), default=None)
        if reach is None or reach > self.params.r_max[link] - margin:
            return 0
        return chain.index(link) + 1

    def _probe_path(self, r: _Round) -> tuple[str, ...]:
        prev = self.committed.order if self.committed is not None else ()
        return tuple(a for a in prev if a in r.members)  # lost antennas leave the chain

    def _start_probe(self, r: _Round, path: tuple[str, ...], now: float, out: Output) -> bool:
        """Send a Probe down `path`, the previous chain; False if it is empty or its first
        link does not hold."""
        if not path:
            return False
        d = distance_to(self.params, self.view, path[0], now)
        if not self.probed_link_holds(path[0], d) or d is None:
            return False
        r.path, r.probing = path, True
        self._send(Probe(self.name, path[0], r.epoch, path, (d,), ()), now, out)
        return True

    def _walk_done(self, chain: tuple[str, ...], links: tuple[float, ...],
                   agent: tuple[AgentSeen, ...], now: float, out: Output) -> None:
        r = self.round
        if self.role != "base" or r is None or r.phase != "walk":
            return
        if not walk_links_ok(self.params, chain, links, r.margin) or not set(chain) <= set(
                r.members):
            self._abort("walk report with a link beyond range", out)
            return
        r.walk = (chain, links, agent)
        if set(chain) == set(r.members):
            self._decide_walk(r, "greedy chain of every antenna", now, out)
            return
        if r.probing:  # sent beside the walk: judge its answer, or wait for it
            r.phase = "probe"
            if r.probed is not None:
                self._probe_done(r, r.probed, now, out)
            return
        path = self._probe_path(r)
        if not path:
            self._decide_walk(r, "no previous chain: partial chain", now, out)
        elif len(chain) > len(path):  # whether the kept chain holds or not: the walk is taken
            self._decide_walk(r, "a longer partial chain", now, out)
        elif not self._start_probe(r, path, now, out):
            self._decide_walk(r, "previous chain broken: partial chain", now, out)
        else:
            r.phase = "probe"

    def _decide_walk(self, r: _Round, reason: str, now: float, out: Output) -> None:
        assert r.walk is not None
        chain, links, agent = r.walk
        prev = self.committed.agent_link if self.committed is not None else None
        link = choose_agent_link(agent, chain, prev, self.rank)
        complete = set(chain) == set(r.members)
        self._commit(r, chain, link, links, complete, False, reason, out, now)

    def _own_epoch(self, c: Committed | None) -> bool:
        """Committed by this incarnation of the base.  A restarted base learns the chain in
        force from the nodes' gossip, under an epoch of its predecessor; its first decision
        is committed even when equal, so that the chain everyone follows (the base's own
        /chain included) carries an epoch above the persisted one (I2)."""
        return c is not None and c.epoch > self._persisted_at_start

    def _commit(self, r: _Round, order: tuple[str, ...], link: str | None,
                links: tuple[float, ...], complete: bool, kept: bool, reason: str,
                out: Output, now: float) -> None:
        unchained = tuple(m for m in r.members if m not in order)
        decision = Committed(r.epoch, order, link, complete, kept, unchained, links,
                             0.0 if kept else r.margin)
        self.round = None
        self._pending.clear()
        if decision.same_chain(self.committed) and self._own_epoch(self.committed):
            out.events.append(Note("round_unchanged", r.epoch, reason))
            return
        if self._newer_commit(r.epoch):
            out.events.append(Note("chain_committed", r.epoch, reason))
            self._adopt(decision, now, out)
