"""The paper's central supervisor (Fig. 1, Section 3.2): owns the virtual chain.

It sees every position (as in the paper, its control plane bypasses the radio model) and, each
step, runs Section 3.2; a change of order or of the agent's link is a new epoch.  One rule is
ours: the paper keeps the previous chain whenever the greedy pass cannot chain every antenna,
but a kept chain whose own links exceed r_max is no chain at all (FIELD-NOTES: "a stale chain
kept after a link exceeds r_max").  Then the supervisor adopts the partial greedy chain; the
antennas it leaves out run the policy's "rejoin" task until a complete chain forms again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manet_mesh.network.chain import (
    chain_is_connected,
    closest_antenna,
    greedy_chain,
    virtual_chain,
)
from manet_mesh.node import ChainView


@dataclass
class Supervisor:
    r_max: NDArray[np.float64]  # per node [m]
    margin: float = 0.0  # a new chain's links must be this much shorter than r_max [m]
    view: ChainView | None = None

    def update(self, positions: NDArray[np.float64],
               members: tuple[int, ...] | None = None) -> tuple[ChainView, str | None]:
        """This step's chain, and a reason string when it changed (a new epoch).

        `members`: the antennas alive (default all); a lost one is dropped from the kept chain,
        and the chain it leaves behind is judged like any other (kept if connected).
        A new greedy chain whose links come within `margin` of r_max is not adopted while the
        previous chain holds: the decision takes effect a step later, after both ends of a
        link may have moved v_max T apart, and a link taken at 23.4 m of 24 broke that way.
        """
        prev = self.view.order if self.view is not None else None
        if members is not None and prev is not None and not set(prev) <= set(members):
            prev = tuple(i for i in prev if i in members)  # a lost antenna leaves the chain
        # The margin guards a change of chain; the first chain is the one the start formed
        # (initial_positions checks it with r_max, as Section 3.1 assumes).
        margin = self.margin if self.view is not None else 0.0
        decision = virtual_chain(positions, self.r_max - margin, prev, members)
        order, link = decision.order, decision.agent_link
        reason = ("greedy chain of every antenna" if decision.complete
                  else "a longer partial chain" if prev is not None and len(order) > len(prev)
                  else "a partial chain carrying more of the bridge"
                  if prev is not None and order != prev else "kept previous")
        if not decision.complete and not chain_is_connected(positions, self.r_max, order):
            order = greedy_chain(positions, self.r_max, members)
            link = closest_antenna(positions, order) if order else None
            reason = "previous chain broken: partial greedy chain"
        if self.view is not None and (order, link) == (self.view.order, self.view.agent_link):
            return self.view, None
        epoch = 0 if self.view is None else self.view.epoch + 1
        self.view = ChainView(epoch, order, link)
        return self.view, reason
