"""Deterministic in-memory network for the election, driven by one seed (tests, benchmark).

Model, in sim seconds and metres:
- radio: a message sent by s at t reaches d iff ||p_d - p_s|| <= r_max[s] at t, unless a cut
  separates them, it is lost (`loss`) or the receiver is down; it arrives after
  delay + U[0, jitter] (so messages reorder) and is duplicated with probability `dup`;
- knowledge: at every tick each node's neighbour table gets the true position of each node
  whose disk it is in (same range, cuts, `pose_loss`), stamped with the tick time; a node
  whose table gets the first position of a restarted neighbour is told (`on_peer_restart`),
  as a node process is by the new incarnation's liveliness token;
- liveliness: a crashed node stays "alive" for `detect` seconds; during a suspicion window
  the base sees a live node as dead (a stalled peer);
- storage: a PersistEpoch effect is durable `persist_delay` later, then acknowledged; a
  restarted node is built with what is durable (the base's last persisted epoch);
- time: one event heap; nodes tick every `tick`; equal times keep FIFO order; with
  `when_due` a node also ticks as soon as its `next_due()` comes (its table unchanged), as
  the real-time port does between control steps.  After any tick `next_due()` must lie in
  the future (I7; else a port that ticks when due would spin).
`Checker` tests the invariants of protocol.py after every event and raises `InvariantError`.
`manual=True` keeps sent messages in `inflight` for a test to deliver, drop or duplicate.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import cast

from manet_mesh.election.messages import (
    Committed,
    ElectionParams,
    Heard,
    Message,
    Output,
    Role,
    Vec,
)
from manet_mesh.election.protocol import ElectionNode

Factory = Callable[[str, Role, ElectionParams, int], ElectionNode]
_DELIVER, _PERSIST, _TICK, _CRASH, _RESTART, _DUE = range(6)


class InvariantError(AssertionError):
    """An invariant of the protocol was broken."""


def default_factory(name: str, role: Role, params: ElectionParams, epoch: int) -> ElectionNode:
    return ElectionNode(name, role, params=params, persisted_epoch=epoch)


@dataclass(frozen=True)
class Faults:
    loss: float = 0.0  # per delivery [1]
    dup: float = 0.0  # per delivery [1]
    delay: float = 0.0  # [s]
    jitter: float = 0.0  # [s]
    pose_loss: float = 0.0  # per table refresh [1]
    cuts: tuple[tuple[float, float, frozenset[frozenset[str]]], ...] = ()  # (t0, t1, pairs)
    crashes: tuple[tuple[float, str, float | None], ...] = ()  # (t, name, restart at)
    suspicions: tuple[tuple[float, float, str], ...] = ()  # (t0, t1, name)
    persist_delay: float = 0.0  # [s]
    until: float = math.inf  # loss, dup and pose_loss stop here [s]


@dataclass
class Checker:
    """Invariants I1-I5 of protocol.py over one run; `slack` [m] allows for motion."""

    params: ElectionParams
    slack: float = 1e-9
    by_epoch: dict[int, Committed] = field(default_factory=dict)
    last: dict[tuple[str, int], tuple[int, int]] = field(default_factory=dict)
    commits: int = 0

    def fail(self, what: str) -> None:
        raise InvariantError(what)

    def sent(self, name: str, msg: Message, durable: int) -> None:
        if name == self.params.base and msg.epoch > durable:
            self.fail(f"I2: base sent {type(msg).__name__} of epoch {msg.epoch} before it "
                      f"was persisted (durable {durable})")

    def after(self, name: str, inc: int, node: ElectionNode, out: Output,
              pos: Callable[[], Mapping[str, Vec]]) -> None:
        seen, epoch = node.seen, node.committed.epoch if node.committed else -1
        old_seen, old_epoch = self.last.get((name, inc), (seen, epoch))
        if seen < old_seen:
            self.fail(f"I1: {name} seen epoch went {old_seen} -> {seen}")
        if epoch < old_epoch:
            self.fail(f"I4: {name} committed epoch went {old_epoch} -> {epoch}")
        self.last[(name, inc)] = (seen, epoch)
        d = out.decision
        if d is None:
            return
        known = self.by_epoch.get(d.epoch)
        if known is not None and known != d:
            self.fail(f"I3: two chains for epoch {d.epoch}: {known} and {d} (at {name})")
        if known is None and name != self.params.base:
            self.fail(f"I3: {name} adopted epoch {d.epoch} that the base never decided")
        if known is None:
            if not d.kept and d.margin < self.params.margin and self.commits > 0:
                self.fail(f"I5: epoch {d.epoch} changed the chain walked at margin "
                          f"{d.margin} m, not {self.params.margin} m")
            self.by_epoch[d.epoch] = d
            self.commits += 1
            self._connected(d, pos())

    def _connected(self, d: Committed, pos: Mapping[str, Vec]) -> None:
        p, r = self.params, self.params.r_max
        hops = (p.base, *d.order)
        if len(d.links) != len(d.order) or (d.agent_link is not None
                                            and d.agent_link not in d.order):
            self.fail(f"I5: malformed decision {d}")
        for j, judged in enumerate(d.links):
            a, b = hops[j], hops[j + 1]
            limit = min(r[a], r[b]) if d.kept else r[a] - d.margin
            true = math.dist(pos[a], pos[b])
            if judged > limit + 1e-9 or true > min(r[a], r[b]) + self.slack:
                self.fail(f"I5: epoch {d.epoch} link {a}-{b} judged {judged:.2f} m, true "
                          f"{true:.2f} m, limit {limit:.2f} m")


class SimNet:
    """The network, the nodes and their storage; `run(until)` advances sim time."""

    def __init__(self, params: ElectionParams, positions: Mapping[str, Vec], *, seed: int,
                 faults: Faults | None = None, tick: float = 0.1, detect: float = 0.2,
                 velocities: Mapping[str, Vec] | None = None, move_until: float = 0.0,
                 factory: Factory = default_factory, manual: bool = False,
                 checker: Checker | None = None, max_events: int = 200_000,
                 when_due: bool = False) -> None:
        self.params, self.rng = params, random.Random(seed)
        self.faults = faults or Faults()
        self.tick, self.detect, self.manual = tick, detect, manual
        self.when_due = when_due
        self._due: dict[str, float] = {}  # when_due: the node's scheduled timer tick [s]
        self.start = dict(positions)
        self.vel = dict(velocities or {})
        self.move_until = move_until  # [s] motion stops here
        self.factory = factory
        self.roles: dict[str, Role] = {params.base: "base"}
        self.roles.update({a: "antenna" for a in params.antennas})
        if params.agent is not None:
            self.roles[params.agent] = "agent"
        self.names = sorted(self.roles)
        self.storage = {n: 0 for n in self.names}  # durable epoch per node
        self.inc = {n: 0 for n in self.names}  # incarnation
        self.nodes: dict[str, ElectionNode | None] = {
            n: factory(n, self.roles[n], params, 0) for n in self.names}
        self.down_at: dict[str, float] = {}
        self.restarted_at: dict[str, float] = {}  # the latest restart of each node [s]
        self.tables: dict[str, dict[str, Heard]] = {n: {} for n in self.names}
        self.checker = checker or Checker(params)
        self.now, self._seq, self.events = 0.0, 0, 0
        self.max_events = max_events
        self.heap: list[tuple[float, int, int, object]] = []
        self.inflight: list[tuple[str, Message]] = []
        self.writes: list[tuple[str, int, int]] = []  # manual: (name, incarnation, epoch)
        self.decisions: list[tuple[float, str, Committed]] = []
        self.log: list[tuple[float, str, str, str]] = []  # (t, node, kind, detail)
        self.sent = 0
        self._push(0.0, _TICK, None)
        for t, name, back in self.faults.crashes:
            self._push(t, _CRASH, name)
            if back is not None:
                self._push(back, _RESTART, name)

    # -- world -------------------------------------------------------------------------------
    def pos(self, name: str, t: float) -> Vec:
        x, y = self.start[name]
        v = self.vel.get(name)
        if v is None:
            return (x, y)
        s = min(t, self.move_until)
        return (x + v[0] * s, y + v[1] * s)

    def positions(self, t: float) -> dict[str, Vec]:
        return {n: self.pos(n, t) for n in self.names}

    def cut(self, a: str, b: str, t: float) -> bool:
        pair = frozenset((a, b))
        return any(t0 <= t < t1 and pair in pairs for t0, t1, pairs in self.faults.cuts)

    def alive(self, t: float) -> frozenset[str]:
        up = {n for n in self.names if self.nodes[n] is not None
              or t - self.down_at.get(n, t) < self.detect}
        up -= {n for t0, t1, n in self.faults.suspicions if t0 <= t < t1}
        return frozenset(up)

    # -- events ------------------------------------------------------------------------------
    def _push(self, t: float, kind: int, payload: object) -> None:
        self._seq += 1
        heapq.heappush(self.heap, (t, self._seq, kind, payload))

    def run(self, until: float, stop: Callable[[], bool] | None = None) -> None:
        """Process every event up to `until` [s] (or until `stop()` holds after a tick)."""
        while self.heap and self.heap[0][0] <= until + 1e-12:
            t, _, kind, payload = heapq.heappop(self.heap)
            self.now = t
            self.events += 1
            if self.events > self.max_events:
                raise RuntimeError(f"more than {self.max_events} events by t = {t:.2f} s")
            if kind == _DELIVER:
                dst, msg = cast(tuple[str, Message], payload)
                self.deliver(dst, msg)
            elif kind == _PERSIST:
                name, inc, epoch = cast(tuple[str, int, int], payload)
                self.persist(name, inc, epoch)
            elif kind == _TICK:
                self.tick_all(t)
                self._push(t + self.tick, _TICK, None)
                if stop is not None and stop():
                    return
            elif kind == _DUE:
                self._tick_due(str(payload), t)
            elif kind == _CRASH:
                self.crash(str(payload))
            else:
                self.restart(str(payload))
        self.now = max(self.now, until)

    def tick_all(self, t: float) -> None:
        pos = self.positions(t)
        pl = self.faults.pose_loss if t < self.faults.until else 0.0
        r, cuts = self.params.r_max, bool(self.faults.cuts)
        up = [n for n in self.names if self.nodes[n] is not None]
        for i in up:
            pi, table = pos[i], self.tables[i]
            for j in up:
                if j == i:
                    continue
                pj = pos[j]
                if (math.hypot(pi[0] - pj[0], pi[1] - pj[1]) <= r[j]
                        and (pl == 0.0 or self.rng.random() >= pl)
                        and not (cuts and self.cut(i, j, t))):
                    old = table.get(j)
                    back = self.restarted_at.get(j)
                    if back is not None and old is not None and old.t < back:
                        node_i = self.nodes[i]  # the first pose of j's new incarnation
                        assert node_i is not None
                        node_i.on_peer_restart(j, t)
                    table[j] = Heard(pj, t)
        alive = self.alive(t)
        self.rng.shuffle(up)
        for n in up:
            node = self.nodes[n]
            if node is not None:
                self.handle(n, node.on_tick(t, pos[n], self.tables[n], alive))
                self._after_tick(n, node, t)

    def _after_tick(self, name: str, node: ElectionNode, t: float) -> None:
        if node.next_due() <= t + 1e-9:  # the timers act at due - 1e-9
            raise InvariantError(f"I7 {name} at t = {t:.3f}: next_due() = "
                                 f"{node.next_due()} is not after the tick that just ran")

    def _schedule_due(self, name: str, node: ElectionNode) -> None:
        due = node.next_due()
        if due < self._due.get(name, math.inf) - 1e-12 and math.isfinite(due):
            self._due[name] = max(due, self.now)
            self._push(self._due[name], _DUE, name)

    def _tick_due(self, name: str, t: float) -> None:
        if self._due.get(name) != t:
            return  # superseded by an earlier one, or the node crashed since
        del self._due[name]
        node = self.nodes[name]
        if node is None or t + 1e-9 < node.next_due():
            if node is not None:
                self._schedule_due(name, node)
            return
        self.handle(name, node.on_tick(t, self.pos(name, t), self.tables[name], self.alive(t)))
        self._after_tick(name, node, t)

    def deliver(self, dst: str, msg: Message) -> None:
        node = self.nodes[dst]
        if node is not None:
            self.handle(dst, node.on_message(msg, self.now))

    def handle(self, name: str, out: Output) -> None:
        """Check the invariants, then carry out an Output: effects first, then messages."""
        node = self.nodes[name]
        assert node is not None
        self.checker.after(name, self.inc[name], node, out, lambda: self.positions(self.now))
        if out.decision is not None:
            self.decisions.append((self.now, name, out.decision))
        self.log.extend((self.now, name, e.kind, e.detail) for e in out.events)
        for eff in out.effects:
            if self.manual:
                self.writes.append((name, self.inc[name], eff.epoch))
            elif self.faults.persist_delay > 0:
                self._push(self.now + self.faults.persist_delay, _PERSIST,
                           (name, self.inc[name], eff.epoch))
            else:
                self.persist(name, self.inc[name], eff.epoch)
        for msg in out.messages:
            self.checker.sent(name, msg, self.storage[name])
            self.radio(name, msg)
        if self.when_due:
            self._schedule_due(name, node)

    def persist(self, name: str, inc: int, epoch: int) -> None:
        if self.inc[name] != inc or self.nodes[name] is None:
            return  # crashed before the write completed: not durable
        self.storage[name] = max(self.storage[name], epoch)
        node = self.nodes[name]
        assert node is not None
        self.handle(name, node.persisted(epoch, self.now))

    def radio(self, src: str, msg: Message) -> None:
        self.sent += 1
        f, t, r = self.faults, self.now, self.params.r_max[src]
        ps = self.pos(src, t)
        for dst in (self.names if msg.to is None else (msg.to,)):
            if dst == src:
                continue
            pd = self.pos(dst, t)
            if math.hypot(pd[0] - ps[0], pd[1] - ps[1]) > r or (f.cuts and self.cut(src, dst, t)):
                continue
            if self.manual:
                self.inflight.append((dst, msg))
                continue
            faulty = t < f.until
            for _ in range(2 if faulty and f.dup and self.rng.random() < f.dup else 1):
                if faulty and f.loss and self.rng.random() < f.loss:
                    continue
                delay = f.delay + (self.rng.random() * f.jitter if f.jitter else 0.0)
                self._push(t + delay, _DELIVER, (dst, msg))

    def crash(self, name: str) -> None:
        if self.nodes[name] is not None:
            self.nodes[name] = None
            self._due.pop(name, None)
            self.down_at[name] = self.now
            self.tables[name] = {}

    def restart(self, name: str) -> None:
        if self.nodes[name] is None:
            self.inc[name] += 1
            self.nodes[name] = self.factory(name, self.roles[name], self.params,
                                            self.storage[name])
            self.down_at.pop(name, None)
            self.restarted_at[name] = self.now

    # -- observations ------------------------------------------------------------------------
    def reachable(self, t: float) -> set[str]:
        """Up nodes a flood from the base reaches (each hop inside the sender's disk)."""
        up = [n for n in self.names if self.nodes[n] is not None]
        if self.params.base not in up:
            return set()
        pos, r = self.positions(t), self.params.r_max
        seen, todo = {self.params.base}, [self.params.base]
        while todo:
            s = todo.pop()
            for n in up:
                if n not in seen and math.dist(pos[s], pos[n]) <= r[s] and not self.cut(s, n, t):
                    seen.add(n)
                    todo.append(n)
        return seen

    def agreed(self, names: set[str]) -> Committed | None:
        """The chain every node of `names` follows, if they all follow the same epoch."""
        got = {(nd.committed.epoch if nd.committed else None) for n in names
               if (nd := self.nodes[n]) is not None}
        if len(got) != 1 or None in got:
            return None
        node = self.nodes[next(iter(names))]
        return node.committed if node is not None else None
