"""The Trickle timer (election/trickle.py) and how the election core uses it."""

from __future__ import annotations

import itertools
import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from manet_mesh.election.messages import Commit, Committed, ElectionParams, Heard
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.election.simnet import SimNet
from manet_mesh.election.trickle import Trickle


def trickle(i_min: float = 1.0, doublings: int = 2, k: int = 2) -> Trickle:
    return Trickle.for_node("antenna-1", i_min, doublings, k)


def run(t: Trickle, until: float, step: float, heard_per_step: int = 0,
        needed: bool = False) -> list[float]:
    """Tick every `step` up to `until`; the times it transmits."""
    sent, now = [], 0.0
    while now < until:
        for _ in range(heard_per_step):
            t.consistent()
        if t.tick(now, needed):
            sent.append(now)
        assert t.due() > now  # the core's I7: never due at the tick that just ran
        now += step
    return sent


@settings(max_examples=200, deadline=None)
@given(i_min=st.floats(0.05, 2.0), doublings=st.integers(0, 4), seed=st.text(max_size=8),
       events=st.lists(st.tuples(st.floats(0.0, 40.0), st.sampled_from("cis")), max_size=30))
def test_intervals_stay_within_bounds_and_points_in_their_second_half(
        i_min: float, doublings: int, seed: str, events: list[tuple[float, str]]) -> None:
    t = Trickle.for_node(seed, i_min, doublings, 1)
    t.start(0.0)
    for now, what in sorted(events):
        t.tick(now)
        if what == "c":
            t.consistent()
        elif what == "i":
            t.inconsistent(now)
        else:
            t.start(now)
        assert i_min - 1e-12 <= t.interval <= i_min * 2 ** doublings + 1e-12
        begin = t.end - t.interval
        if math.isfinite(t.point):
            assert begin + t.interval / 2 - 1e-9 <= t.point < t.end


def test_the_interval_doubles_up_to_its_maximum_and_repeats_spread_out() -> None:
    t = trickle(1.0, 2, 2)
    t.start(0.0)
    sent = run(t, 30.0, 0.01)
    gaps = [b - a for a, b in itertools.pairwise(sent)]
    assert t.interval == 4.0
    assert len(sent) == pytest.approx(2 + 30 / 4, abs=2)  # 1 s, 2 s, then every 4 s
    assert all(g <= 2 * 4.0 for g in gaps)  # within two intervals, whatever the draws


def test_heard_repeats_suppress_unless_a_neighbour_still_needs_it() -> None:
    t = trickle(1.0, 2, 2)
    t.start(0.0)
    assert run(t, 20.0, 0.05, heard_per_step=1) == []  # two neighbours repeat first: silent
    u = trickle(1.0, 2, 2)
    u.start(0.0)
    sent = run(u, 20.0, 0.05, heard_per_step=1, needed=True)
    assert len(sent) >= 18 and u.interval == 1.0  # as often as the fixed gossip, no longer


def test_an_inconsistency_brings_a_repeat_within_i_min() -> None:
    for seed in range(50):
        t = Trickle.for_node(f"n{seed}", 1.0, 3, 1)
        t.start(0.0)
        run(t, 20.0, 0.05)  # the interval grew to its maximum
        assert t.interval == 8.0
        rng = random.Random(seed)
        at = 20.0 + rng.uniform(0.0, 8.0)
        t.tick(at)
        t.inconsistent(at)
        sent = [now for now in (at + 0.01 * i for i in range(1, 101)) if t.tick(now)]
        assert sent and sent[0] <= at + 1.0 + 1e-9


