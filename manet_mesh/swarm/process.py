"""One node as an OS process: its loop around manet_mesh.node.Node, over a NodeTransport.

Data path of one step:  transport callback -> bounded queue -> decode + validate (wire) ->
sequence filter -> link model (range, T_c, jitter, loss) -> Node.hear -> control ->
integrate -> publish pose (outbox) -> per-node MCAP log.  Remote garbage is counted, logged
as a `malformed_message` event and dropped; it never stops the loop.

When steps happen is the clock's business (clocks.py for lockstep and real time, virtual.py
for the discrete-event clock, drive the step methods here); the
chain election's glue is electionport.py; numbering and sending is the outbox's.  With
`--chain supervisor` the base hosts the paper's supervisor, which sees every pose (its
control plane bypasses the link model, as the paper's supervisor sees the whole platoon).
The transport is Zenoh in a real process (main) and memory.MemoryBus in tests.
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType

import numpy as np

from manet_mesh.control.policy import Tuning
from manet_mesh.initial import initial_positions
from manet_mesh.network.radio import bidirectional, bridge_holds, radio_graph
from manet_mesh.node import ChainView, Node
from manet_mesh.runlog.nodelog import NodeLogWriter
from manet_mesh.scenario import Scenario
from manet_mesh.supervisor import Supervisor
from manet_mesh.swarm import wakes
from manet_mesh.swarm.bus import Inbound, NodeTransport, stable_incarnation
from manet_mesh.swarm.clocks import SkewedWall, SystemWall, Wall, run_lockstep, run_realtime
from manet_mesh.swarm.electionport import ElectionPort
from manet_mesh.swarm.faults import Fault, link_boundaries
from manet_mesh.swarm.options import RunOptions
from manet_mesh.swarm.outbox import Outbox
from manet_mesh.swarm.plan import link_model, run_faults, traffic_grid, unicast_hops
from manet_mesh.swarm.skew import skews
from manet_mesh.swarm.startmsg import decode_start
from manet_mesh.wire import Bye, ChainMsg, Pose, Reject, SeqFilter, decode
from manet_mesh.wire.plausible import PlausibilityGuard

MAX_LOGGED_REJECTS = 1000  # malformed_message events logged per node; all are counted [1]
STARTUP_REASK = 3.0  # ask the mesh for live tokens again this often while waiting [wall s]
REJOIN_WAIT = 10.0  # a restarted node waits at most this long to hear the mesh [wall s]
DRAIN_BATCH = 256  # real time: items handled at one wake before the loop looks again [1]
CHAIN_REPEAT = 1.0  # real-time supervisor: an unchanged chain is sent again this often [sim s]


@dataclass(frozen=True)
class NodeConfig:
    name: str
    scenario: Scenario  # with the run's seed applied
    run_id: str
    run_dir: Path
    listen: str  # own Zenoh endpoint, e.g. tcp/127.0.0.1:0
    connect: list[str]  # endpoints to connect to
    options: RunOptions = field(default_factory=RunOptions)
    t0_wall: float = 0.0  # realtime: wall time of sim t = 0 [s since epoch]
    startup_timeout: float = 60.0  # wait for every node to come alive [wall s]
    step_timeout: float = 30.0  # lockstep: longest wait for one barrier [wall s]
    parent_pid: int | None = None  # exit when this process is gone
    restart: int = 0  # k-th start of this node (--restart, real time); 0 = the first
    start_pos: tuple[float, float] | None = None  # a restarted node starts where it was [m]
    await_start: bool = False  # real time: t0_wall comes from the launcher's announcement

    @property
    def kill_at(self) -> float | None:
        """Lockstep `--kill NAME@T` of this node: it SIGKILLs itself at its first step at or
        after T [sim s], so the fault lands on the same step in every run (a signal from
        outside would land wherever the launcher's view of the swarm happens to be)."""
        if self.options.clock != "lockstep":
            return None
        return min((f.at for f in self.faults if f.kind == "kill" and f.node == self.name),
                   default=None)

    @property
    def faults(self) -> tuple[Fault, ...]:
        """Every fault of the run (flags, --faults file, --nemesis), as the launcher planned
        them: the same options give the same list in every process."""
        o, sc = self.options, self.scenario
        return run_faults(o, [n.name for n in sc.nodes],
                          o.duration if o.duration is not None else sc.duration)


def _die_with_parent() -> None:
    """Linux: SIGTERM this process when its parent dies (prctl PR_SET_PDEATHSIG)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)


class NodeProcess:
    def __init__(self, cfg: NodeConfig, transport: NodeTransport, log: NodeLogWriter,
                 wall: Wall | None = None, die: Callable[[], None] | None = None) -> None:
        """`wall` and `die` (how a lockstep self-kill ends it: SIGKILL of this OS process)
        are injected so that several nodes can run in one process in tests."""
        self.cfg, self.tr, self.log = cfg, transport, log
        offset = skews(cfg.options.skew).get(cfg.name) if cfg.options.skew else None
        self.wall = wall or (SkewedWall(offset) if offset else SystemWall())
        self.die = die or (lambda: os.kill(os.getpid(), signal.SIGKILL))
        self.opts = cfg.options
        self.lockstep = self.opts.clock == "lockstep"
        self.virtual = self.opts.clock == "virtual"
        self.vnow = 0.0  # virtual time: the key time of the window in progress [s]
        self.membership_frozen = False  # virtual time: liveliness comes from the grants
        self.incarnations: dict[str, str] = {}  # every incarnation seen, by name
        self.finished = False
        sc = cfg.scenario
        self.names = [n.name for n in sc.nodes]
        self.roster = frozenset(self.names)
        self.index = self.names.index(cfg.name)
        start = initial_positions(sc)
        here = cfg.start_pos or (float(start[self.index, 0]), float(start[self.index, 1]))
        # the controller knows the radio it runs over: walls cut ranges with --los
        self.node = Node(self.index, sc, here,
                         Tuning(los_factor=self.opts.los_factor if self.opts.los else 1.0))
        transport.move(here)  # neighbour-only traffic: listen around here before anything
        self.is_base = self.index == 0
        self.faults = cfg.faults
        self.link = link_model(sc, self.opts, self.faults)
        # neighbour-only traffic: receipts from beyond range are counted, not logged (most of
        # them never arrive at all; the few from the neighbouring cells cost a record each)
        self.scoped = traffic_grid(sc, self.opts) is not None
        self.out_of_range = 0  # [1]
        # the base records the link faults' windows (nobody else carries them out: every
        # receiver's link model applies them by t_send), at their exact times
        self.link_events = link_boundaries(self.faults) if self.is_base else []
        self.outbox = Outbox(transport, log, start_number=cfg.restart)
        self.seq_filters: dict[str, SeqFilter] = {}  # by the path a message came on
        # well-formed lies (a raised seq, a jump across the field) stop here, before they
        # move a filter, `latest`, the bridge monitor or the election (wire/plausible.py)
        self.guard = PlausibilityGuard(sc.T, {n.name: n.v_max for n in sc.nodes})
        self.live: dict[str, str] = {}  # name -> incarnation, from liveliness
        self._alive: frozenset[str] | None = None  # alive(), until `live` changes
        self.poses: dict[int, dict[str, Pose]] = {}  # lockstep: raw poses by step
        self.latest: dict[str, Pose] = {}  # latest raw pose per node (control plane)
        self.chains: dict[int, ChainMsg] = {}  # lockstep: by applies_step
        self.pending: list[tuple[float, int, Pose]] = []  # (release time or step, order, pose)
        self.view: ChainView | None = None
        self.rejects = 0
        self.stopping = False
        self.t = 0.0  # sim time of the step in progress [s]
        self._order = 0
        self.said_bye: set[str] = set()
        self.seen_all = False  # realtime base: every node has been heard of
        self.announced_t0: float | None = None  # real time: the launcher's t0 [wall s]
        if self.is_base:
            self.sup = Supervisor(np.array([n.r_max for n in sc.nodes]),
                                  margin=2.0 * max(n.v_max for n in sc.nodes) * sc.T)
            self.connected = True
            # real time: the chain last sent, when it was first and last sent [sim s]
            self._chain_sent: tuple[ChainView, float, float] | None = None
            self._chain_owed = False  # a node joined the mesh since: send the chain again
        self.duration = self.opts.duration if self.opts.duration is not None else sc.duration
        self.election = (ElectionPort(
            name=cfg.name, kind=self.node.kind, names=self.names, scenario=sc,
            options=self.opts, epoch_file=cfg.run_dir / "nodes" / "base.epoch",
            link=self.link, outbox=self.outbox, log=log, reject=self.reject,
            plausible=self.plausible,
            order=self.next_order, follow=self.follow_commit)
            if self.opts.chain == "election" else None)

    def node_t(self) -> float:
        """Sim time now [s], for records of what happens between steps (receipts, losses,
        commits): lockstep, the step's; real time, the wall clock's (never before the step in
        progress), so that such records are not rounded down to the last step."""
        if self.lockstep:
            return self.t
        if self.virtual:
            return self.vnow
        return max(self.t, self.wall_sim())

    def arrival_t(self, arrived: float | None) -> float:
        """Real time: the sim time a message reached this process's callback, from its wall
        stamp `arrived` [s since epoch] (the loop may take a pose up to a step later, see
        Transport._on_sample; the delay between is the host's, not the middleware's).
        Measured from now back, so a skewed wall clock (--skew) skews it as it does node_t.
        Never before sim t = 0 (what comes before the start is stamped at the start, as in
        wall_sim): a sender whose clock runs ahead (--skew) steps, and so puts its first
        poses in this node's callback, before this node's t0.  The elapsed time is read
        before node_t(), so that a pause between the two reads can only make the stamp
        later.  Read after it, a pause of about 2 ms at the start is enough for a negative
        stamp at 4x, which the log refuses, and the node dies: most likely what killed three
        nodes of a 4x run on a loaded 2-core host (-0.006 s; no skew in that run).
        Elsewhere, or unstamped: node_t()."""
        if arrived is None or self.lockstep or self.virtual or self.cfg.await_start:
            return self.node_t()
        elapsed = max(0.0, time.time() - arrived)  # [wall s]
        return max(0.0, self.node_t() - elapsed * self.opts.speed)

    def wall_sim(self) -> float:
        """Real time: the sim time the wall clock says it is [s] (0 while t0 is not yet
        announced: what happens before the start is stamped at the start)."""
        if self.cfg.await_start:
            return 0.0
        return (self.wall.time() - self.cfg.t0_wall) * self.opts.speed

    def next_order(self) -> int:
        """A tie-breaker for heaps: FIFO among equal release times."""
        self._order += 1
        return self._order

    # -- inbound ---------------------------------------------------------------------------
    def reject(self, reason: str, src: str | None, t: float | None = None,
               kind: str = "malformed_message") -> None:
        self.rejects += 1
        if self.rejects <= MAX_LOGGED_REJECTS:
            self.log.event(self.node_t() if t is None else t, self.cfg.name, kind,
                           f"from {src or '?'}: {reason}", src=src or "?", reason=reason)

    def plausible(self, src: str, seq: int, t_send: float,
                  pos: tuple[float, float] | None = None, incarnation: str | None = None,
                  ) -> bool:
        """Whether a well-formed message of `src` is within what `src` can have sent
        (wire/plausible.py); a suspicious one is counted, logged and dropped."""
        why = self.guard.judge(src, seq, t_send, self.node_t(), pos=pos,
                               incarnation=incarnation)
        if why is not None:
            self.reject(why, src, kind="suspicious_message")
        return why is None

    def handle(self, item: Inbound, sent_key: tuple[float, int] | None = None) -> None:
        """One item from the transport: a message, an election message, or liveliness.
        `sent_key` (virtual time): the event key of the window the item was sent in."""
        if item.kind == "elect":
            if self.election is not None:
                self._election_inbound(item, sent_key)
            return
        if item.kind == "start":
            self._start_announced(item.payload)
            return
        if item.kind != "msg":
            self._membership(item)
            return
        key_src = self.tr.keys.sender_of(item.key)
        msg = decode(item.payload, known_sources=self.roster, max_nodes=len(self.names))
        if isinstance(msg, Reject):
            self.reject(msg.reason, msg.src or key_src)
            return
        if key_src != msg.src:
            self.reject(f"src {msg.src!r} published on the key of {key_src!r}", key_src)
            return
        if msg.src == self.cfg.name:
            return
        live_inc = self.live.get(msg.src)
        if isinstance(msg, Pose) and live_inc is not None and live_inc != msg.incarnation:
            # Only the process holding the liveliness token of that name may speak for it:
            # a forged "restart" (new incarnation, seq 0) would otherwise reset the seq filter.
            # (Before its token is seen, a name's poses are taken: tokens and messages travel
            # on different subscriptions, so the first pose may overtake the token.)
            self.reject(f"pose.incarnation {msg.incarnation!r} is not the live one of "
                        f"{msg.src}", msg.src)
            return
        if isinstance(msg, ChainMsg) and msg.src != "base":
            self.reject(f"chain from {msg.src}: only the base publishes the chain", msg.src)
            return
        if not self.plausible(msg.src, msg.seq, msg.t_send,
                              *((msg.pos, msg.incarnation) if isinstance(msg, Pose) else ())):
            return
        path = self.tr.keys.path_of(item.key)
        stale = self.seq_filter(path).accept(msg)
        if stale is not None:
            self.reject(stale.reason, msg.src)
            return
        if self.link.duplicated(msg.src, self.cfg.name, msg.seq):
            self.duplicate(msg, path)
        if isinstance(msg, Pose):
            self.latest[msg.src] = msg
            if self.lockstep:  # kept by step until the barrier of that step
                self.poses.setdefault(msg.step, {})[msg.src] = msg
            else:
                self.schedule(msg, float(self.node.pos[0]), float(self.node.pos[1]),
                              item.arrived)
        elif isinstance(msg, ChainMsg):
            if self.lockstep or self.virtual:  # followed from the step it applies to
                self.chains[msg.applies_step] = msg
            elif self.view is None or msg.epoch >= self.view.epoch:
                self.adopt(msg)
        elif isinstance(msg, Bye):
            self.said_bye.add(msg.src)
            # virtual time reads a control-plane message at the start of the window after
            # it, which depends on the windows: stamped with its send time instead
            self.log.event(msg.t_send if self.virtual else self.node_t(), self.cfg.name,
                           "peer_bye",
                           f"{msg.src} left: {msg.reason}", peer=msg.src, reason=msg.reason)

    def _election_inbound(self, item: Inbound, sent_key: tuple[float, int] | None) -> None:
        assert self.election is not None
        sender = self.latest.get(self.tr.keys.sender_of(item.key) or "")
        self.election.on_inbound(item.payload, self.tr.keys.sender_of(item.key),
                                 None if sender is None else sender.pos, self.node.pos,
                                 sent_key, path=self.tr.keys.path_of(item.key))

    def _start_announced(self, payload: bytes) -> None:
        t0 = decode_start(payload)
        if isinstance(t0, str):
            self.reject(t0, "launcher")
        elif self.announced_t0 is None:
            self.announced_t0 = t0

    def await_start(self) -> None:
        """Real time: until the launcher's start announcement (startmsg.py), then step from
        its t0; TimeoutError when none arrives within the startup timeout."""
        deadline = self.wall.monotonic() + self.cfg.startup_timeout
        while self.announced_t0 is None and not self.stopping:
            if self.wall.monotonic() > deadline:
                raise TimeoutError(f"{self.cfg.name}: no start announced by the launcher")
            self.pump(min(deadline, self.wall.monotonic() + 0.5),
                      lambda: self.announced_t0 is not None)
        if self.announced_t0 is not None:
            self.cfg = replace(self.cfg, t0_wall=self.announced_t0, await_start=False)

    def _membership(self, item: Inbound) -> None:
        """A liveliness token appeared or went away."""
        member = self.tr.keys.member_of(item.key)
        if member is None:
            return
        name, inc = member
        if self.membership_frozen:
            return  # virtual time: the coordinator's grants say who lives, at which key
        if item.kind == "alive":
            restarted = self.incarnations.get(name, inc) != inc
            if self.is_base and self.live.get(name) != inc:
                self._chain_owed = True  # a newcomer (or a restart) waits for a chain
            self.live[name] = inc
            self._alive = None
            self.incarnations[name] = inc
            if restarted and self.election is not None:
                self.election.peer_restarted(name, self.node_t())
        elif self.live.get(name) == inc:
            self.lose(name)

    def agreed_end(self) -> float:
        """The sim time the run ends, as every node agrees on it [s]: the duration, or
        `linger` after the agent completed its route (sim.stop_now)."""
        agent = self.latest.get("agent")
        done_at = (self.node.done_at if self.cfg.name == "agent" or agent is None
                   else agent.done_at)
        end = self.duration
        return end if done_at is None else min(end, done_at + self.cfg.scenario.linger)

    def in_last_period(self) -> bool:
        """Within one period of the agreed end: every node stops at its first step at or
        after it, so from here on a peer may be gone because the run is over, its Bye
        still in flight behind its liveliness token (Zenoh does not order the two)."""
        return self.node_t() >= self.agreed_end() - self.cfg.scenario.T - 1e-9

    def lose(self, name: str) -> None:
        """`name` left the mesh (its token went); a clean exit announced itself with Bye.
        In the run's last period, a departure is the end of the run, not a fault: it is
        logged as a Bye and the peer stays a member, so that no round is aborted and no
        shorter chain is committed while the swarm shuts down."""
        if name in self.live and self.in_last_period():
            if name not in self.said_bye:
                self.said_bye.add(name)
                self.log.event(self.node_t(), self.cfg.name, "peer_bye",
                               f"{name} left at the end of the run (its Bye not yet heard)",
                               peer=name, reason="end of run")
            return
        inc = self.live.pop(name, None)
        self._alive = None
        if inc is not None and name not in self.said_bye:
            self.log.event(self.loss_time(name), self.cfg.name, "peer_lost",
                           f"{name} (incarnation {inc}) vanished from the mesh",
                           peer=name, incarnation=inc)

    def loss_time(self, name: str) -> float:
        """When to stamp the loss of `name` [sim s]: now, except in lockstep, where a
        scheduled kill lands on the peer's first step at or after its T (clocks._kill_self)
        while an observer may still be in the step before it when the token goes: the loss
        is stamped at the kill's step then, never before the fault that caused it."""
        t = self.node_t()
        if not self.lockstep:
            return t
        T = self.cfg.scenario.T
        kills = [math.ceil(f.at / T - 1e-9) * T for f in self.faults
                 if f.kind == "kill" and f.node == name]
        due = [k for k in kills if k > t + 1e-9 and k - t <= T + 1e-9]
        return min(due) if due else t

    def regain(self, name: str) -> None:
        """Virtual time: `name` is back (its lease had expired while it was paused)."""
        if name in self.incarnations:
            self.live[name] = self.incarnations[name]
            self._alive = None

    def seq_filter(self, path: str) -> SeqFilter:
        """The sequence filter of one subscription path (Keys.path_of): a sender's messages
        on two paths may overtake each other in Zenoh's delivery."""
        f = self.seq_filters.get(path)
        if f is None:
            f = self.seq_filters[path] = SeqFilter()
        return f

    def duplicate(self, msg: Pose | ChainMsg | Bye, path: str = "msg") -> None:
        """The radio delivered `msg` twice (--duplicate): the copy, right behind the original,
        meets the sequence filter, which drops it as a duplicate seq and counts it.  Logged at
        t_send in lockstep (when a message is taken from the transport is not deterministic
        there), else when it is handled."""
        copy = self.seq_filter(path).accept(msg)
        if copy is not None:
            self.reject(copy.reason, msg.src, msg.t_send if self.lockstep else None)

    def schedule(self, pose: Pose, x: float, y: float, arrived: float | None = None) -> None:
        """Link model on receipt: drop, or queue for release (sim time, or lockstep step).
        `arrived`: when the transport's callback got it [wall s since epoch]."""
        delay = self.link.deliver(pose.src, self.cfg.name, pose.seq, pose.pos, (x, y),
                                  t_send=pose.t_send)
        why = "in range" if delay is not None else self.link.why_not(
            pose.src, self.cfg.name, pose.pos, (x, y), pose.t_send)
        if self.scoped and why == "out of range":
            self.out_of_range += 1
            return
        self.log.rx(self.arrival_t(arrived), pose.src, "pose", pose.seq, pose.t_send,
                    delay is not None, why, delay, arrived)
        if delay is None:
            return
        if self.lockstep:
            release = float(pose.step + math.floor(delay / self.cfg.scenario.T + 1e-12))
        else:
            release = pose.t_send + delay
        heapq.heappush(self.pending, (release, self.next_order(), pose))

    def release(self, now: float) -> None:
        while self.pending and self.pending[0][0] <= now + 1e-12:
            _, _, p = heapq.heappop(self.pending)
            self.node.hear(self.names.index(p.src), p.pos, p.vel, p.t_send, p.held)

    def adopt(self, msg: ChainMsg) -> None:
        view = ChainView(msg.epoch, tuple(self.names.index(n) for n in msg.order),
                         None if msg.agent_link is None else self.names.index(msg.agent_link))
        if self.view is None or view != self.view:
            self.log.chain(self.node_t(), view.epoch, list(msg.order), msg.agent_link)
        self.view = view

    def follow_commit(self, view: ChainView, how: str) -> None:
        """Real time: a chain committed by the election is followed from when it arrives.
        A restarted base never follows an epoch below the one it persisted (a commit of its
        predecessor's, still gossiped): /chain must rise across its restart."""
        if (self.is_base and self.election is not None
                and view.epoch < self.election.persisted_epoch):
            return
        if self.view is None or view != self.view:
            order = [self.names[i] for i in view.order]
            link = None if view.agent_link is None else self.names[view.agent_link]
            self.log.chain(self.node_t(), view.epoch, order, link)
            if self.is_base:
                self.log.event(self.node_t(), "base", "chain_changed",
                               f"epoch {view.epoch}: elected ({how})", epoch=view.epoch,
                               reason=f"elected ({how})")
        self.view = view

    def take_quiet_poses(self) -> None:
        """Real time with cells: handle the poses that came without waking the loop
        (Transport._on_sample), in arrival order."""
        quiet = self.tr.quiet_poses
        while quiet:
            self.handle(quiet.popleft())

    def drain(self) -> int:
        """Handle every item already in the inbox, without waiting; how many."""
        self.take_quiet_poses()
        n = 0
        while True:
            try:
                item = self.tr.inbox.get_nowait()
            except queue.Empty:
                return n
            self.handle(item)
            n += 1

    def pump(self, until_wall: float, done: Callable[[], bool] | None = None) -> None:
        """Handle inbound items until the (monotonic) wall deadline or until `done()`."""
        # Election messages are handed over when the link model delivers them, not at the
        # next control step (a round is 3n + 1 hops: one step per hop would take seconds).
        # The wait ends at the election's next delivery or timer (next_wake) or when an item
        # arrives; the cap only bounds how stale the parent check is.
        between = self.election is not None and not self.lockstep
        wait_cap = 0.2  # [wall s]
        try:
            self._pump(until_wall, done, between, wait_cap)
        finally:  # every way out: the step that follows sees every pose that came
            self.take_quiet_poses()

    def _pump(self, until_wall: float, done: Callable[[], bool] | None, between: bool,
              wait_cap: float) -> None:
        while not self.stopping:
            if done is not None and done():
                return
            left = until_wall - self.wall.monotonic()
            wait = min(left, wait_cap)
            if between and self.election is not None:  # and wake for its next delivery or timer
                self.election.between(self.wall_sim(), self.node.pos, self.node.known,
                                      self.alive())
                wake = self.cfg.t0_wall + self.election.next_wake() / self.opts.speed
                wait = min(wait, wake - self.wall.time())
            try:
                item = self.tr.inbox.get(timeout=max(0.0, wait))
            except queue.Empty:
                if left <= 0:
                    return
                self._check_parent()
                continue
            self.take_quiet_poses()  # first: what came before the item (as one queue would)
            self.handle(item)
            if not self.lockstep and done is None:
                # real time: what arrived meanwhile in one go, then the election once (a
                # wake per message, each with its election pass, cost more than the message)
                for _ in range(DRAIN_BATCH):
                    try:
                        self.handle(self.tr.inbox.get_nowait())
                    except queue.Empty:
                        break
            if self.wall.monotonic() >= until_wall:
                return

    def _check_parent(self) -> None:
        if self.cfg.parent_pid is not None and os.getppid() != self.cfg.parent_pid:
            self.stop()

    def stop(self) -> None:
        """End the run at the next point the loop looks (a signal handler may call this)."""
        self.stopping = True

    def alive(self) -> frozenset[str]:
        """The roster members whose liveliness token is held, and this node (cached: the
        pump asks for it at every wake, and it costs O(N))."""
        if self._alive is None:
            self._alive = frozenset(n for n in self.live if n in self.roster) | {self.cfg.name}
        return self._alive

    # -- the step methods the clocks drive -------------------------------------------------
    def begin_step(self, t: float) -> None:
        self.t = t
        if self.link_events:
            self.log_link_faults(t)

    def log_link_faults(self, now: float) -> None:
        """Base: the starts and heals of link faults due by `now` [sim s], each at its own
        time (the first step at or after it logs it)."""
        while self.link_events and self.link_events[0][0] <= now + 1e-9:
            t, kind, f = self.link_events.pop(0)
            what = "starts" if kind == "fault_injected" else "heals"
            self.log.event(t, self.cfg.name, kind, f"{f.spec()}: {what} (link model, by "
                           "t_send)", fault=f.spec(), nodes=list(f.nodes(self.names)))

    def take_poses(self, step: int) -> dict[str, Pose]:
        """Lockstep: the poses of `step`, once its barrier is passed."""
        return self.poses.pop(step, {})

    def hear_step(self, step: int, poses: Mapping[str, Pose]) -> None:
        """Lockstep: the poses of `step` through the link model, heard at that step; the
        election judges its messages of the step on the same positions."""
        x, y = self.node.pos
        for pose in poses.values():
            self.schedule(pose, x, y)
        self.release(float(step))
        if self.election is not None:
            self.election.at_step({n: p.pos for n, p in poses.items()})

    def apply_chain(self, step: int) -> None:
        """Lockstep: follow the chain that applies from `step`, if one was published."""
        msg = self.chains.pop(step, None)
        if msg is not None:
            self.adopt(msg)

    def supervise_live(self, step: int, t: float) -> None:
        """Real-time base: judge the bridge over the latest poses of the live nodes, once
        every node has been heard of."""
        others = {n: p for n, p in self.latest.items() if n in self.live}
        self.seen_all = self.seen_all or all(
            n in others for n in self.names if n != self.cfg.name)
        if self.seen_all:
            self.supervise(step, t, others)

    def pose_of(self, step: int, t: float) -> Pose:
        """This node's pose of `step` (its state at t [s]), numbered when sent."""
        nd = self.node
        return Pose(self.cfg.name, 0, t, step, nd.pos, nd.vel, nd.held, nd.done_at,
                    self.tr.incarnation)

    def send_pose(self, step: int, t: float) -> None:
        self.outbox.send(self.pose_of(step, t))

    def publish_pose(self, pose: Pose) -> None:
        """Send a pose taken earlier with pose_of (the real-time step sends it last)."""
        self.outbox.send(pose)

    def election_tick(self, now: float) -> None:
        if self.election is not None:
            self.election.tick(now, self.node.pos, self.node.known, self.alive())

    def supervise(self, step: int, t: float, poses: dict[str, Pose]) -> None:
        """Base only: judge the bridge over every pose; the supervisor's chain, if it owns it."""
        pos = np.array([self.node.pos if n == self.cfg.name else
                        poses[n].pos if n in poses else (math.nan, math.nan)
                        for n in self.names], dtype=np.float64)
        members = tuple(i for i in range(1, len(self.names) - 1) if self.names[i] in poses)
        cuts = self.link.cut_links(t) if self.link.partitions else []
        if cuts:  # eq. 13 on the radio graph without the links a partition cuts
            g = radio_graph(pos, self.sup.r_max)
            for a, b in cuts:
                g[self.names.index(a), self.names.index(b)] = False
            ok = bidirectional(g, 0, g.shape[0] - 1)
        else:
            ok = bridge_holds(pos, self.sup.r_max)
        if ok != self.connected:
            self.log.event(t, "agent", "reconnected" if ok else "disconnected",
                           "bridge base <-> agent (eq. 13) " + ("restored" if ok else "lost"))
            self.connected = ok
        if self.election is not None:
            return  # the chain is elected, not supervised
        if step == 0 and self.sup.view is None:
            first, _ = self.sup.update(pos, members)
            self.publish_chain(0, t, first)
        view, reason = self.sup.update(pos, members)
        t_next = t + self.cfg.scenario.T
        if reason is not None:
            self.log.event(t_next, "base", "chain_changed", f"epoch {view.epoch}: {reason}",
                           epoch=view.epoch, reason=reason)
        if self.lockstep or self.virtual or self._chain_due(view, t):
            self.publish_chain(step + 1, t, view)

    def _chain_due(self, view: ChainView, t: float) -> bool:
        """Real time: whether the supervisor sends its chain at this step.  A node adopts a
        chain of its epoch or newer when it arrives, so the chain goes out when it changes,
        at the step after (a copy dropped by a congested queue), every CHAIN_REPEAT, and at
        once after a node joined the mesh.  Sent at every step, it woke all N processes at
        once: at 50 processes the pose latency's p99 was 11.8x and 13.1x bare Zenoh."""
        last = self._chain_sent
        if last is None or last[0] != view:
            first = t  # [s]
        else:
            _, first, latest = last
            if not (self._chain_owed or t - first < 1.5 * self.cfg.scenario.T
                    or t - latest >= CHAIN_REPEAT - 1e-9):
                return False
        self._chain_sent = (view, first, t)
        self._chain_owed = False
        return True

    def publish_chain(self, applies: int, t: float, view: ChainView) -> None:
        msg = ChainMsg(self.cfg.name, 0, t, applies, view.epoch,
                       tuple(self.names[i] for i in view.order),
                       None if view.agent_link is None else self.names[view.agent_link])
        sent = self.outbox.send(msg)
        assert isinstance(sent, ChainMsg)
        if self.lockstep or self.virtual:
            self.chains[applies] = sent
        else:  # the base follows its own decision at once
            self.adopt(sent)

    def control(self, step: int, t: float, deadline_missed: bool) -> None:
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
            self.log.event(ev.t, ev.node, ev.kind, ev.detail, **dict(ev.fields))
        nd.integrate()
        self.tr.move(nd.pos)

    def hold_still(self, steps: range, phase: float) -> None:
        """Real time: steps not run in time are logged held still, not replayed."""
        sc, nd = self.cfg.scenario, self.node
        for j in steps:
            self.log.state(j * sc.T + phase, j, nd.name, nd.kind, nd.pos, (0.0, 0.0), ())
        nd.vel = (0.0, 0.0)
        self.log.event(steps.start * sc.T + phase, self.cfg.name, "steps_skipped",
                       f"woke {len(steps) * sc.T:.2f} s of sim time late: steps "
                       f"{steps.start}..{steps.stop - 1} held still, not replayed",
                       first_step=steps.start, count=len(steps))

    def members_missing(self) -> list[str]:
        return sorted(set(self.names) - set(self.live) - {self.cfg.name})

    def wait_for_members(self) -> None:
        """Until every node's liveliness token is seen, asking the mesh again now and then."""
        deadline = self.wall.monotonic() + self.cfg.startup_timeout
        asked = self.wall.monotonic()  # the subscriber's history was the first ask [wall s]
        while not self.stopping and self.members_missing():
            now = self.wall.monotonic()
            if now > deadline:
                raise TimeoutError(f"{self.cfg.name}: nodes never came alive: "
                                   f"{self.members_missing()}")
            if now - asked >= STARTUP_REASK:
                self.tr.query_alive()
                asked = now
            self.pump(now + 0.5, lambda: not self.members_missing())

    def rejoin(self) -> None:
        """A restarted node (real time): the swarm is running, some members may be gone for
        good, so it does not wait for all of them, only to hear the mesh again (a peer, and
        the base unless it is the base: the others' Zenoh sessions reconnect to a restarted
        base's endpoint within about a second), or a short deadline; then it steps from the
        current step on.  A base that stepped at once would hold a round with nobody known
        and commit an empty chain."""
        deadline = self.wall.monotonic() + min(REJOIN_WAIT, self.cfg.startup_timeout)
        self.tr.query_alive()

        def heard() -> bool:
            peers = set(self.live) - {self.cfg.name}
            return bool(peers) and (self.is_base or "base" in peers)

        while not heard() and self.wall.monotonic() < deadline and not self.stopping:
            self.pump(min(deadline, self.wall.monotonic() + 0.5), heard)
            if not heard():
                self.tr.query_alive()
        self.log.event(self.node_t(), self.cfg.name, "node_rejoined",
                       f"start {self.cfg.restart} at [{self.node.pos[0]:.2f}, "
                       f"{self.node.pos[1]:.2f}]; alive: {', '.join(sorted(self.live))}",
                       restart=self.cfg.restart)

    def run(self) -> None:
        """Wait for the swarm, then step to the end of the run by the configured clock."""
        if self.cfg.restart > 0:
            self.rejoin()
            run_realtime(self)
            return
        self.wait_for_members()
        if self.cfg.await_start:
            self.await_start()
            if self.stopping:
                return
        late = self.wall.time() - self.cfg.t0_wall
        if not self.lockstep and not self.virtual and late > 0:
            self.log.event(0.0, self.cfg.name, "late_start",
                           f"every node alive {late:.1f} s after the agreed sim t = 0",
                           late_s=late)
        if self.lockstep:
            run_lockstep(self)
        elif self.virtual:
            from manet_mesh.swarm.virtual import run_virtual
            run_virtual(self)
        else:
            run_realtime(self)

    def finish(self) -> None:
        """Say goodbye and log the counters; on every way out of the run (once)."""
        if self.finished:
            return
        self.finished = True
        for t, kind, f in self.link_events:  # the run ended first
            if kind == "fault_injected":
                self.log.event(self.node_t(), self.cfg.name, "fault_not_injected",
                               f"{f.spec()}: the run ended at {self.node_t():g} s, before "
                               f"{t:g} s", fault=f.spec())
        self.link_events = []
        with contextlib.suppress(Exception):
            self.outbox.send(Bye(self.cfg.name, 0, self.node_t(), "end of run"))
        if self.rejects:
            self.log.event(self.node_t(), self.cfg.name, "malformed_summary",
                           f"{self.rejects} malformed messages dropped", count=self.rejects)
        if self.out_of_range:
            self.log.event(self.node_t(), self.cfg.name, "out_of_range_summary",
                           f"{self.out_of_range} poses from beyond radio range (not logged "
                           "one by one)", count=self.out_of_range)
        if self.tr.dropped:
            self.log.event(self.node_t(), self.cfg.name, "inbox_overflow",
                           f"{self.tr.dropped} inbound items dropped: loop too slow",
                           count=self.tr.dropped)


def main(cfg: NodeConfig) -> int:
    """Run one node to the end of the run; 0 on a clean end, 1 on a timeout.

    With MANET_MESH_PROFILE=DIR in the environment, the node runs under cProfile and
    writes DIR/<name>.prof (a development aid: `python -m pstats DIR/antenna-3.prof`), timed
    by this process's CPU time (waits cost nothing, a busy neighbour does not inflate it);
    MANET_MESH_PROFILE_NODES=a,b limits it to those nodes."""
    prof_dir = os.environ.get("MANET_MESH_PROFILE")
    only = os.environ.get("MANET_MESH_PROFILE_NODES")
    if prof_dir and (not only or cfg.name in only.split(",")):
        import cProfile

        with cProfile.Profile(time.process_time) as prof:
            try:
                return _main(cfg)
            finally:
                Path(prof_dir).mkdir(parents=True, exist_ok=True)
                prof.dump_stats(str(Path(prof_dir) / f"{cfg.name}.prof"))
    return _main(cfg)


def _main(cfg: NodeConfig) -> int:
    from manet_mesh.swarm.transport import Transport

    _die_with_parent()
    # virtual time: reproducible, as everything else of the run (peer_lost names it)
    incarnation = (stable_incarnation(cfg.name) if cfg.options.clock == "virtual"
                   else uuid.uuid4().hex[:12])
    node_dir = cfg.run_dir / "nodes"
    node_dir.mkdir(parents=True, exist_ok=True)
    suffix = f".r{cfg.restart}" if cfg.restart else ""  # merge finds a node's logs by metadata
    with (NodeLogWriter(node_dir / f"{cfg.name}{suffix}.mcap", name=cfg.name, run_id=cfg.run_id,
                        incarnation=incarnation, clock=cfg.options.clock) as log,
          Transport(cfg.run_id, cfg.name, incarnation,
                    listen=cfg.listen if cfg.options.topology != "router" else None,
                    connect=cfg.connect, express=cfg.options.clock == "virtual",
                    mode="peer" if cfg.options.topology != "router" else "client",
                    grid=traffic_grid(cfg.scenario, cfg.options), every_pose=cfg.name == "base",
                    secure=cfg.options.secure,
                    unicast=unicast_hops(cfg.options)) as tr):
        log.scenario(cfg.scenario.to_record())
        proc = NodeProcess(cfg, tr, log)
        ledger = wakes.from_env(cfg.name)  # MANET_MESH_WAKES=DIR: the loop's CPU by wake
        if ledger is not None:
            ledger[0].install(proc)

        def on_term(signum: int, frame: FrameType | None) -> None:
            proc.stop()

        signal.signal(signal.SIGTERM, on_term)
        signal.signal(signal.SIGINT, on_term)
        try:
            proc.run()
        except TimeoutError as exc:
            log.event(proc.node_t(), cfg.name, "timeout", str(exc))
            return 1
        finally:
            proc.finish()
            if ledger is not None:
                ledger[0].write(ledger[1])
    return 0
