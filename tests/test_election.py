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
    AgentSeen,
    Commit,
    Committed,
    ElectionParams,
    Heard,
    Message,
    Output,
    PersistEpoch,
    Probe,
    Report,
    Role,
    Stretched,
    Token,
    Vec,
)
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.election.simnet import Faults, SimNet
from manet_mesh.network.chain import greedy_chain
from manet_mesh.supervisor import Supervisor

R = 24.0


def _notes(out: Output) -> list[tuple[str, str]]:
    """The protocol's log notes as (kind, detail) pairs."""
    return [e.pair() for e in out.events]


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



class DecisiveFailure(ElectionNode):
    """Its first hop given up decides the round and a new one begins (as the base's Probe
    given up can), which forgets the round's other hops."""

    def _hop_failed(self, msg: Any, now: float, out: Output) -> None:
        self._advance(self.seen + 1, now, out)


def test_a_hop_given_up_that_ends_its_round_leaves_the_rounds_other_hops_alone() -> None:
    """Two hops exhausted at the same tick, the first of which ends the round: the second is
    neither given up nor sent again (it raised KeyError at the base, a Probe and a Token of
    one round both unanswered on a 90 % lossy radio: a random sweep's zigzag run)."""
    p, pos = params(2, resend=0.1, max_resends=1), line(2)
    a1 = DecisiveFailure("antenna-1", "antenna", params=p)

    def tick(t: float) -> Output:
        return a1.on_tick(t, pos["antenna-1"], table(pos, "antenna-1", t), frozenset(pos))

    tick(0.0)
    a1.on_message(_token(1), 0.0)  # forwarded to antenna-2: the hop "token"
    a1._send(Report("antenna-1", "base", 1, "walk", ("antenna-1",), (18.0,), (), True), 0.0,
             Output())  # and a second hop of the round, due with it
    assert len(tick(0.1).messages) == 2  # both sent again: their last try
    out = tick(0.2)
    assert [k for k, _ in _notes(out)] == ["hop_abandoned"]
    assert not [m for m in out.messages if getattr(m, "epoch", None) == 1]
    assert a1.seen == 2 and a1.next_due() == math.inf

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
    assert b.next_due() == pytest.approx(min(b._last_start + 1.0, b._repeat_due,
                                            b._trickle.due()))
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


def stalled_antenna_2(name: str, role: Role, p: ElectionParams, epoch: int) -> ElectionNode:
    cls = Stalled if name == "antenna-2" else ElectionNode
    return cls(name, role, params=p, persisted_epoch=epoch)


def test_a_lost_token_times_out_and_the_round_is_retried_with_a_higher_epoch() -> None:
    # resends outlast the timeout: the hop is not given up before the round is
    net = SimNet(params(3, round_timeout=0.6, max_resends=20), line(3), seed=0, tick=0.05,
                 faults=Faults(delay=0.005), factory=stalled_antenna_2)
    net.run(3.0)
    aborted = [(t, d) for t, n, k, d in net.log if k == "round_aborted"]
    assert aborted and "timeout" in aborted[0][1] and aborted[0][0] == pytest.approx(0.6)
    d = base_of(net).committed
    assert d is not None and d.complete and d.epoch >= 2
    assert all(c.epoch >= 2 for _, _, c in net.decisions)  # nothing of the lost round


def test_a_token_given_up_ends_the_walk_before_the_round_times_out() -> None:
    net = SimNet(params(3, round_timeout=2.0, max_resends=2), line(3), seed=0, tick=0.05,
                 faults=Faults(delay=0.005), factory=stalled_antenna_2)
    net.run(3.0)
    assert not [d for _, _, k, d in net.log if k == "round_aborted"]
    given_up = [(t, n) for t, n, k, d in net.log if k == "hop_abandoned"]
    assert given_up and given_up[0][1] == "antenna-1" and given_up[0][0] < 1.0
    first = net.decisions[0][2]  # antenna-1 reported the walk back: the partial chain
    assert first.epoch == 1 and first.order == ("antenna-1",) and not first.complete
    d = base_of(net).committed
    assert d is not None and d.complete and d.epoch >= 2  # once antenna-2 answers


def _unanswered(node: ElectionNode, msg: Message, now: float, pos: dict[str, Vec]
                ) -> list[Message]:
    """What `node` sends after `msg` while nobody acknowledges anything, until it stops."""
    sent: list[Message] = [m for m in node.on_message(msg, now).messages
                           if not isinstance(m, Ack)]
    t = now
    for _ in range(40):
        t += 0.05
        sent += node.on_tick(t, pos[node.name], table(pos, node.name, t), frozenset(pos)).messages
    return [m for m in sent if not isinstance(m, Commit)]


def test_a_probe_given_up_reports_the_kept_chain_broken_at_its_sender() -> None:
    p, pos = params(3, max_resends=2), line(3)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    path = ("antenna-1", "antenna-2", "antenna-3")
    sent = _unanswered(a1, Probe("base", "antenna-1", 1, path, (18.0,), ()), 0.0, pos)
    probes = [m for m in sent if isinstance(m, Probe)]
    assert len(probes) == 3 and {m.to for m in probes} == {"antenna-2"}  # sent, resent twice
    reports = [m for m in sent if isinstance(m, Report)]
    assert reports and reports[0] == Report(
        "antenna-1", "base", 1, "probe", ("antenna-1",), (18.0,), reports[0].agent, False)


def test_a_token_given_up_goes_to_the_next_closest_member() -> None:
    p, pos = params(3, max_resends=2), line(3, 11.0)  # antenna-3 in antenna-1's disk too
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    tok = Token("base", "antenna-1", 1, p.antennas, ("antenna-1",), (11.0,), (), 0.0)
    sent = [m for m in _unanswered(a1, tok, 0.0, pos) if isinstance(m, Token)]
    assert [m.to for m in sent] == ["antenna-2"] * 3 + ["antenna-3"] * 3
    assert sent[-1].chain == ("antenna-1", "antenna-3") and sent[-1].links == (11.0, 22.0)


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
        # a node that came into range after the flood hears the chain from a neighbour's
        # Trickle repeat within gossip_period of being heard: 0.4 s leaves room for the
        # agreement checked 0.95 s after each move
        p = params(n, period=1.0, fresh=0.3, gossip_period=0.4)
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


# -- boundaries: exactly at a bound is inside it ---------------------------------------------


def _just_beyond(x: float) -> float:
    return math.nextafter(x, math.inf)


@pytest.mark.parametrize(("margin", "far"), [(0.0, False), (2.0, False), (0.0, True),
                                             (2.0, True)])
def test_a_walk_takes_a_member_at_exactly_r_max_minus_margin_and_none_beyond(
        margin: float, far: bool) -> None:
    p = params(2, margin=margin)
    x = 18.0 + R - margin
    pos = {"base": (0.0, 0.0), "antenna-1": (18.0, 0.0),
           "antenna-2": (_just_beyond(x) if far else x, 0.0), "agent": (80.0, 0.0)}
    heard = {m: Heard(q, 1.0) for m, q in pos.items() if m != "agent"}
    view = kn.View(1.0, pos["antenna-1"], heard, frozenset(pos))
    rank = {a: i for i, a in enumerate(p.antennas)}
    got = kn.pick_next(p, rank, "antenna-1", view, p.antennas, ("antenna-1",), 1.0, margin)
    assert got == (None if far else ("antenna-2", R - margin))
    # the same rule at a node: the Token's margin, not the node's parameter, is applied
    a1 = ElectionNode("antenna-1", "antenna", params=params(2, margin=7.0))
    a1.on_tick(1.0, pos["antenna-1"], heard, frozenset(pos))
    tok = Token("base", "antenna-1", 4, p.antennas, ("antenna-1",), (18.0,), (), margin)
    sent = a1.on_message(tok, 1.0).messages
    if far:
        assert sent[1:] == [Report("antenna-1", "base", 4, "walk", ("antenna-1",), (18.0,), (),
                                   True)]
    else:
        assert sent[1:] == [Token("antenna-1", "antenna-2", 4, p.antennas,
                                  ("antenna-1", "antenna-2"), (18.0, R - margin), (), margin)]


