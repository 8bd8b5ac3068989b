"""The launcher's side of `--clock virtual`: the coordinator over a Zenoh session of its own.

It hears every node's Done on `manet/<run>/vt/done/*`, feeds them to the sans-IO Coordinator
and publishes its grants on `manet/<run>/vt/grant`.  The Zenoh callback only queues bytes
(FIELD-NOTES: a slow callback stalls the session); decoding and deciding happen in `pump`,
on the launcher's thread.  Reports and grants are idempotent, so both sides repeat the last
one after a silence (REPEAT): a message published before the other side's subscription had
reached this session is not waited for forever.
"""

from __future__ import annotations

import contextlib
import math
import queue
import sys
import time
from collections.abc import Sequence
from types import TracebackType
from typing import Any

import zenoh

from manet_mesh.swarm.bus import Keys
from manet_mesh.swarm.coordinator import Coordinator
from manet_mesh.swarm.faults import Fault
from manet_mesh.swarm.grants import Grant, decode_done, encode_grant
from manet_mesh.swarm.transport import zenoh_config

REPEAT = 1.0  # re-publish the last grant after this long without a report [wall s]


class CoordinatorHost:
    def __init__(self, run_id: str, hub: str, names: Sequence[str],
                 faults: Sequence[Fault] = (), *, lookahead: float = 0.0,
                 step: float = 0.0,
                 barriers: Sequence[tuple[float, int]] = ((0.0, 1), (0.0, 2)),
                 topology: str = "mesh", secure: str | None = None) -> None:
        """`lookahead` [s], `step` [s], `barriers`: as Coordinator's; `secure`: --secure's
        certificate directory (the coordinator speaks as the launcher)."""
        self.keys = Keys(run_id)
        self.hub = hub
        self.topology = topology  # "mesh" (a peer of the nodes) or "router" (a client)
        self.secure = secure
        self.roster = frozenset(names)
        self.coord = Coordinator(names, faults, lookahead=lookahead, step=step,
                                 barriers=barriers)
        self.inbox: queue.Queue[bytes] = queue.Queue()
        self.last: Grant | None = None
        self.last_sent = 0.0  # [wall monotonic s]
        self.killed_at: dict[str, float] = {}  # name -> sim time of its kill [s]
        self.rejects = 0  # malformed reports [1]
        self.gone: set[str] = set()
        self.first_wall: float | None = None  # [wall monotonic s]
        self.end_wall: float | None = None
        self._session: Any = None
        self._keep: list[Any] = []

    def __enter__(self) -> CoordinatorHost:
        mesh = self.topology != "router"
        self._session = zenoh.open(zenoh_config("tcp/127.0.0.1:0" if mesh else None, [self.hub],
                                                mode="peer" if mesh else "client",
                                                secure=self.secure, identity="launcher"))
        self._keep.append(self._session.declare_subscriber(
            f"{self.keys.prefix}/vt/done/*", self._on_done))
        self._pub = self._session.declare_publisher(
            self.keys.grant(), express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for item in reversed(self._keep):
            with contextlib.suppress(Exception):
                item.undeclare()
        self._keep.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def _on_done(self, sample: Any) -> None:
        self.inbox.put(bytes(sample.payload.to_bytes()))

    @property
    def ended(self) -> bool:
        return self.coord.ended

    @property
    def sim_time(self) -> float:
        """The key time of the last grant [s]."""
        return self.last.key[0] if self.last is not None else 0.0

    def pump(self, timeout: float) -> None:
        """Handle reports for up to `timeout` wall seconds; publish grants as they are due."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                buf = self.inbox.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            d = decode_done(buf, self.roster)
            if isinstance(d, str):
                self.rejects += 1
                if self.rejects <= 10:
                    print(f"launch: coordinator: malformed report dropped: {d}",
                          file=sys.stderr)
                continue
            self._publish(self.coord.on_done(d))
        if self.last is not None and not self.ended and (
                time.monotonic() - self.last_sent > REPEAT):
            self._publish(self.last)  # idempotent: a node that has it ignores it

    def exited(self, name: str) -> None:
        """Node `name`'s process ended: it is no longer waited for."""
        if name in self.gone:
            return
        self.gone.add(name)
        self._publish(self.coord.on_exit(name))

    def _publish(self, g: Grant | None) -> None:
        if g is None or self._session is None:
            return
        for n in g.kill:
            self.killed_at[n] = g.key[0]
        self._pub.put(encode_grant(g))
        self.last, self.last_sent = g, time.monotonic()
        if self.first_wall is None:
            self.first_wall = self.last_sent
        if g.end:
            self.end_wall = self.last_sent

    def speed_line(self) -> str | None:
        """How fast sim time went, from the first grant to the end [sim s per wall s]."""
        if self.first_wall is None or self.end_wall is None or self.last is None:
            return None
        wall = max(self.end_wall - self.first_wall, 1e-9)
        t = self.sim_time
        return (f"virtual clock: {self.coord.window} windows, {t:.1f} s of sim time in "
                f"{wall:.1f} s wall ({t / wall:.1f}x real time)")

    def end(self) -> None:
        """Release every node still waiting (Ctrl-C, or a node lost for good)."""
        if self._session is not None:
            t = self.last.key if self.last is not None else (0.0, 0)
            w = self.coord.window + 1 if self.coord.window >= 0 else 0
            self._pub.put(encode_grant(Grant(w, (t[0] if math.isfinite(t[0]) else 0.0, t[1]),
                                             end=True)))
