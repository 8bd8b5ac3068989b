"""The virtual clock, node side: what one node does in a window, and its loop over a transport.

Sim time advances by events (docs/virtual-time.md).  A window is one event key K = (t, micro)
granted by the coordinator (coordinator.py); in it a node
1. handles what it received since the last window, in a canonical order (wire messages before
   election messages, senders by name, each sender's in the order it sent them): the link
   model judges each on the positions then, as in real time, and queues it for t_send + delay;
2. applies the grant's membership changes (lost, back, left) at t, as liveliness would;
3. runs its events due at K, in this order: election deliveries (release_key), its control
   step's phases, and an election tick when a timer is due or liveliness changed;
4. reports Done: how many messages it has sent, and the earliest key at which anything can
   happen to it: its next step phase, its next queued delivery, its next timer, and, when it
   sent election messages now, t + the smallest link delay (t with the micro step raised when
   that delay is 0): a message sent now is due no earlier.
A control step has three phases at t = kT: (t, 0) every node publishes its pose; (t, 1) the
base judges the bridge and publishes the chain (supervisor) on the poses of step k, and runs
its control step; (t, 2) the others run theirs on what the link model has delivered by t, with
the chain that applies at step k.  With T_c = 0 this is the lockstep step, bit for bit.

Nothing here reads a clock: the same code runs in one process (des.py) and in a node process
over Zenoh (`run_virtual`), which is why the two give identical logs.
"""

from __future__ import annotations

import math
import queue
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import msgpack

from manet_mesh.sim import stop_now
from manet_mesh.swarm.bus import Inbound
from manet_mesh.swarm.clocks import step_phase
from manet_mesh.swarm.grants import Done, Grant, Key, decode_grant, encode_done

SEND, BASE_ACT, ACT = 0, 1, 2  # micro steps of a control step's phases
REPEAT = 1.0  # say ready again this often until the first grant [wall s]
MAX_EVENTS_PER_WINDOW = 100_000  # a node whose timers never advance fails loudly [1]


def peek_seq(payload: bytes) -> int | None:
    """The sender's sequence number of a wire or election message, None for garbage (which
    is handled at once and rejected there, with its reason)."""
    try:
        env = msgpack.unpackb(payload, raw=False)
    except Exception:  # msgpack raises several types for garbage
        return None
    seq = env.get("seq") if isinstance(env, dict) else None
    return seq if type(seq) is int and seq >= 0 else None


def canonical(keys: Any, items: Sequence[Inbound]) -> list[Inbound]:
    """Messages in the order a window handles them: senders by name, each sender's in the
    order it sent them (the in-memory bus keeps it, across both channels; `run_virtual`
    restores it by seq), messages on keys of no sender last."""
    def order(item: Inbound) -> tuple[bool, str]:
        sender = keys.sender_of(item.key)
        return (sender is None, sender or "")
    return sorted((i for i in items if i.kind in ("msg", "elect")), key=order)  # stable


def node_phase(name: str, T: float, phases: str, names: Sequence[str]) -> float:
    """A node's step offset [s]: 0 when aligned, its real-time one when spread."""
    return 0.0 if phases == "aligned" else step_phase(name, T, names)


def barrier_phases(names: Sequence[str], T: float, phases: str) -> list[tuple[float, int]]:
    """(offset [s], micro) of every node's control phase: the coordinator's barriers."""
    return [(node_phase(n, T, phases, names), BASE_ACT if i == 0 else ACT)
            for i, n in enumerate(names)]


def min_link_delay(link: Any) -> float:
    """The smallest delay any message can have on this radio [s] (jitter and reordering only
    add; degrade windows and per-link overrides included: LinkModel.min_delay)."""
    return float(link.min_delay())