def test_the_bases_recheck_accepts_exactly_r_max_minus_margin_at_the_base_end() -> None:
    p = dataclasses.replace(params(2), r_max={"base": 30.0, "antenna-1": 20.0,
                                              "antenna-2": 24.0, "agent": 24.0})
    two = ("antenna-1", "antenna-2")
    assert kn.walk_links_ok(p, two, (28.0, 18.0), 2.0)  # base end 30 - 2, antenna-1's 20 - 2
    assert not kn.walk_links_ok(p, two, (_just_beyond(28.0), 18.0), 2.0)
    assert not kn.walk_links_ok(p, two, (28.0, _just_beyond(18.0)), 2.0)
    assert kn.walk_links_ok(p, two, (30.0, 20.0), 0.0)
    assert not kn.walk_links_ok(p, two, (30.0, _just_beyond(20.0)), 0.0)
    assert not kn.walk_links_ok(p, two, (18.0,), 2.0)  # a hop per antenna
    assert not kn.walk_links_ok(p, ("antenna-1", "antenna-1"), (18.0, 0.0), 2.0)
    assert kn.walk_links_ok(p, (), (), 2.0)
    # a kept link holds within both ranges: the shorter one bounds it
    assert kn.kept_links_ok(p, two, (20.0, 20.0))
    assert not kn.kept_links_ok(p, two, (_just_beyond(20.0), 20.0))
    assert not kn.kept_links_ok(p, two, (20.0, _just_beyond(20.0)))
    assert not kn.kept_links_ok(p, two, (20.0,))
    assert kn.link_holds(p, "antenna-2", "antenna-1", 20.0)
    assert not kn.link_holds(p, "antenna-2", "antenna-1", _just_beyond(20.0))
    assert not kn.link_holds(p, "base", "antenna-2", None)


def _base_in_round(p: ElectionParams, persisted: int,
                   alive: frozenset[str] | None = None) -> tuple[ElectionNode, Token]:
    """A base whose round is walking: its first Token is out."""
    pos = line(2)
    alive = frozenset(pos) if alive is None else alive
    base = ElectionNode("base", "base", params=p, persisted_epoch=persisted)
    out = base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), alive)
    assert out.effects == [PersistEpoch(persisted + 1)]
    out = base.persisted(persisted + 1, 0.01)
    tok = out.messages[0]
    assert isinstance(tok, Token) and tok.to == "antenna-1"
    return base, tok


@pytest.mark.parametrize(("persisted", "margin"), [(0, 0.0), (1, 2.0)])
@pytest.mark.parametrize("far", [False, True])
def test_the_base_rechecks_every_reported_link_against_the_rounds_margin(
        persisted: int, margin: float, far: bool) -> None:
    """The run's first round walks at r_max, later ones (a restarted base too) at r_max -
    margin; the base commits a walk at exactly that bound and aborts one beyond it."""
    p = params(2, margin=2.0)
    base, tok = _base_in_round(p, persisted)
    assert tok.margin == margin and tok.links == (18.0,)
    edge = R - margin
    rep = Report("antenna-1", "base", persisted + 1, "walk", ("antenna-1", "antenna-2"),
                 (18.0, _just_beyond(edge) if far else edge), (("antenna-2", 8.0, True),), True)
    out = base.on_message(rep, 0.05)
    assert out.messages[0] == Ack("base", "antenna-1", persisted + 1, "report:walk")
    if far:
        assert out.decision is None and base.committed is None and base.round is None
        assert _notes(out) == [("round_aborted", f"epoch {persisted + 1}: walk report with a "
                                                "link beyond range")]
    else:
        assert out.decision == Committed(persisted + 1, ("antenna-1", "antenna-2"),
                                         "antenna-2", True, links=(18.0, edge), margin=margin)
        assert _notes(out) == [("chain_committed", f"epoch {persisted + 1}: greedy chain of "
                                                  "every antenna")]


def test_the_base_aborts_a_walk_that_chains_a_non_member() -> None:
    base, _ = _base_in_round(params(2), 0, frozenset({"base", "antenna-1", "agent"}))
    rep = Report("antenna-1", "base", 1, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0), (),
                 True)
    out = base.on_message(rep, 0.05)
    assert out.decision is None and base.round is None
    assert ("round_aborted", "epoch 1: walk report with a link beyond range") in _notes(out)


def _chained_antenna(stretch: float = 1.0) -> ElectionNode:
    p = params(2, stretch_margin=stretch, report_period=0.5)
    a2 = ElectionNode("antenna-2", "antenna", params=p)
    c = Committed(3, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    assert a2.on_message(c.to_message("antenna-1"), 0.0).decision == c
    return a2


@pytest.mark.parametrize(("d", "want"), [
    (R - 1.0, None), (_just_beyond(R - 1.0), False), (R, False), (_just_beyond(R), True),
    (None, True)])
def test_a_member_reports_its_base_side_link_beyond_r_max_minus_stretch_margin(
        d: float | None, want: bool | None) -> None:
    a2 = _chained_antenna()
    heard = {} if d is None else {"antenna-1": Heard((0.0, 0.0), 1.0)}
    out = a2.on_tick(1.0, (d or 0.0, 0.0), heard, frozenset())
    got = [m for m in out.messages if isinstance(m, Stretched)]
    if want is None:
        assert got == []
    else:
        assert got == [Stretched("antenna-2", "antenna-1", 3, "antenna-2", "antenna-1",
                                 math.inf if d is None else d, want, 1)]
        again = a2.on_tick(1.49, (d or 0.0, 0.0), heard, frozenset())
        assert not [m for m in again.messages if isinstance(m, Stretched)]  # report_period
        later = a2.on_tick(1.5, (d or 0.0, 0.0), heard, frozenset())
        assert [m.nonce for m in later.messages if isinstance(m, Stretched)] == [2]


@pytest.mark.parametrize(("d", "reason"), [
    (R - 1.0, None), (_just_beyond(R - 1.0), "stretched"), (R, "stretched"),
    (_just_beyond(R), "broken")])
def test_the_base_judges_its_own_first_link_against_r_max_and_the_stretch_margin(
        d: float, reason: str | None) -> None:
    p = params(2, period=100.0, min_gap=0.2, report_period=0.5, stretch_margin=1.0)
    base, _ = _base_in_round(p, 0)
    rep = Report("antenna-1", "base", 1, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0), (),
                 True)
    assert base.on_message(rep, 0.05).decision is not None  # the round started at 0.0
    pos = {"base": (0.0, 0.0), "antenna-1": (d, 0.0), "antenna-2": (d + 18.0, 0.0),
           "agent": (d + 26.0, 0.0)}
    heard = {"antenna-1": Heard(pos["antenna-1"], 0.3)}

    def started(t: float) -> list[tuple[str, str]]:
        out = base.on_tick(t, pos["base"], heard, frozenset(pos))
        return [e for e in _notes(out) if e[0] == "round_started"]

    if reason == "broken":  # urgent: not within min_gap
        assert started(0.1) == []
        assert started(0.3) == [("round_started", "epoch 2: broken link base-antenna-1")]
    elif reason == "stretched":  # it waits report_period
        assert started(0.3) == [] and started(0.49) == []
        assert started(0.5) == [("round_started", "epoch 2: stretched link base-antenna-1")]
    else:  # the period
        assert started(0.3) == [] and started(0.5) == [] and started(1.3) == []


