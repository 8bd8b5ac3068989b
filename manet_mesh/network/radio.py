"""Radio graph G, communication matrix C (eq. 11) and the bridge condition (eq. 13).

Indexing follows the paper: node 0 is the base station, 1..n the antennas, n+1 the agent.
g_ij = 1 when p_j lies in the disk I_i of radius r_max_i around p_i (i can talk to j), so G
is asymmetric when the radii differ.  C = G + G^2 + ... (eq. 11, see communication_matrix for
the number of hops) counts walks; it is exact but O(N^4) and its counts overflow int64 for
dense swarms beyond ~18 nodes, so it is kept for small swarms and as the oracle for the
csgraph reachability used everywhere else.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manet_mesh.geometry import segments_cross

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def radio_graph(positions: FloatArray, r_max: FloatArray, walls: FloatArray | None = None,
                los_factor: float = 1.0) -> BoolArray:
    """G as a boolean (N, N) matrix: G[i, j] when ||p_j - p_i|| <= r_max[i], G[i, i] False.

    With `walls` ((M, 4) segments [m]) and `los_factor` < 1, the radio of a run with `--los`:
    an edge longer than los_factor r_max[i] exists only if no wall touches the line between
    the two nodes, the rule network/link.py's LinkModel delivers by (a test holds them
    equal), so that the bridge a run is judged by is the radio its nodes had.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(r_max, dtype=np.float64).reshape(-1)
    if r.shape[0] != p.shape[0]:
        raise ValueError(f"r_max has {r.shape[0]} entries for {p.shape[0]} positions")
    dist = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    g = dist <= r[:, None]
    np.fill_diagonal(g, False)
    if walls is not None and len(walls) and los_factor < 1.0:
        band = g & (dist > r[:, None] * los_factor)
        cut: dict[tuple[int, int], bool] = {}
        for i, j in zip(*np.nonzero(band), strict=True):
            key = (min(i, j), max(i, j))  # the line is the same both ways
            if key not in cut:
                cut[key] = line_cut(p[i], p[j], walls)
            if cut[key]:
                g[i, j] = False
    return np.asarray(g)


def line_cut(a: FloatArray, b: FloatArray, walls: FloatArray) -> bool:
    """Some wall touches the line a-b (geometry.segments_cross, bounding boxes first)."""
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    lo_x, hi_x, lo_y, hi_y = min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)
    for w in walls:
        wx0, wy0, wx1, wy1 = (float(v) for v in w)
        if max(wx0, wx1) < lo_x or min(wx0, wx1) > hi_x or max(wy0, wy1) < lo_y \
                or min(wy0, wy1) > hi_y:
            continue
        if segments_cross((ax, ay, bx, by), (wx0, wy0, wx1, wy1)):
            return True
    return False


def communication_matrix(g: BoolArray, hops: int | None = None) -> NDArray[np.int64]:
    """C = G + G^2 + ... + G^hops (eq. 11); hops defaults to N - 1 = n + 1.

    The paper sums to G^n, but the path from the base through all n antennas to the agent has
    n + 1 hops, so G^n alone misses it (found by the reachability cross-check test); N - 1 is
    the longest simple path among N nodes.  Entries count walks (the paper's "crude
    measurement of the degree of redundancy").
    """
    gi = np.asarray(g, dtype=np.int64)
    n_hops = max(1, gi.shape[0] - 1) if hops is None else hops
    c = np.zeros_like(gi)
    power = np.eye(gi.shape[0], dtype=np.int64)
    for _ in range(n_hops):
        power = power @ gi
        c += power
    return c


def reachability(g: BoolArray) -> BoolArray:
    """R[i, j] when a message from i reaches j over any number of hops (i != j)."""
    gi = np.asarray(g, dtype=bool)
    from scipy.sparse import csr_matrix  # here: 0.4 s of import a node process may not need
    from scipy.sparse.csgraph import shortest_path

    hops = shortest_path(csr_matrix(gi.astype(np.float64)), method="D", unweighted=True)
    r = np.isfinite(hops)
    np.fill_diagonal(r, False)
    return np.asarray(r)


def hop_counts(g: BoolArray, source: int) -> FloatArray:
    """Fewest hops from `source` to every node (inf where unreachable)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    out = shortest_path(
        csr_matrix(np.asarray(g, dtype=np.float64)), method="D", unweighted=True, indices=source
    )
    return np.asarray(out, dtype=np.float64)


def reaches(g: BoolArray, i: int, j: int) -> bool:
    """A message from i reaches j over some number of hops (breadth first over the rows of
    G: a swarm is a few dozen nodes, where this is ~30x cheaper than a scipy graph search)."""
    gi = np.asarray(g, dtype=bool)
    seen = np.zeros(gi.shape[0], dtype=bool)
    seen[i] = True
    frontier = seen.copy()
    while frontier.any():
        nxt = gi[frontier].any(axis=0) & ~seen
        if nxt[j]:
            return True
        seen |= nxt
        frontier = nxt
    return bool(seen[j] and i == j)


def bidirectional(g: BoolArray, i: int, j: int) -> bool:
    """Eq. (12): c_ij * c_ji != 0, computed by reachability."""
    return reaches(g, i, j) and reaches(g, j, i)


def bridge_holds(positions: FloatArray, r_max: FloatArray) -> bool:
    """Eq. (13) for the paper's indexing: base (0) and agent (last) talk both ways."""
    g = radio_graph(positions, r_max)
    return bidirectional(g, 0, g.shape[0] - 1)


def path_redundancy(positions: FloatArray, r_max: FloatArray) -> tuple[int, int]:
    """(c_0,n+1, c_n+1,0): walks base -> agent and back within n hops (small swarms only)."""
    c = communication_matrix(radio_graph(positions, r_max))
    return int(c[0, -1]), int(c[-1, 0])
