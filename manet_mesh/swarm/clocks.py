"""Two of the clocks a node process can step by: lockstep (a simulator) and realtime (a
robot).  The third, virtual time (discrete events, latency costs sim time), is virtual.py.

- lockstep: step k starts when every live node has published its pose of step k-1 and (for
  all but the base) the chain that applies at step k has arrived.  The barrier counts every
  pose received, whatever the link model decides (it is the simulator's control plane, not a
  radio); what the node *hears* is decided by the link model, delivered at the first step at
  or after t_send + delay - T (T_c < T: the same step, as in `manet-mesh sim`).  With the
  election the barrier has two phases: poses, then every node ticks its protocol on the
  poses of step k, and the base runs that step's round to its end before it publishes the
  step marker (a ChainMsg) that makes the decision apply at step k+1 everywhere.
- realtime: each node wakes every T / speed wall seconds at its own phase and uses what has
  arrived; a message is heard at sim time t_send + delay.  A node that wakes a whole step or
  more late (it was paused, or starved of CPU) does not replay the steps it missed, as a
  real controller would not: it logs them held still (the robot stood while nothing drove
  it), says so in a `steps_skipped` event, and goes on from the current step.

A clock decides *when*; what a step does is the node process's (the `Steppable` interface
below, which NodeProcess provides).  The wall clock is injected (`Wall`), so a test can drive
the real-time stepper on a fake one, deterministically.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from manet_mesh.sim import stop_now


class Wall(Protocol):
    def time(self) -> float: ...  # [s since epoch]

    def monotonic(self) -> float: ...  # [s]


class SystemWall:
    def time(self) -> float:
        return float(time.time())

    def monotonic(self) -> float:
        return float(time.monotonic())


class SkewedWall(SystemWall):
    """The wall clock of a node whose clock runs `offset` seconds off (--skew, real time):
    time() is off, monotonic() (durations, deadlines of waits) is not."""

    def __init__(self, offset: float) -> None:
        self.offset = offset  # [wall s]

    def time(self) -> float:
        return float(time.time()) + self.offset


class Steppable(Protocol):
    """What the clocks drive: the step methods of a node process, and what they read of it
    (read only: a clock changes a node only through these methods)."""

    @property
    def cfg(self) -> Any: ...  # NodeConfig: name, scenario, step_timeout, t0_wall, kill_at
    @property
    def opts(self) -> Any: ...  # RunOptions
    @property
    def wall(self) -> Wall: ...
    @property
    def stopping(self) -> bool: ...
    @property
    def duration(self) -> float: ...  # [sim s]
    @property
    def is_base(self) -> bool: ...
    @property
    def node(self) -> Any: ...  # manet_mesh.node.Node
    @property
    def election(self) -> Any: ...  # ElectionPort | None
    @property
    def live(self) -> Mapping[str, str]: ...
    @property
    def names(self) -> Sequence[str]: ...
    @property
    def poses(self) -> Mapping[int, Mapping[str, Any]]: ...
    @property
    def latest(self) -> Mapping[str, Any]: ...
    @property
    def chains(self) -> Mapping[int, Any]: ...
    @property
    def log(self) -> Any: ...

    def begin_step(self, t: float) -> None: ...
    def pump(self, until_wall: float, done: Callable[[], bool] | None = None) -> None: ...
    def send_pose(self, step: int, t: float) -> None: ...
    def pose_of(self, step: int, t: float) -> Any: ...
    def publish_pose(self, pose: Any) -> None: ...
    def take_poses(self, step: int) -> dict[str, Any]: ...
    def hear_step(self, step: int, poses: Mapping[str, Any]) -> None: ...
    def release(self, now: float) -> None: ...
    def supervise(self, step: int, t: float, poses: dict[str, Any]) -> None: ...
    def supervise_live(self, step: int, t: float) -> None: ...
    def publish_chain(self, applies: int, t: float, view: Any) -> None: ...
    def apply_chain(self, step: int) -> None: ...
    def control(self, step: int, t: float, deadline_missed: bool) -> None: ...
    def election_tick(self, now: float) -> None: ...
    def hold_still(self, steps: range, phase: float) -> None: ...
    def alive(self) -> frozenset[str]: ...
    def die(self) -> None: ...


def step_phase(name: str, T: float, names: Sequence[str]) -> float:
    """The offset in [0, T) at which node `name` of the run's `names` steps in real time (and
    in virtual time with `--phases spread`) [s].

    The nodes take the N slots jT/N (j < N) in the order of a hash of their names: every run and
    both clocks agree, neighbours along a chain are not in phase order (which would make one
    direction's poses systematically fresh and the other's stale), and no two nodes step
    at once.  On a real robot each node has its own CPU; here N share 2 cores, and nodes
    stepping within a few ms of each other (the hash itself put 5 of 50 within 4 ms) delayed
    each other's messages: their poses took 1.5-1.9 ms at the median against 0.9 ms.
    """
    if name not in names:
        raise ValueError(f"step_phase: {name!r} is not one of the run's nodes")
    order = sorted(set(names), key=lambda n: (uuid.uuid5(uuid.NAMESPACE_DNS, n).int, n))
    return order.index(name) / len(order) * T


class SelfKillError(Exception):
    """A node's own lockstep `--kill` took it, where `die` returns (an in-memory node)."""


