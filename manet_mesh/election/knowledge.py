"""What one node can judge from its own knowledge: its position and its neighbour table.

Pure functions, no state.  They are the only place distances are measured, so every choice
of the walk (Section 3.2 step 2), every link judgement of a probe and every agent distance
(step 4) follows the same rules:
- a neighbour counts only when heard within `fresh` seconds; an entry in the table means the
  neighbour's own transmission reached us, so a chosen link works both ways when radii are
  equal (and the chooser also checks its own disk, as the paper's I_{k_j});
- ties on distance go to the antenna listed first in `ElectionParams.antennas` (the paper's
  index order), as `manet_mesh.network.chain.greedy_chain` does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from manet_mesh.election.messages import AgentSeen, ElectionParams, Heard, Vec
from manet_mesh.geometry import segments_cross


@dataclass(frozen=True, slots=True)
class View:
    """A node's knowledge at its last tick."""

    now: float = -math.inf  # [s]
    pos: Vec | None = None  # own position [m]
    table: Mapping[str, Heard] = field(default_factory=dict)
    alive: frozenset[str] = frozenset()  # from liveliness: a hint, never a proof


def distance_to(params: ElectionParams, view: View, other: str, now: float) -> float | None:
    """Distance [m] to `other` as heard within `fresh` of `now`, else None."""
    h = view.table.get(other)
    if view.pos is None or h is None or now - h.t > params.fresh:
        return None
    return math.hypot(h.pos[0] - view.pos[0], h.pos[1] - view.pos[1])


def attenuation(params: ElectionParams, view: View, other: str) -> float:
    """The factor on r_max of my link to `other`: `los_factor` when a wall touches the line
    to where I last heard it (a run with `--los`), else 1."""
    h = view.table.get(other)
    if params.los_factor >= 1.0 or not params.walls or h is None or view.pos is None:
        return 1.0
    line = (view.pos[0], view.pos[1], h.pos[0], h.pos[1])
    return params.los_factor if any(segments_cross(line, w) for w in params.walls) else 1.0


def pick_next(params: ElectionParams, rank: Mapping[str, int], me: str, view: View,
              members: tuple[str, ...], chain: tuple[str, ...],
              now: float, margin: float) -> tuple[str, float] | None:
    """Step 2: the closest un-chained member inside my disk (r_max - margin), or None."""
    best: tuple[float, int, str] | None = None
    for m in members:
        if m == me or m in chain:
            continue
        d = distance_to(params, view, m, now)
        if d is None or d > params.r_max[me] * attenuation(params, view, m) - margin:
            continue
        cand = (d, rank.get(m, len(rank)), m)
        if best is None or cand < best:
            best = cand
    return None if best is None else (best[2], best[0])


def link_holds(params: ElectionParams, a: str, b: str, d: float | None,
               factor: float = 1.0) -> bool:
    """A kept chain's link a-b holds when heard and within both ranges (chain_is_connected),
    times `factor` (`attenuation`, when a wall is in the way)."""
    return d is not None and d <= min(params.r_max[a], params.r_max[b]) * factor


def agent_seen(params: ElectionParams, me: str, view: View, now: float) -> AgentSeen | None:
    """My distance to the agent's last heard position, however old (flagged if not fresh)."""
    agent = params.agent
    h = view.table.get(agent) if agent is not None else None
    if agent is None or h is None or view.pos is None:
        return None
    d = math.hypot(h.pos[0] - view.pos[0], h.pos[1] - view.pos[1])
    return (me, d, now - h.t <= params.fresh)


def choose_agent_link(seen: tuple[AgentSeen, ...], order: tuple[str, ...],
                      previous: str | None, rank: Mapping[str, int]) -> str | None:
    """Step 4: the chained antenna closest to the agent, fresh reports first.

    When no chained antenna has ever heard the agent, the previous link is kept if it is
    still chained (the agent was last attached there), else there is none.
    """
    best: tuple[bool, float, int, str] | None = None
    for name, d, fresh in seen:
        if name not in order:
            continue
        cand = (not fresh, d, rank.get(name, len(rank)), name)
        if best is None or cand < best:
            best = cand
    if best is not None:
        return best[3]
    return previous if previous in order else None


def walk_links_ok(params: ElectionParams, chain: tuple[str, ...],
                  links: tuple[float, ...], margin: float) -> bool:
    """The base's recheck of a walk: one judged hop per antenna, each inside r_max - margin."""
    if len(links) != len(chain) or len(set(chain)) != len(chain):
        return False
    hops = (params.base, *chain)
    return all(d <= params.r_max[hops[j]] - margin for j, d in enumerate(links))


def kept_links_ok(params: ElectionParams, path: tuple[str, ...],
                  links: tuple[float, ...]) -> bool:
    """The base's recheck of a probe: every hop of the kept chain judged within range."""
    if len(links) != len(path):
        return False
    hops = (params.base, *path)
    return all(link_holds(params, hops[j], hops[j + 1], d) for j, d in enumerate(links))
