"""The chain election node by node, and its equality with Section 3.2 when nothing is lost."""

from __future__ import annotations

import dataclasses
import math
import random
from typing import Any

import numpy as np
import pytest

from manet_mesh.election import knowledge as kn
from manet_mesh.election.messages import (
    Ack,
    Committed,
    ElectionParams,
    Heard,
    Message,
    Output,
    PersistEpoch,
    Role,
    Token,
    Vec,
)
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.election.simnet import Faults, SimNet
from manet_mesh.network.chain import greedy_chain
from manet_mesh.supervisor import Supervisor

R = 24.0


def params(n: int, **kw: Any) -> ElectionParams:
    ants = tuple(f"antenna-{i}" for i in range(1, n + 1))
    p = ElectionParams(base="base", antennas=ants, agent="agent",
                       r_max={m: R for m in ("base", *ants, "agent")})
    return dataclasses.replace(p, **kw)


def line(n: int, step: float = 18.0) -> dict[str, Vec]:
    pos: dict[str, Vec] = {"base": (0.0, 0.0), "agent": (step * n + 8.0, 0.0)}
    pos.update({f"antenna-{i}": (step * i, 0.0) for i in range(1, n + 1)})
    return pos


def table(pos: dict[str, Vec], me: str, t: float) -> dict[str, Heard]:
    return {m: Heard(p, t) for m, p in pos.items()
            if m != me and math.dist(p, pos[me]) <= R}


# -- one node at a time ----------------------------------------------------------------------


def test_base_sends_nothing_of_an_epoch_before_it_is_persisted() -> None:
    p, pos = params(2), line(2)
    base = ElectionNode("base", "base", params=p)
    out = base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))
    assert out.effects == [PersistEpoch(1)] and out.messages == []
    out = base.on_tick(0.05, pos["base"], table(pos, "base", 0.05), frozenset(pos))
    assert out.messages == [] and out.effects == []  # still waiting for the write
    out = base.persisted(1, 0.1)
    assert [type(m) for m in out.messages] == [Token]
    tok = out.messages[0]
    assert isinstance(tok, Token) and tok.to == "antenna-1" and tok.epoch == 1


def test_a_restarted_base_starts_above_its_persisted_epoch() -> None:
    p, pos = params(2), line(2)
    base = ElectionNode("base", "base", params=p, persisted_epoch=41)
    out = base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))
    assert out.effects == [PersistEpoch(42)]


def _token(epoch: int, src: str = "base", to: str = "antenna-1") -> Token:
    return Token(src, to, epoch, ("antenna-1", "antenna-2"), (to,), (18.0,), ())


def test_round_traffic_of_an_older_epoch_is_rejected_and_duplicates_only_acked() -> None:
    p, pos = params(2), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    first = a1.on_message(_token(5), 0.01)
    assert isinstance(first.messages[0], Ack)
    assert isinstance(first.messages[1], Token) and first.messages[1].to == "antenna-2"
    again = a1.on_message(_token(5), 0.02)
    assert again.messages == [Ack("antenna-1", "base", 5, "token")]
    assert a1.on_message(_token(4), 0.03).messages == []  # stale: not even acknowledged
    assert a1.seen == 5
    assert a1.on_message(_token(5, to="antenna-2"), 0.04).messages == []  # overheard


