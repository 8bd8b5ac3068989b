"""Which tasks a node runs, at which priority, given its role and what it knows (Sec. 3.1).

The paper's lists, highest priority first:
  antenna k_j:  avoid obstacles; [keep agent, if closest];
                keep next k_{j+1}; keep prev k_{j-1}
  robot:        avoid obstacles; [stay in the attached antenna's comfort zone, near its limit]; goal

Taken literally, "keep next" above "keep prev" lets a robot chasing an unreachable goal drag the
whole chain off the base (FIELD-NOTES; docs/control-decisions.md).  The supervisor of Fig. 1 is
allowed to reorder priorities at run time; our supervisor rule ("anchored") is: the link toward
the base always outranks the links away from it.  The order only matters when both links are
active and conflict, i.e. when the antenna is pulled outward while its base-side link is at its
limit; then the base side wins and the pull propagates down the chain instead of breaking it,
and a robot at the end of a fully stretched chain waits (the paper's "stop and wait").

Thresholds (why two per link): a link has a *follower* threshold d_max - follow_margin at the
end that should move (the base-side node follows its outward neighbour) and a hard *anchor*
limit d_max - anchor_margin at the other end.  If both ends used d_max, each would see zero
error at the limit and the link would deadlock with the robot jittering at the boundary.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

from manet_mesh.control.tasks import DistanceTask, PositionTask, Task, Vec
from manet_mesh.control.visibility import corner_graph, first_waypoint, round_body, visible
from manet_mesh.geometry import Segment, closest_point_on_segment, distance

PriorityMode = Literal["anchored", "paper"]
DETOUR_MARGIN = 1.0  # detour points lie this much beyond a corner's clearance [m]
ANCHORED_TOL = 0.5  # a link this close to its hard limit holds its outer end back [m]


@dataclass(frozen=True)
class Tuning:
    """Margins and switches of the task policy; defaults are the documented choices."""

    follow_margin: float = 4.0  # a node follows its outward neighbour beyond d_max - this [m]
    anchor_margin: float = 0.5  # hard link limit d_max - this [m]
    priorities: PriorityMode = "anchored"
    avoid_horizon: float = 3.0  # bodies/walls farther than bound + this are not tasks [m]
    stale_after: float = 1.0  # a body not heard for this long is out of radio range [s]
    spares_advance: bool = True  # antennas beyond the agent's antenna move toward the agent
    advance_to: float = 1.5  # ... until within this many d_min of it [1]
    chain_margin: bool = True  # new chains keep 2 v_max T below r_max (supervisor.py)
    detour: bool = True  # slide along a wall that blocks the way to the pulling neighbour
    spread: float = 1.8  # lowest priority: keep this many d_min from other bodies [1]
    give_way: float = 1.5  # keep this many d_min from bodies ahead on the chain (<= 1: off) [1]
    agent_yield: float = 0.5  # the agent keeps only this fraction of d_min from antennas [1]
    predict_horizon: float = 0.5  # dead-reckon a neighbour's pose by at most this age [s]
    # The run's radio, not a choice: with `--los` a wall between two nodes cuts their range
    # to this x r_max, and their comfort bound to this x d_max with it (1: no attenuation)
    los_factor: float = 1.0
    # ... and a line passing a wall closer than this counts as cut: a step moves each end up
    # to v_max T (0.45 m), and a link in plain sight that a corner then cuts is broken at once
    los_guard: float = 1.0  # [m]
    # ... judged by the end that follows (a pull toward the outward neighbour) with this wider
    # guard: the two-threshold rule of the module docstring for the line's distance to a
    # wall.  With one guard at both ends the outer node stopped where its line reached the
    # guard while its follower, seeing the same line just outside, felt no pull (zigzag seed
    # 810 with `--los`: the robot crept 11 s at a wall's end, its antenna 10.6 m away)
    los_follow_guard: float = 2.0  # [m]
    # Two antennas keep d_min (and the spread) from each other, both of them: each takes
    # this share of the other's heard velocity as the bound's feed-forward (1: all of it,
    # which makes the pair a period-2 oscillator, docs/control-decisions.md section 15)
    mutual_share: float = 0.5  # [1]

    @classmethod
    def literal(cls) -> Tuning:
        """The paper taken literally: its priorities, thresholds at d_max, nothing added."""
        return cls(follow_margin=0.0, anchor_margin=0.0, priorities="paper",
                   spares_advance=False, detour=False, spread=1.0, give_way=0.0,
                   chain_margin=False, predict_horizon=0.0, mutual_share=1.0)


def predicted(known: Mapping[int, Heard], now: float, horizon: float) -> Mapping[int, Heard]:
    """Neighbour poses dead-reckoned to `now` with the velocity each one reported.

    The paper's controller uses p_j as if it were current; over a radio it is T_c plus up to a
    period (more after a loss) old, and a body closing at v_max gets that much closer than the
    controller believes (5.33 m for d_min = 6 m, building, T_c = 50 ms, 5 % loss).  The age
    is capped at `horizon`: an old velocity says little about now.  Ages of zero (the
    simulation, lockstep with T_c < T) leave every pose as heard.
    """
    if horizon <= 0.0:
        return known
    out = dict(known)
    for j, h in known.items():
        if h.t < now:  # an age > 0 (no float is built for the usual age of 0)
            age = min(now - h.t, horizon)  # [s]
            out[j] = Heard((h.pos[0] + h.vel[0] * age, h.pos[1] + h.vel[1] * age), h.vel, h.t,
                           h.held)
    return out


@dataclass(slots=True)
class Heard:
    """The latest pose heard from another node, and when.

    A value: replaced, never changed.  Not a frozen dataclass, like the tasks (see
    control/tasks.py): one is built per message received and per neighbour dead-reckoned,
    and its fields are read some 75 times in an antenna's step.
    """

    pos: Vec  # [m]
    vel: Vec  # commanded velocity the sender reported [m/s]
    t: float  # sim time of the pose [s]
    held: bool = False  # the sender reported its motion pinned by obstacle and link limits


@dataclass(frozen=True)
class Limits:
    d_max: float  # [m]
    d_min: float  # [m]
    r_max: float = math.inf  # radio range: who hears this node [m]
    v_max: float = math.inf  # how far it can have gone since it was heard [m/s]


def silent_nearby(p: Vec, h: Heard, now: float, lim: Limits) -> bool:
    """A body not heard lately that must still be in radio range of `p`, so would be heard
    if it were sending: stalled, crashed, or its messages lost.  It cannot have moved more
    than v_max * age from where it was heard; if even that leaves it inside its r_max, it
    is in range (triangle inequality), so its last position is no phantom of a body that
    drove off: it is where a stalled body stands."""
    age = now - h.t  # [s]
    return math.hypot(p[0] - h.pos[0], p[1] - h.pos[1]) + lim.v_max * age < lim.r_max


def _away_from(me: int, other: int) -> Vec:
    """Deterministic separation direction for coincident nodes: opposite for the two ends."""
    return (1.0, 0.0) if me > other else (-1.0, 0.0)


def _as_heard(h: Heard, now: float, horizon: float) -> Heard:
    """Undo `predicted`'s dead reckoning (by min(age, horizon)): the pose as heard, still."""
    back = min(now - h.t, horizon) if horizon > 0.0 else 0.0  # [s]
    return Heard((h.pos[0] - h.vel[0] * back, h.pos[1] - h.vel[1] * back), (0.0, 0.0), h.t,
                 h.held)


