"""The two clocks a node process can step by: lockstep (a simulator) and realtime (a robot).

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
"""

from __future__ import annotations

import math
import os
import signal
import time
import uuid
from typing import TYPE_CHECKING

from manet_mesh.sim import stop_now

if TYPE_CHECKING:
    from manet_mesh.swarm.process import NodeProcess


def run_lockstep(proc: NodeProcess) -> None:
    sc = proc.cfg.scenario
    steps = math.floor(proc.duration / sc.T + 1e-9) + 1
    port = proc.election
    for k in range(steps):
        if proc.stopping:
            return
        t = k * sc.T
        proc.t = t
        if proc.cfg.kill_at is not None and t >= proc.cfg.kill_at - 1e-9:
            _kill_self(proc, k, t)
        proc.send(proc.pose_msg(k, t))
        deadline = time.monotonic() + proc.cfg.step_timeout
        # Election: the chain of step k+1 is elected from the poses of step k, which every
        # node must feed to its protocol first: so wait for the poses, tick, then the chain.
        phase1 = _poses_done if port is not None else _barrier_done
        proc.pump(deadline, lambda k=k, f=phase1: f(proc, k))  # type: ignore[misc]
        if proc.stopping:
            return
        if not phase1(proc, k):
            raise TimeoutError(f"{proc.cfg.name}: step {k} barrier timed out; "
                               f"have {sorted(proc.poses.get(k, {}))}")
        here = proc.poses.pop(k, {})
        agent = here.get("agent") if proc.cfg.name != "agent" else None
        done_at = proc.node.done_at if agent is None else agent.done_at
        if stop_now(done_at, t, sc.linger):
            return
        x, y = proc.node.pos
        for pose in here.values():
            proc.schedule(pose, x, y)
        proc.release(float(k))
        if port is not None:
            port.tick_poses = {n: p.pos for n, p in here.items()}
        if proc.is_base:  # publishes the chain for step k+1 (and, at k = 0, for step 0)
            proc.supervise(k, t, here)
            if port is not None and k + 1 < steps:
                _elect_for_next_step(proc, k, t)
        elif port is not None:
            port.tick(t)
            proc.pump(deadline, lambda k=k: _chain_done(proc, k))  # type: ignore[misc]
            if proc.stopping:
                return
            if not _chain_done(proc, k):
                raise TimeoutError(f"{proc.cfg.name}: no chain for step {k}")
        if k in proc.chains:
            proc.adopt(proc.chains.pop(k))
        proc.control(k, t, False)
        proc.log.maybe_flush(time.time())


def _elect_for_next_step(proc: NodeProcess, k: int, t: float) -> None:
    """Lockstep base: run this step's round to its end, then mark the step with it.

    The round itself runs over the modelled radio, hop by hop; the ChainMsg that follows is
    the lockstep clock's step marker (control plane, like the barrier): it makes the elected
    decision take effect at step k+1 everywhere, which is what keeps a lockstep run
    deterministic.  The chain is logged when it applies (at step k+1), like the supervisor's.
    """
    port = proc.election
    assert port is not None
    election = port.node
    port.tick(t)
    deadline = time.monotonic() + proc.cfg.step_timeout

    def lost_member() -> bool:  # a member of the round in progress left the mesh
        return election.round is not None and any(
            m not in proc.live for m in election.round.members)

    for _ in range(len(proc.names)):  # each retry drops a lost member: bounded
        proc.pump(deadline, lambda: election.round is None or lost_member())
        if election.round is None or not lost_member():
            break
        # The protocol sees the new liveliness set, abandons the round and starts one without
        # the lost member, at the same sim time (liveliness only starts rounds, I6).
        port.tick(t)
    if election.round is not None:
        raise TimeoutError(f"base: election round of step {k} did not end")
    d = port.elected
    if d is None:
        raise TimeoutError(f"base: no chain elected at step {k}")
    view = port.view_of(d)
    if k == 0:  # the first chain is also the one for step 0 (the start formed it)
        proc.publish_chain(0, t, view)
        proc.adopt(proc.chains.pop(0))
    elif d.epoch != proc.chains[k].epoch:  # logged when it applies, like the supervisor's
        proc.log.event(t + proc.cfg.scenario.T, "base", "chain_changed",
                       f"epoch {d.epoch}: elected ({port.how(d)})")
    proc.publish_chain(k + 1, t, view)


def _poses_done(proc: NodeProcess, k: int) -> bool:
    got = proc.poses.get(k, {})
    return not any(n not in got for n in proc.live if n != proc.cfg.name and n in proc.names)


def _chain_done(proc: NodeProcess, k: int) -> bool:
    base_alive = "base" in proc.live or proc.is_base
    return proc.is_base or not base_alive or k in proc.chains


def _barrier_done(proc: NodeProcess, k: int) -> bool:
    return _poses_done(proc, k) and _chain_done(proc, k)


def run_realtime(proc: NodeProcess) -> None:
    sc = proc.cfg.scenario
    period = sc.T / proc.cfg.speed  # [wall s]
    phase = (int(uuid.uuid5(uuid.NAMESPACE_DNS, proc.cfg.name)) % 1000) / 1000 * sc.T  # [s]
    k = 0
    while not proc.stopping:
        t = k * sc.T + phase
        if t > proc.duration:
            return
        wake = proc.cfg.t0_wall + t / proc.cfg.speed
        proc.pump(time.monotonic() + max(0.0, wake - time.time()))
        late = time.time() - wake
        if late >= period and k > 0:
            missed = int(late / period)  # whole steps behind [1]
            _hold_through(proc, k, missed, phase)
            k += missed
            t = k * sc.T + phase
            if t > proc.duration:
                return
            late -= missed * period
        proc.t = t
        proc.release(t)
        agent = proc.latest.get("agent")
        done_at = proc.node.done_at if proc.cfg.name == "agent" or agent is None else (
            agent.done_at)
        if stop_now(done_at, t, sc.linger):
            return
        proc.send(proc.pose_msg(k, t))
        if proc.election is not None:
            proc.election.tick(t)
        if proc.is_base:
            others = {n: p for n, p in proc.latest.items() if n in proc.live}
            proc.seen_all = proc.seen_all or all(
                n in others for n in proc.names if n != proc.cfg.name)
            if proc.seen_all:  # judge the bridge once every node has been heard of
                proc.supervise(k, t, others)
        proc.control(k, t, late > period / 2)
        proc.log.maybe_flush(time.time())
        k += 1


def _hold_through(proc: NodeProcess, k: int, missed: int, phase: float) -> None:
    """Steps k .. k + missed - 1 were not run in time: log them held still, not replayed."""
    sc, nd = proc.cfg.scenario, proc.node
    for j in range(k, k + missed):
        proc.log.state(j * sc.T + phase, j, nd.name, nd.kind, nd.pos, (0.0, 0.0), ())
    nd.vel = (0.0, 0.0)
    proc.log.event(k * sc.T + phase, proc.cfg.name, "steps_skipped",
                   f"woke {missed * sc.T:.2f} s of sim time late: steps {k}..{k + missed - 1} "
                   "held still, not replayed")


def _kill_self(proc: NodeProcess, k: int, t: float) -> None:
    """`launch --kill` in lockstep: die as a SIGKILL would take it, before step k."""
    proc.log.event(t, proc.cfg.name, "fault_injected",
                   f"SIGKILL (--kill {proc.cfg.name}@{proc.cfg.kill_at:g}), by itself before "
                   f"step {k}: lockstep kills land on a step")
    proc.log.flush()
    os.kill(os.getpid(), signal.SIGKILL)