def test_an_inconsistency_after_the_point_at_i_min_still_repeats_within_i_min() -> None:
    """RFC 6206 would wait for the next interval's point, up to 3 I_min away: a neighbour
    that came into range just after the point heard the chain that late."""
    checked = 0
    for seed in range(50):
        t = Trickle.for_node(f"n{seed}", 1.0, 2, 1)
        t.start(0.0)
        now = 0.0
        while not t.tick(now):
            now += 0.001
        if t.interval != 1.0:
            continue  # the point fell within a tick of the interval's end
        assert math.isinf(t.point)
        t.inconsistent(now + 0.001)
        assert t.point <= now + 0.001 + 1.0  # a repeat is drawn, not only the interval end
        checked += 1
    assert checked >= 45


def test_an_inconsistency_at_i_min_keeps_a_pending_point() -> None:
    """RFC 6206: at I = I_min a reset changes nothing, so a stream of inconsistencies (a
    neighbour flickering at the edge of range) cannot postpone the repeat for ever."""
    t = trickle(1.0, 2, 1)
    t.start(0.0)
    point = t.point
    for now in (0.1, 0.2, 0.3, 0.4):
        t.inconsistent(now)
    assert t.point == point


def test_the_same_name_draws_the_same_points() -> None:
    a, b = trickle(), trickle()
    a.start(0.0)
    b.start(0.0)
    assert run(a, 30.0, 0.01) == run(b, 30.0, 0.01)


@pytest.mark.parametrize(("i_min", "doublings", "k"), [(0.0, 2, 1), (1.0, -1, 1),
                                                        (1.0, 2, 0)])
def test_bad_parameters_are_refused_by_name(i_min: float, doublings: int, k: int) -> None:
    with pytest.raises(ValueError, match="trickle"):
        Trickle.for_node("x", i_min, doublings, k)


# -- in the core ---------------------------------------------------------------------------

R = 24.0  # [m]


def line_params(n: int, **kw: float) -> ElectionParams:
    ants = tuple(f"antenna-{i}" for i in range(1, n + 1))
    names = ("base", *ants, "agent")
    return ElectionParams(base="base", antennas=ants, agent="agent",
                          r_max=dict.fromkeys(names, R), **kw)  # type: ignore[arg-type]


def line(n: int, spacing: float = 18.0) -> dict[str, tuple[float, float]]:
    names = ["base", *(f"antenna-{i}" for i in range(1, n + 1)), "agent"]
    return {m: (i * spacing, 0.0) for i, m in enumerate(names)}


def test_a_quiet_chain_repeats_far_less_than_once_a_period_per_node() -> None:
    """The old fixed gossip sent n + 2 repeats every `gossip_period`; with Trickle the quiet
    chain's repeats fall to well under half of that, and every node still follows it."""
    n = 8
    p = line_params(n, period=1000.0, gossip_period=1.0)  # no round after the first
    net = SimNet(p, line(n), seed=3, tick=0.1)
    net.run(5.0)
    before = net.sent
    net.run(45.0)
    repeats = net.sent - before
    assert net.agreed(net.reachable(net.now)) is not None
    assert repeats < 0.4 * (n + 2) * 40.0
    assert repeats > 0  # ... but not silent


def test_a_node_that_comes_into_range_after_the_flood_hears_the_chain_within_i_min() -> None:
    n = 3
    p = line_params(n, period=1000.0, gossip_period=1.0)
    pos = line(n)
    pos["antenna-3"] = (500.0, 0.0)  # far away: left out of the flood
    net = SimNet(p, pos, seed=5, tick=0.1)
    net.run(30.0)  # the others' intervals grew to 4 s
    far = net.nodes["antenna-3"]
    assert far is not None and far.committed is None
    net.start["antenna-3"] = (3 * 18.0, 0.0)
    net.run(30.0 + 1.0 + 0.2)  # heard at the next tick, a repeat within I_min = 1 s
    assert far.committed is not None


def test_a_quick_restart_is_told_the_chain_within_i_min() -> None:
    """A restart quicker than `fresh` and than liveliness's notice leaves the neighbour
    table and the live set as they were; the new incarnation still hears the chain."""
    n = 3
    p = line_params(n, period=1000.0, gossip_period=1.0, fresh=1.0)
    net = SimNet(p, line(n), seed=7, tick=0.1, detect=0.5)
    net.run(30.0)
    net.crash("antenna-2")
    net.run(30.15)
    net.restart("antenna-2")
    node = net.nodes["antenna-2"]
    assert node is not None and node.committed is None
    net.run(30.15 + 1.0 + 0.2)
    assert node.committed is not None


