"""One node's behaviour: what it knows, how it decides its velocity, how it moves.

This is the only implementation of a node.  The centralized reference simulation steps one
Node per body in a single process; the distributed swarm runs one Node per OS process.  A
Node learns about others only through `hear` (a received pose) and about the chain only
through the ChainView it is given, so both ways of running it see exactly the same inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from manet_mesh.control.policy import (
    Heard,
    Limits,
    Tuning,
    antenna_levels,
    predicted,
    robot_levels,
)
from manet_mesh.control.srtp import Solution, saturate, solve
from manet_mesh.control.tasks import Vec
from manet_mesh.events import Event, EventKind, make_event
from manet_mesh.geometry import distance
from manet_mesh.scenario import Scenario

WAIT_SPEED = 0.05  # an agent slower than this with its comfort task on is waiting [m/s]
RESUME_SPEED = 0.2  # ... and has resumed above this [m/s]
WAIT_STEPS = 3  # consecutive slow steps before agent_waiting is reported [1]


@dataclass(frozen=True)
class ChainView:
    """The chain as a node was told it: antennas from the base outward, and the agent's link."""

    epoch: int
    order: tuple[int, ...]
    agent_link: int | None


@dataclass(slots=True)
class StepOutput:
    vel: Vec  # commanded velocity [m/s]
    active: tuple[str, ...]  # tasks that shaped it
    events: list[Event] = field(default_factory=list)


@dataclass
class Node:
    """A base station, antenna or agent, indexed as in the paper (0 base .. n+1 agent)."""

    index: int
    scenario: Scenario
    pos: Vec  # [m]
    tuning: Tuning = field(default_factory=Tuning)
    vel: Vec = (0.0, 0.0)  # last commanded velocity [m/s]
    known: dict[int, Heard] = field(default_factory=dict)
    waypoint: int = 0  # agent: index of the route entry being pursued
    waiting: bool = False
    slow_steps: int = 0
    held: bool = False  # last step's motion was pinned by avoidance and the base-side link
    done_at: float | None = None  # agent: sim time its route was completed [s]

    def __post_init__(self) -> None:
        spec = self.scenario.nodes[self.index]
        self.name = spec.name
        self.kind: Literal["base", "antenna", "agent"] = spec.kind
        self.v_max = spec.v_max
        self.agent_index = len(self.scenario.nodes) - 1
        self.limits = {i: Limits(n.d_max, n.d_min, n.r_max, n.v_max)
                       for i, n in enumerate(self.scenario.nodes)}

    @property
    def route_done(self) -> bool:
        return self.waypoint >= len(self.scenario.agent.route)

    def hear(self, src: int, pos: Vec, vel: Vec, t: float, held: bool = False) -> None:
        """A pose received from node `src`; older news than what is known is ignored."""
        if src == self.index:
            return
        old = self.known.get(src)
        if old is None or t >= old.t:
            self.known[src] = Heard(pos, vel, t, held)

    def control(self, t: float, chain: ChainView) -> StepOutput:
        """Decide this step's velocity from own state and what was heard (eqs. 4-8)."""
        sc = self.scenario
        if self.kind == "base":
            out = StepOutput((0.0, 0.0), ())
        elif self.kind == "antenna":
            known = predicted(self.known, t, self.tuning.predict_horizon)
            levels = antenna_levels(self.index, self.pos, t, known, chain.order,
                                    chain.agent_link, self.agent_index, self.limits,
                                    sc.obstacles, sc.gain, self.tuning)
            sol = solve(levels, self.pos, self.v_max)
            out = StepOutput(sol.v, sol.active)
            # pinned: by avoidance and the base-side link, or by avoidance alone in two
            # directions (a wall or body on each side); either way it cannot make room
            avoiding = sum(a.startswith("avoid") for a in sol.active)
            self.held = avoiding >= 2 or ("keep-prev" in sol.active and avoiding > 0)
        elif sc.agent.kind == "human":
            out = self._human(t)
        else:
            out = self._robot(t, chain)
        self.vel = out.vel
        return out

    def integrate(self) -> None:
        """Eq. (5): p(t_k+1) = p(t_k) + v(t_k) T."""
        T = self.scenario.T
        self.pos = (self.pos[0] + self.vel[0] * T, self.pos[1] + self.vel[1] * T)

    def _advance_route(self, t: float, events: list[Event]) -> Vec | None:
        ag = self.scenario.agent
        while not self.route_done:
            wp = ag.route[self.waypoint]
            tol = ag.goal_tolerance if wp.kind == "goal" else ag.via_tolerance
            if distance(self.pos, wp.pos) > tol:
                return wp.pos
            kind = EventKind.GOAL_REACHED if wp.kind == "goal" else EventKind.VIA_REACHED
            events.append(make_event(
                t, self.name, kind, f"{wp.kind} {self.waypoint} at [{wp.pos[0]:g}, {wp.pos[1]:g}]",
                index=self.waypoint, x=wp.pos[0], y=wp.pos[1]))
            self.waypoint += 1
        if self.done_at is None:
            self.done_at = t
        return None

    def _robot(self, t: float, chain: ChainView) -> StepOutput:
        sc = self.scenario
        events: list[Event] = []
        goal = self._advance_route(t, events)
        known = predicted(self.known, t, self.tuning.predict_horizon)
        levels = robot_levels(self.index, self.pos, t, known, chain.agent_link, goal,
                              self.limits, sc.obstacles, sc.agent.clearance, sc.gain, self.tuning)
        sol: Solution = solve(levels, self.pos, self.v_max)
        speed = math.hypot(*sol.v)
        unlinked = chain.agent_link is None and sc.n_antennas > 0
        held = ("keep-attached" in sol.active or unlinked) and goal is not None
        self.slow_steps = self.slow_steps + 1 if held and speed < WAIT_SPEED else 0
        if not self.waiting and self.slow_steps >= WAIT_STEPS:
            self.waiting = True
            link = chain.agent_link
            if link is None:
                events.append(make_event(t, self.name, EventKind.AGENT_WAITING,
                                         "no antenna is linked to it: holding until one is"))
            else:
                antenna = sc.nodes[link].name
                events.append(make_event(t, self.name, EventKind.AGENT_WAITING,
                                         f"held by its comfort zone to {antenna}",
                                         antenna=antenna))
        elif self.waiting and (speed > RESUME_SPEED or goal is None):
            self.waiting = False
            events.append(make_event(t, self.name, EventKind.AGENT_RESUMED,
                                     f"speed {speed:.2f} m/s", speed=speed))
        return StepOutput(sol.v, sol.active, events)

    def _human(self, t: float) -> StepOutput:
        """A human walks its route at its own speed, whatever the antennas do."""
        events: list[Event] = []
        goal = self._advance_route(t, events)
        if goal is None:
            return StepOutput((0.0, 0.0), (), events)
        dx, dy = goal[0] - self.pos[0], goal[1] - self.pos[1]
        dist = math.hypot(dx, dy)
        step = self.v_max * self.scenario.T
        v = (dx / self.scenario.T, dy / self.scenario.T) if dist <= step else saturate(
            (dx / dist * self.v_max, dy / dist * self.v_max), self.v_max)
        return StepOutput(v, ("walk",), events)
