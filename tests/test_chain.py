"""The virtual chain of Section 3.2: greedy construction, keeping, agent attachment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from manet_mesh.network.chain import (
    ChainDecision,
    carried,
    chain_is_connected,
    closest_antenna,
    greedy_chain,
    virtual_chain,
)
from manet_mesh.network.radio import bridge_holds
from manet_mesh.node import ChainView
from manet_mesh.supervisor import Supervisor


def nodes(*xy: tuple[float, float]) -> np.ndarray:
    return np.array(xy, dtype=np.float64)


R = 12.0


def radii(pos: np.ndarray, r: float = R) -> np.ndarray:
    return np.full(len(pos), r)


# -- greedy_chain --------------------------------------------------------------------------


def test_straight_line_is_ordered_from_the_base() -> None:
    # base, antennas 1..3 shuffled along the x axis, agent
    pos = nodes((0, 0), (30, 0), (10, 0), (20, 0), (40, 0))
    assert greedy_chain(pos, radii(pos)) == (2, 3, 1)


def test_closest_first_choice_at_every_step() -> None:
    # from the base 1 (6 m) and 2 (5 m) are in range, 3 (12.8 m) is not: 2 first; from 2,
    # antenna 1 is 7.8 m and 3 is 10.4 m away: 1 next, then 3 (8.9 m) from 1
    pos = nodes((0, 0), (6, 0), (0, 5), (10, 8), (50, 50))
    chain = greedy_chain(pos, radii(pos))
    assert chain[0] == 2
    assert chain == (2, 1, 3)


def test_greedy_uses_the_current_antennas_disk() -> None:
    # I_{k_j}: antenna 1 has a long range, antenna 2 is only reachable through it
    pos = nodes((0, 0), (10, 0), (28, 0), (60, 0))
    r = np.array([12.0, 20.0, 5.0, 5.0])
    assert greedy_chain(pos, r) == (1, 2)
    r_short = np.array([12.0, 12.0, 5.0, 5.0])
    assert greedy_chain(pos, r_short) == (1,)


def test_partial_chain_when_an_antenna_is_out_of_range() -> None:
    pos = nodes((0, 0), (10, 0), (50, 50), (20, 0), (30, 0))
    assert greedy_chain(pos, radii(pos)) == (1, 3)
    # nothing in the base's range: empty chain
    far = nodes((0, 0), (100, 0), (110, 0), (120, 0))
    assert greedy_chain(far, radii(far)) == ()


def test_members_restrict_the_candidates() -> None:
    pos = nodes((0, 0), (10, 0), (20, 0), (30, 0), (40, 0))
    r = radii(pos)
    assert greedy_chain(pos, r, members=(2, 3)) == ()  # 1 was the only stepping stone
    assert greedy_chain(pos, r, members=(1, 3)) == (1,)
    assert greedy_chain(pos, r, members=(3, 1, 2)) == (1, 2, 3)  # order given is irrelevant
    assert greedy_chain(pos, r, members=()) == ()


def test_ties_go_to_the_lower_index() -> None:
    # antennas 1 and 2 mirror images 6 m from the base; then 3 is equidistant to nothing
    pos = nodes((0, 0), (6, 0), (-6, 0), (0, 6), (50, 50))
    assert greedy_chain(pos, radii(pos)) == (1, 3, 2)
    # swapping which index sits where swaps the choice, never the tie rule
    pos2 = nodes((0, 0), (-6, 0), (6, 0), (0, 6), (50, 50))
    assert greedy_chain(pos2, radii(pos2)) == (1, 3, 2)
    # deterministic: same input, same answer, every time
    assert all(greedy_chain(pos, radii(pos)) == (1, 3, 2) for _ in range(5))


def test_range_boundary_is_inclusive() -> None:
    pos = nodes((0, 0), (12, 0), (24, 0), (36, 0))
    assert greedy_chain(pos, radii(pos)) == (1, 2)


@given(
    st.integers(1, 7).flatmap(
        lambda n: hnp.arrays(np.float64, (n + 2, 2), elements=st.floats(-30.0, 30.0))
    )
)
def test_greedy_chain_invariants(pos: np.ndarray) -> None:
    r = radii(pos)
    chain = greedy_chain(pos, r)
    n = len(pos) - 2
    assert len(set(chain)) == len(chain)
    assert all(1 <= k <= n for k in chain)
    hops = (0, *chain)
    for a, b in itertools.pairwise(hops):
        assert np.hypot(*(pos[b] - pos[a])) <= r[a]  # each link inside I_{k_j}
        # closest-first: no remaining antenna in range was closer
        rest = [k for k in range(1, n + 1) if k not in hops[: hops.index(b)]]
        d = {k: float(np.hypot(*(pos[k] - pos[a]))) for k in rest}
        assert d[b] == min(d.values())
    # a maximal chain: nothing remaining is in range of its last node
    last = hops[-1]
    left = [k for k in range(1, n + 1) if k not in chain]
    assert all(np.hypot(*(pos[k] - pos[last])) > r[last] for k in left)


# -- closest_antenna -----------------------------------------------------------------------


def test_closest_antenna_to_the_agent() -> None:
    pos = nodes((0, 0), (10, 0), (20, 0), (30, 0), (21, 5))
    assert closest_antenna(pos, (1, 2, 3)) == 2  # not necessarily the last of the chain
    assert closest_antenna(pos, (3, 1)) == 3
    tie = nodes((0, 0), (10, 0), (20, 0), (15, 0))
    assert closest_antenna(tie, (2, 1)) == 1  # ties: lower index
    with pytest.raises(ValueError):
        closest_antenna(pos, ())


# -- chain_is_connected --------------------------------------------------------------------


def test_chain_is_connected_needs_both_directions() -> None:
    pos = nodes((0, 0), (10, 0), (20, 0), (25, 0))
    assert chain_is_connected(pos, radii(pos), (1, 2))
    assert chain_is_connected(pos, radii(pos), ())  # only the base: trivially
    assert not chain_is_connected(pos, radii(pos), (2, 1))  # base -> 2 is 20 m
    r = radii(pos)
    r[2] = 9.0  # 2 hears 1 only one way
    assert not chain_is_connected(pos, r, (1, 2))
    assert chain_is_connected(pos, r, (1,))


# -- virtual_chain (steps 1-4) -------------------------------------------------------------


def test_virtual_chain_uses_the_new_chain_when_complete() -> None:
    pos = nodes((0, 0), (20, 0), (10, 0), (25, 3))
    d = virtual_chain(pos, radii(pos), previous=(1, 2))
    assert d == ChainDecision(order=(2, 1), agent_link=1, complete=True)
    assert bridge_holds(pos, radii(pos))


def test_virtual_chain_keeps_the_previous_one_when_incomplete() -> None:
    pos = nodes((0, 0), (10, 0), (40, 0), (41, 1))  # antenna 2 fell out of range
    d = virtual_chain(pos, radii(pos), previous=(1, 2))
    assert d.complete is False
    assert d.order == (1, 2)  # k(t_k) := k(t_{k-1})
    assert d.agent_link == 2  # step 4 still picks the agent's closest antenna


def test_virtual_chain_takes_a_partial_chain_longer_than_a_partial_previous_one() -> None:
    """A kept chain that is itself partial (an antenna lost or paused) gives way to a partial
    greedy chain with more antennas: the antenna back in range is chained again."""
    pos = nodes((0, 0), (10, 0), (20, 0), (60, 0), (61, 1))  # antenna 3 out of range
    d = virtual_chain(pos, radii(pos), previous=(1,))
    assert (d.order, d.complete) == ((1, 2), False)
    assert virtual_chain(pos, radii(pos), previous=(2, 1)).order == (2, 1)  # as long: kept
    sup = Supervisor(radii(pos), view=ChainView(4, (1,), 1))
    view, reason = sup.update(pos)
    assert view == ChainView(5, (1, 2), 2) and reason == "a longer partial chain"


def test_virtual_chain_takes_a_partial_chain_that_carries_more_of_the_bridge() -> None:
    """u-turn seed 749: a complete kept chain whose agent's antenna is its first (the rest
    spares behind it) gives way to a partial greedy chain with more antennas up to the
    agent's antenna, if that one reaches the agent; the antenna left out rejoins."""
    pos = nodes((0, 0), (10, 0), (5, 1), (-11, 0), (20, 0))  # base, 1, 2, 3, agent
    assert greedy_chain(pos, radii(pos)) == (2, 1)  # antenna 3 is 13 m from 2: partial
    assert carried(pos, radii(pos), (1, 2, 3)) == 1 and carried(pos, radii(pos), (2, 1)) == 2
    d = virtual_chain(pos, radii(pos), previous=(1, 2, 3))
    assert (d.order, d.agent_link, d.complete) == ((2, 1), 1, False)
    sup = Supervisor(radii(pos), view=ChainView(4, (1, 2, 3), 1))
    view, reason = sup.update(pos)
    assert view == ChainView(5, (2, 1), 1)
    assert reason == "a partial chain carrying more of the bridge"
    far = nodes((0, 0), (10, 0), (5, 1), (-11, 0), (23, 0))  # the agent 13 m from antenna 1
    assert carried(far, radii(far), (2, 1)) == 0  # carries nothing: the kept chain stays
    assert virtual_chain(far, radii(far), previous=(1, 2, 3)).order == (1, 2, 3)


def test_virtual_chain_without_previous_takes_the_partial_chain() -> None:
    pos = nodes((0, 0), (10, 0), (40, 0), (12, 3))
    d = virtual_chain(pos, radii(pos), previous=None)
    assert d.complete is False
    assert d.order == (1,)
    assert d.agent_link == 1