def _fed_forward(h: Heard, j: int, mutual: Callable[[int], bool] | None,
                 share: float) -> Vec:
    """The velocity of body j fed forward by a bound kept from it [m/s]: all of it, or
    `share` of it when j keeps the same bound from this node (Tuning.mutual_share)."""
    if mutual is None or share == 1.0 or not mutual(j):
        return h.vel
    return share * h.vel[0], share * h.vel[1]


def nearby(p: Vec, now: float, known: Mapping[int, Heard], reach: float,
           stale_after: float) -> dict[int, Heard]:
    """The bodies that a step's avoidance, spread and give-way tasks can be about: those
    heard lately closer than `reach` [m] (at least every such task's distance threshold),
    and those not heard lately, which avoidance judges by where they were heard.

    Only a filter: each task function applies its own test to what passes.  A node hears
    every body in radio range, and most are a link or more away, far beyond the thresholds;
    measured once here, they are not measured again by each function.
    """
    px, py = p
    out = {}
    for j, h in known.items():
        q = h.pos
        if now - h.t > stale_after or math.hypot(px - q[0], py - q[1]) < reach:
            out[j] = h
    return out


def _body_reach(tuning: Tuning, d_min: float) -> float:
    """A reach for `nearby` that covers avoidance, spread and give-way of an antenna [m];
    1e-6 above the largest threshold, so no rounding of a distance can make a difference."""
    return max(1.0, tuning.spread, tuning.give_way) * d_min + tuning.avoid_horizon + 1e-6