# -- epochs: a newer epoch ends the older round's resends -------------------------------------


def _forwarding(p: ElectionParams) -> tuple[ElectionNode, dict[str, Vec]]:
    """antenna-1 has handed the epoch-1 token on and resends it until acknowledged."""
    pos = line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    assert [m.to for m in a1.on_message(_token(1), 0.0).messages] == ["base", "antenna-2"]
    return a1, pos


def _resent(a1: ElectionNode, pos: dict[str, Vec], t: float) -> list[Message]:
    out = a1.on_tick(t, pos["antenna-1"], table(pos, "antenna-1", t), frozenset(pos))
    return [m for m in out.messages if isinstance(m, (Token, Probe, Report))]


def test_round_traffic_of_a_newer_epoch_drops_the_older_resends_and_handled_keys() -> None:
    p = params(2, resend=0.1, max_resends=15)
    a1, pos = _forwarding(p)
    assert [m.epoch for m in _resent(a1, pos, 0.1)] == [1]  # still pending
    out = a1.on_message(Ack("antenna-2", "antenna-1", 2, "probe"), 0.15)  # epoch 2 exists
    assert out == Output() and a1.seen == 2
    assert _resent(a1, pos, 0.3) == [] and a1.next_due() == math.inf
    out = a1.on_message(_token(2), 0.35)  # the same hop key in the new epoch is new
    assert [(type(m), m.epoch) for m in out.messages] == [(Ack, 2), (Token, 2)]


