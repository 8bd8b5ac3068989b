"""The virtual chain of Section 3.2, exactly as the paper writes it.

Node indices are the paper's: 0 the base, 1..n the antennas, n+1 the agent.  A chain is the
tuple k = (k_1, ..., k_n) of antenna indices from the base outward.

1. from the base k_0, the closest antenna inside I_0 becomes k_1;
2. from the current k_j, the closest remaining antenna inside I_{k_j} becomes k_{j+1};
3. repeat while antennas remain; if all n were chained use the new chain, else keep k(t_{k-1});
4. the agent attaches to its closest antenna (not necessarily k_n).

What to do when the kept chain itself is broken is not in the paper; that policy lives with
whoever owns the chain (the supervisor, or the election protocol) and is documented there.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Chain = tuple[int, ...]


def greedy_chain(positions: FloatArray, r_max: FloatArray, members: Chain | None = None) -> Chain:
    """Steps 1-3 of Section 3.2: the greedy chain, possibly partial.

    `positions` and `r_max` are indexed by node (0 base .. n+1 agent); `members` restricts the
    antennas considered (default: all of 1..n).  Ties on distance go to the lower index, so the
    result is a deterministic function of its inputs.
    """
    p = np.asarray(positions, dtype=np.float64)
    n = p.shape[0] - 2
    remaining = list(range(1, n + 1)) if members is None else sorted(members)
    chain: list[int] = []
    current = 0
    while remaining:
        cx, cy = float(p[current, 0]), float(p[current, 1])
        radius = float(r_max[current])
        best, best_d = -1, math.inf
        for idx in remaining:
            d = math.hypot(float(p[idx, 0]) - cx, float(p[idx, 1]) - cy)
            if d <= radius and d < best_d:
                best, best_d = idx, d
        if best < 0:
            break
        chain.append(best)
        remaining.remove(best)
        current = best
    return tuple(chain)


def closest_antenna(positions: FloatArray, candidates: Chain) -> int:
    """Step 4: the antenna closest to the agent (the last row of `positions`)."""
    if not candidates:
        raise ValueError("closest_antenna needs at least one candidate antenna")
    p = np.asarray(positions, dtype=np.float64)
    ax, ay = float(p[-1, 0]), float(p[-1, 1])
    return min(candidates, key=lambda i: (math.hypot(p[i, 0] - ax, p[i, 1] - ay), i))


def carried(positions: FloatArray, r_max: FloatArray, chain: Chain) -> int:
    """How many antennas of `chain` carry the bridge: those from the base up to the agent's
    antenna (closest_antenna), that one included, the ones beyond it being spares; 0 when
    that antenna is farther than its r_max from the agent (the chain carries nothing)."""
    if not chain:
        return 0
    p = np.asarray(positions, dtype=np.float64)
    hook = closest_antenna(p, chain)
    reach = math.hypot(float(p[hook, 0] - p[-1, 0]), float(p[hook, 1] - p[-1, 1]))
    return chain.index(hook) + 1 if reach <= float(r_max[hook]) else 0


def carries_more(positions: FloatArray, r_max: FloatArray, fresh: Chain,
                 previous: Chain) -> bool:
    """The greedy chain `fresh` carries the bridge with more antennas than `previous`
    (`carried`).

    A kept chain's spares (the antennas beyond the agent's antenna) add nothing to the
    bridge, and where they cannot pass the antennas ahead of them (a lane narrower than
    two clearances) they never will: u-turn seeds 749, 1019, 1049 and 3010 (1 in 50) stood
    20.5 m short of a via point for 390 s with three antennas carrying the bridge and six
    spares behind them, while the greedy chain, partial, carried six.
    """
    return carried(positions, r_max, fresh) > carried(positions, r_max, previous)


def chain_is_connected(positions: FloatArray, r_max: FloatArray, chain: Chain) -> bool:
    """Every consecutive pair of base + chain is within radio range both ways."""
    p = np.asarray(positions, dtype=np.float64)
    hops = (0, *chain)
    for a, b in itertools.pairwise(hops):
        d = math.hypot(float(p[a, 0] - p[b, 0]), float(p[a, 1] - p[b, 1]))
        if d > min(float(r_max[a]), float(r_max[b])):
            return False
    return True


@dataclass(frozen=True)
class ChainDecision:
    """One step's outcome of Section 3.2."""

    order: Chain  # antennas from the base outward
    agent_link: int | None  # antenna the agent attaches to (None: no antenna chained)
    complete: bool  # the greedy pass chained every antenna (else `order` was kept)


def virtual_chain(
    positions: FloatArray, r_max: FloatArray, previous: Chain | None,
    members: Chain | None = None,
) -> ChainDecision:
    """Section 3.2 steps 1-4: the new greedy chain when complete, else the previous one,
    unless the previous one is itself partial and the greedy pass chains more antennas.

    `members` are the antennas alive (default: all); "complete" means every one of them.
    The paper keeps the previous chain because it was complete; a partial one kept after a
    loss or a pause held an antenna that came back out of the chain for good (seen: a
    paused antenna, back 12 s later, never chained again in the 17 s left of the run).
    A partial greedy chain that `carries_more` of the bridge is taken too.
    """
    n = np.asarray(positions).shape[0] - 2 if members is None else len(members)
    fresh = greedy_chain(positions, r_max, members)
    complete = len(fresh) == n
    longer = previous is not None and len(fresh) > len(previous)
    order = fresh if complete or previous is None or longer or carries_more(
        positions, r_max, fresh, previous) else previous
    candidates = order or fresh
    link = closest_antenna(positions, candidates) if candidates else None
    return ChainDecision(order, link, complete)
