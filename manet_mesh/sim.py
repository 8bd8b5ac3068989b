"""The centralized reference simulation: every node stepped in one process.

Each step k (t_k = k T):
  1. every node broadcasts its pose (p(t_k), v(t_k-1)); node i hears node j only when it is
     inside j's radio disk (||p_i - p_j|| <= r_max_j), so G may be asymmetric;
  2. every node decides v(t_k) from its own state, what it has heard, and the chain the
     supervisor published at the previous step (a distributed decision takes effect one step
     later; the initial chain is computed from the initial positions);
  3. the supervisor computes the chain from the poses of t_k, for step k+1;
  4. every node integrates (eq. 5).
The distributed swarm in lockstep performs the same three exchanges, which is why it can
reproduce this simulation exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from manet_mesh.control.policy import Tuning
from manet_mesh.events import Event, EventKind, FieldValue, make_event
from manet_mesh.initial import initial_positions
from manet_mesh.network.radio import bridge_holds
from manet_mesh.node import ChainView, Node
from manet_mesh.scenario import Scenario
from manet_mesh.supervisor import Supervisor


class Recorder(Protocol):
    """What the simulation reports, step by step (the run log writer implements it)."""

    def state(self, t: float, step: int, name: str, kind: str, pos: tuple[float, float],
              vel: tuple[float, float], active: Sequence[str] | None = None) -> None: ...

    def chain(self, t: float, epoch: int, order: Sequence[str],
              agent_link: str | None) -> None: ...

    def event(self, t: float, node: str, kind: EventKind | str, detail: str = "", /,
              **fields: FieldValue) -> None: ...

    def scene(self, t: float, positions: Mapping[str, tuple[float, float]],
              order: Sequence[str], agent_link: str | None) -> None: ...


@dataclass
class SimResult:
    scenario: Scenario
    t: NDArray[np.float64]  # (S,) [s]
    pos: NDArray[np.float64]  # (S, N, 2) [m]
    vel: NDArray[np.float64]  # (S, N, 2) [m/s]
    chains: list[tuple[float, ChainView]]
    events: list[Event]
    bridge: NDArray[np.bool_]  # (S,) eq. 13 at every step
    route_done: bool
    seed: int
    goal_times: list[float] = field(default_factory=list)  # [s]

    @property
    def success(self) -> bool:
        """Every goal reached and the bridge held at every step."""
        return self.route_done and bool(self.bridge.all())


def stop_now(done_at: float | None, t: float, linger: float) -> bool:
    """The run ends `linger` after the agent completed its route (every process agrees)."""
    return done_at is not None and t - done_at >= linger - 1e-9


def node_names(scenario: Scenario) -> list[str]:
    return [n.name for n in scenario.nodes]


def simulate(
    scenario: Scenario,
    *,
    seed: int | None = None,
    tuning: Tuning | None = None,
    recorder: Recorder | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Run the scenario to its end (route done + linger, or duration)."""
    tuning = tuning or Tuning()
    start = initial_positions(scenario, seed)
    n_nodes = len(scenario.nodes)
    nodes = [Node(i, scenario, (float(start[i, 0]), float(start[i, 1])), tuning)
             for i in range(n_nodes)]
    names = node_names(scenario)
    r_max = np.array([s.r_max for s in scenario.nodes])
    v_max = max(s.v_max for s in scenario.nodes)
    sup = Supervisor(r_max, margin=2.0 * v_max * scenario.T if tuning.chain_margin else 0.0)
    view, reason = sup.update(start)
    chains = [(0.0, view)]
    events: list[Event] = []

    def log_chain(t: float, v: ChainView) -> None:
        if recorder is not None:
            recorder.chain(t, v.epoch, [names[i] for i in v.order],
                           None if v.agent_link is None else names[v.agent_link])

    def emit(ev: Event) -> None:
        events.append(ev)
        if recorder is not None:
            recorder.event(ev.t, ev.node, ev.kind, ev.detail, **ev.fields)

    log_chain(0.0, view)
    steps = math.floor(scenario.duration / scenario.T + 1e-9) + 1
    ts: list[float] = []
    all_pos: list[list[tuple[float, float]]] = []
    all_vel: list[list[tuple[float, float]]] = []
    bridge: list[bool] = []
    connected = True
    agent = nodes[-1]
    goal_times: list[float] = []
    for k in range(steps):
        t = k * scenario.T
        if stop_now(agent.done_at, t, scenario.linger):
            break  # decided from what every node knows at t_k (the agent's last pose)
        pos = np.array([nd.pos for nd in nodes])
        for j, sender in enumerate(nodes):  # 1. broadcast within the sender's radio disk
            for i, receiver in enumerate(nodes):
                if i != j and math.dist(sender.pos, receiver.pos) <= r_max[j]:
                    receiver.hear(j, sender.pos, sender.vel, t, sender.held)
        ok = bridge_holds(pos, r_max)
        if ok != connected:
            emit(make_event(t, "agent", EventKind.RECONNECTED if ok else EventKind.DISCONNECTED,
                            "bridge base <-> agent (eq. 13) " + ("restored" if ok else "lost")))
            connected = ok
        outs = [nd.control(t, view) for nd in nodes]  # 2. decide with the previous chain
        for nd, out in zip(nodes, outs, strict=True):
            for ev in out.events:
                emit(ev)
                if ev.kind == EventKind.GOAL_REACHED:
                    goal_times.append(ev.t)
            if recorder is not None:
                recorder.state(t, k, nd.name, nd.kind, nd.pos, out.vel, out.active)
        if recorder is not None:
            recorder.scene(t, {nd.name: nd.pos for nd in nodes}, [names[i] for i in view.order],
                           None if view.agent_link is None else names[view.agent_link])
        ts.append(t)
        all_pos.append([nd.pos for nd in nodes])
        all_vel.append([out.vel for out in outs])
        bridge.append(ok)
        new_view, reason = sup.update(pos)  # 3. chain for the next step, logged when it applies
        if reason is not None:
            t_next = (k + 1) * scenario.T
            chains.append((t_next, new_view))
            log_chain(t_next, new_view)
            emit(make_event(t_next, "base", EventKind.CHAIN_CHANGED,
                            f"epoch {new_view.epoch}: {reason}", epoch=new_view.epoch,
                            reason=reason))
            view = new_view
        if progress is not None:
            progress(t)
        for nd in nodes:  # 4. integrate
            nd.integrate()
    return SimResult(scenario, np.array(ts), np.array(all_pos), np.array(all_vel), chains,
                     events, np.array(bridge), agent.route_done,
                     scenario.seed if seed is None else seed, goal_times)
