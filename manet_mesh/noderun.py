"""One node as an OS process: its loop around manet_mesh.node.Node, over Zenoh.

Data path of one step:  Zenoh callback -> bounded queue (transport) -> decode + validate
(wire) -> sequence filter -> link model (range, T_c, jitter, loss) -> Node.hear -> control ->
integrate -> publish pose -> per-node MCAP log.  Remote garbage is counted, logged as a
`malformed_message` event and dropped; it never stops the loop.

Two clocks:
- lockstep: step k starts when every live node has published its pose of step k-1 and (for
  all but the base) the chain that applies at step k has arrived.  The barrier counts every
  pose received, whatever the link model decides (it is the simulator's control plane, not a
  radio); what the node *hears* is decided by the link model, delivered at the first step at
  or after t_send + delay - T (T_c < T: the same step, as in `manet-mesh sim`).
- realtime: each node wakes every T / speed wall seconds at its own phase and uses what has
  arrived; a message is heard at sim time t_send + delay.
The base also hosts the paper's supervisor, which sees every pose (its control plane bypasses
the link model, as the paper's supervisor sees the whole platoon).
"""

from __future__ import annotations

import contextlib
import ctypes
import heapq
import math
import os
import queue
import signal
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Literal

import numpy as np

from manet_mesh.control.policy import Tuning
from manet_mesh.election import Committed, ElectionNode, ElectionParams, Output
from manet_mesh.election import Heard as ElectionHeard
from manet_mesh.election.codec import Elect, decode_election, encode_election
from manet_mesh.initial import initial_positions
from manet_mesh.network.link import LinkModel, LinkParams
from manet_mesh.network.radio import bridge_holds
from manet_mesh.node import ChainView, Node
from manet_mesh.runlog.nodelog import NodeLogWriter
from manet_mesh.scenario import Scenario
from manet_mesh.sim import stop_now
from manet_mesh.supervisor import Supervisor
from manet_mesh.transport import Inbound, Transport
from manet_mesh.wire import Bye, ChainMsg, Pose, Reject, SeqFilter, decode, encode

Clock = Literal["lockstep", "realtime"]
MAX_LOGGED_REJECTS = 1000  # malformed_message events logged per node; all are counted [1]


@dataclass(frozen=True)
class NodeConfig:
    name: str
    scenario: Scenario
    run_id: str
    run_dir: Path
    listen: str  # own Zenoh endpoint, e.g. tcp/127.0.0.1:0
    connect: list[str]  # endpoints to connect to
    clock: Clock = "lockstep"
    speed: float = 1.0  # realtime: sim seconds per wall second [1]
    link: LinkParams = field(default_factory=LinkParams)
    t0_wall: float = 0.0  # realtime: wall time of sim t = 0 [s since epoch]
    startup_timeout: float = 60.0  # wait for every node to come alive [wall s]
    step_timeout: float = 30.0  # lockstep: longest wait for one barrier [wall s]
    parent_pid: int | None = None  # exit when this process is gone
    duration: float | None = None  # override of the scenario's duration [sim s]
    chain: Literal["supervisor", "election"] = "supervisor"  # who owns the virtual chain


