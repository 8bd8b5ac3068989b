"""Deterministic simulation testing of the chain election.

A seed draws a small swarm (3-8 antennas), a geometry, a fault schedule (loss, duplication,
delay and reordering, cuts, crashes and restarts including the base's, false suspicions,
slow motion) that ends at `quiet`, and runs the in-memory network.  The invariants of
protocol.py are checked after every event by simnet.Checker (a violation raises); liveness
is checked once faults stop: every node the base can reach agrees on one epoch within a
bounded time, and when the geometry allows a complete chain it is the greedy chain of
Section 3.2 for the true positions.

Odd seeds also tick each node the moment a timer of it is due (`SimNet(when_due=True)`),
as the real-time port does between control steps.

SWEEP_SEEDS seeds in CI (cheap: ~10 ms each; the environment variable ELECTION_DST_SEEDS sets
fewer for a quick run, e.g. under mutation testing); a hypothesis state machine explores orders
no seed draws (ELECTION_DST_EXAMPLES examples, 300 by default); planted bugs show the harness
catches what it should.
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import dataclass

import pytest
from hypothesis import Phase, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    rule,
    run_state_machine_as_test,
)

from manet_mesh.election.messages import Committed, ElectionParams, Output, Role, Vec
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.election.simnet import (
    Factory,
    Faults,
    InvariantError,
    SimNet,
    default_factory,
)

SWEEP_SEEDS = int(os.environ.get("ELECTION_DST_SEEDS", "10000"))
CHUNK = min(1_000, SWEEP_SEEDS)
EXAMPLES = int(os.environ.get("ELECTION_DST_EXAMPLES", "300"))  # state machine runs
LIVENESS_BOUND = 6.0  # [s] after faults stop: timeout + period + a round + gossip, with room


@dataclass(frozen=True)
class Case:
    params: ElectionParams
    pos: dict[str, Vec]
    vel: dict[str, Vec]
    faults: Faults
    quiet: float  # [s] every fault has ended
    delay: float  # [s]
    jitter: float  # [s]


def draw_case(seed: int) -> Case:
    """One random swarm, geometry and fault schedule; everything from `seed`."""
    rng = random.Random(seed)
    n = rng.randint(3, 8)
    ants = tuple(f"antenna-{i}" for i in range(1, n + 1))
    names = ("base", *ants, "agent")
    equal = rng.random() < 0.7
    r_max = {m: 24.0 if equal else rng.uniform(20.0, 28.0) for m in names}
    pos: dict[str, Vec] = {"base": (0.0, 0.0)}
    shape = rng.choice(("line", "line", "cloud", "gap"))
    heading, here = rng.uniform(0, 2 * math.pi), (0.0, 0.0)
    spots: list[Vec] = []
    for k in range(n):
        if shape == "cloud":
            here = (rng.uniform(-8.0 * n, 8.0 * n), rng.uniform(-8.0 * n, 8.0 * n))
        else:
            step = rng.uniform(0.45, 0.95) * 24.0 * (1.6 if shape == "gap" and k == n // 2
                                                   else 1.0)
            ang = heading + rng.uniform(-1.0, 1.0)
            here = (here[0] + step * math.cos(ang), here[1] + step * math.sin(ang))
        spots.append(here)
    rng.shuffle(spots)
    pos.update(zip(ants, spots, strict=True))
    anchor = pos[rng.choice(ants)]
    pos["agent"] = (anchor[0] + rng.uniform(-15, 15), anchor[1] + rng.uniform(-15, 15))
    quiet = rng.uniform(0.5, 3.0)
    vel: dict[str, Vec] = {}
    if rng.random() < 0.3:
        vel = {m: (rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)) for m in (*ants, "agent")}
    delay, jitter = rng.uniform(0.0, 0.02), rng.choice((0.0, rng.uniform(0.0, 0.03)))
    cuts = tuple((t0, t0 + rng.uniform(0.1, 1.0), frozenset(
        frozenset(rng.sample(names, 2)) for _ in range(rng.randint(1, 4))))
        for t0 in (rng.uniform(0, quiet - 0.1) for _ in range(rng.choice((0, 0, 1, 2)))))
    crashes = []
    for _ in range(rng.choice((0, 0, 1, 2))):
        who, t = rng.choice(names), rng.uniform(0.0, quiet)
        back = min(quiet, t + rng.uniform(0.05, 1.0)) if who == "base" or rng.random() < 0.6 \
            else None
        crashes.append((t, who, back))
    suspicions = tuple((t0, min(quiet, t0 + rng.uniform(0.1, 1.0)), rng.choice(ants))
                       for t0 in (rng.uniform(0, quiet) for _ in range(rng.choice((0, 0, 1)))))
    faults = Faults(loss=rng.choice((0.0, rng.uniform(0.0, 0.3))),
                    dup=rng.choice((0.0, rng.uniform(0.0, 0.2))), delay=delay, jitter=jitter,
                    pose_loss=rng.choice((0.0, rng.uniform(0.0, 0.3))), cuts=cuts,
                    crashes=tuple(crashes), suspicions=suspicions,
                    persist_delay=rng.choice((0.0, rng.uniform(0.0, 0.05))), until=quiet)
    params = ElectionParams(base="base", antennas=ants, agent="agent", r_max=r_max,
                            margin=rng.choice((0.0, 0.0, 2.0)), period=1.0, min_gap=0.2,
                            round_timeout=1.5, resend=0.1, fresh=0.6, gossip_period=0.5)
    return Case(params, pos, vel, faults, quiet, delay, jitter)


def expected_chain(p: ElectionParams, pos: dict[str, Vec], up: list[str]) -> tuple[str, ...]:
    """Section 3.2 steps 1-3 on true positions, with the protocol's table rule (the chosen
    antenna hears the tail: d <= r_cand) and margin; equals greedy_chain for equal radii."""
    chain: list[str] = []
    tail, rest = p.base, [a for a in p.antennas if a in up]
    while rest:
        options = [(math.dist(pos[tail], pos[a]), i, a) for i, a in enumerate(rest)]
        options = [o for o in options
                   if o[0] <= p.r_max[tail] - p.margin and o[0] <= p.r_max[o[2]]]
        if not options:
            break
        tail = min(options)[2]
        chain.append(tail)
        rest.remove(tail)
    return tuple(chain)


def run_case(seed: int, factory: Factory = default_factory, *,
             liveness: bool = True) -> SimNet:
    c = draw_case(seed)
    slack = 2 * 1.5 * (c.params.fresh + c.params.round_timeout) if c.vel else 1e-9
    net = SimNet(c.params, c.pos, seed=seed, faults=c.faults, velocities=c.vel,
                 move_until=c.quiet, factory=factory, when_due=seed % 2 == 1)
    net.checker.slack = slack
    net.run(c.quiet)
    if not liveness:
        net.run(c.quiet + LIVENESS_BOUND)
        return net
    p = c.params
    final = net.positions(c.quiet)
    up = [a for a in p.antennas if net.nodes[a] is not None]
    want = expected_chain(p, final, up)

    def settled() -> bool:
        d = net.agreed(net.reachable(net.now))
        if d is None or net.now < c.quiet + p.fresh + 0.2:
            return False
        if len(want) < len(up):
            return True
        return d.complete and d.order == want and agent_ok(d)

    def agent_ok(d: Committed) -> bool:
        if net.nodes["agent"] is None:
            return True  # a dead agent: its link is whatever was heard last
        near = [(math.dist(final["agent"], final[a]), p.rank(a), a) for a in d.order
                if math.dist(final["agent"], final[a]) <= p.r_max["agent"]]
        return not near or d.agent_link == min(near)[2]

    net.run(c.quiet + LIVENESS_BOUND, stop=settled)
    if not settled():
        d = net.agreed(net.reachable(net.now))
        raise AssertionError(f"seed {seed}: not settled {LIVENESS_BOUND} s after faults "
                             f"stopped at {c.quiet:.2f} s: want {want}, agreed {d}")
    return net


@pytest.mark.slow  # 10,000 seeds, ~100 s
@pytest.mark.parametrize("chunk", range(math.ceil(SWEEP_SEEDS / CHUNK)))
def test_seed_sweep_keeps_every_invariant_and_settles(chunk: int) -> None:
    commits = 0
    seeds = range(chunk * CHUNK, min((chunk + 1) * CHUNK, SWEEP_SEEDS))
    for seed in seeds:
        try:
            net = run_case(seed)
        except InvariantError as exc:
            raise AssertionError(f"seed {seed}: {exc}") from exc
        commits += net.checker.commits
    assert commits >= len(seeds)  # every seed commits at least once


# -- planted bugs: the harness must catch each -----------------------------------------------


class AcceptsStaleCommit(ElectionNode):
    """Adopts any commit of another epoch, even an older one than the chain it follows."""

    def _newer_commit(self, epoch: int) -> bool:
        return self.committed is None or epoch != self.committed.epoch


class ReusesEpoch(ElectionNode):
    """Starts every round in the same epoch: commits twice per epoch."""

    def _next_epoch(self) -> int:
        return max(self.seen, 1)


class ForgetsPersistedEpoch(ElectionNode):
    """A restarted base starts from epoch 0 again."""

    def __init__(self, name: str, role: Role, *, params: ElectionParams,
                 persisted_epoch: int = 0) -> None:
        super().__init__(name, role, params=params, persisted_epoch=0)


class SendsBeforePersisted(ElectionNode):
    """Starts the walk without waiting for the epoch to be durable."""

    def _start(self, now: float, reason: str, out: Output) -> None:
        super()._start(now, reason, out)
        assert self.round is not None
        out.extend(self.persisted(self.round.epoch, now))


class IgnoresRange(ElectionNode):
    """Walk tails ignore the margin, and the base does not recheck the links."""

    def __init__(self, name: str, role: Role, *, params: ElectionParams,
                 persisted_epoch: int = 0) -> None:
        from dataclasses import replace

        super().__init__(name, role, params=replace(params, margin=-5.0),
                         persisted_epoch=persisted_epoch)


class DueAtOnce(ElectionNode):
    """Says a timer is due right away, always: a port ticking when due would spin."""

    def next_due(self) -> float:
        return min(super().next_due(), 0.0)


def bug(cls: type[ElectionNode]) -> Factory:
    def make(name: str, role: Role, params: ElectionParams, epoch: int) -> ElectionNode:
        return cls(name, role, params=params, persisted_epoch=epoch)
    return make


@pytest.mark.parametrize(("cls", "rule"), [
    (AcceptsStaleCommit, "I4"), (ReusesEpoch, "I3"), (ForgetsPersistedEpoch, "I3"),
    (SendsBeforePersisted, "I2"), (IgnoresRange, "I5"), (DueAtOnce, "I7")])
def test_harness_catches_a_planted_bug(cls: type[ElectionNode], rule: str) -> None:
    for seed in range(3000):
        try:
            run_case(seed, bug(cls), liveness=False)
        except InvariantError as exc:
            assert str(exc).startswith(rule), exc
            return
    pytest.fail(f"{cls.__name__}: no seed of 3000 broke an invariant")


# -- hypothesis: arbitrary delivery orders, drops, duplicates, crashes ----------------------


class ElectionMachine(RuleBasedStateMachine):
    """The adversary picks every delivery; time only moves when it ticks."""

    net: SimNet
    factory: Factory = staticmethod(default_factory)

    @initialize(n=st.integers(2, 5), seed=st.integers(0, 2**16), margin=st.sampled_from(
        (0.0, 2.0)))
    def build(self, n: int, seed: int, margin: float) -> None:
        rng = random.Random(seed)
        ants = tuple(f"antenna-{i}" for i in range(1, n + 1))
        names = ("base", *ants, "agent")
        pos: dict[str, Vec] = {"base": (0.0, 0.0)}
        for i, a in enumerate(rng.sample(ants, n)):
            pos[a] = (18.0 * (i + 1) + rng.uniform(-6, 6), rng.uniform(-8, 8))
        pos["agent"] = (18.0 * n + 10.0, 0.0)
        params = ElectionParams(base="base", antennas=ants, agent="agent",
                                r_max={m: 24.0 for m in names}, margin=margin, fresh=0.6,
                                round_timeout=1.5, gossip_period=0.5)
        self.net = SimNet(params, pos, seed=seed, manual=True, factory=self.factory)
        self.net.checker.slack = math.inf  # `move` teleports: only judged lengths can be checked
        self.t = 0.0
        self.net.tick_all(0.0)

    @rule(dt=st.sampled_from((0.05, 0.1, 0.3, 1.0, 2.0)))
    def tick(self, dt: float) -> None:
        self.t += dt
        self.net.now = self.t
        self.net.tick_all(self.t)

    @rule(i=st.integers(0, 10_000), keep=st.booleans())
    def deliver(self, i: int, keep: bool) -> None:
        fl = self.net.inflight
        if fl:
            dst, msg = fl[i % len(fl)] if keep else fl.pop(i % len(fl))
            self.net.deliver(dst, msg)  # keep: a duplicate stays in flight

    @rule(upto=st.integers(1, 200))
    def deliver_in_order(self, upto: int) -> None:
        """Progress: the oldest messages, in order (replies join the end of the queue)."""
        for _ in range(min(upto, len(self.net.inflight))):
            self.net.deliver(*self.net.inflight.pop(0))
        if self.net.writes:
            self.net.persist(*self.net.writes.pop(0))

    @rule(upto=st.integers(1, 50))
    def deliver_newest_first(self, upto: int) -> None:
        """Reordering at its worst: the latest messages overtake everything in flight."""
        for _ in range(min(upto, len(self.net.inflight))):
            self.net.deliver(*self.net.inflight.pop())

    @rule(i=st.integers(0, 10_000))
    def drop(self, i: int) -> None:
        if self.net.inflight:
            self.net.inflight.pop(i % len(self.net.inflight))

    @rule(i=st.integers(0, 10_000))
    def persist(self, i: int) -> None:
        if self.net.writes:
            self.net.persist(*self.net.writes.pop(i % len(self.net.writes)))

    @rule(i=st.integers(0, 10_000), back=st.booleans())
    def crash(self, i: int, back: bool) -> None:
        name = self.net.names[i % len(self.net.names)]
        self.net.crash(name)
        if back:
            self.net.restart(name)

    @rule(i=st.integers(0, 10_000), dx=st.floats(-10, 10), dy=st.floats(-10, 10))
    def move(self, i: int, dx: float, dy: float) -> None:
        name = self.net.names[i % len(self.net.names)]
        x, y = self.net.start[name]
        self.net.start[name] = (x + dx, y + dy)

    @invariant()
    def bounded(self) -> None:
        assert len(self.net.inflight) < 20_000

    def teardown(self) -> None:
        """Liveness: restart everyone, deliver everything, tick; the swarm must agree."""
        net = getattr(self, "net", None)
        if net is None:
            return
        for name in net.names:
            net.restart(name)
        for _ in range(60):  # bounded: 60 ticks of 0.1 s
            for _ in range(10_000):
                if net.writes:
                    net.persist(*net.writes.pop(0))
                elif net.inflight:
                    net.deliver(*net.inflight.pop(0))
                else:
                    break
            if net.agreed(net.reachable(self.t)) is not None and self.t > 2.0:
                return
            self.t += 0.1
            net.now = self.t
            net.tick_all(self.t)
        raise AssertionError("no agreement 6 s after faults stopped")


TestElectionMachine = ElectionMachine.TestCase
TestElectionMachine.settings = settings(max_examples=EXAMPLES, stateful_step_count=60,
                                        deadline=None)
# slow: 300 examples x 60 steps, ~25 s
TestElectionMachine.pytestmark = [pytest.mark.slow]  # type: ignore[attr-defined]


class StaleCommitMachine(ElectionMachine):
    factory = staticmethod(bug(AcceptsStaleCommit))


def test_the_state_machine_catches_a_planted_bug_too() -> None:
    with pytest.raises(InvariantError, match="I4"):
        run_state_machine_as_test(StaleCommitMachine, settings=settings(
            max_examples=300, stateful_step_count=60, deadline=None, database=None,
            phases=[Phase.generate], derandomize=True))