JOINT_TOL = 1e-6  # a wall's end this close to another wall is a joint of the two [m]


def wall_tasks(p: Vec, walls: Sequence[Segment], clearance: float, gain: float,
               tuning: Tuning) -> list[DistanceTask]:
    """Eq. (17) for the walls near `p`, less the ones another wall's task already implies.

    Beside a corner where two walls meet, the closest point of one wall is the corner, which
    lies on the other wall: keeping `clearance` from the other wall (never farther than the
    corner) keeps it from the corner too.  As two tasks, their rows are near-parallel with
    slightly different rates, the pair fixes the whole plane and no lower task can act
    (zig-zag seed 518: the robot stood 330 s at the corridor's entrance corner).  So a wall
    whose closest point is an end of it lying on a nearer wall (or on an equally near one of
    lower index) has no task.  Walls met at their interiors (both sides of a corridor, the
    two walls of an inside corner) each keep theirs.
    """
    near: list[tuple[int, float, float, float]] = []  # wall index, closest point, distance
    for w, seg in enumerate(walls):
        cx, cy, dist = closest_point_on_segment(p[0], p[1], seg)
        if dist < clearance + tuning.avoid_horizon:
            near.append((w, cx, cy, dist))
    tasks = []
    for w, cx, cy, dist in near:
        ax, ay, bx, by = walls[w]
        # (a + 1.0 (b - a) need not be b in floating point: ends are compared by distance)
        at_end = (math.hypot(cx - ax, cy - ay) <= JOINT_TOL
                  or math.hypot(cx - bx, cy - by) <= JOINT_TOL)
        if at_end and any(
                (d2 < dist or (d2 == dist and w2 < w))
                and closest_point_on_segment(cx, cy, walls[w2])[2] <= JOINT_TOL
                for w2, _, _, d2 in near if w2 != w):
            continue
        tasks.append(DistanceTask(f"avoid-wall-{w}", (cx, cy), clearance, math.inf, gain,
                                  _away_from(1, 0)))
    return tasks


def avoidance_tasks(
    me: int, p: Vec, now: float, known: Mapping[int, Heard], walls: Sequence[Segment],
    body_clearance: float, wall_clearance: float, gain: float, tuning: Tuning,
    free_clearance: float | None = None, limits: Mapping[int, Limits] | None = None,
    mutual: Callable[[int], bool] | None = None,
) -> list[Task]:
    """Priority 1: every wall (eq. 17, closest point) and every other body heard lately.

    Bodies are taken in index order, never in the order their messages happened to arrive:
    activation is greedy within a level, so the order is part of the result, and a
    distributed run must equal the simulation.

    A body not heard for `stale_after` is usually outside its radio range (far beyond any
    clearance), so its last heard position must not be avoided: that would be a phantom
    obstacle.  Unless it is `silent_nearby` (it must be in range, yet says nothing: a stalled
    or crashed node), when `limits` tells its range and speed: then it is avoided where it
    was last heard, as a body that stopped (`known` comes dead-reckoned by `predicted` with
    `tuning.predict_horizon`; that is undone for it).  `free_clearance`, when given, applies
    to bodies that did not report themselves held.  `mutual(j)` says that body j keeps the
    same clearance from this one: its velocity is then fed forward by `tuning.mutual_share`
    only (`_fed_forward`).
    """
    tasks: list[Task] = list(wall_tasks(p, walls, wall_clearance, gain, tuning))
    share = tuning.mutual_share
    px, py = p
    horizon = tuning.avoid_horizon
    stale_after = tuning.stale_after
    body_reach = body_clearance + horizon  # [m]: lo + horizon, for either lo
    free_reach = body_reach if free_clearance is None else free_clearance + horizon
    for j in sorted(known):  # (sorting the int keys alone is twice as fast as the items)
        h = known[j]
        silent = now - h.t > stale_after
        if silent:
            if limits is None or j not in limits:
                continue
            h = _as_heard(h, now, tuning.predict_horizon)  # a stalled body stands still
            if not silent_nearby(p, h, now, limits[j]):
                continue
        qx, qy = h.pos
        if math.hypot(px - qx, py - qy) < (body_reach if silent or h.held else free_reach):
            lo = body_clearance if free_clearance is None or h.held or silent else free_clearance
            tasks.append(DistanceTask(f"avoid-{j}", h.pos, lo, math.inf, gain,
                                      (1.0, 0.0) if me > j else (-1.0, 0.0),
                                      _fed_forward(h, j, mutual, share)))
    return tasks