@pytest.mark.parametrize("epoch", [1, 2])
def test_a_commit_of_the_current_or_a_newer_epoch_ends_its_round_at_a_node(epoch: int) -> None:
    p = params(2, resend=0.1, max_resends=15)
    a1, pos = _forwarding(p)
    c = Committed(epoch, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    assert a1.on_message(c.to_message("base"), 0.05).decision == c
    assert a1.seen == epoch and _resent(a1, pos, 0.3) == []


def test_a_commit_of_an_older_epoch_is_adopted_but_the_round_in_progress_goes_on() -> None:
    p = params(2, resend=0.1, max_resends=15)
    a1, pos = _forwarding(p)
    a1.on_message(_token(5), 0.01)
    c = Committed(4, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    assert a1.on_message(c.to_message("base"), 0.05).decision == c  # I4: a decided fact
    assert a1.seen == 5 and [m.epoch for m in _resent(a1, pos, 0.2)] == [5]


def test_the_base_drops_its_rounds_resends_when_it_decides() -> None:
    p = params(2, resend=0.1)
    base, _ = _base_in_round(p, 0)
    assert base.next_due() == pytest.approx(0.11)
    rep = Report("antenna-1", "base", 1, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0), (),
                 True)
    assert base.on_message(rep, 0.05).decision is not None
    assert base._pending == {} and base.next_due() == pytest.approx(0.05 + p.resend)  # gossip


# -- a lost member aborts the round in progress -----------------------------------------------


def test_a_lost_member_aborts_the_round_at_once_and_the_next_one_leaves_it_out() -> None:
    p = params(2, min_gap=0.2, period=1.0)
    base, _ = _base_in_round(p, 0)
    pos = line(2)
    alive = frozenset(pos) - {"antenna-2"}
    out = base.on_tick(0.05, pos["base"], table(pos, "base", 0.05), alive)
    assert _notes(out) == [("round_aborted", "epoch 1: member lost antenna-2")]
    assert base.round is None and base._pending == {} and out.effects == []
    assert _resent_base(base, pos, alive, 0.1) == []  # the aborted round's Token is not resent
    out = base.on_tick(0.2, pos["base"], table(pos, "base", 0.2), alive)
    assert _notes(out) == [("round_started", "epoch 2: lost antenna-2")]
    assert out.effects == [PersistEpoch(2)] and base.round is not None
    assert base.round.members == ("antenna-1",) and base.round.urgent


def _resent_base(base: ElectionNode, pos: dict[str, Vec], alive: frozenset[str],
                 t: float) -> list[Message]:
    out = base.on_tick(t, pos["base"], table(pos, "base", t), alive)
    return [m for m in out.messages if isinstance(m, (Token, Probe, Report))]


def test_a_joining_antenna_does_not_abort_the_round_but_starts_the_next() -> None:
    p = params(2, min_gap=0.2, period=1.0, round_timeout=2.0)
    pos = line(2)
    base, _ = _base_in_round(p, 0, frozenset(pos) - {"antenna-2"})
    assert base.round is not None and base.round.members == ("antenna-1",)
    out = base.on_tick(0.05, pos["base"], table(pos, "base", 0.05), frozenset(pos))
    assert _notes(out) == [] and base.round is not None and base.round.epoch == 1
    assert base._reason == "joined antenna-2"
    rep = Report("antenna-1", "base", 1, "walk", ("antenna-1",), (18.0,), (), True)
    assert base.on_message(rep, 0.1).decision is not None
    out = base.on_tick(0.2, pos["base"], table(pos, "base", 0.2), frozenset(pos))
    assert _notes(out) == [("round_started", "epoch 2: joined antenna-2")]
    r = base.round
    assert r is not None and r.members == ("antenna-1", "antenna-2")


def test_a_lost_antenna_outside_the_round_does_not_abort_it() -> None:
    p = params(2, min_gap=0.2, period=1.0, round_timeout=2.0)
    pos = line(2)
    base, _ = _base_in_round(p, 0, frozenset(pos) - {"antenna-2"})
    base.on_tick(0.05, pos["base"], table(pos, "base", 0.05), frozenset(pos))  # joins
    out = base.on_tick(0.1, pos["base"], table(pos, "base", 0.1), frozenset(pos) - {"antenna-2"})
    assert _notes(out) == [] and base.round is not None and base.round.epoch == 1


# -- small pieces the rest relies on ---------------------------------------------------------


def test_a_node_that_follows_no_chain_says_so() -> None:
    a1 = ElectionNode("antenna-1", "antenna", params=params(2))
    assert a1.status(0.0) == "none" and a1.chained is None and a1.committed is None


def test_an_output_extended_keeps_the_latest_decision() -> None:
    c1 = Committed(1, ("antenna-1",), None, True)
    c2 = Committed(2, ("antenna-2",), None, False)
    out = Output(events=[("a", "1")])
    out.extend(Output(messages=[c1.to_message("base")], decision=c1, events=[("b", "2")],
                      effects=[PersistEpoch(1)]))
    assert out == Output([c1.to_message("base")], [PersistEpoch(1)], c1, [("a", "1"), ("b", "2")])
    out.extend(Output())
    assert out.decision == c1  # nothing new decided: the decision stays
    out.extend(Output(decision=c2))
    assert out.decision == c2


def test_rank_is_the_index_order_and_a_non_antenna_ranks_last() -> None:
    p = params(3)
    assert [p.rank(a) for a in p.antennas] == [0, 1, 2]
    assert p.rank("agent") == p.rank("base") == p.rank("nobody") == 3


def test_the_documented_defaults() -> None:
    p = ElectionParams(base="base", antennas=("antenna-1",), agent=None, r_max={"base": R})
    assert (p.margin, p.stretch_margin, p.fresh, p.period, p.min_gap, p.round_timeout,
            p.resend, p.max_resends, p.report_period, p.gossip_period) == (
        0.0, 1.0, 1.0, 1.0, 0.2, 2.0, 0.1, 15, 0.5, 1.0)
    c = Committed(1, ("antenna-1",), None, True)
    assert (c.kept, c.unchained, c.links, c.margin) == (False, (), (), 0.0)
    assert _token(1).margin == 0.0


def test_a_decision_is_the_same_chain_whatever_its_epoch_lengths_and_kept_flag() -> None:
    c = Committed(3, ("antenna-1", "antenna-2"), "antenna-2", False, kept=False,
                  unchained=("antenna-3",), links=(18.0, 18.0), margin=2.0)
    assert c.same_chain(dataclasses.replace(c, epoch=9, kept=True, links=(1.0, 2.0),
                                            margin=0.0))
    assert not c.same_chain(None)
    for change in ({"order": ("antenna-2", "antenna-1")}, {"agent_link": "antenna-1"},
                   {"agent_link": None}, {"complete": True}, {"unchained": ()}):
        assert not c.same_chain(dataclasses.replace(c, **change)), change
    msg = c.to_message("antenna-7")
    assert msg == Commit("antenna-7", None, 3, c.order, "antenna-2", False, False,
                         ("antenna-3",), (18.0, 18.0), 2.0)
    assert Committed.of(msg) == c


def test_an_entry_heard_exactly_fresh_ago_counts_and_a_position_is_needed() -> None:
    p = params(2, fresh=1.0)
    table_ = {"antenna-1": Heard((3.0, 4.0), 9.0), "agent": Heard((0.0, 2.0), 9.0)}
    view = kn.View(10.0, (0.0, 0.0), table_, frozenset())
    assert kn.distance_to(p, view, "antenna-1", 10.0) == 5.0
    assert kn.distance_to(p, view, "antenna-1", _just_beyond(10.0)) is None
    assert kn.distance_to(p, view, "antenna-2", 10.0) is None  # never heard
    assert kn.agent_seen(p, "antenna-2", view, 10.0) == ("antenna-2", 2.0, True)
    assert kn.agent_seen(p, "antenna-2", view, _just_beyond(10.0)) == ("antenna-2", 2.0, False)
    assert kn.agent_seen(p, "antenna-2", view, 100.0) == ("antenna-2", 2.0, False)  # however old
    blind = kn.View(10.0, None, table_, frozenset())  # not ticked yet: no own position
    assert kn.distance_to(p, blind, "antenna-1", 10.0) is None
    assert kn.agent_seen(p, "antenna-2", blind, 10.0) is None
    assert kn.agent_seen(dataclasses.replace(p, agent=None), "antenna-2", view, 10.0) is None
    unheard = kn.View(10.0, (0.0, 0.0), {"antenna-1": Heard((3.0, 4.0), 9.0)}, frozenset())
    assert kn.agent_seen(p, "antenna-2", unheard, 10.0) is None


def test_the_agent_link_is_the_closest_chained_antenna_fresh_reports_first() -> None:
    rank = {f"antenna-{i}": i for i in range(1, 5)}
    order = ("antenna-1", "antenna-2", "antenna-3")
    seen = (("antenna-1", 9.0, True), ("antenna-2", 3.0, False), ("antenna-3", 9.0, True),
            ("antenna-4", 1.0, True))  # antenna-4 is not chained
    assert kn.choose_agent_link(seen, order, None, rank) == "antenna-1"  # fresh, tie: index
    assert kn.choose_agent_link(seen[1:], order, None, rank) == "antenna-3"
    assert kn.choose_agent_link(seen[1:2], order, None, rank) == "antenna-2"  # stale only
    assert kn.choose_agent_link((("antenna-3", 2.0, True), ("antenna-1", 1.0, True)), order,
                                None, rank) == "antenna-1"
    assert kn.choose_agent_link(seen[3:], order, "antenna-2", rank) == "antenna-2"  # kept
    assert kn.choose_agent_link((), order, "antenna-4", rank) is None  # no longer chained
    assert kn.choose_agent_link((), order, None, rank) is None
    assert kn.choose_agent_link((("x", 1.0, True), ("antenna-3", 1.0, True)), ("x", "antenna-3"),
                                None, rank) == "antenna-3"  # an unranked name ranks last


def test_a_walk_picks_the_closest_unchained_member_and_breaks_ties_by_index() -> None:
    p = params(4)
    rank = {a: i for i, a in enumerate(p.antennas)}
    heard = {"antenna-1": Heard((10.0, 0.0), 0.0), "antenna-2": Heard((0.0, 10.0), 0.0),
             "antenna-3": Heard((6.0, 0.0), 0.0), "antenna-4": Heard((0.0, 5.0), 0.0)}
    view = kn.View(0.0, (0.0, 0.0), heard, frozenset())
    members = ("antenna-1", "antenna-2", "antenna-3")  # antenna-4 is not a member
    assert kn.pick_next(p, rank, "base", view, members, (), 0.0, 0.0) == ("antenna-3", 6.0)
    assert kn.pick_next(p, rank, "base", view, members, ("antenna-3",), 0.0, 0.0) == (
        "antenna-1", 10.0)
    assert kn.pick_next(p, rank, "antenna-3", view, members, (), 0.0, 0.0) == (
        "antenna-1", 10.0)  # never itself
    assert kn.pick_next(p, rank, "base", view, members, members, 0.0, 0.0) is None


def _base_with_chain(p: ElectionParams) -> tuple[ElectionNode, dict[str, Vec]]:
    """A base that committed (antenna-1, antenna-2) in epoch 1, its round started at 0."""
    base, _ = _base_in_round(p, 0)
    rep = Report("antenna-1", "base", 1, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0),
                 (("antenna-2", 6.0, True),), True)
    d = base.on_message(rep, 0.05).decision
    assert d is not None and d.agent_link == "antenna-2"
    return base, line(2)


@pytest.mark.parametrize("epoch", [1, 0, 2])
@pytest.mark.parametrize(("broken", "distance", "first", "reason"), [
    (True, math.inf, 0.2, "broken link antenna-1-antenna-2 (inf m)"),
    (False, 23.5, 0.5, "stretched link antenna-1-antenna-2 (23.5 m)")])
def test_a_relayed_stretched_report_starts_a_round_at_the_base(
        epoch: int, broken: bool, distance: float, first: float, reason: str) -> None:
    """Broken: urgent (min_gap); merely stretched: not within report_period; about another
    chain than the one in force (epoch 1): ignored, the period starts the next round."""
    p = params(2, period=1.0, min_gap=0.2, report_period=0.5)
    base, pos = _base_with_chain(p)
    rep = Stretched("antenna-1", "base", epoch, "antenna-2", "antenna-1", distance, broken, 1)
    assert base.on_message(rep, 0.1) == Output()

    def started(t: float) -> list[tuple[str, str]]:
        out = base.on_tick(t, pos["base"], table(pos, "base", t), frozenset(pos))
        return [e for e in _notes(out) if e[0] == "round_started"]

    assert started(0.15) == [] and started(first - 0.01) == []
    if epoch == 1:
        assert started(first) == [("round_started", f"epoch 2: {reason}")]
    else:
        assert started(first) == [] and started(0.99) == []
        assert started(1.0) == [("round_started", "epoch 2: period")]