# -- lockstep -------------------------------------------------------------------------------
def run_lockstep(proc: Steppable) -> None:
    sc = proc.cfg.scenario
    steps = math.floor(proc.duration / sc.T + 1e-9) + 1
    port = proc.election
    kill_at = proc.cfg.kill_at
    for k in range(steps):
        if proc.stopping:
            return
        t = k * sc.T
        proc.begin_step(t)
        if kill_at is not None and t >= kill_at - 1e-9:
            _kill_self(proc, k, t, kill_at)
        proc.send_pose(k, t)
        deadline = proc.wall.monotonic() + proc.cfg.step_timeout
        # Election: the chain of step k+1 is elected from the poses of step k, which every
        # node must feed to its protocol first: so wait for the poses, tick, then the chain.
        phase1 = poses_done if port is not None else barrier_done
        proc.pump(deadline, lambda k=k, f=phase1: f(proc, k))  # type: ignore[misc]
        if proc.stopping:
            return
        if not phase1(proc, k):
            raise TimeoutError(f"{proc.cfg.name}: step {k} barrier timed out; "
                               f"have {sorted(proc.poses.get(k, {}))}")
        here = proc.take_poses(k)
        agent = here.get("agent") if proc.cfg.name != "agent" else None
        done_at = proc.node.done_at if agent is None else agent.done_at
        if stop_now(done_at, t, sc.linger):
            return
        proc.hear_step(k, here)
        if proc.is_base:  # publishes the chain for step k+1 (and, at k = 0, for step 0)
            proc.supervise(k, t, here)
            if port is not None and k + 1 < steps:
                _elect_for_next_step(proc, k, t, proc.wall.monotonic() + proc.cfg.step_timeout)
        elif port is not None:
            proc.election_tick(t)
            proc.pump(deadline, lambda k=k: chain_done(proc, k))  # type: ignore[misc]
            if proc.stopping:
                return
            if not chain_done(proc, k):
                raise TimeoutError(f"{proc.cfg.name}: no chain for step {k}")
        proc.apply_chain(k)
        proc.control(k, t, False)
        proc.log.maybe_flush(proc.wall.monotonic())


def _elect_for_next_step(proc: Steppable, k: int, t: float, deadline: float) -> None:
    """Lockstep base: run this step's round to its end, then mark the step with it.

    The round itself runs over the modelled radio, hop by hop; the ChainMsg that follows is
    the lockstep clock's step marker (control plane, like the barrier): it makes the elected
    decision take effect at step k+1 everywhere, which is what keeps a lockstep run
    deterministic.  The chain is logged when it applies (at step k+1), like the supervisor's.
    """
    port = proc.election
    d = port.decide_for_next_step(k, t, proc.node.pos, proc.node.known, proc.alive,
                                  lambda done: proc.pump(deadline, done))
    view = port.view_of(d)
    if k == 0:  # the first chain is also the one for step 0 (the start formed it)
        proc.publish_chain(0, t, view)
        proc.apply_chain(0)
    elif d.epoch != proc.chains[k].epoch:  # logged when it applies, like the supervisor's
        reason = f"elected ({port.how(d)})"
        proc.log.event(t + proc.cfg.scenario.T, "base", "chain_changed",
                       f"epoch {d.epoch}: {reason}", epoch=d.epoch, reason=reason)
    proc.publish_chain(k + 1, t, view)