def spread_tasks(me: int, p: Vec, now: float, known: Mapping[int, Heard], d_min: float,
                 gain: float, tuning: Tuning, mutual: Callable[[int], bool] | None = None,
                 ) -> list[Task]:
    """Lowest priority: idle antennas make room, so nobody stays boxed in by an idle body.
    Every antenna spreads from every other: `mutual` as in `avoidance_tasks`."""
    if tuning.spread <= 1.0:
        return []
    share = tuning.mutual_share
    lo = tuning.spread * d_min
    reach = lo + tuning.avoid_horizon  # [m]
    stale_after = tuning.stale_after
    tasks: list[Task] = []
    for j in sorted(known):
        h = known[j]
        if now - h.t <= stale_after and distance(p, h.pos) < reach:
            tasks.append(DistanceTask(f"spread-{j}", h.pos, lo, math.inf, gain,
                                      (1.0, 0.0) if me > j else (-1.0, 0.0),  # _away_from
                                      _fed_forward(h, j, mutual, share)))
    return tasks


def detour_tasks(p: Vec, target: Vec, walls: Sequence[Segment], clearance: float,
                 gain: float, tuning: Tuning, reach: float = 0.0) -> list[Task]:
    """Below the pull: go round a wall that blocks the straight way to `target`.

    Pulled straight at a wall, a node stops dead on it: the pull has no component along the
    wall for the null space to keep (a local minimum of any local obstacle avoidance).  When the
    node is pressed against a wall, the segment p -> target crosses a wall or points nearly
    straight into a corner it is held off by (visibility.in_the_way), and the pull wants it
    closer (farther than `reach` [m] from the target), it heads for the first detour point on
    the shortest way round the walls (control/visibility.py): `clearance` + DETOUR_MARGIN
    beyond a wall's end or convex corner, from where it sees round it; obstacle avoidance keeps
    it off the walls meanwhile.  No way round: no detour (the pull presses on).
    """
    if not tuning.detour or distance(p, target) <= reach:
        return []
    if not any(closest_point_on_segment(p[0], p[1], seg)[2] <= clearance + 1.0 for seg in walls):
        return []
    graph = corner_graph(tuple(walls), clearance + DETOUR_MARGIN)
    point = first_waypoint(graph, p, target, clearance)
    return [] if point is None else [PositionTask("detour", point, gain)]


def bodies_in(avoid: Sequence[Task]) -> list[tuple[Vec, float]]:
    """(centre, avoidance bound) of every body among a node's avoidance tasks."""
    return [(t.q, t.lo) for t in avoid
            if isinstance(t, DistanceTask) and not t.name.startswith("avoid-wall-")]


def round_body_tasks(p: Vec, target: Vec, avoid: Sequence[Task], gain: float,
                     tuning: Tuning) -> list[Task]:
    """Below the pull: step aside from a body the way to `target` runs straight into
    (visibility.round_body), where the avoidance of that body would hold the node still."""
    if not tuning.detour:
        return []
    beside = round_body(p, target, bodies_in(avoid))
    return [] if beside is None else [PositionTask("round-body", beside, gain)]


def chain_rank(node: int, order: Sequence[int], hook: int, agent: int) -> int:
    """Right of way between bodies: higher goes first.  The agent, then the chain from the
    agent's antenna back to the base, then the spares beyond the agent's antenna in chain
    order (each advances toward the one before it, so it follows that one instead of
    pushing it on), then the antennas no chain holds; the base has none (it cannot give way,
    and is kept by all)."""
    n = len(order)
    if node == agent:
        return 2 * n + 1
    if node in order:
        pos = order.index(node)
        return n + pos if pos <= hook else n - pos  # spares: below every chain member
    return -2 * n - 1