def test_commits_are_idempotent_and_never_go_back() -> None:
    p = params(2)
    a2 = ElectionNode("antenna-2", "antenna", params=p)
    c3 = Committed(3, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    out = a2.on_message(c3.to_message("antenna-1"), 0.0)
    assert out.decision == c3 and out.messages == [c3.to_message("antenna-2")]  # flooded once
    assert a2.on_message(c3.to_message("base"), 0.1) == Output()
    c2 = dataclasses.replace(c3, epoch=2, order=("antenna-2",))
    assert a2.on_message(c2.to_message("base"), 0.2) == Output()
    assert a2.committed == c3 and a2.chained and a2.status(0.2) == "cut off"  # hears nobody
    c4 = dataclasses.replace(c3, epoch=4, order=("antenna-1",), unchained=("antenna-2",))
    assert a2.on_message(c4.to_message("base"), 0.3).decision == c4
    assert a2.chained is False and a2.status(0.3) == "unchained"  # the controller: rejoin


def test_resends_until_acknowledged_and_bounded() -> None:
    p, pos = params(2, resend=0.1, max_resends=3), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    a1.on_message(_token(1), 0.0)
    sent = []
    for k in range(1, 10):
        t = 0.1 * k
        sent += a1.on_tick(t, pos["antenna-1"], table(pos, "antenna-1", t),
                           frozenset(pos)).messages
    assert [m.to for m in sent if isinstance(m, Token)] == ["antenna-2"] * 3
    a1.on_message(_token(2), 1.0)
    a1.on_message(Ack("antenna-2", "antenna-1", 2, "token"), 1.01)
    out = a1.on_tick(1.5, pos["antenna-1"], table(pos, "antenna-1", 1.5), frozenset(pos))
    assert not [m for m in out.messages if isinstance(m, Token)]


def test_next_due_names_the_resend_and_nothing_fires_before_it() -> None:
    p, pos = params(2, resend=0.1, gossip_period=1.0), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)

    def tick(t: float) -> Output:
        return a1.on_tick(t, pos["antenna-1"], table(pos, "antenna-1", t), frozenset(pos))

    tick(0.0)
    assert a1.next_due() == math.inf  # no hop pending, no chain to gossip
    a1.on_message(_token(1), 0.02)
    assert a1.next_due() == pytest.approx(0.12)
    assert not tick(0.119).messages  # before it: nothing
    out = tick(0.12)
    assert [m.to for m in out.messages if isinstance(m, Token)] == ["antenna-2"]
    assert a1.next_due() == pytest.approx(0.22)
    a1.on_message(Ack("antenna-2", "antenna-1", 1, "token"), 0.15)
    assert a1.next_due() == math.inf


def test_next_due_at_the_base_follows_its_rounds() -> None:
    p, pos = params(2, period=1.0, min_gap=0.2, round_timeout=1.5), line(2)
    base = ElectionNode("base", "base", params=p)
    assert base.next_due() == -math.inf  # never ticked: tick now
    base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))
    assert base.round is not None and base.next_due() == pytest.approx(1.5)  # its timeout
    net = net_for(pos, 2, period=1.0, min_gap=0.2)
    net.run(0.5)
    b = base_of(net)
    assert b.round is None and b.committed is not None
    assert b.next_due() == pytest.approx(min(b._last_start + 1.0, b._gossip_due))
    assert b.next_due() > net.now  # nothing overdue between the ticks


def test_knowledge_ignores_stale_entries_and_ties_go_to_the_lower_index() -> None:
    p = params(3, fresh=1.0)
    view = kn.View(10.0, (0.0, 0.0), {"antenna-1": Heard((3.0, 4.0), 9.0),
                                      "antenna-2": Heard((1.0, 0.0), 5.0),
                                      "antenna-3": Heard((0.0, 5.0), 9.5)}, frozenset())
    assert kn.distance_to(p, view, "antenna-1", 10.0) == pytest.approx(5.0)
    assert kn.distance_to(p, view, "antenna-2", 10.0) is None
    rank = {a: i for i, a in enumerate(p.antennas)}
    assert kn.pick_next(p, rank, "base", view, p.antennas, (), 10.0, p.margin) == ("antenna-1", 5.0)


# -- small swarms in the simulated network ---------------------------------------------------


def net_for(pos: dict[str, Vec], n: int, **kw: float) -> SimNet:
    return SimNet(params(n, **kw), pos, seed=0, faults=Faults(delay=0.005), tick=0.05)


def base_of(net: SimNet) -> ElectionNode:
    node = net.nodes["base"]
    assert node is not None
    return node


