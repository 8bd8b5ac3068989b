"""Live progress of a launched swarm, from an observer Zenoh session (no liveliness token).

Shows what a user watches a run for: sim time, the chain (epoch and order), live nodes,
whether the bridge (eq. 13) holds on the poses seen, and the agent's distance to its goal.
"""

from __future__ import annotations

import math
import queue
import sys
import time
import uuid
from types import TracebackType

import numpy as np

from manet_mesh.election import Commit
from manet_mesh.election.codec import decode_election
from manet_mesh.network.radio import bridge_holds
from manet_mesh.scenario import Scenario
from manet_mesh.swarm.startmsg import decode_start
from manet_mesh.swarm.transport import Transport
from manet_mesh.wire import ChainMsg, Pose, Reject, decode

FULL_VIEW = 30  # nodes up to which the monitor hears every pose and judges the bridge [1]


class Monitor:
    def __init__(self, run_id: str, hub: str, scenario: Scenario, *,
                 progress: str = "auto", topology: str = "mesh",
                 secure: str | None = None) -> None:
        """progress: "bar" redraws one line in place, "lines" prints one every 5 s, "auto"
        picks bar on a terminal and lines otherwise, "none" does not even listen."""
        self.sc = scenario
        self.names = [n.name for n in scenario.nodes]
        self.enabled = True  # listen to the swarm (the launcher's start handshake needs it)
        self.show = progress != "none"  # print progress lines
        mesh = topology != "router"
        # The bridge needs every pose: decoding them all costs the launcher O(N) a step,
        # which a large swarm on 2 cores cannot spare; past FULL_VIEW it shows the agent only.
        self.full_view = len(self.names) <= FULL_VIEW
        self.tr = Transport(run_id, "launcher", uuid.uuid4().hex[:12],
                            listen="tcp/127.0.0.1:0" if mesh else None, connect=[hub],
                            member=False, mode="peer" if mesh else "client",
                            every_pose=self.full_view, observer=True, secure=secure)
        self.poses: dict[str, Pose] = {}
        self.chain: ChainMsg | Commit | None = None
        self.live: set[str] = set()
        self.t0: float | None = None  # real time: the announced wall time of sim t = 0 [s]
        self.tty = progress == "bar" or (progress == "auto" and sys.stderr.isatty())
        self.last_print = 0.0

    def __enter__(self) -> Monitor:
        if self.enabled:
            self.tr.__enter__()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.enabled:
            self.tr.__exit__(exc_type, exc, tb)

    def update(self, timeout: float) -> None:
        """Drain what arrived (waiting at most `timeout` wall seconds) and print a line."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                item = self.tr.inbox.get(timeout=max(0.0, left))
            except queue.Empty:
                break
            if item.kind == "elect":
                e = decode_election(item.payload, frozenset(self.names))
                if (not isinstance(e, Reject) and isinstance(e.msg, Commit)
                        and (self.chain is None or e.msg.epoch >= self.chain.epoch)):
                    self.chain = e.msg
            elif item.kind == "msg":
                msg = decode(item.payload, known_sources=frozenset(self.names),
                             max_nodes=len(self.names))
                if isinstance(msg, Pose):
                    self.poses[msg.src] = msg
                elif isinstance(msg, ChainMsg) and (self.chain is None
                                                    or msg.epoch >= self.chain.epoch):
                    self.chain = msg
                elif isinstance(msg, Reject):
                    continue
            elif item.kind == "start":  # another host's launcher leads the start
                t0 = decode_start(item.payload)
                if not isinstance(t0, str) and self.t0 is None:
                    self.t0 = t0
            else:
                member = self.tr.keys.member_of(item.key)
                if member is not None:
                    (self.live.add if item.kind == "alive" else self.live.discard)(member[0])
        now = time.monotonic()
        if self.show and now - self.last_print >= (0.5 if self.tty else 5.0):
            self.last_print = now
            self._print()

    def sim_time(self) -> float:
        """The latest sim time any node has published a pose for [s]."""
        return max((p.t_send for p in self.poses.values()), default=0.0)

    def line(self) -> str:
        agent = self.poses.get("agent")
        t = self.sim_time()
        goal = self.sc.agent.route[-1].pos
        dist = f"{math.dist(agent.pos, goal):6.1f} m" if agent else "     ? m"
        bridge = "?" if self.full_view else "n/a"
        if all(n in self.poses for n in self.names):
            pos = np.array([self.poses[n].pos for n in self.names])
            bridge = "ok" if bridge_holds(pos, np.array([n.r_max for n in self.sc.nodes])) \
                else "BROKEN"
        chain = (f"chain epoch {self.chain.epoch}: " + ">".join(n.split("-")[-1]
                                                          for n in self.chain.order)
                 if self.chain else "no chain yet")
        return (f"t={t:7.1f} s  live {len(self.live)}/{len(self.names)}  bridge {bridge:6}  "
                f"agent->goal {dist}  {chain}")

    def _print(self) -> None:
        text = self.line()
        if self.tty:
            sys.stderr.write("\r" + text[:150].ljust(150))
        else:
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def finish(self) -> None:
        if self.show:
            self._print()
            if self.tty:
                sys.stderr.write("\n")