@lru_cache(maxsize=16)
def _rank_map(order: tuple[int, ...], hook: int, agent: int) -> dict[int, int]:
    """chain_rank of the agent and of every antenna in `order`, for one chain in force."""
    ranks = {j: chain_rank(j, order, hook, agent) for j in order}
    ranks[agent] = chain_rank(agent, order, hook, agent)
    return ranks


def give_way_tasks(me: int, p: Vec, now: float, known: Mapping[int, Heard],
                   order: Sequence[int], hook: int, agent: int, d_min: float, gain: float,
                   tuning: Tuning, walls: Sequence[Segment] = (),
                   d_max: float = math.inf,
                   near: Mapping[int, Heard] | None = None) -> list[Task]:
    """Below the base-side link, above the pull: keep `give_way` d_min from every body with
    right of way over this one (`chain_rank`).

    Bodies only keep d_min from each other, symmetrically, so in a passage narrower than
    two clearances (a door) two antennas that both want through hold each other still
    (room-door seed 515: the agent's antenna, a chain member behind it and a spare, jammed
    below the door for 175 s).  The one with less right of way now backs off first, as far
    as its own base-side link allows, and the chain files through in order.

    `near`, when given, holds every body of `known` that can be given way to (`nearby`).
    """
    if tuning.give_way <= 1.0:
        return []
    ranks = _rank_map(tuple(order), hook, agent)
    unranked = -2 * len(order) - 1  # chain_rank of an antenna no chain holds
    mine = ranks.get(me, unranked)
    lo = tuning.give_way * d_min
    taut = d_max - tuning.anchor_margin - ANCHORED_TOL  # a base-side link this long holds
    return [DistanceTask(f"give-way-{j}", h.pos, lo, math.inf, gain, _away_from(me, j), h.vel)
            for j, h in sorted((known if near is None else near).items())
            if j != 0 and now - h.t <= tuning.stale_after
            and ranks.get(j, unranked) > mine
            and distance(p, h.pos) < lo + tuning.avoid_horizon
            and not _behind_member(p, j, h, known, order, hook, agent, walls, d_min, taut)]


def _behind_member(p: Vec, j: int, h: Heard, known: Mapping[int, Heard],
                   order: Sequence[int], hook: int, agent: int, walls: Sequence[Segment],
                   clearance: float, anchored_at: float) -> bool:
    """Chain member j is held by its base-side link (at least `anchored_at` [m] long) and
    `p` lies behind it: in the half-plane away from j's way to the node it is pulled to (the
    next one, or the agent for the agent's antenna; round the walls, by the first detour
    point of that way).  Then this node is not in j's way: j cannot move on anyway.

    A taut member needs no way from a spare beside or behind it, and 1.5 d_min from it
    closed a lane (u-turn seed 709: four spares below a member in the 8 m that antennas can
    use of a 20 m corridor, the robot 3.3 m short of its via point for 375 s).  Spares and
    the agent, whose way this node does not know, are given way all round.  The way, not the
    straight line: in a door, a spare beside a member that must go through it is ahead of
    it (room-door seed 701: judged by the straight line, the spare kept the door, 12 of 50
    seeds stalled); and a member with slack behind it is held by whatever keeps it, maybe
    this node (room-door seed 904: a member pinned between the door's end and a spare at
    d_min, the spare pinned by the other end)."""
    if j not in order:
        return False
    pos = order.index(j)
    if pos > hook:
        return False
    outward = agent if pos == hook else order[pos + 1]
    o = known.get(outward)
    back = known.get(order[pos - 1] if pos > 0 else 0)
    if o is None or back is None or distance(h.pos, back.pos) < anchored_at:
        return False  # a member with slack behind it could move, were this node not there
    qx, qy = h.pos
    way = None
    if walls:
        way = first_waypoint(corner_graph(tuple(walls), clearance + DETOUR_MARGIN), h.pos,
                             o.pos, clearance)
    wx, wy = o.pos if way is None else way
    return (p[0] - qx) * (wx - qx) + (p[1] - qy) * (wy - qy) < 0.0


