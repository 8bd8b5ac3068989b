"""An in-memory network for node processes: the `NodeTransport` of several NodeProcess
objects in one Python process, with no Zenoh and no sockets.

Publishing puts the bytes into every other member's inbox at once (the link model, applied
by the receiving node, still decides delivery and delay, exactly as over Zenoh); declaring a
member announces its liveliness token to everyone, `crash` withdraws it as a SIGKILL would.
Tests can also inject raw bytes on any key, as an outside Zenoh client could.
Like h11's ConnectionPair or the election's SimNet, it exists so that the node runtime can be
tested in well under a second per case.
"""

from __future__ import annotations

import queue
import threading
from collections import deque

from manet_mesh.swarm.bus import (
    Inbound,
    Keys,
    cell_subscription,
    matches,
    stable_incarnation,
    subscriptions,
)
from manet_mesh.swarm.cells import CellGrid, Scope


class MemoryBus:
    """The shared medium of one run."""

    def __init__(self, run_id: str = "mem") -> None:
        self.keys = Keys(run_id)
        self.members: dict[str, MemoryTransport] = {}
        self.lock = threading.Lock()  # members may publish from their own threads
        self.sent: list[Inbound] = []  # everything published, in order
        self.dones: queue.Queue[Inbound] = queue.Queue()  # virtual time: to the coordinator

    def transport(self, name: str, incarnation: str | None = None, *,
                  grid: CellGrid | None = None, every_pose: bool = False,
                  unicast: bool = False) -> MemoryTransport:
        """A member; `grid`, `every_pose`, `unicast` as for the Zenoh transport."""
        tr = MemoryTransport(self, name, incarnation or stable_incarnation(name), grid=grid,
                             every_pose=every_pose, unicast=unicast)
        with self.lock:
            existing = list(self.members.values())
            self.members[name] = tr
        token = Inbound("alive", self.keys.alive(name, tr.incarnation), b"")
        for other in existing:  # both ways: as a liveliness subscriber's history would
            other.inbox.put(token)
            tr.inbox.put(Inbound("alive", self.keys.alive(other.name, other.incarnation), b""))
        tr.inbox.put(token)  # a node sees its own token too
        return tr

    def deliver(self, item: Inbound, sender: str | None) -> None:
        """To every member but the sender; a crashed member's sends go nowhere."""
        with self.lock:
            if sender is not None and sender not in self.members:
                return
            self.sent.append(item)
            targets = [t for n, t in self.members.items() if n != sender
                       and (item.kind not in ("msg", "elect") or t.hears(item.key))]
        for t in targets:
            t.inbox.put(item)

    def publish_grant(self, payload: bytes) -> None:
        """Virtual time: the coordinator's grant, to every member."""
        item = Inbound("grant", self.keys.grant(), payload)
        with self.lock:
            targets = list(self.members.values())
        for t in targets:
            t.inbox.put(item)

    def crash(self, name: str) -> None:
        """The member vanishes, as a SIGKILLed process: its token goes, its inbox is dead."""
        with self.lock:
            tr = self.members.pop(name)
        self.deliver(Inbound("gone", self.keys.alive(name, tr.incarnation), b""), None)

    def inject(self, kind: str, sender_key_name: str, payload: bytes) -> None:
        """Raw bytes on `msg/<name>` or `elect/<name>`, from outside any member."""
        key = (self.keys.msg if kind == "msg" else self.keys.elect)(sender_key_name)
        self.deliver(Inbound("msg" if kind == "msg" else "elect", key, payload), None)


class MemoryTransport:
    def __init__(self, bus: MemoryBus, name: str, incarnation: str, *,
                 grid: CellGrid | None = None, every_pose: bool = False,
                 unicast: bool = False) -> None:
        self.bus, self.keys, self.name, self.incarnation = bus, bus.keys, name, incarnation
        self.unicast = unicast
        self.inbox: queue.Queue[Inbound] = queue.Queue()
        # the bus hands poses over at once: its harness times every event itself
        self.quiet_poses: deque[Inbound] = deque()
        self.dropped = 0
        self.scope = Scope(grid) if grid is not None else None
        self.every_pose = every_pose

    def hears(self, key: str) -> bool:
        """What the Zenoh transport's subscriptions (bus.subscriptions) would match."""
        exprs = subscriptions(self.keys, self.name, scoped=self.scope is not None,
                              every_pose=self.every_pose, unicast=self.unicast)
        if self.scope is not None:
            exprs += [cell_subscription(self.keys, c, every_pose=self.every_pose)
                      for c in self.scope.listening]
        return any(matches(e, key) for e in exprs)

    def move(self, pos: tuple[float, float]) -> None:
        if self.scope is not None:
            with self.bus.lock:
                self.scope.move(pos)

    def publish(self, payload: bytes) -> None:
        self.bus.deliver(Inbound("msg", self.keys.msg(self.name), payload), self.name)

    def publish_pose(self, payload: bytes, everyone: bool = False) -> None:
        if self.scope is None:
            key = self.keys.msg(self.name)
        elif everyone:
            key = self.keys.everyone("pose", self.name)
        else:
            assert self.scope.cell is not None, "move() first"
            key = self.keys.cell(self.scope.cell, "pose", self.name)
        self.bus.deliver(Inbound("msg", key, payload), self.name)

    def publish_election(self, payload: bytes, to: str | None = None) -> None:
        if to is not None and (self.scope is not None or self.unicast):
            key = self.keys.to(to, self.name)
        elif self.scope is None:
            key = self.keys.elect(self.name)
        else:
            assert self.scope.cell is not None, "move() first"
            key = self.keys.cell(self.scope.cell, "elect", self.name)
        self.bus.deliver(Inbound("elect", key, payload), self.name)

    def publish_done(self, payload: bytes) -> None:
        self.bus.dones.put(Inbound("done", self.keys.done(self.name), payload))

    def query_alive(self) -> None:
        with self.bus.lock:
            members = list(self.bus.members.values())
        for m in members:
            self.inbox.put(Inbound("alive", self.keys.alive(m.name, m.incarnation), b""))