class VirtualAgenda:
    """One node's events in virtual time, over its NodeProcess (the step methods)."""

    def __init__(self, proc: Any) -> None:
        self.proc = proc
        sc = proc.cfg.scenario
        self.T = sc.T  # [s]
        self.last_step = math.floor(proc.duration / sc.T + 1e-9)  # as lockstep counts [1]
        self.k = 0  # the step in progress or next [1]
        self.acting = False  # step k has published its pose; its control phase is next
        self.act_micro = BASE_ACT if proc.is_base else ACT
        self.phase = node_phase(proc.cfg.name, sc.T, proc.opts.phases,
                                [n.name for n in sc.nodes])  # [s]
        self.lookahead = min_link_delay(proc.link)  # [s]
        self.prev: Key = (0.0, 0)  # the window before this one
        self.prev_t = 0.0  # its time [s]
        self.last: Key = (0.0, 0)  # the last key this node ran events at
        self.held: list[tuple[Key, Inbound]] = []  # received while paused, not yet handled
        self.paused = False
        self.finished = False
        self.dying = False

    # -- keys -------------------------------------------------------------------------------
    def step_t(self) -> float:
        return float(self.k * self.T + self.phase)  # [s]

    def step_key(self) -> Key:
        return (self.step_t(), self.act_micro if self.acting else SEND)

    def next_key(self, now: Key, sent_election: bool, start: Key | None = None) -> Key:
        """The earliest key after `now` at which anything can happen to this node; with
        `sent_election`, also the earliest a message it sent since `start` can be due."""
        if self.finished or self.dying:
            return (math.inf, 0)
        cands = [self.step_key()]
        port = self.proc.election
        if port is not None:
            cands.append(port.next_key())
            if port.ticked_t > -math.inf:
                cands.append(max((port.node.next_due(), 0), (now[0], now[1] + 1)))
        if sent_election:
            s = now if start is None else start
            cands.append((s[0] + self.lookahead, 0) if self.lookahead > 0
                         else (s[0], s[1] + 1))
        return min(cands)

    def ready(self) -> Done:
        """The report before the first window."""
        return Done(-1, self.proc.cfg.name, self.proc.outbox.seq, self.step_key())

    # -- one window -------------------------------------------------------------------------
    def window(self, g: Grant, arrivals: Sequence[Inbound]) -> Done:
        """Window g.key, with the messages sent in the window before, in `canonical` order."""
        proc, name = self.proc, self.proc.cfg.name
        key, t = g.key, g.key[0]
        proc.vnow = t
        proc.membership_frozen = True
        tagged = [(self.prev, a) for a in arrivals if a.kind in ("msg", "elect")]
        self.prev = key
        self.prev_t = t
        elect_before = proc.outbox.election_sent
        if self.finished or self.dying:
            return self._done(g, key, False)
        if name in g.kill:
            spec = f"--kill {name}@{t:g}"
            proc.log.event(t, name, "fault_injected",
                           f"SIGKILL ({spec}), at the coordinator's key ({t:g}, {key[1]}): "
                           "virtual-time kills land on an event key", fault=spec,
                           signal="SIGKILL")
            proc.log.flush()
            self.dying = True
            return self._done(g, key, False)
        if name in g.paused:  # frozen: nothing is read, nothing runs
            self.held += tagged
            if not self.paused:
                self._pause_event(t, "fault_injected")
            self.paused = True
            return self._done(g, key, False)
        items = self.held + tagged
        self.held = []
        for sent_key, item in items:
            proc.handle(item, sent_key)
        for n in g.lost:
            proc.lose(n)
        for n in g.back:
            proc.regain(n)
        # g.left (members that finished) changes nothing here: a member finishes only in the
        # run's last period, where a departure is the end of the run and the peer stays a
        # member (SwarmNode.lose, as in real time).  Applying it at this window's start made
        # the run depend on the windows: which grant names a finished member depends on how
        # far the window it finished in reached (the lookahead), and a changed alive set
        # ticks the election (tests/test_virtual.py::test_the_windows_do_not_change_the_run).
        if self.paused:
            self._resume(t)
        bound = g.bound
        now = key
        for _ in range(MAX_EVENTS_PER_WINDOW):
            self._events_at(now)
            self.last = now
            if self.finished:
                break
            now = self.next_key(now, False)
            if now >= bound:
                break
            proc.vnow = now[0]
        else:
            raise RuntimeError(f"{name}: more than {MAX_EVENTS_PER_WINDOW} events in the "
                               f"window [{key}, {bound}): its timers do not advance")
        proc.log.maybe_flush(proc.wall.monotonic())
        return self._done(g, key, proc.outbox.election_sent > elect_before)

    def _events_at(self, key: Key) -> None:
        """Everything of this node due at `key`: deliveries, step phases, a tick."""
        proc, t = self.proc, key[0]
        port = proc.election
        if port is not None:
            port.release_key(key)
        ticked = False
        while not self.finished and self.step_key() <= key:
            if not self.acting:
                self._send()
            else:
                ticked = True
                self._act()
        # exact: a tolerance would tick at another node's key just before the timer, and
        # which keys a node sees depends on the windows
        if (port is not None and not ticked and not self.finished
                and port.ticked_t > -math.inf
                and (t >= port.node.next_due() or proc.alive() != port.tick_alive)):
            proc.election_tick(t)

    def _done(self, g: Grant, key: Key, sent_election: bool) -> Done:
        p = self.proc
        nxt = self.next_key(max(self.last, key), sent_election, start=key)
        return Done(g.window, p.cfg.name, p.outbox.seq, nxt, dying=self.dying,
                    finished=self.finished)

    def _finish(self) -> None:
        self.proc.finish()
        self.finished = True

    def _send(self) -> None:
        if self.k > self.last_step:
            self._finish()
            return
        t = self.step_t()
        self.proc.begin_step(t)
        self.proc.send_pose(self.k, t)
        self.acting = True

    def _act(self) -> None:
        proc, k = self.proc, self.k
        t = self.step_t()
        proc.release(t)
        agent = proc.latest.get("agent")
        done_at = proc.node.done_at if proc.cfg.name == "agent" or agent is None else (
            agent.done_at)
        if stop_now(done_at, t, proc.cfg.scenario.linger):
            self._finish()
            return
        proc.election_tick(t)
        if proc.is_base:
            proc.supervise_live(k, t)
        proc.apply_chain(k)
        proc.control(k, t, False)
        self.k += 1
        self.acting = False
        if self.k > self.last_step:
            self._finish()

    def _pause_event(self, t: float, kind: str) -> None:
        """A pause of this node starts or ends at t [s]: logged by the node itself, at the
        coordinator's key (the frozen node writes nothing else meanwhile)."""
        proc = self.proc
        mine = [f for f in proc.faults if f.kind == "pause" and f.node == proc.cfg.name]
        if kind == "fault_injected":  # the pause in force at t
            now = [f for f in mine if f.at <= t + 1e-9 < f.end]
        else:  # the latest one over by t
            now = sorted((f for f in mine if f.end <= t + 1e-9), key=lambda f: f.end)[-1:]
        if not now:
            return
        f = now[0]
        what = "frozen" if kind == "fault_injected" else "resumed"
        proc.log.event(t, proc.cfg.name, kind, f"{f.spec()}: {what} at the coordinator's key "
                       f"({t:g} s)", fault=f.spec(), signal="SIGSTOP" if kind ==
                       "fault_injected" else "SIGCONT")

    def _resume(self, t: float) -> None:
        """After a pause: the steps that fell in it are logged held still, not replayed."""
        self._pause_event(t, "fault_ended")
        self.paused = False
        first = self.k
        while self.k <= self.last_step and self.step_key() < (t, 0):
            self.k += 1
            self.acting = False
        if self.k > first:
            self.proc.hold_still(range(first, self.k), self.phase)
        if self.k > self.last_step:
            self._finish()