def rejoin_tasks(
    me: int, p: Vec, now: float, known: Mapping[int, Heard], order: Sequence[int],
    d_min: float, lim: Callable[[int, float], float], gain: float, tuning: Tuning,
) -> list[Task]:
    """An antenna the chain in force leaves out heads for the chain's far end.

    The next round's walk (Section 3.2) hands its token from each node to the closest
    un-chained antenna in range, so an antenna that merely keeps in range of the node closest
    to it is chained only if the walk happens to pass it.  Next to the base, with the walk
    going off to another antenna first, it never is: two-walls in real time with antenna-4
    killed and antenna-2 paused, antennas 2 and 7 sat within range of the base, left out
    by every round for the last 23 s, while the robot went on with four antennas.  The tail
    (the chain's last node) always hands the token on to an antenna in its range, so that is
    where a left-out antenna goes: to the chained node farthest along the chain that it
    hears fresh, within `advance_to` d_min of it so that the next one comes into radio
    range, and to the comfort zone of the tail once it hears the tail.  With nothing chained
    heard fresh it keeps to the closest one it knows of, as before.
    """
    fresh = [j for j in (0, *order) if j in known and now - known[j].t <= tuning.stale_after]
    if fresh:
        along = {a: i for i, a in enumerate(order)}
        j = max(fresh, key=lambda a: along.get(a, -1))
        hi = lim(j, tuning.follow_margin)
        if j != (order[-1] if order else 0):  # not yet the tail: close in to hear the next
            hi = min(hi, tuning.advance_to * d_min)
        return [link_task("rejoin", me, j, known[j], hi, gain)]
    anchors = [j for j in (0, *order) if j in known]
    if not anchors:
        return []
    j = min(anchors, key=lambda a: distance(p, known[a].pos))
    return [link_task("rejoin", me, j, known[j], lim(j, tuning.follow_margin), gain)]


def link_bound(p: Vec, q: Vec | None, d_max: float, walls: Sequence[Segment],
               tuning: Tuning, guard: float | None = None) -> float:
    """A link's comfort bound [m]: `d_max`, or `los_factor` d_max when a wall touches the
    line to the neighbour at `q` in a run whose walls attenuate the radio.

    The comfort zone sits below the radio range (d_max < r_max) so that a link has slack for
    motion and latency; a wall cuts the range to los_factor r_max (network/link.py), and with
    the paper's figures (d_max 16 m, r_max 24 m, los_factor 0.5) a link held at d_max through
    a wall carries nothing.  Scaling the bound with the range keeps the slack, and the detour
    (section 12 of docs/control-decisions.md) takes the node round the corner, where the full
    bound applies again.  "Touches" includes passing within `los_guard` of a wall: a link
    12.4 m long in plain sight was cut by a corner within one step (zigzag seed 701 with
    `--los`, the robot's link, the bridge down for 2 samples).  `guard` [m]: that distance,
    `tuning.los_guard` unless given (a follower's pull uses `los_follow_guard`).
    """
    if tuning.los_factor >= 1.0 or q is None or not walls or not _near_wall(
            p, q, walls, tuning.los_guard if guard is None else guard):
        return d_max
    return tuning.los_factor * d_max


def _near_wall(p: Vec, q: Vec, walls: Sequence[Segment], guard: float) -> bool:
    """A wall touches the line p-q or passes within `guard` [m] of it."""
    if not visible(p, q, walls):
        return True
    line = (p[0], p[1], q[0], q[1])
    for w in walls:
        if (closest_point_on_segment(w[0], w[1], line)[2] < guard
                or closest_point_on_segment(w[2], w[3], line)[2] < guard
                or closest_point_on_segment(p[0], p[1], w)[2] < guard
                or closest_point_on_segment(q[0], q[1], w)[2] < guard):
            return True
    return False


def link_task(name: str, me: int, other: int, h: Heard, hi: float, gain: float) -> DistanceTask:
    """Comfort zone upper bound toward one neighbour (eqs. 15-16; d_min is in avoidance)."""
    return DistanceTask(name, h.pos, 0.0, hi, gain, (1.0, 0.0) if me > other else (-1.0, 0.0),
                        h.vel)  # _away_from(me, other)