def test_a_node_that_follows_no_chain_ignores_stretched_reports() -> None:
    a1 = ElectionNode("antenna-1", "antenna", params=params(2))
    rep = Stretched("antenna-2", "antenna-1", 0, "antenna-2", "antenna-1", math.inf, True, 1)
    assert a1.on_message(rep, 0.1) == Output()
    base = ElectionNode("base", "base", params=params(2))
    assert base.on_message(dataclasses.replace(rep, to="base"), 0.1) == Output()
    assert base._reason == "first round"  # no other trigger recorded


def _base_probing() -> ElectionNode:
    """The base's periodic round 2 walked only antenna-1: its Probe of the chain of epoch 1
    (antenna-1, antenna-2) is out; later walks are judged with margin 2 m, kept chains not."""
    p = params(2, period=1.0, margin=2.0)
    base, pos = _base_with_chain(p)
    out = base.on_tick(1.0, pos["base"], table(pos, "base", 1.0), frozenset(pos))
    assert out.effects == [PersistEpoch(2)]
    assert [type(m) for m in base.persisted(2, 1.0).messages] == [Token]  # no probe yet
    walk = Report("antenna-1", "base", 2, "walk", ("antenna-1",), (18.0,), (), True)
    out = base.on_message(walk, 1.1)
    assert out.messages[1:] == [Probe("base", "antenna-1", 2, ("antenna-1", "antenna-2"),
                                      (18.0,), ())]
    return base


@pytest.mark.parametrize(("route", "links", "ok", "want"), [
    (("antenna-1", "antenna-2"), (18.0, 18.0), True, "kept previous"),
    (("antenna-1",), (18.0,), False, "previous chain broken: partial chain"),
    (("antenna-1", "antenna-2"), (18.0, _just_beyond(R)), True,
     "previous chain broken: partial chain"),
    (("antenna-1",), (18.0,), True, None)])
@pytest.mark.parametrize("agent", [(("antenna-1", 5.0, True),), ()])
def test_the_probes_report_keeps_the_previous_chain_only_if_every_link_held(
        route: tuple[str, ...], links: tuple[float, ...], ok: bool, want: str | None,
        agent: tuple[AgentSeen, ...]) -> None:
    """Step 4 on the kept chain: the agent's closest antenna, else the previous link (2)."""
    base = _base_probing()
    out = base.on_message(Report("antenna-1", "base", 2, "probe", route, links, agent, ok), 1.2)
    if want is None:  # a probe report of another path than the one sent
        assert _notes(out) == [("round_aborted", "epoch 2: probe report of another path")]
        assert out.decision is None
    elif want == "kept previous":
        assert _notes(out) == [("chain_committed", "epoch 2: kept previous")]
        assert out.decision == Committed(2, ("antenna-1", "antenna-2"),
                                         "antenna-1" if agent else "antenna-2", False,
                                         kept=True, links=links, margin=0.0)
    else:
        assert _notes(out) == [("chain_committed", f"epoch 2: {want}")]
        assert out.decision == Committed(2, ("antenna-1",), None, False,
                                         unchained=("antenna-2",), links=(18.0,), margin=2.0)
        assert base.committed == out.decision


def test_a_partial_walk_longer_than_the_kept_partial_chain_is_committed_without_a_probe(
        ) -> None:
    """As the supervisor (network/chain.virtual_chain): the kept chain was partial itself,
    so a walk that chains more antennas is taken; its Probe is not even sent."""
    p = params(3, period=1.0, margin=2.0)
    pos = line(3)
    base = ElectionNode("base", "base", params=p)
    base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))
    base.persisted(1, 0.01)
    out = base.on_message(Report("antenna-1", "base", 1, "walk", ("antenna-1",), (18.0,), (),
                                 True), 0.05)
    assert out.decision is not None and out.decision.order == ("antenna-1",)
    out = base.on_tick(1.0, pos["base"], table(pos, "base", 1.0), frozenset(pos))
    assert out.effects == [PersistEpoch(2)]
    base.persisted(2, 1.0)
    walk = Report("antenna-1", "base", 2, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0),
                  (), True)
    out = base.on_message(walk, 1.1)
    assert _notes(out) == [("chain_committed", "epoch 2: a longer partial chain")]
    assert not [m for m in out.messages if isinstance(m, Probe)]
    assert out.decision == Committed(2, ("antenna-1", "antenna-2"), None, False,
                                     unchained=("antenna-3",), links=(18.0, 18.0), margin=2.0)


@pytest.mark.parametrize(("seen", "kept"), [
    (("antenna-1", 10.0, True), False),
    (("antenna-1", 10.0, False), True),  # not heard fresh: the walk carries nothing
    (("antenna-1", R - 1.0, True), True)])  # beyond r_max - the walk's margin (2 m)
def test_a_partial_walk_carrying_more_of_the_bridge_replaces_a_complete_kept_chain(
        seen: AgentSeen, kept: bool) -> None:
    """As the supervisor (network/chain.carries_more): the kept chain carries the bridge
    with one antenna (the agent's antenna is its first; two spares beyond it), the walk,
    partial, with two.  Kept only when the walk's agent's antenna did not hear the agent
    fresh within r_max - margin."""
    p = params(3, period=1.0, margin=2.0)
    pos = line(3)
    base = ElectionNode("base", "base", params=p)
    base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))
    base.persisted(1, 0.01)
    every = ("antenna-1", "antenna-2", "antenna-3")
    near_1 = (("antenna-1", 10.0, True),)
    out = base.on_message(Report("antenna-1", "base", 1, "walk", every, (18.0,) * 3, near_1,
                                 True), 0.05)
    assert out.decision is not None and out.decision.agent_link == "antenna-1"
    out = base.on_tick(1.0, pos["base"], table(pos, "base", 1.0), frozenset(pos))
    assert out.effects == [PersistEpoch(2)]
    base.persisted(2, 1.0)
    walk = Report("antenna-2", "base", 2, "walk", ("antenna-2", "antenna-1"), (18.0, 12.0),
                  (seen,), True)
    out = base.on_message(walk, 1.1)
    assert [type(m) for m in out.messages if isinstance(m, Probe)] == [Probe]
    probed = Report("antenna-1", "base", 2, "probe", every, (18.0,) * 3, near_1, True)
    out = base.on_message(probed, 1.2)
    if kept:
        assert [n for _, n in _notes(out)] == ["epoch 2: kept previous"]
        assert base.committed is not None and base.committed.order == every
        return
    assert _notes(out) == [("chain_committed",
                            "epoch 2: a partial chain carrying more of the bridge")]
    assert out.decision == Committed(2, ("antenna-2", "antenna-1"), "antenna-1", False,
                                     unchained=("antenna-3",), links=(18.0, 12.0),
                                     margin=2.0)