def _die_with_parent() -> None:
    """Linux: SIGTERM this process when its parent dies (prctl PR_SET_PDEATHSIG)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)


class NodeProcess:
    def __init__(self, cfg: NodeConfig, transport: Transport, log: NodeLogWriter) -> None:
        self.cfg, self.tr, self.log = cfg, transport, log
        sc = cfg.scenario
        self.names = [n.name for n in sc.nodes]
        self.roster = frozenset(self.names)
        self.index = self.names.index(cfg.name)
        start = initial_positions(sc)
        self.node = Node(self.index, sc, (float(start[self.index, 0]),
                                          float(start[self.index, 1])), Tuning())
        self.is_base = self.index == 0
        r_max = {n.name: n.r_max for n in sc.nodes}
        self.link = LinkModel(cfg.link, sc.seed, r_max, sc.obstacles)
        self.seq_filter = SeqFilter()
        self.seq = 0
        self.live: dict[str, str] = {}  # name -> incarnation, from liveliness
        self.poses: dict[int, dict[str, Pose]] = {}  # lockstep: raw poses by step
        self.latest: dict[str, Pose] = {}  # latest raw pose per node (control plane)
        self.chains: dict[int, ChainMsg] = {}  # lockstep: by applies_step
        self.pending: list[tuple[float, int, Pose]] = []  # (release time or step, seq, pose)
        self.view: ChainView | None = None
        self.rejects = 0
        self.stopping = False
        self._t = 0.0  # sim time of the step in progress [s]
        self._order = 0
        self.said_bye: set[str] = set()
        self._seen_all = False
        self._ticked_t = -math.inf  # sim time of the last election tick [s]
        self._tick_pos: tuple[float, float] = self.node.pos  # own position then [m]
        self._tick_poses: dict[str, tuple[float, float]] = {}  # everyone's, lockstep [m]
        if self.is_base:
            self.sup = Supervisor(np.array([n.r_max for n in sc.nodes]),
                                  margin=2.0 * max(n.v_max for n in sc.nodes) * sc.T)
            self.connected = True
        self.duration = cfg.duration if cfg.duration is not None else sc.duration
        self.election: ElectionNode | None = None
        self.elected: Committed | None = None  # lockstep base: the decision of this step
        self.elect_filter = SeqFilter()
        self.elect_pending: list[tuple[float, int, Elect]] = []
        if cfg.chain == "election":
            self.epoch_file = cfg.run_dir / "nodes" / "base.epoch"
            self.election = self._new_election(sc)

    def _new_election(self, sc: Scenario) -> ElectionNode:
        v_max = max(n.v_max for n in sc.nodes)
        lk = self.cfg.link
        hop = lk.tc + lk.jitter  # [s]
        n = sc.n_antennas
        params = ElectionParams(
            base="base", antennas=tuple(self.names[1:-1]), agent="agent",
            r_max={nd.name: nd.r_max for nd in sc.nodes},
            # a decision takes a round to arrive: keep links clear of r_max by what the two
            # ends can drift meanwhile
            # (lockstep: the decision arrives at the next step, like the supervisor's; its
            # first chain is taken at r_max, so no margin, see docs/election.md)
            margin=0.0 if self.cfg.clock == "lockstep" else 2.0 * v_max * (
                sc.T + (3 * n + 1) * hop),
            fresh=3.0 * sc.T,
            # lockstep: a round at every step, like the supervisor's decision per step
            period=sc.T if self.cfg.clock == "lockstep" else 1.0,
            min_gap=0.0 if self.cfg.clock == "lockstep" else sc.T,
            resend=max(sc.T, 2.5 * hop), round_timeout=max(2.0, 3.0 * (3 * n + 1) * hop),
            gossip_period=1.0)
        role = self.node.kind
        persisted = 0
        if role == "base" and self.epoch_file.exists():
            persisted = int(self.epoch_file.read_text().strip() or 0)
        return ElectionNode(self.cfg.name, role, params=params, persisted_epoch=persisted)

    def _election_out(self, out: Output, now: float) -> None:
        """Carry out an election Output in order: effects, messages, decision, events."""
        assert self.election is not None
        for eff in out.effects:  # persist before anything of that epoch leaves this node
            tmp = self.epoch_file.with_suffix(".tmp")
            with tmp.open("w") as fh:
                fh.write(str(eff.epoch))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.epoch_file)
            self._election_out(self.election.persisted(eff.epoch, now), now)
        for msg in out.messages:
            data = encode_election(msg, self.seq, now)
            self.tr.publish_election(data)
            self.log.tx(now, "elect-" + type(msg).__name__.lower(), self.seq, len(data))
            self.seq += 1
        if out.decision is not None:
            if self.cfg.clock == "realtime":
                self._follow(out.decision)
            elif self.is_base:  # lockstep: it applies at the next step, via the step marker
                self.elected = out.decision
        for kind, detail in out.events:
            self.log.event(now, self.cfg.name, kind, detail)

    def _view_of(self, d: Committed) -> ChainView:
        return ChainView(d.epoch, tuple(self.names.index(a) for a in d.order),
                         None if d.agent_link is None else self.names.index(d.agent_link))

    @staticmethod
    def _how(d: Committed) -> str:
        return ("complete" if d.complete else "partial") + (", kept" if d.kept else "")

    def _follow(self, d: Committed) -> None:
        """Real time: a committed chain is followed from the moment it arrives."""
        view = self._view_of(d)
        if self.view is None or view != self.view:
            self.log.chain(self.node_t(), d.epoch, list(d.order), d.agent_link)
            if self.is_base:
                self.log.event(self.node_t(), "base", "chain_changed",
                               f"epoch {d.epoch}: elected ({self._how(d)})")
        self.view = view

    def _election_release(self, now: float) -> None:
        """Hand the protocol every election message the link model has delivered by now.

        Lockstep: messages of step k wait until this node has ticked step k (its neighbour
        table is that of step k), and the radio range is judged on the poses of that step,
        so the outcome does not depend on which process happened to run first.
        """
        assert self.election is not None
        while self.elect_pending and self.elect_pending[0][0] <= now + 1e-9:
            _, _, e = heapq.heappop(self.elect_pending)
            if self.cfg.clock == "lockstep":
                sender = self._tick_poses.get(e.src)
                if sender is None or self.link.deliver(
                        e.src, self.cfg.name, e.seq, sender, self._tick_pos) is None:
                    continue
            self._election_out(self.election.on_message(e.msg, now), now)

    def _election_tick(self, now: float) -> None:
        if self.election is None:
            return
        if self.cfg.clock == "realtime":
            self._election_release(now)
        neighbours = {self.names[j]: ElectionHeard(h.pos, h.t)
                      for j, h in self.node.known.items()}
        self._ticked_t, self._tick_pos = now, self.node.pos
        alive = frozenset(n for n in self.live if n in self.roster) | {self.cfg.name}
        self._election_out(self.election.on_tick(now, self.node.pos, neighbours, alive), now)
        if self.cfg.clock == "lockstep":  # messages of this step that came early
            self._election_release(now)

    def _on_elect(self, item: Inbound) -> None:
        key_src = self.tr.sender_of(item.key)
        e = decode_election(item.payload, self.roster)
        if isinstance(e, Reject):
            self._reject(e.reason, e.src or key_src)
            return
        if e.src != key_src:
            self._reject(f"election src {e.src!r} on the key of {key_src!r}", key_src)
            return
        if e.src == self.cfg.name or self.election is None:
            return
        stale = self.elect_filter.accept(e)  # type: ignore[arg-type]
        if stale is not None:
            self._reject(stale.reason, e.src)
            return
        if self.cfg.clock == "lockstep":
            self._order += 1
            heapq.heappush(self.elect_pending, (e.t_send, self._order, e))
            if e.t_send <= self._ticked_t + 1e-9:  # this node has ticked that step
                self._election_release(self._ticked_t)
            return
        sender = self.latest.get(e.src)
        if sender is None:  # no pose yet: we cannot place the sender, the radio drops it
            return
        delay = self.link.deliver(e.src, self.cfg.name, e.seq, sender.pos, self.node.pos)
        if delay is None:
            return
        self._order += 1
        heapq.heappush(self.elect_pending, (e.t_send + delay, self._order, e))

    # -- inbound ---------------------------------------------------------------------------
    def _reject(self, reason: str, src: str | None) -> None:
        self.rejects += 1
        if self.rejects <= MAX_LOGGED_REJECTS:
            self.log.event(self.node_t(), self.cfg.name, "malformed_message",
                           f"from {src or '?'}: {reason}")

    def node_t(self) -> float:
        return self._t

    def _handle(self, item: Inbound) -> None:
        if item.kind == "elect":
            self._on_elect(item)
            return
        if item.kind != "msg":
            member = self.tr.member_of(item.key)
            if member is None:
                return
            name, inc = member
            if item.kind == "alive":
                self.live[name] = inc
            elif self.live.get(name) == inc:
                del self.live[name]
                if name not in self.said_bye:  # a clean exit announced itself with Bye
                    self.log.event(self.node_t(), self.cfg.name, "peer_lost",
                                   f"{name} (incarnation {inc}) vanished from the mesh")
            return
        key_src = self.tr.sender_of(item.key)
        msg = decode(item.payload, known_sources=self.roster, max_nodes=len(self.names))
        if isinstance(msg, Reject):
            self._reject(msg.reason, msg.src or key_src)
            return
        if key_src != msg.src:
            self._reject(f"src {msg.src!r} published on the key of {key_src!r}", key_src)
            return
        if msg.src == self.cfg.name:
            return
        live_inc = self.live.get(msg.src)
        if isinstance(msg, Pose) and live_inc is not None and live_inc != msg.incarnation:
            # Only the process holding the liveliness token of that name may speak for it:
            # a forged "restart" (new incarnation, seq 0) would otherwise reset the seq filter.
            # (Before its token is seen, a name's poses are taken: tokens and messages travel
            # on different subscriptions, so the first pose may overtake the token.)
            self._reject(f"pose.incarnation {msg.incarnation!r} is not the live one of "
                         f"{msg.src}", msg.src)
            return
        if isinstance(msg, ChainMsg) and msg.src != "base":
            self._reject(f"chain from {msg.src}: only the base publishes the chain", msg.src)
            return
        stale = self.seq_filter.accept(msg)
        if stale is not None:
            self._reject(stale.reason, msg.src)
            return
        lockstep = self.cfg.clock == "lockstep"
        if isinstance(msg, Pose):
            self.latest[msg.src] = msg
            if lockstep:  # kept by step until the barrier of that step
                self.poses.setdefault(msg.step, {})[msg.src] = msg
            else:
                self._schedule(msg, float(self.node.pos[0]), float(self.node.pos[1]))
        elif isinstance(msg, ChainMsg):
            if lockstep:
                self.chains[msg.applies_step] = msg
            elif self.view is None or msg.epoch >= self.view.epoch:
                self._adopt(msg)
        elif isinstance(msg, Bye):
            self.said_bye.add(msg.src)

    def _schedule(self, pose: Pose, x: float, y: float) -> None:
        """Link model on receipt: drop, or queue for release (sim time, or lockstep step)."""
        delay = self.link.deliver(pose.src, self.cfg.name, pose.seq, pose.pos, (x, y))
        self.log.rx(self.node_t(), pose.src, "pose", pose.seq, pose.t_send,
                    delay is not None, "in range" if delay is not None else "out of range or lost",
                    delay)
        if delay is None:
            return
        if self.cfg.clock == "lockstep":
            release = float(pose.step + math.floor(delay / self.cfg.scenario.T + 1e-12))
        else:
            release = pose.t_send + delay
        self._order += 1  # FIFO among equal release times
        heapq.heappush(self.pending, (release, self._order, pose))

    def _release(self, now: float) -> None:
        while self.pending and self.pending[0][0] <= now + 1e-12:
            _, _, p = heapq.heappop(self.pending)
            self.node.hear(self.names.index(p.src), p.pos, p.vel, p.t_send, p.held)

    def _adopt(self, msg: ChainMsg) -> None:
        view = ChainView(msg.epoch, tuple(self.names.index(n) for n in msg.order),
                         None if msg.agent_link is None else self.names.index(msg.agent_link))
        if self.view is None or view != self.view:
            self.log.chain(self.node_t(), view.epoch, list(msg.order), msg.agent_link)
        self.view = view

    def pump(self, until_wall: float, done: Callable[[], bool] | None = None) -> None:
        """Handle inbound items until the wall deadline or until `done()` holds."""
        # Election messages are handed over when the link model delivers them, not at the
        # next control step (a round is 3n + 1 hops: one step per hop would take seconds).
        between = self.election is not None and self.cfg.clock == "realtime"
        wait_cap = 0.01 if between else 0.2  # [wall s]
        while not self.stopping:
            if done is not None and done():
                return
            if between:
                self._election_release((time.time() - self.cfg.t0_wall) * self.cfg.speed)
            left = until_wall - time.monotonic()
            try:
                item = self.tr.inbox.get(timeout=max(0.0, min(left, wait_cap)))
            except queue.Empty:
                if left <= 0:
                    return
                self._check_parent()
                continue
            self._handle(item)
            if time.monotonic() >= until_wall:
                return

    def _check_parent(self) -> None:
        if self.cfg.parent_pid is not None and os.getppid() != self.cfg.parent_pid:
            self.stopping = True

    # -- outbound --------------------------------------------------------------------------
    def _send(self, msg: Pose | ChainMsg | Bye) -> None:
        data = encode(msg)
        self.tr.publish(data)
        self.log.tx(self.node_t(), msg.__class__.__name__.lower(), msg.seq, len(data))
        self.seq += 1

    def _pose(self, step: int, t: float) -> Pose:
        nd = self.node
        return Pose(self.cfg.name, self.seq, t, step, nd.pos, nd.vel, nd.held, nd.done_at,
                    self.tr.incarnation)

    # -- one control step (both clocks) ----------------------------------------------------
    def _supervise(self, step: int, t: float, poses: dict[str, Pose]) -> None:
        """Base only: the paper's supervisor over every pose of this step."""
        pos = np.array([self.node.pos if n == self.cfg.name else
                        poses[n].pos if n in poses else (math.nan, math.nan)
                        for n in self.names], dtype=np.float64)
        members = tuple(i for i in range(1, len(self.names) - 1) if self.names[i] in poses)
        ok = bridge_holds(pos, self.sup.r_max)
        if ok != self.connected:
            self.log.event(t, "agent", "reconnected" if ok else "disconnected",
                           "bridge base <-> agent (eq. 13) " + ("restored" if ok else "lost"))
            self.connected = ok
        if self.election is not None:
            return  # the chain is elected, not supervised
        if step == 0 and self.sup.view is None:
            first, _ = self.sup.update(pos, members)
            self._publish_chain(0, t, first)
        view, reason = self.sup.update(pos, members)
        t_next = t + self.cfg.scenario.T
        if reason is not None:
            self.log.event(t_next, "base", "chain_changed", f"epoch {view.epoch}: {reason}")
        self._publish_chain(step + 1, t, view)

    def _publish_chain(self, applies: int, t: float, view: ChainView) -> None:
        msg = ChainMsg(self.cfg.name, self.seq, t, applies, view.epoch,
                       tuple(self.names[i] for i in view.order),
                       None if view.agent_link is None else self.names[view.agent_link])
        self._send(msg)
        if self.cfg.clock == "lockstep":
            self.chains[applies] = msg
        else:  # the base follows its own decision at once
            self._adopt(msg)

    def _control(self, step: int, t: float, deadline_missed: bool) -> None:
        t_start = time.perf_counter()
        nd = self.node
        if self.view is None:  # realtime start-up: no chain heard yet, hold still
            self.log.state(t, step, nd.name, nd.kind, nd.pos, (0.0, 0.0), ())
            nd.vel = (0.0, 0.0)
            return
        out = nd.control(t, self.view)
        compute_us = (time.perf_counter() - t_start) * 1e6
        self.log.state(t, step, nd.name, nd.kind, nd.pos, out.vel, out.active)
        ages = {self.names[j]: t - h.t for j, h in sorted(nd.known.items())}
        self.log.used(t, step, ages, list(out.active), compute_us, deadline_missed)
        for ev in out.events:
            self.log.event(ev.t, ev.node, ev.kind, ev.detail)
        nd.integrate()

    # -- clocks ----------------------------------------------------------------------------
    def wait_for_members(self) -> None:
        deadline = time.monotonic() + self.cfg.startup_timeout
        while not self.stopping and not set(self.names) <= set(self.live) | {self.cfg.name}:
            if time.monotonic() > deadline:
                missing = sorted(set(self.names) - set(self.live) - {self.cfg.name})
                raise TimeoutError(f"{self.cfg.name}: nodes never came alive: {missing}")
            self.pump(time.monotonic() + 0.5,
                      lambda: set(self.names) <= set(self.live) | {self.cfg.name})

    def run_lockstep(self) -> None:
        sc = self.cfg.scenario
        steps = math.floor(self.duration / sc.T + 1e-9) + 1
        for k in range(steps):
            if self.stopping:
                return
            t = k * sc.T
            self._t = t
            self._send(self._pose(k, t))
            deadline = time.monotonic() + self.cfg.step_timeout
            # Election: the chain of step k is elected from the poses of step k-1 (k-1 = 0 at
            # the start), which every node must feed to its protocol first: so wait for the
            # poses, tick, and only then for the chain.
            phase1 = self._poses_done if self.election is not None else self._barrier_done
            self.pump(deadline, lambda k=k, f=phase1: f(k))  # type: ignore[misc]
            if self.stopping:
                return
            if not phase1(k):
                raise TimeoutError(f"{self.cfg.name}: step {k} barrier timed out; "
                                   f"have {sorted(self.poses.get(k, {}))}")
            here = self.poses.pop(k, {})
            agent = here.get("agent") if self.cfg.name != "agent" else None
            done_at = self.node.done_at if agent is None else agent.done_at
            if stop_now(done_at, t, sc.linger):
                return
            x, y = self.node.pos
            for pose in here.values():
                self._schedule(pose, x, y)
            self._release(float(k))
            self._tick_poses = {n: p.pos for n, p in here.items()}
            if self.is_base:  # publishes the chain for step k+1 (and, at k = 0, for step 0)
                self._supervise(k, t, here)
                if self.election is not None and k + 1 < steps:
                    self._elect_for_next_step(k, t)
            elif self.election is not None:
                self._election_tick(t)
                self.pump(deadline, lambda k=k: self._chain_done(k))  # type: ignore[misc]
                if self.stopping:
                    return
                if not self._chain_done(k):
                    raise TimeoutError(f"{self.cfg.name}: no chain for step {k}")
            if k in self.chains:
                self._adopt(self.chains.pop(k))
            self._control(k, t, False)
            self.log.maybe_flush(time.time())

    def _elect_for_next_step(self, k: int, t: float) -> None:
        """Lockstep base: run this step's round to its end, then mark the step with it.

        The round itself runs over the modelled radio, hop by hop; the ChainMsg that follows
        is the lockstep clock's step marker (control plane, like the barrier): it makes the
        elected decision take effect at step k+1 everywhere, which is what keeps a lockstep
        run deterministic.
        """
        assert self.election is not None
        election = self.election
        self._election_tick(t)
        deadline = time.monotonic() + self.cfg.step_timeout

        def lost_member() -> bool:  # a member of the round in progress left the mesh
            return election.round is not None and any(
                m not in self.live for m in election.round.members)

        for _ in range(len(self.names)):  # each retry drops a lost member: bounded
            self.pump(deadline, lambda: election.round is None or lost_member())
            if election.round is None or not lost_member():
                break
            # The protocol sees the new liveliness set, abandons the round and starts one
            # without the lost member, at the same sim time (liveliness starts rounds only).
            self._election_tick(t)
        if election.round is not None:
            raise TimeoutError(f"base: election round of step {k} did not end")
        d = self.elected
        if d is None:
            raise TimeoutError(f"base: no chain elected at step {k}")
        view = self._view_of(d)
        if k == 0:  # the first chain is also the one for step 0 (the start formed it)
            self._publish_chain(0, t, view)
            self._adopt(self.chains.pop(0))
        elif d.epoch != self.chains[k].epoch:  # logged when it applies, like the supervisor's
            self.log.event(t + self.cfg.scenario.T, "base", "chain_changed",
                           f"epoch {d.epoch}: elected ({self._how(d)})")
        self._publish_chain(k + 1, t, view)

    def _poses_done(self, k: int) -> bool:
        got = self.poses.get(k, {})
        return not any(n not in got for n in self.live if n != self.cfg.name and n in self.names)

    def _chain_done(self, k: int) -> bool:
        base_alive = "base" in self.live or self.is_base
        return self.is_base or not base_alive or k in self.chains

    def _barrier_done(self, k: int) -> bool:
        return self._poses_done(k) and self._chain_done(k)

    def run_realtime(self) -> None:
        sc = self.cfg.scenario
        period = sc.T / self.cfg.speed  # [wall s]
        phase = (int(uuid.uuid5(uuid.NAMESPACE_DNS, self.cfg.name)) % 1000) / 1000 * sc.T
        k = 0
        while not self.stopping:
            t = k * sc.T + phase
            if t > self.duration:
                return
            wake = self.cfg.t0_wall + t / self.cfg.speed
            self.pump(time.monotonic() + max(0.0, wake - time.time()))
            late = time.time() - wake
            self._t = t
            self._release(t)
            agent = self.latest.get("agent")
            done_at = self.node.done_at if self.cfg.name == "agent" or agent is None else (
                agent.done_at)
            if stop_now(done_at, t, sc.linger):
                return
            self._send(self._pose(k, t))
            self._election_tick(t)
            if self.is_base:
                others = {n: p for n, p in self.latest.items() if n in self.live}
                self._seen_all = self._seen_all or all(
                    n in others for n in self.names if n != self.cfg.name)
                if self._seen_all:  # judge the bridge once every node has been heard of
                    self._supervise(k, t, others)
            self._control(k, t, late > period / 2)
            self.log.maybe_flush(time.time())
            k += 1


