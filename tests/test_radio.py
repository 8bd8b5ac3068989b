"""Radio graph G, communication matrix C (eq. 11), bridge condition (eqs. 12-13)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from manet_mesh.network.radio import (
    bidirectional,
    bridge_holds,
    communication_matrix,
    hop_counts,
    path_redundancy,
    radio_graph,
    reachability,
    reaches,
)


@st.composite
def configurations(draw: st.DrawFn, max_n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(2, max_n))
    pos = draw(hnp.arrays(np.float64, (n, 2), elements=st.floats(-40.0, 40.0)))
    r = draw(hnp.arrays(np.float64, (n,), elements=st.sampled_from([8.0, 12.0, 20.0, 30.0])))
    return pos, r


def line(n_nodes: int, spacing: float = 10.0) -> np.ndarray:
    return np.column_stack([np.arange(n_nodes) * spacing, np.zeros(n_nodes)])


# -- G -------------------------------------------------------------------------------------


def test_radio_graph_definition_and_asymmetry() -> None:
    pos = np.array([[0.0, 0.0], [15.0, 0.0], [0.0, 30.0]])
    g = radio_graph(pos, np.array([20.0, 10.0, 40.0]))
    # g_ij: p_j inside the disk of radius r_max_i around p_i
    assert g.tolist() == [[False, True, False], [False, False, False], [True, True, False]]
    assert not np.array_equal(g, g.T)
    assert not np.any(np.diag(g))
    # equal radii: symmetric (the paper's remark after the definition of G)
    g_eq = radio_graph(pos, np.full(3, 20.0))
    assert np.array_equal(g_eq, g_eq.T)


def test_radio_graph_range_is_closed_and_checks_lengths() -> None:
    pos = np.array([[0.0, 0.0], [24.0, 0.0]])
    assert radio_graph(pos, np.array([24.0, 23.999])).tolist() == [[False, True], [False, False]]
    with pytest.raises(ValueError, match="r_max"):
        radio_graph(pos, np.array([24.0]))


@given(configurations())
def test_radio_graph_matches_pairwise_definition(cfg: tuple) -> None:
    pos, r = cfg
    g = radio_graph(pos, r)
    for i in range(len(pos)):
        for j in range(len(pos)):
            want = i != j and float(np.hypot(*(pos[j] - pos[i]))) <= r[i]
            assert bool(g[i, j]) == want


# -- C (eq. 11) vs reachability ------------------------------------------------------------


@given(configurations())
@example(cfg=(np.array([[0.0, 22.0], [22.0, 0.0], [22.0, 22.0]]), np.full(3, 30.0)))  # 2 hops
@example(cfg=(np.column_stack([np.arange(8) * 10.0, np.zeros(8)]), np.full(8, 12.0)))
def test_communication_matrix_agrees_with_reachability(cfg: tuple) -> None:
    """Eq. (11) with its default number of hops: c_ij > 0 iff j is reachable from i."""
    pos, r = cfg
    g = radio_graph(pos, r)
    c = communication_matrix(g)
    reach = reachability(g)
    off = ~np.eye(len(pos), dtype=bool)
    assert np.array_equal((c > 0)[off], reach[off])


@given(configurations())
def test_communication_matrix_with_n_plus_1_hops_agrees_with_reachability(cfg: tuple) -> None:
    """Oracle check: with N - 1 hops (the longest simple path among N nodes) C and the
    csgraph reachability must agree exactly."""
    pos, r = cfg
    g = radio_graph(pos, r)
    c = communication_matrix(g, hops=len(pos) - 1)
    off = ~np.eye(len(pos), dtype=bool)
    assert np.array_equal((c > 0)[off], reachability(g)[off])


def test_default_hops_cover_a_full_chain_through_every_antenna() -> None:
    """Base -> antenna 1 -> ... -> antenna n -> agent needs n + 1 hops: the bridge (eq. 13)
    must be seen by C when it holds."""
    for n in (1, 2, 3, 5):
        pos = line(n + 2)
        r = np.full(n + 2, 12.0)
        assert bridge_holds(pos, r)
        c = communication_matrix(radio_graph(pos, r))
        assert c[0, -1] * c[-1, 0] != 0, f"n={n}: C misses the only base-agent path"


def test_communication_matrix_counts_walks() -> None:
    # path graph 0 - 1 - 2: walks of length <= 2 (hops=2)
    g = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    c = communication_matrix(g, hops=2)
    assert c.tolist() == [[1, 1, 1], [1, 2, 1], [1, 1, 1]]
    gi = g.astype(np.int64)
    assert np.array_equal(communication_matrix(g, hops=3), gi + gi @ gi + gi @ gi @ gi)


def test_hop_counts() -> None:
    g = radio_graph(line(4), np.full(4, 12.0))
    assert hop_counts(g, 0).tolist() == [0.0, 1.0, 2.0, 3.0]
    g_one_way = radio_graph(line(3), np.array([12.0, 12.0, 5.0]))
    assert hop_counts(g_one_way, 2).tolist() == [np.inf, np.inf, 0.0]


# -- bridge (eqs. 12-13) -------------------------------------------------------------------


def test_bridge_holds_along_a_chain_within_range() -> None:
    assert bridge_holds(line(5), np.full(5, 12.0))


def test_bridge_breaks_at_a_gap() -> None:
    pos = line(5)
    pos[3:] += [5.0, 0.0]  # 15 m gap between antennas 2 and 3
    assert not bridge_holds(pos, np.full(5, 12.0))


def test_one_way_link_is_not_a_bridge() -> None:
    pos = line(4)
    r = np.full(4, 12.0)
    r[-1] = 5.0  # the agent hears antenna 2 but cannot answer it
    g = radio_graph(pos, r)
    assert g[2, 3] and not g[3, 2]
    assert not bidirectional(g, 0, 3)
    assert not bridge_holds(pos, r)
    # even with the base reaching the agent directly, the agent cannot answer
    r2 = r.copy()
    r2[0] = 31.0
    g2 = radio_graph(pos, r2)
    assert reachability(g2)[0, 3] and not reachability(g2)[3, 0]
    assert not bridge_holds(pos, r2)


def test_bridge_may_go_around_a_one_way_link() -> None:
    # 0 talks to 1 and 2; 1 cannot answer 0 (short range) but 2 can; 3 is the agent
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0], [18.0, 4.0]])
    r = np.array([12.0, 9.5, 14.0, 9.5])
    g = radio_graph(pos, r)
    assert g[0, 1] and not g[1, 0]
    assert bidirectional(g, 0, 3) and bridge_holds(pos, r)


# -- path_redundancy -----------------------------------------------------------------------


def test_path_redundancy_counts_two_disjoint_routes() -> None:
    # base, antennas above/below the axis (14 m apart: not linked), agent: two 2-hop routes
    # each way, no direct link and no longer walk, whatever the number of hops counted
    pos = np.array([[0.0, 0.0], [10.0, 7.0], [10.0, -7.0], [20.0, 0.0]])
    r = np.full(4, 13.0)
    assert path_redundancy(pos, r) == (2, 2)
    c = communication_matrix(radio_graph(pos, r), hops=3)
    assert (c[0, 3], c[3, 0]) == (2, 2)


def test_walk_counts_with_a_direct_one_way_link() -> None:
    pos = np.array([[0.0, 0.0], [10.0, 7.0], [10.0, -7.0], [20.0, 0.0]])
    r = np.array([13.0, 13.0, 13.0, 21.0])  # the agent hears the base directly, not back
    g = radio_graph(pos, r)
    assert g[3, 0] and not g[0, 3]
    c2 = communication_matrix(g, hops=2)
    assert c2[0, 3] == 2  # base -> a1/a2 -> agent
    assert c2[3, 0] == 3  # agent -> base, agent -> a1 -> base, agent -> a2 -> base
    c3 = communication_matrix(g, hops=3)
    assert c3[0, 3] == 2  # no 3-hop walk forward
    # back adds agent -> base -> a_i -> base and agent -> a_i -> agent -> base
    assert c3[3, 0] == 3 + 4
    # path_redundancy reports exactly C's two entries
    c = communication_matrix(g)
    assert path_redundancy(pos, r) == (int(c[0, 3]), int(c[3, 0]))


def test_path_redundancy_sees_the_straight_chain() -> None:
    """One route base -> 1 -> 2 -> agent: redundancy (1, 1), not zero, for a holding bridge."""
    pos = line(4)
    r = np.full(4, 12.0)
    assert bridge_holds(pos, r)
    assert path_redundancy(pos, r) == (1, 1)


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 12), st.floats(0.0, 0.6), st.integers(0, 2**32 - 1))
def test_reaches_agrees_with_the_graph_search(n: int, density: float, seed: int) -> None:
    """The breadth-first `reaches` (the per-step bridge check) against scipy's search."""
    rng = np.random.default_rng(seed)
    g = rng.random((n, n)) < density
    np.fill_diagonal(g, False)
    for i in range(n):
        hops = hop_counts(g, i)
        for j in range(n):
            if i != j:
                assert reaches(g, i, j) == bool(np.isfinite(hops[j])), (i, j)
