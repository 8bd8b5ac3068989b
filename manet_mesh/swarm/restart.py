"""`--restart NAME@T`: the node comes back at sim time T as a new process and incarnation.

A crashed robot that reboots, a base station power-cycled: the process starts again where the
body is (its last logged position: a robot does not teleport while its software is down),
with a fresh state (no neighbour knowledge, no chain), and rejoins the running swarm through
the same mechanisms as anyone else (liveliness, poses, the election's next round).  If the
node still runs at T it is killed first (SIGKILL, then respawn: a reboot).  The base's
persisted epoch (nodes/base.epoch) carries over, so its first commit after the restart is
above every epoch before it.

Real time only, for now: in lockstep every node waits for every member at every step, and the
virtual clock's coordinator admits no new member; both would need a join protocol of their
own (refused by `validate_restarts` with that reason).

The restarted process writes nodes/<name>.r<k>.mcap (k = 1, 2, ...); merge puts the node's
logs together (for a step in two of them, the later log wins).  Pure module: parsing,
validation and the schedule; starting processes is the launcher's.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

from manet_mesh.swarm.faults import Fault


@dataclass(frozen=True)
class Restart:
    node: str
    at: float  # [sim s]
    origin: str = field(default="", compare=False)  # a file entry, the nemesis; for errors

    def spec(self) -> str:
        return f"--restart {self.node}@{self.at:g}"

    def label(self) -> str:
        return f"{self.origin}: {self.spec()}" if self.origin else self.spec()


def parse_restart(text: str) -> Restart:
    """`NAME@T`; ValueError naming the option otherwise."""
    name, sep, when = text.partition("@")
    if not sep or not name or "+" in when:
        raise ValueError(f"--restart {text!r}: expected NAME@T (a node name, '@', a sim time)")
    try:
        at = float(when)
    except ValueError:
        raise ValueError(f"--restart {text!r}: T = {when!r} is not a number of sim "
                         "seconds") from None
    if not math.isfinite(at) or at < 0.0:
        raise ValueError(f"--restart {text!r}: T must be a finite time >= 0 s, got {when}")
    return Restart(name, at)


def validate_restarts(restarts: Sequence[Restart], faults: Sequence[Fault],
                      names: Collection[str], *, clock: str, duration: float) -> None:
    """Refuse restarts that cannot be carried out, before any process starts."""
    seen: dict[tuple[str, float], Restart] = {}
    for r in restarts:
        if r.node not in names:
            raise ValueError(f"{r.label()}: {r.node!r} is not a node of the scenario "
                             f"({', '.join(names)})")
        if clock != "realtime":
            raise ValueError(f"{r.label()}: --restart needs --clock realtime (in lockstep every "
                             "node waits for every member at every step, and the virtual "
                             "clock admits no new member: neither has a join protocol yet)")
        if r.at <= 0.0 or r.at >= duration:
            raise ValueError(f"{r.label()}: T = {r.at:g} s must be inside the run "
                             f"(0, {duration:g}) s")
        if (r.node, r.at) in seen:
            raise ValueError(f"{r.label()}: given twice")
        seen[(r.node, r.at)] = r
        for f in faults:
            if f.node == r.node and f.kind == "pause" and f.at <= r.at <= f.at + f.duration:
                raise ValueError(f"{r.label()}: {r.node} is paused then ({f.spec()})")
            if f.node == r.node and f.kind == "kill" and f.at == r.at:
                raise ValueError(f"{r.label()}: {f.spec()} at the same time; a restart of a "
                                 "running node kills it first")


class RestartSchedule:
    """Which restarts are due by sim time `now`, each once, in time order (sans-IO)."""

    def __init__(self, restarts: Sequence[Restart]) -> None:
        self._todo = sorted(restarts, key=lambda r: (r.at, r.node))

    def due(self, now: float) -> list[Restart]:
        out = [r for r in self._todo if r.at <= now]
        self._todo = self._todo[len(out):]
        return out

    @property
    def pending(self) -> int:
        return len(self._todo)

    def left_over(self) -> list[Restart]:
        return list(self._todo)