def test_a_lost_middle_antenna_starts_a_round_that_drops_it() -> None:
    pos = line(4, 11.0)  # every antenna within range of the next but one
    net = net_for(pos, 4)
    net.run(0.5)
    assert base_of(net).committed == net.agreed(set(net.names))
    net.crash("antenna-2")
    net.run(1.2)
    d = net.agreed(net.reachable(net.now))
    assert d is not None and d.order == ("antenna-1", "antenna-3", "antenna-4") and d.complete
    t_new = next(t for t, n, c in net.decisions if n == "base" and "antenna-2" not in c.order)
    assert t_new < 0.5 + 0.2 + 0.2  # detection + one round, well inside the period


def test_incomplete_round_keeps_a_connected_previous_chain() -> None:
    pos: dict[str, Vec] = {"base": (0.0, 0.0), "antenna-1": (18.0, 0.0),
                           "antenna-2": (34.0, 0.0), "antenna-3": (34.0, 12.0),
                           "antenna-4": (200.0, 0.0),  # alive but out of everyone's range
                           "agent": (40.0, 3.0)}
    net = net_for(pos, 4)
    net.run(0.5)
    d = base_of(net).committed
    assert d is not None and not d.complete and d.order == ("antenna-1", "antenna-2",
                                                            "antenna-3")
    assert d.unchained == ("antenna-4",) and d.agent_link == "antenna-2"
    net.start["antenna-3"], net.start["agent"] = (30.0, 6.0), (31.0, 9.0)
    net.run(2.5)  # the walk now goes 1, 3, 2 but is incomplete: the old chain holds
    d2 = base_of(net).committed
    assert d2 is not None and d2.order == d.order and d2.kept and d2.epoch > d.epoch
    assert d2.agent_link == "antenna-3"  # step 4 on the kept chain


def test_incomplete_round_replaces_a_broken_previous_chain_and_says_who_is_out() -> None:
    pos = line(4)
    net = net_for(pos, 4)
    net.run(0.5)
    assert base_of(net).committed is not None
    net.start["antenna-4"] = (200.0, 0.0)
    net.start["antenna-3"] = (36.0, 10.0)
    net.run(3.0)
    d = base_of(net).committed
    assert d is not None and d.order == ("antenna-1", "antenna-2", "antenna-3")
    assert d.unchained == ("antenna-4",) and not d.complete and not d.kept
    a4 = net.nodes["antenna-4"]
    assert a4 is not None and a4.committed is not None and a4.committed.epoch < d.epoch
    assert a4.status(net.now) == "cut off"  # the flood cannot reach it: it rejoins anyway
    a3 = net.nodes["antenna-3"]
    assert a3 is not None and a3.status(net.now) == "chained"


def test_a_stretched_link_is_reported_and_starts_a_round() -> None:
    net = net_for(line(3), 3, period=100.0, stretch_margin=3.0)
    net.run(0.5)
    assert base_of(net).seen == 1
    net.start["antenna-3"] = (58.0, 0.0)  # 22 m from antenna-2: beyond 24 - 3
    net.run(1.5)
    started = [d for t, n, k, d in net.log if k == "round_started"]
    assert any("stretched link antenna-2-antenna-3" in d for d in started), started
    assert base_of(net).seen >= 2  # a round ran although the period is 100 s


class Stalled(ElectionNode):
    """Answers nothing before t = 1 s (its poses are still heard: it looks alive)."""

    def on_message(self, msg: Message, now: float) -> Output:
        return Output() if now < 1.0 else super().on_message(msg, now)


def test_a_lost_token_times_out_and_the_round_is_retried_with_a_higher_epoch() -> None:
    def make(name: str, role: Role, p: ElectionParams, epoch: int) -> ElectionNode:
        cls = Stalled if name == "antenna-2" else ElectionNode
        return cls(name, role, params=p, persisted_epoch=epoch)

    net = SimNet(params(3, round_timeout=0.6, max_resends=2), line(3), seed=0, tick=0.05,
                 faults=Faults(delay=0.005), factory=make)
    net.run(3.0)
    aborted = [(t, d) for t, n, k, d in net.log if k == "round_aborted"]
    assert aborted and "timeout" in aborted[0][1] and aborted[0][0] == pytest.approx(0.6)
    d = base_of(net).committed
    assert d is not None and d.complete and d.epoch >= 2
    assert all(c.epoch >= 2 for _, _, c in net.decisions)  # nothing of the lost round