def test_an_antenna_relays_each_stretched_report_once_toward_the_base() -> None:
    p = params(3)
    a2 = ElectionNode("antenna-2", "antenna", params=p)
    c = Committed(3, ("antenna-1", "antenna-2", "antenna-3"), "antenna-3", True)
    a2.on_message(c.to_message("antenna-1"), 0.0)
    rep = Stretched("antenna-3", "antenna-2", 3, "antenna-3", "antenna-2", math.inf, True, 1)
    relayed = Stretched("antenna-2", "antenna-1", 3, "antenna-3", "antenna-2", math.inf, True, 1)
    assert a2.on_message(rep, 0.1).messages == [relayed]
    assert a2.on_message(rep, 0.2).messages == []  # the same report again
    other = dataclasses.replace(rep, origin="agent", pred="antenna-3", broken=False,
                                distance=23.5)
    assert a2.on_message(other, 0.2).messages == [
        dataclasses.replace(other, src="antenna-2", to="antenna-1")]  # per origin
    newer = dataclasses.replace(rep, nonce=2, broken=False, distance=23.5)
    assert a2.on_message(newer, 0.3).messages == [
        dataclasses.replace(newer, src="antenna-2", to="antenna-1")]
    assert a2.on_message(dataclasses.replace(rep, nonce=1), 0.4).messages == []  # older
    stale = dataclasses.replace(rep, epoch=2, nonce=9)
    assert a2.on_message(stale, 0.5).messages == []  # about a chain it does not follow
    # the agent follows the chain too, but relays nothing: its link is the chain's end
    ag = ElectionNode("agent", "agent", params=p)
    ag.on_message(c.to_message("antenna-3"), 0.0)
    assert ag.on_message(dataclasses.replace(rep, to="agent"), 0.1).messages == []


# -- the base's rounds, event by event -------------------------------------------------------


def test_an_unacknowledged_hop_is_abandoned_after_max_resends_and_logged() -> None:
    p, pos = params(2, resend=0.1, max_resends=2), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    a1.on_message(_token(1), 0.0)
    abandoned, last = [], Output()
    for t in (0.1, 0.2, 0.3, 0.4):
        last = a1.on_tick(t, pos["antenna-1"], table(pos, "antenna-1", t), frozenset(pos))
        abandoned += last.events
    events = [e.pair() for e in abandoned]
    assert events == [("hop_abandoned", "epoch 1 token to antenna-2")]
    (note,) = abandoned
    assert note.fields() == {"epoch": 1, "hop": "token", "to": "antenna-2"}
    # no other member in its disk: the walk goes back to the base as it stands, until acked
    assert [m for m in last.messages if isinstance(m, Report)] == [
        Report("antenna-1", "base", 1, "walk", ("antenna-1",), (18.0,), (), True)]
    assert a1.next_due() == pytest.approx(0.4 + p.resend)


def test_a_base_that_hears_no_antenna_commits_an_empty_partial_chain() -> None:
    p = params(2)
    pos = {"base": (0.0, 0.0), "antenna-1": (100.0, 0.0), "antenna-2": (200.0, 0.0),
           "agent": (300.0, 0.0)}
    base = ElectionNode("base", "base", params=p)
    base.on_tick(0.0, pos["base"], {}, frozenset(pos))  # start-up: waits for poses
    assert base.round is None
    out = base.on_tick(p.fresh, pos["base"], {}, frozenset(pos))
    assert _notes(out) == [("round_started", "epoch 1: first round")]
    out = base.persisted(1, p.fresh)
    assert _notes(out) == [("chain_committed", "epoch 1: no previous chain: partial chain")]
    assert out.decision == Committed(1, (), None, False, unchained=p.antennas)


def test_a_round_not_decided_in_time_is_abandoned_and_retried() -> None:
    p = params(2, round_timeout=0.5, min_gap=0.2)
    pos = line(2)
    base = ElectionNode("base", "base", params=p)
    base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))  # never persisted
    out = base.on_tick(0.49, pos["base"], table(pos, "base", 0.49), frozenset(pos))
    assert _notes(out) == []
    out = base.on_tick(0.5, pos["base"], table(pos, "base", 0.5), frozenset(pos))
    assert _notes(out) == [("round_aborted", "epoch 1: timeout in phase persist"),
                          ("round_started", "epoch 2: retry after timeout")]
    assert out.effects == [PersistEpoch(2)]


def test_a_higher_epoch_heard_at_the_base_ends_its_round() -> None:
    base, _ = _base_in_round(params(2), 0)
    out = base.on_message(Ack("antenna-1", "base", 5, "token"), 0.05)
    assert _notes(out) == [("round_aborted", "epoch 1: epoch 5 seen")]
    assert base.round is None and base.seen == 5 and base._pending == {}


def test_a_decision_equal_to_the_chain_in_force_spends_its_epoch_only() -> None:
    p = params(2, period=1.0)
    base, pos = _base_with_chain(p)
    first = base.committed
    base.on_tick(1.0, pos["base"], table(pos, "base", 1.0), frozenset(pos))
    base.persisted(2, 1.0)
    rep = Report("antenna-1", "base", 2, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0),
                 (), True)
    out = base.on_message(rep, 1.1)
    assert _notes(out) == [("round_unchanged", "epoch 2: greedy chain of every antenna")]
    assert out.decision is None and base.committed == first and base.round is None
    assert base.seen == 2  # the next period, or the chain's repeat before it
    assert base.next_due() == pytest.approx(min(2.0, base._trickle.due()))


@pytest.mark.parametrize("why", ["stale", "beyond"])
def test_a_partial_walk_whose_previous_first_link_fails_commits_the_partial_chain(
        why: str) -> None:
    p = params(2, period=1.0)
    base, pos = _base_with_chain(p)
    heard = ({"antenna-1": Heard(pos["antenna-1"], 1.0 - p.fresh - 0.01)} if why == "stale"
             else {"antenna-1": Heard((_just_beyond(R), 0.0), 1.0)})
    base.on_tick(1.0, pos["base"], heard, frozenset(pos))
    out = base.persisted(2, 1.0)  # nobody heard fresh: the walk ends at once, no probe starts
    assert out.decision is not None and out.messages == [out.decision.to_message("base")]
    assert _notes(out) == [("chain_committed", "epoch 2: previous chain broken: partial chain")]
    assert out.decision == Committed(2, (), None, False, unchained=("antenna-1", "antenna-2"))


def test_an_urgent_round_probes_beside_the_walk_and_judges_the_probe_after_it() -> None:
    p = params(2, period=1.0, min_gap=0.2)
    base, pos = _base_with_chain(p)
    out = base.on_tick(0.3, pos["base"], {"antenna-1": Heard(pos["antenna-1"], 0.3)},
                       frozenset(pos) - {"antenna-2"})  # lost: urgent
    assert _notes(out) == [("round_started", "epoch 2: lost antenna-2")]
    alive = frozenset(pos) - {"antenna-2"}
    base.on_tick(0.31, pos["base"], table(pos, "base", 0.31), alive)
    sent = base.persisted(2, 0.31).messages
    assert sent == [Probe("base", "antenna-1", 2, ("antenna-1",), (18.0,), ()),
                    Token("base", "antenna-1", 2, ("antenna-1",), ("antenna-1",), (18.0,), (),
                          p.margin)]
    probe = Report("antenna-1", "base", 2, "probe", ("antenna-1",), (18.0,), (), True)
    out = base.on_message(probe, 0.35)
    assert out.decision is None and _notes(out) == []  # kept until the walk is back
    walk = Report("antenna-1", "base", 2, "walk", ("antenna-1",), (18.0,), (), True)
    out = base.on_message(walk, 0.4)
    assert _notes(out) == [("chain_committed", "epoch 2: greedy chain of every antenna")]
    assert out.decision == Committed(2, ("antenna-1",), None, True, links=(18.0,))