# -- the node loop over a transport ---------------------------------------------------------
def run_virtual(proc: Any) -> None:
    """A node process in virtual time: report ready, then one window per grant, until the
    end.  A window starts only when the grant is in and every message it counts has arrived
    (Grant.expect), so what the node handles never depends on how fast the transport was."""
    agenda = VirtualAgenda(proc)
    proc.wait_for_members()
    proc.membership_frozen = True
    roster = frozenset(proc.names)
    name = proc.cfg.name
    last = encode_done(agenda.ready())
    proc.tr.publish_done(last)
    said = proc.wall.monotonic()  # [wall s]
    window = 0
    # Per sender, by seq: a faster node's messages of the window being granted may arrive
    # before this node starts it; a window takes exactly the seqs below Grant.expect.
    waiting: dict[str, dict[int, Inbound]] = defaultdict(dict)
    garbage: list[Inbound] = []
    taken: dict[str, int] = defaultdict(int)  # per sender, seqs handled so far [1]
    grant: Grant | None = None
    timeout = proc.cfg.step_timeout  # [wall s]
    deadline = proc.wall.monotonic() + timeout

    def complete(g: Grant) -> bool:
        return all(all(s in waiting[n] for s in range(taken[n], c))
                   for n, c in g.expect.items() if n != name)

    while not proc.stopping:
        if grant is not None and complete(grant):
            if agenda.dying:  # I4: everything it sent has been received: go, as SIGKILL
                proc.die()
                return
            if agenda.finished or grant.end:
                return
            arrivals: list[Inbound] = []
            for n in sorted(grant.expect):
                got = waiting[n]
                for s in range(taken[n], grant.expect[n]):
                    if s in got:
                        arrivals.append(got.pop(s))
                taken[n] = max(taken[n], grant.expect[n])
            done = agenda.window(grant, arrivals + garbage)
            garbage = []
            last = encode_done(done)
            proc.tr.publish_done(last)
            window, grant = window + 1, None
            deadline = proc.wall.monotonic() + timeout
            continue
        if window == 0 and grant is None and proc.wall.monotonic() - said > REPEAT:
            proc.tr.publish_done(last)  # the coordinator may not have been listening yet
            said = proc.wall.monotonic()
        try:
            item = proc.tr.inbox.get(timeout=0.5 if window else 0.1)
        except queue.Empty:
            if proc.wall.monotonic() > deadline:
                missing = {n: [s for s in range(taken[n], c) if s not in waiting[n]]
                           for n, c in (grant.expect if grant else {}).items() if n != name}
                raise TimeoutError(  # noqa: B904 (the timeout is the error, not the Empty)
                    f"{name}: virtual window {window} not complete after {timeout:g} s: "
                    + (f"messages missing {missing}" if grant else "no grant"))
            proc._check_parent()
            continue
        if item.kind in ("msg", "elect"):
            sender = proc.tr.keys.sender_of(item.key)
            seq = peek_seq(item.payload)
            if sender is None or seq is None or seq < taken[sender] or seq in waiting[sender]:
                garbage.append(item)  # rejected when handled, with its reason
            else:
                waiting[sender][seq] = item
        elif item.kind == "grant":
            g = decode_grant(item.payload, roster)
            if isinstance(g, str):
                proc.reject(g, "coordinator")
            elif g.window == window:
                grant = g
            elif g.window == window - 1:  # repeated: the coordinator misses a report
                proc.tr.publish_done(last)
