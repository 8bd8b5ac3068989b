"""The part of the election every node runs: epochs, hops with acks, commits, link watch.

`NodeCore` is subclassed by `protocol.ElectionNode`, which adds the base's rounds.  Rules
here (the invariants are listed in protocol.py):
- round traffic (Token, Probe, Report, Ack) of an epoch below `seen` is dropped; a higher
  epoch first moves `seen` up and forgets the older round (pending sends, handled keys);
- each hop is sent until acknowledged (at most `max_resends` more times), each hop key is
  handled once per epoch and a duplicate only gets its Ack again, so loss and duplication
  change nothing but timing; a hop given up may decide its round, and the hops that ended
  with it are then neither sent again nor given up in turn;
- a Commit is adopted iff its epoch is above the committed one: idempotent, never backwards;
- an adopted Commit is flooded at once and again after `resend`; from then on a node repeats
  it on a Trickle timer (election/trickle.py): a Commit of its epoch heard counts as
  consistent, an older one, a neighbour newly heard or a node that joined liveliness as
  inconsistent; a node never leaves out its repeat while a neighbour heard fresh has not
  been heard with the chain's epoch (`_confirmed`), so none is left without a repeater;
- any message whose epoch is more than EPOCH_JUMP above `seen` is dropped as suspicious:
  the base raises epochs one round at a time, so only a forger (or a run of over a million
  rounds missed) jumps that far, and a forged huge epoch would otherwise be adopted by
  everyone and walk the base's epochs toward the codec's bound (wire.EPOCH_LIMIT).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass

from manet_mesh.election.knowledge import (
    View,
    agent_seen,
    attenuation,
    distance_to,
    link_holds,
    pick_next,
)
from manet_mesh.election.messages import (
    Ack,
    AgentSeen,
    Commit,
    Committed,
    ElectionParams,
    Heard,
    Message,
    Note,
    Output,
    Probe,
    Report,
    Role,
    Stretched,
    Token,
    Vec,
)
from manet_mesh.election.rtt import RttEstimator
from manet_mesh.election.trickle import Trickle

Reliable = Token | Probe | Report
EPOCH_JUMP = 2**20  # [1] the furthest a message's epoch may be above the highest seen


def key_of(msg: Reliable) -> str:
    """The hop a reliable message stands for; one per node and epoch."""
    if isinstance(msg, Report):
        return f"report:{msg.stage}"
    return "token" if isinstance(msg, Token) else "probe"


@dataclass(slots=True)
class _Pending:
    msg: Reliable
    due: float  # next resend [s]
    sent: float  # first sent [s]
    tries: int = 0


class NodeCore:
    """Protocol state shared by every role; no I/O, `now` is always passed in."""

    def __init__(self, name: str, role: Role, *, params: ElectionParams,
                 persisted_epoch: int = 0) -> None:
        if name not in params.r_max:
            raise ValueError(f"{name!r} has no r_max in the election parameters")
        self.name, self.role, self.params = name, role, params
        self.rank = {a: i for i, a in enumerate(params.antennas)}
        self.seen = persisted_epoch  # highest epoch seen; never decreases
        self.committed: Committed | None = None  # its epoch never decreases
        self.view = View()
        self._done: set[str] = set()  # hop keys handled in epoch `seen`
        self._pending: dict[str, _Pending] = {}  # unacknowledged hops of epoch `seen`
        self._unreachable: set[str] = set()  # Token hops of epoch `seen` that went unanswered
        self._repeat_due = math.inf  # [s] the flood's one repeat of a newly adopted Commit
        self._trickle = Trickle.for_node(name, params.gossip_period, params.gossip_doublings,
                                         params.gossip_redundancy)
        self._fresh_names: frozenset[str] = frozenset()  # heard within `fresh` at the last tick
        self._confirmed: set[str] = set()  # nodes heard sending the committed epoch's Commit
        self._report_due = -math.inf  # [s]
        self._nonce = 0
        self._relayed: dict[str, int] = {}  # origin -> highest Stretched nonce relayed
        self.rtt = RttEstimator()  # hop round trips, when params.measured_timers

    # -- inputs ------------------------------------------------------------------------------
    def on_tick(self, now: float, own_pos: Vec, neighbours: Mapping[str, Heard],
                alive: frozenset[str]) -> Output:
        """Periodic input: fresh knowledge and the timers (resends, gossip, rounds).

        `neighbours`: the latest position heard from each node and its send time; `alive`:
        the names liveliness reports alive.  At the base, the antennas in `alive` are the
        next round's members ("complete" means all of them), so pass every live name.
        """
        fresh = frozenset(n for n, h in neighbours.items()
                          if now - h.t <= self.params.fresh and n != self.name)
        came = (fresh - self._fresh_names) | (alive - self.view.alive)
        if came:  # back in range, or restarted: it may have missed the chain
            self._confirmed -= came
            self._trickle.inconsistent(now)
        self._fresh_names = fresh
        self.view = View(now, own_pos, neighbours, alive)
        out = Output()
        for key, p in list(self._pending.items()):
            if self._pending.get(key) is not p:
                # an earlier hop given up at this tick decided its round and a new one began
                # (_advance cleared the hops), or sent this hop again: not this hop's turn
                continue
            if now + 1e-9 < p.due:
                continue
            if p.tries >= self.params.max_resends:
                del self._pending[key]
                out.events.append(Note("hop_abandoned", p.msg.epoch, hop=key,
                                       to=None if p.msg.to is None else str(p.msg.to)))
                self._hop_failed(p.msg, now, out)
                continue
            p.tries += 1
            p.due = now + self.resend_after()
            out.messages.append(p.msg)
        if self.committed is not None:
            if now + 1e-9 >= self._repeat_due:
                self._repeat_due = math.inf
                self._trickle.start(now)
                out.messages.append(self.committed.to_message(self.name))
            elif self._trickle.tick(now, needed=not fresh <= self._confirmed):
                out.messages.append(self.committed.to_message(self.name))
        self._watch_link(now, out)
        self._tick_rounds(now, out)
        return out

    def resend_after(self) -> float:
        """An unacknowledged hop's resend interval [s]: the configured one, lengthened to
        the measured round trip (election/rtt.py) when `measured_timers`."""
        if not self.params.measured_timers:
            return self.params.resend
        return self.rtt.rto(self.params.resend)

    def next_due(self) -> float:
        """The earliest time a timer of this node fires (a resend, the gossip, a round) [s].

        A caller that ticks only at its control steps need not ask; one that can tick between
        steps (real time) ticks again once `now` reaches this, so that a lost hop costs
        `resend` and not `resend` rounded up to the next control step.
        """
        due = min((p.due for p in self._pending.values()), default=math.inf)
        if self.committed is not None:
            due = min(due, self._repeat_due, self._trickle.due())
        return min(due, self._rounds_due())

    def on_peer_restart(self, name: str, now: float) -> None:
        """`name` came back as a new process (a new incarnation heard): it follows no chain
        until told, and a restart quicker than `fresh` and liveliness's notice changes
        nothing else this node sees, so repeat the chain within `gossip_period`."""
        self._confirmed.discard(name)
        if name in self._fresh_names:  # out of range, it is acted on once heard ("came")
            self._trickle.inconsistent(now)

    def on_message(self, msg: Message, now: float) -> Output:
        """A received message (possibly late, duplicated, or meant for another node)."""
        out = Output()
        if (msg.to is not None and msg.to != self.name) or msg.src == self.name:
            return out  # overheard: the radio is a broadcast medium
        if msg.epoch > self.seen + EPOCH_JUMP:
            out.events.append(Note("suspicious_message", msg.epoch, src=msg.src, reason=(
                f"epoch {msg.epoch} jumps more than 2**20 past {self.seen}, the highest "
                f"seen here")))
            return out
        if isinstance(msg, Commit):
            self._on_commit(msg, now, out)
        elif isinstance(msg, Stretched):
            self._on_stretched(msg, now, out)
        elif self._current(msg.epoch, now, out):
            if isinstance(msg, Ack):
                p = self._pending.get(msg.key)
                if p is not None and p.msg.to == msg.src:
                    del self._pending[msg.key]
                    if p.tries == 0 and self.params.measured_timers:
                        self.rtt.sample(now - p.sent)  # Karn: never from a resent hop
                return out
            key = key_of(msg)
            ack = Ack(self.name, msg.src, msg.epoch, key)
            out.messages.append(ack)
            if key in self._done:
                return out  # a duplicate: acknowledged again, handled once
            self._done.add(key)
            if isinstance(msg, Token):
                self._on_token(msg, now, out)
            elif isinstance(msg, Probe):
                self._on_probe(msg, now, out)
            else:
                self._on_report(msg, now, out)
        return out

    # -- epochs and hops ---------------------------------------------------------------------
    def _current(self, epoch: int, now: float, out: Output) -> bool:
        """Accept round traffic of epoch >= seen (moving up to it); reject older epochs."""
        if self._is_stale(epoch):
            return False
        if epoch > self.seen:
            self._advance(epoch, now, out)
        return True

    def _is_stale(self, epoch: int) -> bool:
        return epoch < self.seen

    def _advance(self, epoch: int, now: float, out: Output) -> None:
        """A newer epoch exists: older rounds are over for this node."""
        self.seen = epoch
        self._done.clear()
        self._pending.clear()
        self._unreachable.clear()

    def _send(self, msg: Reliable, now: float, out: Output) -> None:
        self._pending[key_of(msg)] = _Pending(msg, now + self.resend_after(), now)
        out.messages.append(msg)

    def _pred(self, route: tuple[str, ...], me: str) -> str | None:
        """The node before `me` on base + route (None if `me` is not on it)."""
        if me not in route:
            return None
        i = route.index(me)
        return route[i - 1] if i > 0 else self.params.base

    def _seen_agent(self, now: float) -> tuple[AgentSeen, ...]:
        s = agent_seen(self.params, self.name, self.view, now)
        return () if s is None or self.role != "antenna" else (s,)

    # -- the walk (Section 3.2 step 2) and the probe -------------------------------------------
    def _walk_step(self, epoch: int, members: tuple[str, ...], chain: tuple[str, ...],
                   links: tuple[float, ...], agent: tuple[AgentSeen, ...], margin: float,
                   now: float, out: Output) -> None:
        """I am the tail: hand the token to my closest un-chained member, or report back."""
        nxt = pick_next(self.params, self.rank, self.name, self.view, members,
                        (*chain, *self._unreachable), now, margin)
        if nxt is not None:
            self._send(Token(self.name, nxt[0], epoch, members, (*chain, nxt[0]),
                             (*links, nxt[1]), agent, margin), now, out)
        elif chain:
            to = self._pred(chain, self.name) or self.params.base
            self._send(Report(self.name, to, epoch, "walk", chain, links, agent, True), now, out)
        else:
            self._walk_done(chain, links, agent, now, out)

    def _hop_failed(self, msg: Reliable, now: float, out: Output) -> None:
        """A hop went unanswered through every resend: the link to its addressee carries
        nothing, whatever the table says (a kept link judged at r_max from a pose up to
        `fresh` old: two-walls in real time with antenna-4 killed, antenna-1's Probe to
        antenna-3 went unanswered in 2 of 6 runs, the round timed out, and the chain without
        the dead antenna came 5.7-6.4 s after the kill).  So the sender acts on it as on a
        link that does not hold: a Probe reports the kept chain broken here, a Token goes to
        the next closest member instead.  A lost Report has no other way back; its round
        times out."""
        if isinstance(msg, Probe):
            i = len(msg.links) - 2  # my place on the path: my own hop was the last link
            if i >= 0 and msg.path[i] != self.name:
                return
            route, links = msg.path[:i + 1], msg.links[:-1]
            failed = Report(self.name, self._pred(route, self.name) or self.params.base,
                            msg.epoch, "probe", route, links, msg.agent, False)
            if self.role == "base":
                self._report_at_base(failed, now, out)
            else:
                self._send(failed, now, out)
        elif isinstance(msg, Token) and msg.to is not None:
            self._unreachable.add(msg.to)
            self._walk_step(msg.epoch, msg.members, msg.chain[:-1], msg.links[:-1], msg.agent,
                            msg.margin, now, out)

    def _on_token(self, msg: Token, now: float, out: Output) -> None:
        if self.role == "antenna" and msg.chain and msg.chain[-1] == self.name:
            self._walk_step(msg.epoch, msg.members, msg.chain, msg.links,
                            msg.agent + self._seen_agent(now), msg.margin, now, out)

    def _on_probe(self, msg: Probe, now: float, out: Output) -> None:
        path, i = msg.path, len(msg.links) - 1
        if self.role != "antenna" or not 0 <= i < len(path) or path[i] != self.name:
            return
        agent = msg.agent + self._seen_agent(now)
        to = self._pred(path, self.name) or self.params.base
        if i == len(path) - 1:
            self._send(Report(self.name, to, msg.epoch, "probe", path, msg.links, agent, True),
                       now, out)
            return
        nxt = path[i + 1]
        d = distance_to(self.params, self.view, nxt, now)
        if d is not None and self.probed_link_holds(nxt, d):
            self._send(Probe(self.name, nxt, msg.epoch, path, (*msg.links, d), agent), now, out)
        else:
            self._send(Report(self.name, to, msg.epoch, "probe", path[:i + 1], msg.links,
                              agent, False), now, out)

    def probed_link_holds(self, nxt: str, d: float | None) -> bool:
        """Whether my link to `nxt` on a probed path holds, by `link_holds`; a link the
        chain I follow does not have (the probe's path left out a lost antenna between us)
        is new, and holds only inside my disk less the walk's `margin`, as a walked one.

        Judged at r_max like a kept link, the bridge over a killed antenna was taken at
        23.92 m of 24 and drifting apart (two-walls, antenna-4 killed at 30 s): the Probe to
        it went unanswered until given up 3.7 s after the kill; the margin fails it at once."""
        factor = attenuation(self.params, self.view, nxt)
        if not link_holds(self.params, self.name, nxt, d, factor) or d is None:
            return False
        order = self.committed.order if self.committed is not None else ()
        hops = (self.params.base, *order)
        kept = (self.name, nxt) in itertools.pairwise(hops)
        return kept or d <= self.params.r_max[self.name] * factor - self.params.margin

    def _on_report(self, msg: Report, now: float, out: Output) -> None:
        if self.role == "base":
            self._report_at_base(msg, now, out)
            return
        to = self._pred(msg.route, self.name)
        if to is not None:
            self._send(Report(self.name, to, msg.epoch, msg.stage, msg.route, msg.links,
                              msg.agent, msg.ok), now, out)

    # -- commits -----------------------------------------------------------------------------
    def _on_commit(self, msg: Commit, now: float, out: Output) -> None:
        if not self._newer_commit(msg.epoch):
            # a duplicate, or older than what this node follows: idempotent; for the Trickle
            # timer, a neighbour that repeated the chain, or one that lags behind it
            assert self.committed is not None
            if msg.epoch == self.committed.epoch:
                self._confirmed.add(msg.src)
                self._trickle.consistent()
            else:
                self._confirmed.discard(msg.src)
                self._trickle.inconsistent(now)
            return
        if msg.epoch >= self.seen:
            self._advance(msg.epoch, now, out)  # its round is over
        self._adopt(Committed.of(msg), now, out)
        self._confirmed.add(msg.src)

    def _newer_commit(self, epoch: int) -> bool:
        return self.committed is None or epoch > self.committed.epoch

    def _adopt(self, decision: Committed, now: float, out: Output) -> None:
        """Follow `decision` from now on and flood it: at once, again after `resend` (a lost
        flood hop then costs a resend, not a gossip period), then on the Trickle timer from
        `gossip_period` up."""
        self.committed = decision
        self._relayed.clear()  # Stretched reports are per chain
        out.decision = decision
        out.messages.append(decision.to_message(self.name))
        self._repeat_due = now + self.params.resend
        self._trickle.stop()  # started by the repeat
        self._confirmed.clear()  # of the previous epoch

    # -- stretched links (a trigger only) ------------------------------------------------------
    def _chain_pred(self) -> str | None:
        """My base-side neighbour in the chain I follow (the agent: its antenna)."""
        c = self.committed
        if c is None:
            return None
        if self.role == "antenna":
            return self._pred(c.order, self.name)
        return c.agent_link if self.role == "agent" else None

    def _watch_link(self, now: float, out: Output) -> None:
        pred, c = self._chain_pred(), self.committed
        if pred is None or c is None or now < self._report_due:
            return
        d = distance_to(self.params, self.view, pred, now)
        limit = min(self.params.r_max[self.name], self.params.r_max[pred]) * attenuation(
            self.params, self.view, pred)
        if d is not None and d <= limit - self.params.stretch_margin:
            return
        self._nonce += 1
        self._report_due = now + self.params.report_period
        out.messages.append(Stretched(self.name, pred, c.epoch, self.name, pred,
                                      math.inf if d is None else d,
                                      d is None or d > limit, self._nonce))

    def _on_stretched(self, msg: Stretched, now: float, out: Output) -> None:
        if self.committed is None or msg.epoch != self.committed.epoch:
            return  # about a chain this node does not follow (older, or not heard yet)
        if self.role == "base":
            self._trigger(f"{'broken' if msg.broken else 'stretched'} link {msg.pred}-"
                          f"{msg.origin} ({msg.distance:.1f} m)", now, urgent=msg.broken)
            return
        if msg.nonce <= self._relayed.get(msg.origin, 0):
            return
        self._relayed[msg.origin] = msg.nonce
        pred = self._chain_pred() if self.role == "antenna" else None
        if pred is not None:
            out.messages.append(Stretched(self.name, pred, msg.epoch, msg.origin, msg.pred,
                                          msg.distance, msg.broken, msg.nonce))

    # -- hooks the base implements --------------------------------------------------------------
    def _tick_rounds(self, now: float, out: Output) -> None:
        """Base: start, time out and retry rounds."""

    def _rounds_due(self) -> float:
        """Base: when `_tick_rounds` next has something to do [s]."""
        return math.inf

    def _walk_done(self, chain: tuple[str, ...], links: tuple[float, ...],
                   agent: tuple[AgentSeen, ...], now: float, out: Output) -> None:
        """Base: the walk ended at the base itself (no antenna in range)."""

    def _report_at_base(self, msg: Report, now: float, out: Output) -> None:
        """Base: a walk's or probe's result arrived."""

    def _trigger(self, reason: str, now: float, urgent: bool = True) -> None:
        """Base: something asks for a new round."""