def antenna_levels(
    me: int, p: Vec, now: float, known: Mapping[int, Heard], order: Sequence[int],
    agent_link: int | None,
    agent: int, limits: Mapping[int, Limits], walls: Sequence[Segment], gain: float,
    tuning: Tuning,
) -> list[list[Task]]:
    """Prioritised task levels of antenna `me` on the chain base -> order -> (agent)."""
    own = limits[me]

    def mutual(j: int) -> bool:  # another antenna: it keeps d_min (and spreads) from me too
        return j != 0 and j != agent

    near = nearby(p, now, known, _body_reach(tuning, own.d_min), tuning.stale_after)
    avoid = avoidance_tasks(me, p, now, near, walls, own.d_min, own.d_min, gain, tuning,
                            limits=limits, mutual=mutual)

    def lim(other: int, margin: float, guard: float | None = None) -> float:
        hi = min(own.d_max, limits[other].d_max)
        if tuning.los_factor < 1.0:
            hi = link_bound(p, known[other].pos if other in known else None, hi, walls, tuning,
                            guard)
        return hi - margin

    hook = order.index(agent_link) if agent_link in order else len(order) - 1
    if me not in order:  # not chained: go where the next walk reaches it
        rejoin = rejoin_tasks(me, p, now, known, order, own.d_min, lim, gain, tuning)
        if not rejoin:
            return [avoid]
        way = give_way_tasks(me, p, now, known, order, hook, agent, own.d_min, gain, tuning,
                             walls, own.d_max, near)
        return [avoid, way, rejoin]
    pos = order.index(me)
    prev = order[pos - 1] if pos > 0 else 0
    keep_prev: list[Task] = []
    if prev in known:
        keep_prev.append(link_task("keep-prev", me, prev, known[prev],
                                   lim(prev, tuning.anchor_margin), gain))
    if tuning.priorities == "paper":  # Section 3.1 literally, nothing added
        nxt = order[pos + 1] if pos + 1 < len(order) else None
        keep_next: list[Task] = [
            link_task("keep-next", me, nxt, known[nxt], lim(nxt, tuning.follow_margin), gain)
            for _ in (0,) if nxt is not None and nxt in known]
        keep_agent: list[Task] = [
            link_task("keep-agent", me, agent, known[agent], lim(agent, tuning.follow_margin),
                      gain)
            for _ in (0,) if agent_link == me and agent in known]
        return [avoid, keep_agent, keep_next, keep_prev]
    spread = spread_tasks(me, p, now, near, own.d_min, gain, tuning, mutual)
    way = give_way_tasks(me, p, now, known, order, hook, agent, own.d_min, gain, tuning,
                         walls, own.d_max, near)
    if pos > hook:  # a spare beyond the agent's antenna: advance toward the agent
        # A spare's base-side link carries no part of the bridge, so giving way outranks it:
        # a spare held to its neighbour across a door would block the chain member that
        # needs the door (room-door seed 501).  It stays in radio range of the chain (r_max
        # is well above d_max) and closes up again once the way is clear.
        if not tuning.spares_advance:
            return [avoid, way, keep_prev, spread]
        heard_agent = agent in known and now - known[agent].t <= tuning.stale_after
        goal = agent if heard_agent else prev  # out of the agent's range: close up the chain
        if goal not in known:
            return [avoid, way, keep_prev, spread]
        advance: list[Task] = [DistanceTask("advance", known[goal].pos, 0.0,
                                            tuning.advance_to * own.d_min, gain,
                                            _away_from(me, goal))]
        reach = tuning.advance_to * own.d_min
        detour = detour_tasks(p, known[goal].pos, walls, own.d_min, gain, tuning, reach)
        if not detour and distance(p, known[goal].pos) > reach:
            detour = round_body_tasks(p, known[goal].pos, avoid, gain, tuning)
        return [avoid, way, keep_prev, detour or advance, spread]
    outward = agent if pos == hook else order[pos + 1]
    if outward not in known:
        return [avoid, keep_prev, way, spread]
    name = "keep-agent" if outward == agent else "keep-next"
    reach = lim(outward, tuning.follow_margin, tuning.los_follow_guard)
    pull: list[Task] = [link_task(name, me, outward, known[outward], reach, gain)]
    # Pulling straight into a wall is pointless (the outward node's keep-prev, not this pull,
    # keeps the link): go round the wall instead.
    detour = detour_tasks(p, known[outward].pos, walls, own.d_min, gain, tuning, reach)
    if not detour and distance(p, known[outward].pos) > reach:
        detour = round_body_tasks(p, known[outward].pos, avoid, gain, tuning)
    # antennas only: an antenna the agent presses into a wall is held (section 7 of
    # docs/control-decisions.md), and the agent then keeps its distance
    retreat = retreat_tasks(p, [t for t in way if t.name != f"give-way-{agent}"],
                            known.get(prev), known[outward].pos, reach, walls, own.d_min, gain,
                            tuning)
    return [avoid, keep_prev, way, retreat, detour or pull, spread]