def main(cfg: NodeConfig) -> int:
    """Run one node to the end of the run; 0 on a clean end, 1 on a timeout."""
    _die_with_parent()
    incarnation = uuid.uuid4().hex[:12]
    node_dir = cfg.run_dir / "nodes"
    node_dir.mkdir(parents=True, exist_ok=True)
    with (NodeLogWriter(node_dir / f"{cfg.name}.mcap", name=cfg.name, run_id=cfg.run_id,
                        incarnation=incarnation, clock=cfg.clock) as log,
          Transport(cfg.run_id, cfg.name, incarnation, listen=cfg.listen,
                    connect=cfg.connect) as tr):
        log.scenario(cfg.scenario.to_record())
        proc = NodeProcess(cfg, tr, log)

        def on_term(signum: int, frame: FrameType | None) -> None:
            proc.stopping = True

        signal.signal(signal.SIGTERM, on_term)
        signal.signal(signal.SIGINT, on_term)
        try:
            proc.wait_for_members()
            late = time.time() - cfg.t0_wall
            if cfg.clock == "realtime" and late > 0:
                log.event(0.0, cfg.name, "late_start",
                          f"every node alive {late:.1f} s after the agreed sim t = 0")
            if cfg.clock == "lockstep":
                proc.run_lockstep()
            else:
                proc.run_realtime()
        except TimeoutError as exc:
            log.event(proc.node_t(), cfg.name, "timeout", str(exc))
            return 1
        finally:
            with contextlib.suppress(Exception):
                proc._send(Bye(cfg.name, proc.seq, proc.node_t(), "end of run"))
            if proc.rejects:
                log.event(proc.node_t(), cfg.name, "malformed_summary",
                          f"{proc.rejects} malformed messages dropped")
            if tr.dropped:
                log.event(proc.node_t(), cfg.name, "inbox_overflow",
                          f"{tr.dropped} inbound items dropped: loop too slow")
    return 0