def poses_done(proc: Steppable, k: int) -> bool:
    got = proc.poses.get(k, {})
    return not any(n not in got for n in proc.live if n != proc.cfg.name and n in proc.names)


def chain_done(proc: Steppable, k: int) -> bool:
    base_alive = "base" in proc.live or proc.is_base
    return proc.is_base or not base_alive or k in proc.chains


def barrier_done(proc: Steppable, k: int) -> bool:
    return poses_done(proc, k) and chain_done(proc, k)


def _kill_self(proc: Steppable, k: int, t: float, kill_at: float) -> None:
    """`launch --kill` in lockstep: die as a SIGKILL would take it, before step k."""
    spec = f"--kill {proc.cfg.name}@{kill_at:g}"
    proc.log.event(t, proc.cfg.name, "fault_injected",
                   f"SIGKILL ({spec}), by itself before step {k}: lockstep kills land on a step",
                   fault=spec, signal="SIGKILL")
    proc.log.flush()
    proc.die()
    raise SelfKillError(spec)


# -- real time ------------------------------------------------------------------------------
class RealtimeStepper:
    """Which step is due when, and running it; the loop around it waits (run_realtime) or a
    test driver advances a fake wall clock to `next_wake()`."""

    def __init__(self, proc: Steppable) -> None:
        self.proc = proc
        sc = proc.cfg.scenario
        self.T = sc.T  # [s]
        self.period = sc.T / proc.opts.speed  # [wall s]
        self.phase = step_phase(proc.cfg.name, sc.T, [n.name for n in sc.nodes])
        self.k = 0
        if proc.cfg.restart > 0:  # a restarted node steps from the current step, not from 0
            now = (proc.wall.time() - proc.cfg.t0_wall) * proc.opts.speed  # [sim s]
            self.k = max(0, math.ceil((now - self.phase) / self.T - 1e-9))

    def next_t(self) -> float:
        """Sim time of the next step [s]."""
        return float(self.k * self.T + self.phase)

    def next_wake(self) -> float:
        """Wall time of the next step [s since epoch]."""
        return float(self.proc.cfg.t0_wall + self.next_t() / self.proc.opts.speed)

    def step(self) -> bool:
        """Run the step that is due now (or, woken a step or more late, skip to the current
        one, holding still through the missed ones).  False when the run is over."""
        proc = self.proc
        t = self.next_t()
        if t > proc.duration:
            return False
        late = proc.wall.time() - self.next_wake()
        if late >= self.period and self.k > 0:
            missed = int(late / self.period)  # whole steps behind [1]
            proc.hold_still(range(self.k, self.k + missed), self.phase)
            self.k += missed
            t = self.next_t()
            if t > proc.duration:
                return False
            late -= missed * self.period
        proc.begin_step(t)
        proc.release(t)
        agent = proc.latest.get("agent")
        done_at = proc.node.done_at if proc.cfg.name == "agent" or agent is None else (
            agent.done_at)
        if stop_now(done_at, t, proc.cfg.scenario.linger):
            return False
        # The pose of step k is the state at t, taken before the control moves the node, and
        # sent last: after it the node sleeps, and the cores go to the Zenoh threads and the
        # receivers it wakes.  Sent first, the node computed for ~0.6 ms right after the put
        # (the election, the controller, the logs), taking one of the 2 cores while the
        # message fanned out (benchmarks/busy_after_put.py: 1 ms of work after the put made
        # the receivers' callbacks 0.5-0.65 ms later at the median; sending last took 0.4 ms
        # off the swarm's median at 12 processes).  The receivers lose nothing: t_send, and
        # so the link model's delivery time, is t either way.
        pose = proc.pose_of(self.k, t)
        proc.election_tick(t)
        if proc.is_base:
            proc.supervise_live(self.k, t)
        proc.control(self.k, t, late > self.period / 2)
        proc.log.maybe_flush(proc.wall.monotonic())
        proc.publish_pose(pose)
        self.k += 1
        return True


def run_realtime(proc: Steppable) -> None:
    stepper = RealtimeStepper(proc)
    while not proc.stopping:
        if stepper.next_t() > proc.duration:
            return
        proc.pump(proc.wall.monotonic() + max(0.0, stepper.next_wake() - proc.wall.time()))
        if proc.stopping or not stepper.step():
            return
