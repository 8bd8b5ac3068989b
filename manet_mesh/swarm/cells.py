"""Neighbour-only traffic: which keys a node publishes on and listens to, by where it is.

Full fan-out (every pose to every process) costs every node N decodes a step, N^2 in all,
although the link model drops everything from beyond r_max.  Here the plane is cut into
square cells of side L = R + m (R: the largest radio range of the run, m: a margin) and a
node publishes its poses and broadcast election messages under its cell's key
(`cell/<i>/<j>/...`), listening to the 3 x 3 block of cells around its own.  Unicast
election messages go under the addressee's key (`to/<name>/...`): every other node in range
would hear them and ignore them (election/messages.py), so not sending them changes nothing.

Why nothing the link model would deliver is lost (the invariant the tests check):
- a sender within R of the receiver lies in the block around the receiver's cell, wherever
  the receiver is inside it (L >= R);
- when the receiver moves into a new cell it keeps the previous cell's block too, until it
  leaves that cell's neighbourhood: while the new block's declarations travel to the
  publishers (milliseconds of wall time), it is still within m of the old cell, which that
  block covers for any sender within R;
- the link model never reaches beyond R (walls only shorten it), so the cells decide only
  what could never be delivered.
Some processes must hear every pose whatever the range: the base judges the bridge (eq. 13)
on everyone's latest pose, so it listens to every cell's poses.  Every node must read the
agent's `done_at` (it ends the run everywhere), so a pose that carries it goes under `all/`.
Before that the agent's poses go under its cell like anyone's: sent to all 50 processes of a
large swarm every step, they woke every process on 2 cores at once and the last one took
the message ~10 ms late (measured: the agent's poses then had a p50 of 10.7 ms, 7x the
others', and made most of the latency's p99).

Pure: no Zenoh, no clock; the Zenoh transport and the in-memory bus both use it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

Cell = tuple[int, int]

MARGIN_TIME = 2.0  # the margin m covers this much of the fastest node's motion [sim s]
MIN_MARGIN = 1.0  # [m]


@dataclass(frozen=True)
class CellGrid:
    side: float  # L [m]

    def __post_init__(self) -> None:
        if not (self.side > 0.0 and math.isfinite(self.side)):
            raise ValueError(f"CellGrid.side must be a positive finite length, got {self.side!r}")

    def cell_of(self, pos: tuple[float, float]) -> Cell:
        x, y = pos
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"position must be finite, got {pos!r}")
        return (math.floor(x / self.side), math.floor(y / self.side))

    @staticmethod
    def block(cell: Cell) -> frozenset[Cell]:
        """The 3 x 3 cells around `cell` (itself included)."""
        i, j = cell
        return frozenset((i + di, j + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1))


def grid_for(r_max: Iterable[float], v_max: Iterable[float]) -> CellGrid | None:
    """The grid of a run whose nodes have these ranges [m] and top speeds [m/s]; None when a
    range is infinite (every node may hear every other: no cells)."""
    reach = max(r_max)
    if not math.isfinite(reach):
        return None
    margin = max(MIN_MARGIN, MARGIN_TIME * max(v_max))
    return CellGrid(reach + margin)


@dataclass
class Scope:
    """The cells one node listens to as it moves: its cell's block and its previous one's."""

    grid: CellGrid
    cell: Cell | None = None  # where the node is
    previous: Cell | None = None  # the cell it was in before (its block is still held)
    listening: frozenset[Cell] = field(default_factory=frozenset)

    def move(self, pos: tuple[float, float]) -> tuple[frozenset[Cell], frozenset[Cell]]:
        """The node is at `pos` [m]: (cells to start listening to, cells to stop), in that
        order of use (declare the new before dropping the old)."""
        cell = self.grid.cell_of(pos)
        if cell == self.cell:
            return frozenset(), frozenset()
        if self.cell is not None:
            self.previous = self.cell
        self.cell = cell
        want = CellGrid.block(cell)
        if self.previous is not None:
            want |= CellGrid.block(self.previous)
        add, drop = want - self.listening, self.listening - want
        self.listening = want
        return add, drop