def test_an_older_commit_heard_brings_a_repeat_within_i_min() -> None:
    p = line_params(2, gossip_period=1.0, resend=0.1)
    pos = line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    new = Committed(2, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    old = Committed(1, ("antenna-1",), None, False, unchained=("antenna-2",), links=(18.0,))
    table = {m: Heard(pos[m], 0.0) for m in ("base", "antenna-2")}  # in range (18 m)
    a1.on_message(new.to_message("base"), 0.0)
    now = 0.0
    while now < 20.0:  # grow the interval; everyone heard repeating the same epoch
        now += 0.1
        for m in ("base", "antenna-2"):
            a1.on_message(Commit(m, None, 2, new.order, new.agent_link, True, False, (),
                                 new.links, 0.0), now)
        a1.on_tick(now, pos["antenna-1"], {m: Heard(h.pos, now) for m, h in table.items()},
                   frozenset(pos))
    assert a1._trickle.interval == 4.0
    a1.on_message(old.to_message("antenna-2"), now)  # antenna-2 went back: it lags
    sent: list[Commit] = []
    while not sent:
        now += 0.05
        out = a1.on_tick(now, pos["antenna-1"], {m: Heard(h.pos, now) for m, h in
                                                  table.items()}, frozenset(pos))
        sent = [m for m in out.messages if isinstance(m, Commit)]
    assert sent[0].epoch == 2 and now <= 20.0 + 1.0 + 0.1


def test_a_neighbour_never_heard_with_the_chain_keeps_the_repeats_at_i_min() -> None:
    """Two neighbours repeat the chain at every tick (enough to suppress), a third is heard
    but never with the chain (it lost the flood): the node repeats at least once per I_min
    and its interval does not grow."""
    p = line_params(2, gossip_period=1.0, resend=0.1)
    pos = line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    new = Committed(2, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    a1.on_message(new.to_message("base"), 0.0)
    heard = {"base": pos["base"], "antenna-2": pos["antenna-2"], "agent": (18.0, 10.0)}
    now, sent = 0.0, []
    while now < 20.0:
        now += 0.1
        for m in ("base", "antenna-2"):
            a1.on_message(Commit(m, None, 2, new.order, new.agent_link, True, False, (),
                                 new.links, 0.0), now)
        out = a1.on_tick(now, pos["antenna-1"], {m: Heard(q, now) for m, q in heard.items()},
                         frozenset(pos))
        sent += [now for m in out.messages if isinstance(m, Commit)]
    assert a1._trickle.interval == 1.0
    assert len(sent) >= 18


def test_a_node_process_tells_its_election_of_a_new_incarnation(tmp_path: Path) -> None:
    """The node process's side of `on_peer_restart`: the liveliness token of a second
    incarnation of a name is a restart; the first token of a name and a repeat are not."""
    from manet_mesh.scenario import load_scenario
    from manet_mesh.swarm.bus import Inbound
    from manet_mesh.swarm.inmemory import InMemorySwarm

    with InMemorySwarm(load_scenario("two-walls"), tmp_path,
                       {"clock": "lockstep", "chain": "election"}) as sw:
        proc = sw.procs["antenna-1"]
        assert proc.election is not None
        told: list[str] = []
        proc.election.node.on_peer_restart = (  # type: ignore[method-assign]
            lambda name, now: told.append(name))
        keys = proc.tr.keys
        for inc in ("first", "first", "second"):
            proc.handle(Inbound("alive", keys.alive("antenna-2", inc), b""))
        proc.handle(Inbound("alive", keys.alive("antenna-3", "only"), b""))
    assert told == ["antenna-2"]
