"""Scheduled process faults for `manet-mesh launch`: kill a node, or pause it for a while.

A study of what the swarm does when parts of it fail should be repeatable, so the faults are
given on the command line in sim time (`--kill antenna-4@30`, `--pause antenna-2@25+5`) and
the launcher carries them out by PID, not by hand from another terminal.  This module is the
pure part: parsing, validation against the scenario before any process starts, and a
schedule that says what is due at a given sim time.  Sending the signals is the launcher's.

- kill: SIGKILL, as a crashed robot or a flat battery; the process never comes back.
- pause: SIGSTOP, then SIGCONT `for` sim seconds later: a stalled peer (a hung process, a
  radio that stops and resumes).  Its liveliness token expires after the lease, so the
  others see it as lost and then back: the election must survive a peer that looks dead
  (liveliness is only a hint, docs/election.md I6).  Real time only: in lockstep every node
  waits for the paused one, so sim time itself would stop.
"""

from __future__ import annotations

import itertools
import math
import signal
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Literal

FaultKind = Literal["kill", "pause"]


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
    node: str
    at: float  # [sim s]
    duration: float = 0.0  # pause only [sim s]

    def spec(self) -> str:
        """As written on the command line."""
        tail = f"+{self.duration:g}" if self.kind == "pause" else ""
        return f"--{self.kind} {self.node}@{self.at:g}{tail}"


def parse_fault(kind: FaultKind, text: str) -> Fault:
    """`NAME@T` (kill) or `NAME@T+D` (pause); ValueError naming the option otherwise."""
    form = "NAME@T+D" if kind == "pause" else "NAME@T"
    name, sep, when = text.partition("@")
    if not sep or not name:
        raise ValueError(f"--{kind} {text!r}: expected {form} (a node name, '@', a sim time)")
    at_text, plus, dur_text = when.partition("+")
    if kind == "kill" and plus:
        raise ValueError(f"--kill {text!r}: a kill has no duration; expected NAME@T")
    if kind == "pause" and not plus:
        raise ValueError(f"--pause {text!r}: expected NAME@T+D (D: how long, sim seconds)")
    at = _seconds(kind, text, "T", at_text)
    duration = _seconds(kind, text, "D", dur_text) if kind == "pause" else 0.0
    if kind == "pause" and duration <= 0.0:
        raise ValueError(f"--pause {text!r}: D must be > 0 s, got {duration:g}")
    return Fault(kind, name, at, duration)


def _seconds(kind: str, text: str, what: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise ValueError(f"--{kind} {text!r}: {what} = {value!r} is not a number of sim "
                         "seconds") from None
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"--{kind} {text!r}: {what} must be a finite time >= 0 s, got {value}")
    return v


def validate(faults: Sequence[Fault], names: Collection[str], *, clock: str,
             duration: float) -> None:
    """Refuse a schedule that cannot be carried out, before any process starts."""
    killed: dict[str, float] = {}
    for f in faults:
        if f.node not in names:
            raise ValueError(f"{f.spec()}: {f.node!r} is not a node of the scenario "
                             f"({', '.join(names)})")
        if f.at > duration:
            raise ValueError(f"{f.spec()}: T = {f.at:g} s is after the run's end "
                             f"({duration:g} s)")
        if f.kind == "pause" and clock == "lockstep":
            raise ValueError(f"{f.spec()}: --pause needs --clock realtime or virtual (in "
                             "lockstep every node waits for the paused one, so sim time "
                             "stops with it)")
        if f.kind == "kill":
            if f.node in killed:
                raise ValueError(f"{f.spec()}: {f.node} is already killed at "
                                 f"{killed[f.node]:g} s")
            killed[f.node] = f.at
    for f in faults:
        if f.kind == "pause" and f.node in killed and killed[f.node] <= f.at + f.duration:
            raise ValueError(f"{f.spec()}: {f.node} is killed at {killed[f.node]:g} s, "
                             "before the pause ends")
    pauses = sorted((f for f in faults if f.kind == "pause"), key=lambda f: (f.node, f.at))
    for a, b in itertools.pairwise(pauses):
        if a.node == b.node and b.at < a.at + a.duration:
            raise ValueError(f"{b.spec()}: overlaps {a.spec()}")


@dataclass(frozen=True)
class Action:
    """A signal to send now, and the event that records it."""

    node: str
    signal: int
    kind: str  # event kind: "fault_injected" or "fault_ended"
    detail: str
    fault: str  # the fault as given on the command line

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signal).name


class FaultSchedule:
    """What is due by sim time `now`, each action once, in time order (sans-IO)."""

    def __init__(self, faults: Sequence[Fault]) -> None:
        steps: list[tuple[float, int, Action]] = []
        for i, f in enumerate(faults):
            if f.kind == "kill":
                steps.append((f.at, i, Action(f.node, signal.SIGKILL, "fault_injected",
                                              f"SIGKILL ({f.spec()})", f.spec())))
            else:
                steps.append((f.at, i, Action(f.node, signal.SIGSTOP, "fault_injected",
                                              f"SIGSTOP for {f.duration:g} s ({f.spec()})",
                                              f.spec())))
                steps.append((f.at + f.duration, i, Action(
                    f.node, signal.SIGCONT, "fault_ended", f"SIGCONT ({f.spec()})", f.spec())))
        self._steps = sorted(steps, key=lambda s: (s[0], s[1]))
        self._next = 0

    def due(self, now: float) -> list[Action]:
        out = []
        while self._next < len(self._steps) and self._steps[self._next][0] <= now:
            out.append(self._steps[self._next][2])
            self._next += 1
        return out

    @property
    def pending(self) -> int:
        return len(self._steps) - self._next

    def left_over(self) -> list[tuple[float, Action]]:
        """The actions never due because the run ended first, with their times [sim s]."""
        return [(t, a) for t, _, a in self._steps[self._next:]]
