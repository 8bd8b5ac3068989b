"""Scheduled faults for a swarm run: process faults (kill, pause) and link faults (partition,
degrade), as flags, from a schedule file (faultfile.py) or drawn by the nemesis (nemesis.py).

A study of what the swarm does when parts of it fail should be repeatable, so the faults are
given in sim time (`--kill antenna-4@30`, `--pause antenna-2@25+5`,
`--partition base,antenna-1|*@30+10`, `--degrade 'antenna-1-antenna-2@20+5 tc=0.3 loss=0.2'`)
and carried out by the launcher (signals by PID) or by the link model (windows of t_send), not
by hand from another terminal.  This module is the pure part: parsing, validation against the
scenario before any process starts (errors name the flag, or the file entry, and what is
wrong), the link model's windows, and a schedule that says what is due at a given sim time.
docs/faults.md describes every kind.

- kill: SIGKILL, as a crashed robot or a flat battery; the process never comes back.
- pause: SIGSTOP, then SIGCONT `for` sim seconds later: a stalled peer (a hung process, a
  radio that stops and resumes).  Its liveliness token expires after the lease, so the
  others see it as lost and then back: the election must survive a peer that looks dead
  (liveliness is only a hint, docs/election.md I6).  Real time only: in lockstep every node
  waits for the paused one, so sim time itself would stop.
- partition: every message between two of the groups sent in [T, T + D) is dropped by the
  receiver's link model; `*` is every node not named in another group.
- degrade: messages sent in [T, T + D) on the given links get another tc / jitter / loss.
"""

from __future__ import annotations

import itertools
import math
import signal
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from typing import Literal

from manet_mesh.network.link import Degrade, Partition

FaultKind = Literal["kill", "pause", "partition", "degrade"]
FAULT_KINDS: tuple[str, ...] = ("kill", "pause", "partition", "degrade")
PROCESS_KINDS: tuple[str, ...] = ("kill", "pause")  # carried out on a process
LINK_KINDS: tuple[str, ...] = ("partition", "degrade")  # carried out by the link model
DEGRADE_KEYS: tuple[str, ...] = ("tc", "jitter", "loss")


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
    node: str  # kill, pause: the node; "" for link faults
    at: float  # [sim s]
    duration: float = 0.0  # pause, partition, degrade [sim s]
    groups: tuple[tuple[str, ...], ...] = ()  # partition, as written ("*": the others)
    links: tuple[str, ...] = ()  # degrade, as written: "*", "A-B", "A>B" or "NAME"
    tc: float | None = None  # degrade [s]
    jitter: float | None = None  # degrade [s]
    loss: float | None = None  # degrade [0, 1)
    origin: str = field(default="", compare=False)  # where it came from, for errors

    @property
    def end(self) -> float:
        """[sim s] when it heals (a kill: never, so its time)."""
        return self.at + self.duration

    @property
    def windowed(self) -> bool:
        return self.kind != "kill"

    def spec(self) -> str:
        """As written on the command line (the `fault` field of its events)."""
        tail = f"+{self.duration:g}" if self.windowed else ""
        if self.kind == "partition":
            target = "|".join(",".join(g) for g in self.groups)
        elif self.kind == "degrade":
            target = ",".join(self.links)
        else:
            target = self.node
        text = f"{target}@{self.at:g}{tail}"
        if self.kind == "degrade":
            text += "".join(f" {k}={getattr(self, k):g}" for k in DEGRADE_KEYS
                            if getattr(self, k) is not None)
        return f"--{self.kind} {text}"

    def label(self) -> str:
        """Where it came from (a file entry, the nemesis) and what it is, for errors."""
        return f"{self.origin}: {self.spec()}" if self.origin else self.spec()

    def nodes(self, names: Sequence[str]) -> tuple[str, ...]:
        """The nodes it touches (a degrade: both ends of its links), in roster order."""
        if self.kind in PROCESS_KINDS:
            return (self.node,)
        if self.kind == "partition":
            return tuple(n for n in names if any(n in g for g in partition_groups(self, names)))
        ends = {e for link in degrade_links(self, names) for e in link}
        return tuple(n for n in names if n in ends)