RETREAT_STEP = 1.0  # a retreat asks for this much less of the base-side link at a time [m]
PRESSED_TOL = 0.5  # a wall this close beyond its clearance holds a node against it [m]


def retreat_tasks(p: Vec, way: Sequence[Task], prev: Heard | None, outward: Vec,
                  reach: float, walls: Sequence[Segment], clearance: float, gain: float,
                  tuning: Tuning) -> list[Task]:
    """Below giving way: back off along one's own base-side link when giving way to another
    antenna (`way`) is blocked.

    A give-way task pushes a node straight away from the body it gives way to.  When a
    wall stands that way, the push and the wall's avoidance are one line, and the node does
    not move at all (room-door seed 3016: two chain members side by side in the door, each
    `clearance` from one end of it; the one behind was pushed into its end of the door for
    164 s, the one ahead held 6 m from it and from the other end).  The way back along the
    base-side link is free (the chain came that way), and only shortens that link.  Only
    while the link outward has slack (shorter than the pull's `reach` [m]): backing off
    must not stretch it.
    """
    if not tuning.detour or prev is None or distance(p, outward) >= reach:
        return []
    if distance(p, prev.pos) <= tuning.advance_to * clearance:
        return []  # close to the base-side neighbour already: avoidance holds it there
    px, py = p
    for task in way:
        if not isinstance(task, DistanceTask) or task.value(p) >= task.lo:
            continue  # no give-way pushes
        ax, ay = px - task.q[0], py - task.q[1]  # away from the body given way to
        for seg in walls:
            cx, cy, dist = closest_point_on_segment(px, py, seg)
            if dist <= clearance + PRESSED_TOL and ax * (cx - px) + ay * (cy - py) > 0.0:
                hi = distance(p, prev.pos) - RETREAT_STEP
                return [DistanceTask("retreat", prev.pos, 0.0, hi, gain, (1.0, 0.0),
                                     prev.vel)]
    return []


def robot_levels(
    me: int, p: Vec, now: float, known: Mapping[int, Heard], attached: int | None, goal: Vec | None,
    limits: Mapping[int, Limits], walls: Sequence[Segment], clearance: float, gain: float,
    tuning: Tuning,
) -> list[list[Task]]:
    """Robot: avoid walls and bodies; stay in the attached antenna's comfort zone; goal.

    The antennas keep d_min from the robot; the robot itself keeps only `agent_yield` d_min
    from them, so that it walks on and they give way, instead of both waiting for the other;
    but full d_min from an antenna that reported itself held (pinned between an obstacle and
    its link to the base), which cannot give way without breaking the chain.
    """
    own = limits[me]
    free = own.d_min * tuning.agent_yield
    reach = max(own.d_min, free) + tuning.avoid_horizon + 1e-6  # see _body_reach
    avoid = avoidance_tasks(me, p, now, nearby(p, now, known, reach, tuning.stale_after),
                            walls, own.d_min, clearance, gain, tuning, free, limits)
    levels: list[list[Task]] = [avoid]
    if attached is None:  # the chain links no antenna to it: a robot waits for one (the
        return levels      # elected chain was empty), it does not drive off out of reach
    if attached in known:
        hi = link_bound(p, known[attached].pos, min(own.d_max, limits[attached].d_max), walls,
                        tuning) - tuning.anchor_margin
        levels.append([link_task("keep-attached", me, attached, known[attached], hi, gain)])
    if goal is not None:  # stepping aside from a body in the way is part of the goal task
        levels.append(round_body_tasks(p, goal, avoid, gain, tuning)
                      or [PositionTask("goal", goal, gain)])
    return levels