def test_a_probe_is_judged_only_by_the_antenna_at_its_position_on_the_path() -> None:
    p, pos = params(2), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    path = ("antenna-1", "antenna-2")
    ack = Ack("antenna-1", "base", 2, "probe")
    out = a1.on_message(Probe("base", "antenna-1", 2, path, (18.0,), ()), 0.1)
    assert out.messages == [ack, Probe("antenna-1", "antenna-2", 2, path, (18.0, 18.0), ())]
    for bad in (Probe("base", "antenna-1", 3, path, (), ()),  # no hop judged: no position
                Probe("base", "antenna-1", 4, ("antenna-2", "antenna-1"), (18.0,), ()),
                Probe("base", "antenna-1", 5, path, (18.0, 18.0, 18.0), ())):
        assert a1.on_message(bad, 0.1).messages == [dataclasses.replace(ack, epoch=bad.epoch)]
    ag = ElectionNode("agent", "agent", params=p)
    ag.on_tick(0.0, pos["agent"], table(pos, "agent", 0.0), frozenset(pos))
    forged = Probe("antenna-2", "agent", 2, ("agent",), (1.0,), ())
    assert ag.on_message(forged, 0.1).messages == [Ack("agent", "antenna-2", 2, "probe")]


def test_the_probes_last_antenna_reports_and_a_broken_link_reports_back_early() -> None:
    p, pos = params(2), line(2)
    path = ("antenna-1", "antenna-2")
    a2 = ElectionNode("antenna-2", "antenna", params=p)
    a2.on_tick(0.0, pos["antenna-2"], table(pos, "antenna-2", 0.0), frozenset(pos))
    out = a2.on_message(Probe("antenna-1", "antenna-2", 2, path, (18.0, 18.0), ()), 0.1)
    assert out.messages[1:] == [Report("antenna-2", "antenna-1", 2, "probe", path,
                                       (18.0, 18.0), (("antenna-2", 8.0, True),), True)]
    a1 = ElectionNode("antenna-1", "antenna", params=p)  # antenna-2 a float beyond its r_max
    a1.on_tick(0.0, (0.0, 0.0), {"antenna-2": Heard((_just_beyond(R), 0.0), 0.0)},
               frozenset(pos))
    out = a1.on_message(Probe("base", "antenna-1", 2, path, (18.0,), ()), 0.1)
    assert out.messages[1:] == [Report("antenna-1", "base", 2, "probe", ("antenna-1",),
                                       (18.0,), (), False)]


def test_a_token_is_walked_only_by_the_antenna_at_the_end_of_its_chain() -> None:
    p, pos = params(2), line(2)
    for name, role in (("antenna-1", "antenna"), ("agent", "agent")):
        node = ElectionNode(name, role, params=p)  # type: ignore[arg-type]
        node.on_tick(0.0, pos[name], table(pos, name, 0.0), frozenset(pos))
        for chain in ((), ("antenna-2",), (name,)):
            if chain == (name,) and role == "antenna":
                continue  # the one that walks (tested above)
            tok = Token("base", name, 2, p.antennas, chain, (18.0,) * len(chain), ())
            assert node.on_message(tok, 0.1).messages == [Ack(name, "base", 2, "token")], chain
            node = ElectionNode(name, role, params=p)  # type: ignore[arg-type]
            node.on_tick(0.0, pos[name], table(pos, name, 0.0), frozenset(pos))


def test_the_bases_next_round_is_due_min_gap_after_an_urgent_trigger() -> None:
    p = params(2, period=1.0, min_gap=0.2, report_period=0.5, resend=0.1)
    base, pos = _base_with_chain(p)  # round 1 started at 0.0, decided at 0.05
    alive = frozenset(pos) - {"antenna-2"}
    base.on_tick(0.1, pos["base"], table(pos, "base", 0.1), alive)  # lost: urgent
    base.on_tick(0.16, pos["base"], table(pos, "base", 0.16), alive)  # the gossip goes
    assert base.round is None and base.next_due() == pytest.approx(0.2)


def test_a_report_is_relayed_hop_by_hop_to_the_predecessor_on_its_route() -> None:
    p = params(3)
    a2 = ElectionNode("antenna-2", "antenna", params=p)
    route = ("antenna-1", "antenna-2", "antenna-3")
    agent = (("antenna-3", 4.0, True),)
    rep = Report("antenna-3", "antenna-2", 7, "walk", route, (18.0, 18.0, 18.0), agent, True)
    out = a2.on_message(rep, 0.1)
    assert out.messages == [Ack("antenna-2", "antenna-3", 7, "report:walk"),
                            dataclasses.replace(rep, src="antenna-2", to="antenna-1")]
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    probe = dataclasses.replace(rep, src="antenna-2", to="antenna-1", stage="probe", ok=False)
    assert a1.on_message(probe, 0.1).messages[1:] == [
        dataclasses.replace(probe, src="antenna-1", to="base")]
    off = ElectionNode("antenna-3", "antenna", params=p)  # not on the route: nothing to relay
    stray = dataclasses.replace(rep, src="antenna-2", to="antenna-3",
                                route=("antenna-1", "antenna-2"))
    assert off.on_message(stray, 0.1).messages == [Ack("antenna-3", "antenna-2", 7,
                                                       "report:walk")]


def test_the_base_records_the_highest_epoch_the_caller_persisted() -> None:
    base = ElectionNode("base", "base", params=params(2), persisted_epoch=4)
    assert base.durable == 4
    base.persisted(6, 0.0)
    assert base.durable == 6
    base.persisted(5, 0.0)  # a late confirmation of an older write
    assert base.durable == 6


# -- survivors of the mutation run (docs/election.md, "Mutation testing") ---------------------


def test_a_node_is_refused_without_its_range_or_as_a_base_of_another_name() -> None:
    p = params(2)
    with pytest.raises(ValueError, match=r"^'nobody' has no r_max in the election parameters$"):
        ElectionNode("nobody", "antenna", params=p)
    with pytest.raises(ValueError, match=r"^the base is 'base', not 'antenna-1'$"):
        ElectionNode("antenna-1", "base", params=p)
    assert ElectionNode("antenna-1", "antenna", params=p).seen == 0


def test_every_due_resend_goes_whatever_the_order_of_the_pending_hops() -> None:
    p, pos = params(2, resend=0.1, max_resends=15), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    path = ("antenna-1", "antenna-2")
    a1.on_message(Probe("base", "antenna-1", 1, path, (18.0,), ()), 0.0)  # due 0.1
    a1.on_message(_token(1), 0.05)  # due 0.15
    assert [type(m) for m in _resent(a1, pos, 0.1)] == [Probe]  # the probe: due 0.2
    assert [type(m) for m in _resent(a1, pos, 0.16)] == [Token]  # behind a hop not due