def parse_fault(kind: FaultKind, text: str) -> Fault:
    """`NAME@T` (kill), `NAME@T+D` (pause), `A,B|C,D@T+D` (partition) or
    `LINKS@T+D tc=S jitter=S loss=P` (degrade); ValueError naming the option otherwise."""
    if kind == "partition":
        return _parse_partition(text)
    if kind == "degrade":
        return _parse_degrade(text)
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


def _window(kind: str, text: str, when: str, form: str) -> tuple[float, float]:
    at_text, plus, dur_text = when.partition("+")
    if not plus:
        raise ValueError(f"--{kind} {text!r}: expected {form} (D: how long, sim seconds)")
    at = _seconds(kind, text, "T", at_text)
    duration = _seconds(kind, text, "D", dur_text)
    if duration <= 0.0:
        raise ValueError(f"--{kind} {text!r}: D must be > 0 s, got {duration:g}")
    return at, duration


def _parse_partition(text: str) -> Fault:
    form = "A,B,...|C,D,...@T+D"
    groups_text, sep, when = text.rpartition("@")
    if not sep or not groups_text:
        raise ValueError(f"--partition {text!r}: expected {form} (groups split by '|', "
                         "names by ',', '*' for every other node)")
    groups = tuple(tuple(n.strip() for n in g.split(",")) for g in groups_text.split("|"))
    check_groups(groups, f"--partition {text!r}")
    at, duration = _window("partition", text, when, form)
    return Fault("partition", "", at, duration, groups=groups)


def check_groups(groups: Sequence[Sequence[str]], where: str) -> None:
    """The shape of partition groups (names are checked against a scenario by validate)."""
    if len(groups) < 2:
        raise ValueError(f"{where}: a partition needs at least two groups split by '|'")
    for i, g in enumerate(groups):
        if not g or any(not n for n in g):
            raise ValueError(f"{where}: group {i + 1} has an empty name")
        if "*" in g and len(g) > 1:
            raise ValueError(f"{where}: '*' (every other node) must be a group of its own")
    if sum(list(g) == ["*"] for g in groups) > 1:
        raise ValueError(f"{where}: '*' may stand for one group only")


def _parse_degrade(text: str) -> Fault:
    form = "LINKS@T+D tc=S jitter=S loss=P"
    head, *params = text.split()
    links_text, sep, when = head.rpartition("@") if head else ("", "", "")
    if not sep or not links_text:
        raise ValueError(f"--degrade {text!r}: expected {form} (LINKS: '*', or links A-B "
                         "(both ways), A>B (one way) or NAME (all of its links), split by ',')")
    at, duration = _window("degrade", text, when, form)
    values: dict[str, float] = {}
    for p in params:
        key, eq, value = p.partition("=")
        if not eq or key not in DEGRADE_KEYS:
            raise ValueError(f"--degrade {text!r}: {p!r}: expected KEY=VALUE with KEY one of "
                             f"{', '.join(DEGRADE_KEYS)}")
        if key in values:
            raise ValueError(f"--degrade {text!r}: {key} given twice")
        values[key] = _seconds("degrade", text, key, value)
    if not values:
        raise ValueError(f"--degrade {text!r}: give at least one of tc=, jitter=, loss=")
    fault = Fault("degrade", "", at, duration,
                  links=tuple(x.strip() for x in links_text.split(",")),
                  tc=values.get("tc"), jitter=values.get("jitter"), loss=values.get("loss"))
    check_degrade(fault, f"--degrade {text!r}")
    return fault


