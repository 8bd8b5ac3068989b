"""Initial positions: explicit, or the paper's random start (Section 4).

"The 7 antennas randomly distributed around the base station following an uniform
distribution centered in position [0 0] with an interval of 50 m on the coordinates and
verifying that a virtual chain is formed": we resample until the greedy chain of Section 3.2
takes every antenna, the agent is covered by an antenna (Section 3.1: "the agent is
connected if p_n+1 lies in I_i" of an antenna of the chain; the mission starts covered), and
no two bodies (base, antennas, agent) are closer than d_min, nor any
antenna closer than d_min to a wall.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manet_mesh.geometry import as_segment_array, point_segment_distances
from manet_mesh.network.chain import greedy_chain
from manet_mesh.scenario import Scenario

MAX_DRAWS = 20_000  # bound on rejection sampling attempts [1]


class InitialisationError(RuntimeError):
    pass


def _agent_covered(pos: NDArray[np.float64], r_max: NDArray[np.float64]) -> bool:
    """The agent and some antenna hear each other (both radio disks contain the other)."""
    d = np.hypot(*(pos[1:-1] - pos[-1]).T)
    return bool(np.any((d <= r_max[1:-1]) & (d <= r_max[-1])))


def initial_positions(scenario: Scenario, seed: int | None = None) -> NDArray[np.float64]:
    """(n + 2, 2) positions indexed like the paper: base, antennas 1..n, agent."""
    n = scenario.n_antennas
    pos = np.zeros((n + 2, 2))
    pos[0] = scenario.base
    pos[-1] = scenario.agent.start
    r_max = np.array([s.r_max for s in scenario.nodes])
    d_min = np.array([s.d_min for s in scenario.nodes])
    if scenario.antenna_init == "explicit":
        pos[1:-1] = scenario.antenna_positions
        return pos
    rng = np.random.default_rng(scenario.seed if seed is None else seed)
    walls = as_segment_array(scenario.obstacles)
    half = scenario.init_square / 2.0
    center = np.asarray(scenario.init_center)
    for _ in range(MAX_DRAWS // 100):
        placed = 0
        for _ in range(MAX_DRAWS // 10):
            cand = center + rng.uniform(-half, half, size=2)
            others = np.vstack([pos[: placed + 1], pos[-1:]])
            need = np.maximum(d_min[1 + placed], np.r_[d_min[: placed + 1], d_min[-1]])
            if np.any(np.hypot(*(others - cand).T) < need):
                continue
            if len(walls) and point_segment_distances(cand, walls).min() < d_min[1 + placed]:
                continue
            pos[1 + placed] = cand
            placed += 1
            if placed == n:
                break
        if placed == n and len(greedy_chain(pos, r_max)) == n and _agent_covered(pos, r_max):
            return pos
    raise InitialisationError(
        f"{scenario.source}: no initial placement of {n} antennas in a "
        f"{scenario.init_square:g} m square formed a chain in {MAX_DRAWS} draws")