def test_a_node_gossips_its_chain_under_its_own_name() -> None:
    p, pos = params(2, resend=0.1, gossip_period=1.0), line(2)
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    c = Committed(1, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    a1.on_message(c.to_message("base"), 0.0)
    out = a1.on_tick(0.1, pos["antenna-1"], table(pos, "antenna-1", 0.1), frozenset(pos))
    assert out.messages == [c.to_message("antenna-1")]  # the flood's repeat
    assert 0.6 <= a1.next_due() < 1.1  # Trickle's first point: in [I_min / 2, I_min)


def test_the_agent_watches_its_link_to_the_antenna_the_chain_gave_it() -> None:
    p = params(2, stretch_margin=1.0)
    ag = ElectionNode("agent", "agent", params=p)
    c = Committed(1, ("antenna-1", "antenna-2"), "antenna-2", True, links=(18.0, 18.0))
    ag.on_message(c.to_message("antenna-2"), 0.0)
    assert ag.status(0.0) == "cut off" and ag.chained  # antenna-2 not heard yet
    out = ag.on_tick(0.5, (R, 0.0), {"antenna-2": Heard((0.0, 0.0), 0.5)}, frozenset())
    assert ag.status(0.5) == "chained"
    assert [m for m in out.messages if isinstance(m, Stretched)] == [
        Stretched("agent", "antenna-2", 1, "agent", "antenna-2", R, False, 1)]
    base = ElectionNode("base", "base", params=p)  # the base has no chain predecessor
    base.on_message(c.to_message("antenna-1"), 0.0)
    out = base.on_tick(0.5, (0.0, 0.0), {}, frozenset())
    assert not [m for m in out.messages if isinstance(m, Stretched)]
    assert base.status(0.5) == "chained"


def test_a_loss_and_a_join_at_once_are_both_named() -> None:
    p = params(3, min_gap=0.2, period=1.0)
    pos = line(3)
    base, _ = _base_in_round(p, 0, frozenset(pos) - {"antenna-3"})
    rep = Report("antenna-1", "base", 1, "walk", ("antenna-1", "antenna-2"), (18.0, 18.0), (),
                 True)
    base.on_message(rep, 0.05)
    alive = frozenset(pos) - {"antenna-2"}
    base.on_tick(0.1, pos["base"], table(pos, "base", 0.1), alive)
    out = base.on_tick(0.2, pos["base"], table(pos, "base", 0.2), alive)
    assert _notes(out) == [("round_started", "epoch 2: lost antenna-2, joined antenna-3")]


def test_the_start_up_wait_counts_from_the_bases_first_tick() -> None:
    p = params(2, fresh=1.0)
    base = ElectionNode("base", "base", params=p)
    assert _notes(base.on_tick(5.0, (0.0, 0.0), {}, frozenset())) == []
    assert _notes(base.on_tick(5.99, (0.0, 0.0), {}, frozenset())) == []
    assert base.next_due() == pytest.approx(6.0)
    out = base.on_tick(6.0, (0.0, 0.0), {}, frozenset())
    assert _notes(out) == [("round_started", "epoch 1: first round")]
    assert out.events[0].fields() == {"epoch": 1, "reason": "first round"}


def test_ties_go_to_the_lower_index_not_the_lower_name() -> None:
    ants = ("antenna-9", "antenna-10")  # index order differs from the names' order
    p = ElectionParams(base="base", antennas=ants, agent="agent",
                       r_max={m: R for m in ("base", *ants, "agent")})
    rank = {a: i for i, a in enumerate(ants)}
    view = kn.View(0.0, (0.0, 0.0), {"antenna-9": Heard((5.0, 0.0), 0.0),
                                     "antenna-10": Heard((0.0, 5.0), 0.0)}, frozenset())
    assert kn.pick_next(p, rank, "base", view, ants, (), 0.0, 0.0) == ("antenna-9", 5.0)
    seen = (("antenna-10", 5.0, True), ("antenna-9", 5.0, True))
    assert kn.choose_agent_link(seen, ants, None, rank) == "antenna-9"


def test_an_unchained_report_does_not_hide_the_chained_ones_after_it() -> None:
    rank = {f"antenna-{i}": i for i in range(1, 5)}
    seen = (("antenna-4", 1.0, True), ("antenna-2", 3.0, True))
    assert kn.choose_agent_link(seen, ("antenna-1", "antenna-2"), "antenna-1",
                                rank) == "antenna-2"


def test_a_restarted_base_commits_its_first_decision_even_if_equal_to_the_gossiped_chain(
        ) -> None:
    """The chain in force, learnt from gossip, carries the predecessor's epoch (4); the new
    incarnation (persisted 5) commits the same chain under its own epoch, so that /chain
    rises across the restart; the round after that is unchanged again."""
    p = params(2, period=1.0)
    pos = line(2)
    base = ElectionNode("base", "base", params=p, persisted_epoch=5)
    gossip = Committed(4, ("antenna-1", "antenna-2"), "antenna-2", True).to_message("antenna-1")
    base.on_message(gossip, 0.0)
    assert base.committed is not None and base.committed.epoch == 4

    def rep(epoch: int) -> Report:
        return Report("antenna-1", "base", epoch, "walk", ("antenna-1", "antenna-2"),
                      (18.0, 18.0), (("antenna-2", 6.0, True),), True)

    base.on_tick(0.1, pos["base"], table(pos, "base", 0.1), frozenset(pos))
    base.persisted(6, 0.1)
    out = base.on_message(rep(6), 0.2)
    assert _notes(out) == [("chain_committed", "epoch 6: greedy chain of every antenna")]
    assert out.decision is not None and out.decision.epoch == 6
    assert out.decision.same_chain(Committed.of(gossip))
    base.on_tick(1.1, pos["base"], table(pos, "base", 1.1), frozenset(pos))
    base.persisted(7, 1.1)
    out = base.on_message(rep(7), 1.2)
    assert _notes(out) == [("round_unchanged", "epoch 7: greedy chain of every antenna")]


def test_the_first_round_waits_settle_after_the_first_tick_even_with_a_table() -> None:
    """Real time: the first walk must not miss a neighbour whose first pose is on its way."""
    p = params(2, settle=0.9)
    pos = line(2)
    base = ElectionNode("base", "base", params=p)
    for now in (0.0, 0.3, 0.89):
        out = base.on_tick(now, pos["base"], table(pos, "base", now), frozenset(pos))
        assert _notes(out) == [] and base.round is None
        assert base.next_due() == pytest.approx(0.9)
    out = base.on_tick(0.9, pos["base"], table(pos, "base", 0.9), frozenset(pos))
    assert _notes(out) == [("round_started", "epoch 1: first round")]


@pytest.mark.parametrize(("order", "holds"), [
    (("antenna-1", "antenna-2", "antenna-3"), False),  # antenna-2 lost: antenna-1-3 is new
    (("antenna-1", "antenna-3", "antenna-2"), True),  # a link of the chain in force
])
def test_a_probed_link_over_a_lost_antenna_holds_only_inside_the_walk_margin(
        order: tuple[str, ...], holds: bool) -> None:
    p = params(3, margin=2.0)
    pos: dict[str, Vec] = {"base": (0.0, 0.0), "antenna-1": (18.0, 0.0),
                           "antenna-2": (30.0, 0.0), "antenna-3": (41.0, 0.0),
                           "agent": (90.0, 0.0)}  # antenna-1 to 3: 23 m, in r_max, not r_max - 2
    a1 = ElectionNode("antenna-1", "antenna", params=p)
    a1.on_message(Committed(1, order, order[-1], True).to_message("base"), 0.0)
    a1.on_tick(0.0, pos["antenna-1"], table(pos, "antenna-1", 0.0), frozenset(pos))
    path = tuple(a for a in order if a != "antenna-2") if not holds else order
    out = a1.on_message(Probe("base", "antenna-1", 2, path, (18.0,), ()), 0.0)
    sent = [m for m in out.messages if isinstance(m, Probe | Report)]
    if holds:
        assert sent == [Probe("antenna-1", "antenna-3", 2, path, (18.0, 23.0), ())]
    else:
        assert sent == [Report("antenna-1", "base", 2, "probe", ("antenna-1",), (18.0,), (),
                               False)]
