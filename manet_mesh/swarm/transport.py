"""Zenoh edge: one session per node process, loopback only, keys under a per-run prefix
(manet_mesh.swarm.bus.Keys); provides the `NodeTransport` a node process runs over.

Measured on this machine kind (FIELD-NOTES): a slow subscriber callback or a full FIFO
handler stalls the whole session's receive path and makes live peers look dead.  So the
callbacks here only copy bytes into a bounded queue (put_nowait; a full queue drops and
counts) and the node's own loop does all decoding, validation and protocol work.
"""

from __future__ import annotations

import contextlib
import json
import queue
import time
from collections import deque
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

from manet_mesh.swarm.bus import ElectionFirst, Inbound, Keys, cell_subscription, subscriptions
from manet_mesh.swarm.cells import Cell, CellGrid, Scope

QUEUE_CAPACITY = 65_536  # inbound items buffered between callback and loop [1]
QUIET_PATHS = frozenset({"cell/pose", "all/pose"})  # Keys.path_of of the poses with cells


def zenoh_config(listen: str | None = "tcp/127.0.0.1:0", connect: list[str] | None = None,
                 lease_ms: int = 2000, mode: str = "peer", *, secure: str | None = None,
                 identity: str | None = None) -> zenoh.Config:
    """Explicit loopback endpoints, multicast scouting off.  `mode` "peer": gossip completes
    a full mesh of direct links; "client": everything goes through the router we connect
    to (router.py), one link per process.  `secure`: the certificate directory of --secure
    (mutual TLS as `identity`, whose certificate names it to the router's access control)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    conf.insert_json5("connect/endpoints", json.dumps(connect or []))
    # Every node connects to the base's endpoint (the hub).  When the base is killed and
    # restarted, the others reconnect to it on Zenoh's retry schedule, by default up to
    # 4 s wall apart (16 s of sim time at 4x): a restarted base then saw one antenna alive
    # 25 s of sim time after its restart and its rounds timed out.  On loopback a retry
    # every 0.25-0.5 s wall costs nothing.
    conf.insert_json5("connect/retry", json.dumps(
        {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 2}))
    conf.insert_json5("transport/link/tx/lease", str(lease_ms))
    if secure is not None:
        from manet_mesh.security.acl import apply
        from manet_mesh.security.certs import CertSet

        if identity is None:
            raise ValueError("zenoh_config: secure needs the identity (a certificate name)")
        apply(conf, CertSet.load(Path(secure), [identity]), identity, listen=bool(listen),
              connect=bool(connect))
    return conf


class Transport:
    """A node's Zenoh session: publish own messages, receive everyone's through a queue.

    The node's own messages are not delivered back to it (`Locality.REMOTE`: a node drops
    them unread, as the in-memory bus never delivers them): its cell subscriptions match its
    own poses, and each one woke its callback thread and its loop right after the put, on
    the cores its receivers needed."""

    def __init__(self, run_id: str, name: str, incarnation: str, *, listen: str | None,
                 connect: list[str], lease_ms: int = 2000, member: bool = True,
                 express: bool = False, mode: str = "peer", grid: CellGrid | None = None,
                 every_pose: bool = False, observer: bool = False, secure: str | None = None,
                 unicast: bool = False) -> None:
        """`express`: send each message at once, unbatched, and never drop it for congestion
        (virtual time: every window waits for every message it counts, so a message dropped
        by a congested queue, as happened beside CPU-bound processes, stalls the run).
        `grid`: neighbour-only traffic (cells.py); None: every message to every process.
        `every_pose`: hear every node's pose whatever the cells (the base, an observer);
        `observer`: not a node, hears the broadcasts (bus.subscriptions).
        `secure`: --secure's certificate directory; the session presents `name`'s.
        `unicast`: without cells, a unicast election message still goes to its addressee
        only (lockstep: every node decoded every hop of every round, O(N^2) a round)."""
        self.keys = Keys(run_id)
        self.prefix = self.keys.prefix
        self.name = name
        self.incarnation = incarnation
        self.inbox: queue.Queue[Inbound] = ElectionFirst(maxsize=QUEUE_CAPACITY)
        self.dropped = 0  # items lost because the loop fell behind [1]
        self.quiet_poses: deque[Inbound] = deque()  # see _on_sample
        self._conf = zenoh_config(listen, connect, lease_ms, mode, secure=secure, identity=name)
        self._session: Any = None
        self._keep: list[Any] = []
        self.scope = Scope(grid) if grid is not None else None
        self.every_pose = every_pose
        self.observer = observer
        self.unicast = unicast
        self._cell_subs: dict[Cell, Any] = {}
        self._cell_pubs: dict[tuple[Cell, str], Any] = {}  # the current cell's only
        self._to_pubs: dict[str, Any] = {}  # by key: unicast election, the agent's poses
        self._member = member  # declare a liveliness token (observers such as the launcher don't)
        self._express = express

    def __enter__(self) -> Transport:
        self._session = zenoh.open(self._conf)
        s = self._session
        congestion = (zenoh.CongestionControl.BLOCK if self._express
                      else zenoh.CongestionControl.DROP)
        self._pub = s.declare_publisher(self.keys.msg(self.name),
                                        congestion_control=congestion, express=self._express)
        self._congestion = congestion
        for expr in subscriptions(self.keys, self.name, scoped=self.scope is not None,
                                  every_pose=self.every_pose, observer=self.observer,
                                  unicast=self.unicast):
            self._keep.append(s.declare_subscriber(expr, self._on_sample,
                                                   allowed_origin=zenoh.Locality.REMOTE))
        self._keep.append(s.declare_subscriber(self.keys.grant(), self._on_grant))
        self._keep.append(s.declare_subscriber(self.keys.start(), self._on_start))
        self._done_pub = s.declare_publisher(self.keys.done(self.name), express=True,
                                             congestion_control=zenoh.CongestionControl.BLOCK)
        self._elect_pub = s.declare_publisher(self.keys.elect(self.name),
                                              congestion_control=congestion,
                                              express=self._express)
        self._keep.append(s.liveliness().declare_subscriber(
            f"{self.prefix}/alive/**", self._on_alive, history=True))
        if self._member:
            self._keep.append(s.liveliness().declare_token(
                self.keys.alive(self.name, self.incarnation)))
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for item in [*self._cell_subs.values(), *self._cell_pubs.values(),
                     *self._to_pubs.values(), *reversed(self._keep)]:
            with contextlib.suppress(Exception):  # best effort on the way out
                item.undeclare()
        self._keep.clear()
        self._cell_subs.clear()
        self._cell_pubs.clear()
        self._to_pubs.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def _push(self, item: Inbound) -> None:
        try:
            self.inbox.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _on_grant(self, sample: Any) -> None:
        self._push(Inbound("grant", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_start(self, sample: Any) -> None:
        self._push(Inbound("start", str(sample.key_expr), sample.payload.to_bytes()))

    def publish_start(self, payload: bytes) -> None:
        """The launcher: announce sim t = 0 (startmsg.py) to every node."""
        self._session.put(self.keys.start(), payload)

    def _on_sample(self, sample: Any) -> None:
        """With cells (real time), a pose goes to `quiet_poses` without waking the node loop.
        A pose is used only at the next control step (and the link model's release time is
        t_send + delay, whenever the loop takes it), so the loop takes the poses when it
        wakes for anything else, first, and before every step.  Before, each of the ~8
        poses a step woke the loop, with its election pass: measured at 50 processes with a
        first version, the nodes' CPU fell by about a fifth without those wakes (the whole
        run, start-up included), and the poses' median latency from 1.25 to 0.99 ms."""
        arrived = time.time()  # first, as bare Zenoh stamps [s since epoch]
        key = str(sample.key_expr)
        if self.scope is not None and self.keys.path_of(key) in QUIET_PATHS:
            if len(self.quiet_poses) >= QUEUE_CAPACITY:
                self.dropped += 1
            else:
                self.quiet_poses.append(Inbound("msg", key, sample.payload.to_bytes(), arrived))
            return
        self._push(Inbound("elect" if self.keys.channel_of(key) == "elect" else "msg", key,
                           sample.payload.to_bytes(), arrived))

    def _on_alive(self, sample: Any) -> None:
        gone = sample.kind == zenoh.SampleKind.DELETE
        self._push(Inbound("gone" if gone else "alive", str(sample.key_expr), b""))

    def query_alive(self, timeout: float = 1.0) -> None:  # [s]
        """Ask the mesh again for the live tokens; the answers arrive as "alive" items.

        The liveliness subscriber's history is answered once, when it is declared.  A session
        that had not yet joined the mesh then (one of 52 processes starting on 2 cores) heard
        nothing of the tokens declared before it and waited out its startup timeout; asking
        again while members are missing closes that gap.  `timeout` [s] bounds the query.
        """
        self._session.liveliness().get(f"{self.prefix}/alive/**", self._on_alive_reply,
                                       timeout=timeout)

    def _on_alive_reply(self, reply: Any) -> None:
        sample = reply.ok
        if sample is not None:
            self._push(Inbound("alive", str(sample.key_expr), b""))

    def publish(self, payload: bytes) -> None:
        self._pub.put(payload)

    def publish_pose(self, payload: bytes, everyone: bool = False) -> None:
        if self.scope is None:
            self._pub.put(payload)
        elif everyone:
            self._publisher(self.keys.everyone("pose", self.name)).put(payload)
        else:
            self._cell_publisher("pose").put(payload)

    def publish_election(self, payload: bytes, to: str | None = None) -> None:
        if to is not None and (self.scope is not None or self.unicast):
            self._publisher(self.keys.to(to, self.name)).put(payload)
        elif self.scope is None:
            self._elect_pub.put(payload)
        elif to is not None:
            self._publisher(self.keys.to(to, self.name)).put(payload)
        else:
            self._cell_publisher("elect").put(payload)

    def move(self, pos: tuple[float, float]) -> None:
        """Listen to the cells around `pos` [m] (new ones first, then drop the old)."""
        if self.scope is None:
            return
        add, drop = self.scope.move(pos)
        for cell in sorted(add):
            self._cell_subs[cell] = self._session.declare_subscriber(
                cell_subscription(self.keys, cell, every_pose=self.every_pose), self._on_sample,
                allowed_origin=zenoh.Locality.REMOTE)
        for cell in drop:
            with contextlib.suppress(Exception):
                self._cell_subs.pop(cell).undeclare()
        if add or drop:  # the publishers of the cell left behind go
            for k in [k for k in self._cell_pubs if k[0] != self.scope.cell]:
                with contextlib.suppress(Exception):
                    self._cell_pubs.pop(k).undeclare()

    def _cell_publisher(self, channel: str) -> Any:
        assert self.scope is not None and self.scope.cell is not None, "move() first"
        k = (self.scope.cell, channel)
        pub = self._cell_pubs.get(k)
        if pub is None:
            pub = self._cell_pubs[k] = self._declare_pub(
                self.keys.cell(self.scope.cell, channel, self.name))
        return pub

    def _publisher(self, key: str) -> Any:
        pub = self._to_pubs.get(key)
        if pub is None:
            pub = self._to_pubs[key] = self._declare_pub(key)
        return pub

    def _declare_pub(self, key: str) -> Any:
        return self._session.declare_publisher(key, congestion_control=self._congestion,
                                               express=self._express)

    def publish_done(self, payload: bytes) -> None:
        self._done_pub.put(payload)
