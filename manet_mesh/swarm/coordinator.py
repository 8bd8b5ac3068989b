"""The virtual clock's coordinator, sans-IO: from the nodes' Done reports to the next Grant.

Hosted by the launcher in a multi-process run and called directly by the single-process
driver (des.py): the same object decides the same sequence of grants in both, which is half
of why the two produce identical logs (docs/virtual-time.md).

The run advances in windows.  A window starts at an event key K; the coordinator grants it
when every member has reported the previous one, and K is the smallest key at which anything
can happen: a member's own next event, a delivery a message sent in the last window can
cause (each reporter bounds it), or a fault of the schedule.  It ends before `until`:
K.t + L, where L (the lookahead) is the smallest delay any radio message can have (with
L = 0: K alone); and before the next barrier key: (kT, 1), where the base reads the poses of
step k with no delay (the control plane), (kT, 2), where the others read the chain and the
agent's pose of step k and move (so that every message is handled between the same two
moves of its receiver whatever the windows), and every key of the fault schedule.
Windows are an optimisation: the run is the same with any lookahead (a test).

Invariants
- I1 (nothing arrives late) A grant for K goes out only once every member has reported the
  window before; its `expect` counts every message sent until then, and a node handles K only
  after it has received that many from each sender.  A radio message sent at key S >= K is
  due at >= S.t + L >= until (a zero delay raises the micro step: after S, and with L = 0
  the window is S alone); a zero-delay control-plane message is read only at a barrier,
  which starts a window.  So nothing due in [K, until) is still in flight.
- I2 (nothing is skipped) K is the minimum of every member's reported `next`, of the keys
  of scheduled faults and of paused members' resumption and lease expiry; a report's `next`
  is never later than anything it can cause.  Grants are strictly increasing.
- I3 (determinism) Grants depend only on the reports' contents and the schedule, never on
  the order reports arrive in or on any clock.  Faults land at keys: a kill at (T, 0), before
  anything else at T.
- I4 (clean death) A killed or finished member stays awaited for the window in which it is
  told (it reports `dying` / `finished`), so its last messages are counted and received
  before its process goes; then it is dropped and named in the next grant (`lost`, `left`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from manet_mesh.swarm.faults import Fault
from manet_mesh.swarm.grants import INF_KEY, Done, Grant, Key

LEASE = 2.0  # a member frozen this long looks gone to the others, as Zenoh's lease [sim s]


@dataclass
class _Pause:
    name: str
    at: float  # [sim s]
    until: float  # [sim s]
    started: bool = False
    lost: bool = False  # announced lost after LEASE


class Coordinator:
    def __init__(self, members: Sequence[str], faults: Sequence[Fault] = (),
                 lease: float = LEASE, *, lookahead: float = 0.0, step: float = 0.0,
                 barriers: Sequence[tuple[float, int]] = ((0.0, 1), (0.0, 2))) -> None:
        """`lookahead`: the smallest delay of a radio message [s] (0: single-key windows);
        `step`: the control period T [s]; `barriers`: (offset [s], micro) of each node's
        control phase, barrier keys at kT + offset."""
        self.lookahead, self.step = lookahead, step
        self.barriers = tuple(sorted(set(barriers)))
        self.members: dict[str, Key] = {}  # awaited members -> their reported next key
        self.sent: dict[str, int] = {}  # per member, messages sent so far [1]
        self.ready: set[str] = set()
        self.roster = tuple(members)
        self.lease = lease
        self.window = -1  # the window whose reports are awaited (-1: ready reports)
        self.key: Key = (-math.inf, 0)  # of the last grant
        self.reported: set[str] = set()
        self.kills = sorted((f.at, f.node) for f in faults if f.kind == "kill")
        self.pauses = sorted((_Pause(f.node, f.at, f.at + (f.duration or 0.0))
                              for f in faults if f.kind == "pause"), key=lambda p: p.at)
        self.leaving: dict[str, str] = {}  # told to die / finished in this window -> list
        self.dropped: list[str] = []  # died without a report (process exit) since last grant
        self.grants = 0
        self.ended = False
        self.rejects = 0

    # -- inputs -----------------------------------------------------------------------------
    def on_done(self, d: Done) -> Grant | None:
        """A node's report; the next grant when it was the last one awaited."""
        if self.ended:
            return None
        if d.window == -1 and self.window == -1:
            if d.name in self.roster:
                self.ready.add(d.name)
                self.members[d.name] = d.next
                self.sent[d.name] = d.sent
            return self._first() if self.ready == set(self.roster) else None
        if d.window != self.window or d.name not in self.members or d.name in self.reported:
            self.rejects += 1  # a stale or duplicated report: ignored
            return None
        self.reported.add(d.name)
        self.members[d.name] = d.next
        self.sent[d.name] = d.sent
        if d.dying:
            self.leaving[d.name] = "lost"
        elif d.finished:
            self.leaving[d.name] = "left"
        return self._maybe_grant()

    def on_exit(self, name: str) -> Grant | None:
        """A member's process ended without reporting (it crashed, or was killed from
        outside the schedule): it is no longer awaited and is announced lost."""
        if self.ended or (name not in self.members and name not in self.roster):
            return None
        if self.window == -1:  # before the first grant: the run starts without it
            self.members.pop(name, None)
            self.ready.discard(name)
            self.roster = tuple(n for n in self.roster if n != name)
            return self._first() if self.roster and self.ready == set(self.roster) else None
        if name not in self.members:
            return None
        del self.members[name]
        self.reported.discard(name)
        if name not in self.leaving:  # a finished or killed one keeps its reason (I4)
            self.dropped.append(name)
        return self._maybe_grant()

    # -- decisions --------------------------------------------------------------------------
    def _first(self) -> Grant:
        self.window = 0
        return self._grant()

    def _maybe_grant(self) -> Grant | None:
        if set(self.members) - self.reported:
            return None
        self.window += 1
        return self._grant()

    def _grant(self) -> Grant:
        # sorted: the order reports and exits arrive in must not show (I3)
        lost = sorted([n for n, why in self.leaving.items() if why == "lost"] + self.dropped)
        left = sorted(n for n, why in self.leaving.items() if why == "left")
        for n in self.leaving:
            self.members.pop(n, None)
        self.leaving, self.dropped = {}, []
        self.reported = set()
        key = self._next_key()
        if key == INF_KEY or not self.members:
            self.ended = True
            return Grant(self.window, self.key if self.key[0] > -math.inf else (0.0, 0),
                         dict(self.sent), tuple(lost), left=tuple(left), end=True)
        self.key = key
        t = key[0]
        kill = []
        while self.kills and self.kills[0][0] <= t:  # exact: (at, 0) is a candidate key
            _, name = self.kills.pop(0)
            if name in self.members:
                kill.append(name)
        back, paused = [], []
        for p in self.pauses:
            if p.name not in self.members:  # it ended meanwhile: never back
                continue
            if not p.started and p.at <= t:
                p.started = True
            if p.started and t < p.until:
                paused.append(p.name)
                if not p.lost and t >= p.at + self.lease:
                    p.lost = True
                    lost.append(p.name)
            elif p.started and p.lost:
                p.lost = False
                back.append(p.name)
        self.pauses = [p for p in self.pauses if not (p.started and t >= p.until)]
        lost += kill  # dead from this key on, for the others
        self.grants += 1
        return Grant(self.window, key, dict(self.sent), tuple(lost), tuple(back),
                     tuple(left), tuple(kill), tuple(paused), until=self._until(key))

    def _until(self, key: Key) -> Key:
        """The exclusive end of the window that starts at `key`."""
        single = (key[0], key[1] + 1)
        if self.lookahead <= 0.0 or self.step <= 0.0:
            return single
        t = key[0]
        cands: list[Key] = [(t + self.lookahead, 0)]
        k = math.floor(t / self.step)
        cands += [(j * self.step + off, m) for j in (k - 1, k, k + 1, k + 2)  # as nodes do
                  for off, m in self.barriers]
        cands += [(at, 0) for at, _ in self.kills]
        for p in self.pauses:
            cands += [(p.at, 0), (p.until, 0), (p.at + self.lease, 0)]
        return min((c for c in cands if c > key), default=single)

    def _next_key(self) -> Key:
        paused = {p.name for p in self.pauses if p.started}
        cands = [k for n, k in self.members.items() if n not in paused]
        cands += [(at, 0) for at, n in self.kills if n in self.members]
        for p in self.pauses:
            if not p.started:
                cands.append((p.at, 0))
            else:
                cands.append((p.until, 0))
                if not p.lost:
                    cands.append((p.at + self.lease, 0))
        key = min(cands, default=INF_KEY)
        if key <= self.key:  # I2: strictly increasing
            key = (self.key[0], self.key[1] + 1)
        return key