# -- Section 3.2 when nothing is lost --------------------------------------------------------


def _geometry(rng: random.Random, n: int) -> dict[str, Vec]:
    pos: dict[str, Vec] = {"base": (0.0, 0.0)}
    here, heading = (0.0, 0.0), rng.uniform(0, 2 * math.pi)
    spots = []
    for _ in range(n):
        if rng.random() < 0.1:
            here = (rng.uniform(-60, 60), rng.uniform(-60, 60))
        else:
            step, ang = rng.uniform(5.0, 23.0), heading + rng.uniform(-1.2, 1.2)
            here = (here[0] + step * math.cos(ang), here[1] + step * math.sin(ang))
        spots.append(here)
    rng.shuffle(spots)
    pos.update({f"antenna-{i}": s for i, s in enumerate(spots, 1)})
    a = rng.choice(spots)
    pos["agent"] = (a[0] + rng.uniform(-20, 20), a[1] + rng.uniform(-20, 20))
    return pos


def _array(pos: dict[str, Vec], n: int) -> np.ndarray:
    names = ["base", *(f"antenna-{i}" for i in range(1, n + 1)), "agent"]
    return np.array([pos[m] for m in names], dtype=np.float64)


@pytest.mark.parametrize("chunk", range(4))
def test_no_loss_static_rounds_equal_the_supervisor(chunk: int) -> None:
    """Random geometries, a few moves and losses of antennas between rounds; zero delay.

    Two documented differences (docs/election.md): with no chained antenna in the agent's
    range the supervisor still names the closest one, the protocol keeps the previous link
    (or none); when every antenna of the previous chain is lost and the walk is incomplete,
    the supervisor keeps an empty chain, the protocol commits the partial walk.
    """
    checked = complete = 0
    for seed in range(chunk * 100, (chunk + 1) * 100):
        rng = random.Random(seed)
        n = rng.randint(2, 9)
        pos = _geometry(rng, n)
        p = params(n, period=1.0, fresh=0.3)
        net = SimNet(p, pos, seed=seed, tick=0.1, detect=0.01)
        sup = Supervisor(np.full(n + 2, R))
        for k in range(4):
            if k:
                for a in rng.sample(p.antennas, rng.randint(1, n)):
                    x, y = net.start[a]
                    net.start[a] = (x + rng.uniform(-10, 10), y + rng.uniform(-10, 10))
                if rng.random() < 0.3 and sum(v is not None for v in net.nodes.values()) > 3:
                    net.crash(rng.choice([a for a in p.antennas if net.nodes[a] is not None]))
                for t in net.tables.values():
                    t.clear()
            net.run(k + 0.95)
            now = net.positions(net.now)
            up = tuple(i for i in range(1, n + 1) if net.nodes[f"antenna-{i}"] is not None)
            prev = base_of(net).committed
            before = sup.view
            view, _ = sup.update(_array(now, n), up)
            got = base_of(net).committed
            assert got is not None
            want = tuple(f"antenna-{i}" for i in view.order)
            fresh = greedy_chain(_array(now, n), np.full(n + 2, R), up)
            prev_alive = [] if before is None else [i for i in before.order if i in up]
            if len(fresh) < len(up) and before is not None and not prev_alive:
                want = tuple(f"antenna-{i}" for i in fresh)  # difference 2
                sup.view = dataclasses.replace(view, order=fresh)
            assert got.order == want, (seed, k)
            if got.complete:
                complete += 1
                assert got.order == tuple(f"antenna-{i}" for i in fresh)
            heard = [a for a in got.order if math.dist(now[a], now["agent"]) <= R]
            if heard:
                assert got.agent_link == (None if view.agent_link is None
                                          else f"antenna-{view.agent_link}"), (seed, k)
            else:  # difference 1
                assert got.agent_link in (None, prev.agent_link if prev else None)
            assert net.agreed(net.reachable(net.now)) == got
            checked += 1
    assert checked == 400 and 100 < complete < 350, complete
