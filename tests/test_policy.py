"""Task-policy helpers that are pure functions of what a node heard."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from manet_mesh.control.policy import (
    Heard,
    Limits,
    Tuning,
    _body_reach,
    avoidance_tasks,
    give_way_tasks,
    nearby,
    predicted,
    silent_nearby,
    spread_tasks,
)

coord = st.floats(-100.0, 100.0)
speed = st.floats(-1.0, 1.0)


@given(coord, coord, speed, speed, st.floats(0.0, 50.0))
def test_a_pose_of_age_zero_is_used_as_heard(x: float, y: float, vx: float, vy: float,
                                              t: float) -> None:
    known = {3: Heard((x, y), (vx, vy), t, True)}
    assert predicted(known, t, 1.0) == known


def test_an_old_pose_is_dead_reckoned_with_its_velocity() -> None:
    known = {1: Heard((10.0, 0.0), (1.0, -0.5), 4.0), 2: Heard((0.0, 0.0), (0.0, 0.0), 4.3)}
    got = predicted(known, 4.35, 1.0)
    assert got[1].pos == pytest.approx((10.35, -0.175))
    assert got[1].t == 4.0 and got[1].vel == (1.0, -0.5)  # the age itself is still known
    assert got[2].pos == pytest.approx((0.0, 0.0))


def test_dead_reckoning_stops_at_the_horizon() -> None:
    known = {1: Heard((0.0, 0.0), (1.0, 0.0), 0.0)}
    assert predicted(known, 5.0, 1.0)[1].pos == pytest.approx((1.0, 0.0))


def test_the_literal_paper_uses_poses_as_heard() -> None:
    known = {1: Heard((0.0, 0.0), (1.0, 0.0), 0.0)}
    assert predicted(known, 0.5, Tuning.literal().predict_horizon) == known


ANTENNA = Limits(d_max=16.0, d_min=6.0, r_max=24.0, v_max=1.5)


def test_a_silent_body_that_must_be_in_range_is_not_a_phantom() -> None:
    h = Heard((5.0, 0.0), (1.0, 0.0), 10.0)
    assert silent_nearby((0.0, 0.0), h, 20.0, ANTENNA)  # 5 + 1.5 * 10 < 24: in range
    assert not silent_nearby((0.0, 0.0), h, 23.0, ANTENNA)  # 5 + 19.5 >= 24: may have left
    assert not silent_nearby((0.0, 0.0), h, 11.0, Limits(16.0, 6.0))  # range unknown


@given(st.floats(0.0, 30.0), st.floats(0.0, 20.0), st.floats(0.0, 2 * math.pi))
def test_silent_nearby_is_never_said_of_a_body_that_drove_out_of_range(
        d: float, age: float, heading: float) -> None:
    """Any path at <= v_max from the heard spot that ends out of range refutes it."""
    q = (d, 0.0)
    end = (q[0] + ANTENNA.v_max * age * math.cos(heading),
           q[1] + ANTENNA.v_max * age * math.sin(heading))
    if math.dist((0.0, 0.0), end) > ANTENNA.r_max:
        assert not silent_nearby((0.0, 0.0), Heard(q, (0.0, 0.0), 0.0), age, ANTENNA)


def test_a_stalled_neighbour_is_still_avoided_where_it_stopped() -> None:
    tuning = Tuning()
    # antenna 2 was heard 5 s ago 6.5 m away, driving at 1 m/s; `predicted` moved it on
    known = predicted({2: Heard((6.5, 0.0), (1.0, 0.0), 5.0)}, 10.0, tuning.predict_horizon)
    limits = {1: ANTENNA, 2: ANTENNA}
    tasks = avoidance_tasks(1, (0.0, 0.0), 10.0, known, [], 6.0, 6.0, 1.0, tuning,
                            limits=limits)
    assert [t.name for t in tasks] == ["avoid-2"]
    assert tasks[0].q == pytest.approx((6.5, 0.0))  # as heard, not dead-reckoned
    assert avoidance_tasks(1, (0.0, 0.0), 10.0, known, [], 6.0, 6.0, 1.0, tuning) == []
    old = {2: Heard((6.5, 0.0), (1.0, 0.0), -20.0)}  # 30 s: it may be anywhere by now
    assert avoidance_tasks(1, (0.0, 0.0), 10.0, old, [], 6.0, 6.0, 1.0, tuning,
                           limits=limits) == []


def test_a_robot_no_antenna_is_linked_to_holds_and_says_why() -> None:
    """An empty elected chain (agent_link None) must not let the robot drive off out of
    reach: it holds still, reports agent_waiting with the reason, and drives again as soon
    as a chain links an antenna to it."""
    from manet_mesh.node import WAIT_STEPS, ChainView, Node
    from manet_mesh.scenario import load_scenario

    sc = load_scenario("two-walls")
    agent = Node(len(sc.nodes) - 1, sc, (0.0, 10.0))
    antenna = 1
    agent.hear(antenna, (0.0, 0.0), (0.0, 0.0), 0.0)
    unlinked = ChainView(5, (), None)
    events = []
    for k in range(WAIT_STEPS + 1):
        out = agent.control(k * sc.T, unlinked)
        assert out.vel == (0.0, 0.0) and "goal" not in out.active
        events += out.events
    assert [e.kind for e in events] == ["agent_waiting"]
    assert "no antenna is linked" in events[0].detail
    out = agent.control((WAIT_STEPS + 1) * sc.T, ChainView(6, (antenna,), antenna))
    assert math.hypot(*out.vel) > 0.1 and "goal" in out.active


def _head_on(share: float, steps: int = 80) -> tuple[list[float], float]:
    """Two antennas in a corridor too narrow to pass, each driven to a goal behind the other,
    each keeping d_min = 6 m from the other with the other's last velocity fed forward.
    Returns the step-to-step change of antenna 1's velocity over the last 6 steps [m/s]
    and their final distance [m]."""
    from manet_mesh.control.srtp import solve
    from manet_mesh.control.tasks import PositionTask

    walls = ((-50.0, 2.0, 50.0, 2.0), (-50.0, -2.0, 50.0, -2.0))
    tuning = Tuning(mutual_share=share)
    p = {1: (0.0, 0.3), 2: (5.0, -0.2)}
    goal = {1: (12.0, 0.0), 2: (-7.0, 0.0)}
    v = {1: (0.0, 0.0), 2: (0.0, 0.0)}
    history = []
    for _ in range(steps):
        new = {}
        for me, other in ((1, 2), (2, 1)):
            known = {other: Heard(p[other], v[other], 0.0)}
            avoid = avoidance_tasks(me, p[me], 0.0, known, walls, 6.0, 1.0, 0.5, tuning,
                                    mutual=lambda j: True)
            new[me] = solve([avoid, [PositionTask("goal", goal[me], 0.5)]], p[me], 1.5).v
        p = {i: (p[i][0] + 0.3 * new[i][0], p[i][1] + 0.3 * new[i][1]) for i in p}
        v = new
        history.append(new[1])
    return [math.dist(history[k], history[k - 1]) for k in range(steps - 6, steps)], \
        math.dist(p[1], p[2])


def test_two_antennas_keeping_d_min_from_each_other_settle_instead_of_oscillating() -> None:
    """room-door seed 904: a chain member and a spare in the door, each feeding the other's
    last velocity forward in full, flipped between two velocities every step for 164 s
    (relative rate x_k = 2c - x_(k-1): a period-2 cycle that never damps) and sat closer
    than d_min.  Sharing the feed-forward (x_k = 2c - x_(k-1) / 2) settles at the bound."""
    jumps, distance = _head_on(Tuning().mutual_share)
    assert max(jumps) < 1e-3
    assert distance == pytest.approx(6.0, abs=1e-3)
    jumps, distance = _head_on(1.0)  # the full feed-forward: the cycle, inside d_min
    assert min(jumps) > 1.0 and distance < 5.9


def test_an_antenna_pinned_between_a_wall_and_the_robot_reports_itself_held() -> None:
    """u-turn seed 2010: the agent's antenna, a wall on one side and the robot closing on the
    other, fled at v_max and was squeezed to 5.29 m of the robot and 5.25 m of the wall (the
    robot keeps only agent_yield d_min from an antenna not held).  Pinned by avoidance in
    two directions it is held, so the robot keeps full d_min from it (decision 7)."""
    from manet_mesh.node import ChainView, Node
    from manet_mesh.scenario import load_scenario

    sc = load_scenario("u-turn")  # the divider: x = 0, y from 20 to 70
    agent = len(sc.nodes) - 1
    hook = Node(1, sc, (-6.0, 40.0))
    hook.hear(agent, (-11.9, 40.0), (1.0, 0.0), 0.0)  # 5.9 m away, closing at 1 m/s
    out = hook.control(0.0, ChainView(3, (1,), 1))
    assert sum(a.startswith("avoid") for a in out.active) == 2 and hook.held
    free = Node(1, sc, (-10.0, 40.0))  # off the wall: it can make room
    free.hear(agent, (-15.9, 40.0), (1.0, 0.0), 0.0)
    free.control(0.0, ChainView(3, (1,), 1))
    assert not free.held


heard_body = st.builds(Heard, st.tuples(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0)),
                       st.tuples(speed, speed), st.floats(7.0, 10.0), st.booleans())


@given(st.dictionaries(st.integers(0, 9), heard_body, max_size=9),
       st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
       st.permutations(list(range(1, 8))))
def test_the_nearby_filter_changes_no_body_task(known: dict[int, Heard], p: tuple[float, float],
                                                 order: list[int]) -> None:
    """antenna_levels hands avoidance, spread and give-way only the bodies `nearby` lets
    through: each must make the very tasks it makes of every body heard.  Bodies heard at
    t 7-10 s, judged at 10 s: some are stale (stale_after 1 s), some at every distance."""
    me, now, d_min, tuning = 9, 10.0, 6.0, Tuning()
    known.pop(me, None)
    limits = {j: Limits(16.0, d_min, 24.0, 1.5) for j in range(10)}
    near = nearby(p, now, known, _body_reach(tuning, d_min), tuning.stale_after)
    for bodies in (known, near):
        assert set(bodies) <= set(known)
    assert (avoidance_tasks(me, p, now, near, [], d_min, d_min, 0.5, tuning, limits=limits)
            == avoidance_tasks(me, p, now, known, [], d_min, d_min, 0.5, tuning, limits=limits))
    assert (spread_tasks(me, p, now, near, d_min, 0.5, tuning)
            == spread_tasks(me, p, now, known, d_min, 0.5, tuning))
    chain, hook, agent = order[:6], 4, 8  # me (9): an antenna no chain holds gives way to all
    assert (give_way_tasks(me, p, now, known, chain, hook, agent, d_min, 0.5, tuning, (), 16.0,
                           near)
            == give_way_tasks(me, p, now, known, chain, hook, agent, d_min, 0.5, tuning, (),
                              16.0))