def check_degrade(f: Fault, where: str) -> None:
    if not f.links or any(not x for x in f.links):
        raise ValueError(f"{where}: an empty link in LINKS")
    if f.tc is None and f.jitter is None and f.loss is None:
        raise ValueError(f"{where}: give at least one of tc, jitter, loss")
    if f.loss is not None and not 0.0 <= f.loss < 1.0:
        raise ValueError(f"{where}: loss must be in [0, 1), got {f.loss:g}")


def _seconds(kind: str, text: str, what: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise ValueError(f"--{kind} {text!r}: {what} = {value!r} is not a number of sim "
                         "seconds") from None
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"--{kind} {text!r}: {what} must be a finite time >= 0 s, got {value}")
    return v


# -- link faults against a roster -----------------------------------------------------------
def partition_groups(f: Fault, names: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """The groups with `*` resolved to every node named in no other group."""
    named = {n for g in f.groups for n in g if n != "*"}
    rest = tuple(n for n in names if n not in named)
    return tuple(rest if tuple(g) == ("*",) else tuple(g) for g in f.groups)


def resolve_link(text: str, names: Sequence[str]) -> list[tuple[str, str]]:
    """One LINKS item as directed (src, dst) pairs: `*`, `A>B`, `A-B` (both ways; node names
    hold '-' too, so the split is the one whose two sides are both names) or `NAME` (every
    link to or from it).  ValueError naming the item otherwise."""
    roster = list(names)
    if text == "*":
        return [(a, b) for a in roster for b in roster if a != b]
    if text in roster:
        return [(a, b) for a in roster for b in roster if a != b and text in (a, b)]
    if ">" in text:
        a, _, b = text.partition(">")
        if a in roster and b in roster and a != b:
            return [(a, b)]
        raise ValueError(f"link {text!r}: A>B needs two different node names")
    splits = [(text[:i], text[i + 1:]) for i, c in enumerate(text) if c == "-"]
    found = [(a, b) for a, b in splits if a in roster and b in roster and a != b]
    if len(found) == 1:
        a, b = found[0]
        return [(a, b), (b, a)]
    if len(found) > 1:
        raise ValueError(f"link {text!r} is ambiguous; write A>B and B>A")
    raise ValueError(f"link {text!r}: expected '*', A-B, A>B or a node name ({', '.join(roster)})")


def degrade_links(f: Fault, names: Sequence[str]) -> frozenset[tuple[str, str]]:
    return frozenset(p for item in f.links for p in resolve_link(item, names))


def link_windows(faults: Sequence[Fault], names: Sequence[str]
                 ) -> tuple[tuple[Partition, ...], tuple[Degrade, ...]]:
    """The link model's windows for the run's link faults."""
    parts = tuple(Partition(f.at, f.end, tuple(frozenset(g) for g in partition_groups(f, names)))
                  for f in faults if f.kind == "partition")
    degrades = tuple(Degrade(f.at, f.end, None if "*" in f.links else degrade_links(f, names),
                             f.tc, f.jitter, f.loss)
                     for f in faults if f.kind == "degrade")
    return parts, degrades


def link_boundaries(faults: Sequence[Fault]) -> list[tuple[float, str, Fault]]:
    """(sim time [s], event kind, fault) of every link fault's start and heal, in time order
    (a heal before a start at the same time)."""
    out = [(f.at, "fault_injected", f) for f in faults if f.kind in LINK_KINDS]
    out += [(f.end, "fault_ended", f) for f in faults if f.kind in LINK_KINDS]
    return sorted(out, key=lambda b: (b[0], b[1] != "fault_ended", b[2].spec()))


def validate(faults: Sequence[Fault], names: Collection[str], *, clock: str,
             duration: float, revived: Sequence[tuple[str, float]] = ()) -> None:
    """Refuse a schedule that cannot be carried out, before any process starts.
    `revived`: (node, T) of each restart, after which a killed node can be killed again."""
    roster = list(names)
    killed: dict[str, float] = {}
    for f in sorted(faults, key=lambda f: f.at):
        if f.kind in PROCESS_KINDS and f.node not in names:
            raise ValueError(f"{f.label()}: {f.node!r} is not a node of the scenario "
                             f"({', '.join(names)})")
        if f.at > duration:
            raise ValueError(f"{f.label()}: T = {f.at:g} s is after the run's end "
                             f"({duration:g} s)")
        if f.kind in LINK_KINDS and f.end > duration + 1e-9:
            raise ValueError(f"{f.label()}: T + D = {f.end:g} s is after the run's end "
                             f"({duration:g} s): a link fault must heal within the run")
        if f.kind == "pause" and clock == "lockstep":
            raise ValueError(f"{f.label()}: --pause needs --clock realtime or virtual (in "
                             "lockstep every node waits for the paused one, so sim time "
                             "stops with it)")
        if f.kind == "kill":
            before = killed.get(f.node)
            if before is not None and not any(
                    n == f.node and before < t <= f.at for n, t in revived):
                raise ValueError(f"{f.label()}: {f.node} is already killed at "
                                 f"{killed[f.node]:g} s")
            killed[f.node] = f.at
        if f.kind == "partition":
            check_groups(f.groups, f.label())
            for g in f.groups:
                for n in g:
                    if n != "*" and n not in names:
                        raise ValueError(f"{f.label()}: {n!r} is not a node of the scenario "
                                         f"({', '.join(names)})")
            named = [n for g in f.groups for n in g if n != "*"]
            if len(named) != len(set(named)):
                dup = sorted({n for n in named if named.count(n) > 1})
                raise ValueError(f"{f.label()}: {', '.join(dup)} in two groups")
            if any(not g for g in partition_groups(f, roster)):
                raise ValueError(f"{f.label()}: '*' stands for no node (every node is named)")
        if f.kind == "degrade":
            check_degrade(f, f.label())
            try:
                degrade_links(f, roster)
            except ValueError as exc:
                raise ValueError(f"{f.label()}: {exc}") from None
    for f in faults:
        if f.kind == "pause" and f.node in killed and killed[f.node] <= f.at + f.duration:
            raise ValueError(f"{f.label()}: {f.node} is killed at {killed[f.node]:g} s, "
                             "before the pause ends")
    pauses = sorted((f for f in faults if f.kind == "pause"), key=lambda f: (f.node, f.at))
    for a, b in itertools.pairwise(pauses):
        if a.node == b.node and b.at < a.at + a.duration:
            raise ValueError(f"{b.label()}: overlaps {a.spec()}")
    parts = sorted((f for f in faults if f.kind == "partition"), key=lambda f: f.at)
    for a, b in itertools.pairwise(parts):
        if b.at < a.end:
            raise ValueError(f"{b.label()}: overlaps {a.spec()} (one partition at a time)")
    degrades = sorted((f for f in faults if f.kind == "degrade"), key=lambda f: f.at)
    for i, a in enumerate(degrades):
        for b in degrades[i + 1:]:
            if b.at < a.end and degrade_links(a, roster) & degrade_links(b, roster):
                common = sorted(degrade_links(a, roster) & degrade_links(b, roster))[0]
                raise ValueError(f"{b.label()}: overlaps {a.spec()} on the link "
                                 f"{common[0]}>{common[1]}")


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
    """What is due by sim time `now`, each action once, in time order (sans-IO): the signals
    of the process faults (link faults have no action: the link model carries them out)."""

    def __init__(self, faults: Sequence[Fault], nodes: Collection[str] | None = None) -> None:
        """`nodes`: the ones this launcher runs (None: every one); another host's launcher
        signals the others."""
        steps: list[tuple[float, int, Action]] = []
        for i, f in enumerate(faults):
            if f.kind not in PROCESS_KINDS:
                continue  # link faults are the link model's, at the times of t_send
            if nodes is not None and f.node not in nodes:
                continue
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
