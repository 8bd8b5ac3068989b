"""The way round the walls (control/visibility.py) and the detour that uses it (issue 12)."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from manet_mesh.control.policy import (
    Heard,
    Limits,
    Tuning,
    antenna_levels,
    chain_rank,
    detour_tasks,
)
from manet_mesh.control.srtp import solve
from manet_mesh.control.visibility import (
    ARRIVED,
    corner_graph,
    first_waypoint,
    outer_bisector,
    round_body,
    visible,
)
from manet_mesh.geometry import Segment, closest_point_on_segment

# A U-shaped corridor: a hall below y = 20 open on the left, a divider x = 0 from y = 20 to 70
# with a free end at (0, 70) (the built-in u-turn's walls).
U_TURN: tuple[Segment, ...] = (
    (-20, 20, -20, -20), (-20, -20, 20, -20), (20, -20, 20, 20), (20, 20, 0, 20),
    (-20, 20, -20, 90), (-20, 90, 20, 90), (20, 90, 20, 20),
    (0, 20, 0, 70),
)
OFFSET = 7.0  # clearance 6 + margin 1 [m]


def test_a_free_end_has_its_detour_point_straight_beyond_it() -> None:
    g = corner_graph(((0.0, 0.0, 0.0, 10.0),), OFFSET)
    got = [c for p in sorted(g.points) for c in p]
    assert got == pytest.approx([0.0, -7.0, 0.0, 17.0])


def test_a_convex_corner_gets_a_point_on_its_outer_bisector_and_a_t_junction_none() -> None:
    corner = corner_graph(((0.0, 0.0, 10.0, 0.0), (0.0, 0.0, 0.0, 10.0)), OFFSET)
    d = OFFSET / math.sqrt(2.0)
    assert any(math.dist(p, (-d, -d)) < 1e-9 for p in corner.points)
    # a wall ending on another wall's middle (a baffle on a corridor side): no way round there
    assert outer_bisector([0.0, math.pi, 0.5 * math.pi]) is None
    tee = corner_graph(((-10.0, 0.0, 10.0, 0.0), (0.0, 0.0, 0.0, 10.0)), OFFSET)
    assert all(math.dist(p, (0.0, 0.0)) > OFFSET + 1.0 for p in tee.points)


def test_every_detour_point_keeps_the_offset_from_every_wall_of_the_u_turn() -> None:
    g = corner_graph(U_TURN, OFFSET)
    assert any(math.dist(p, (0.0, 77.0)) < 1e-9 for p in g.points)
    inside = [p for p in g.points if -20 < p[0] < 20 and -20 < p[1] < 90]
    for p in inside:
        assert min(closest_point_on_segment(p[0], p[1], w)[2] for w in U_TURN) \
            >= OFFSET - 1e-9


def test_the_way_from_the_left_lane_to_the_right_goes_over_the_divider_end() -> None:
    # not round the joint (0, 20) that the nearer wall end is: that leads back into the hall
    g = corner_graph(U_TURN, OFFSET)
    assert first_waypoint(g, (-6.0, 40.0), (6.0, 40.0)) == pytest.approx((0.0, 77.0))
    assert first_waypoint(g, (-6.0, 40.0), (-6.0, 80.0)) is None  # in plain sight


def test_a_node_on_a_detour_point_aims_at_the_next_one() -> None:
    g = corner_graph(U_TURN, OFFSET)
    start = (0.0, 77.0 - 0.5 * ARRIVED)
    nxt = first_waypoint(g, start, (15.0, -15.0))  # down the left lane, round (0, 20)
    assert nxt is not None and visible(start, nxt, U_TURN)
    assert math.dist(nxt, (-7 / math.sqrt(2), 20 - 7 / math.sqrt(2))) < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(-19.0, 19.0), st.floats(-19.0, 89.0), st.floats(-19.0, 19.0),
       st.floats(-19.0, 89.0))
@example(1.0, 77.0, 0.0, 0.0)  # 1 m from the end's point: the next lies behind the divider
def test_the_first_waypoint_is_always_in_plain_sight(x: float, y: float, tx: float,
                                                     ty: float) -> None:
    g = corner_graph(U_TURN, OFFSET)
    way = first_waypoint(g, (x, y), (tx, ty))
    assert way is None or visible((x, y), way, U_TURN)


def test_an_antenna_behind_the_divider_end_goes_round_it_instead_of_parking() -> None:
    """u-turn seed 302 of the issue-12 baseline: antenna-3 parked 6 m from the divider's end
    heading for the end point itself, its chain behind unused.  It now heads past the end."""
    p = (-5.5, 72.3)
    tasks = detour_tasks(p, (6.0, 62.0), U_TURN, 6.0, 0.5, Tuning(), reach=12.0)
    assert [t.name for t in tasks] == ["detour"]
    assert tasks[0].goal == pytest.approx((0.0, 77.0))  # type: ignore[union-attr]
    # a pull the link already satisfies needs no detour
    assert detour_tasks(p, (6.0, 62.0), U_TURN, 6.0, 0.5, Tuning(), reach=16.0) == []


def test_an_antenna_resting_on_a_wall_clearance_is_free_to_leave_it() -> None:
    """u-turn seed 301: antenna-4 at exactly 6 m from the outer wall, pulled away from it
    toward its outward neighbour, was held still by a zero-rate avoidance row."""
    walls = U_TURN
    lim = {i: Limits(16.0, 6.0, 24.0, 1.5) for i in range(12)}
    p = (-20.0 + 6.0 - 1e-15, 75.8)
    known = {3: Heard((-14.0, 63.8), (0.0, 0.0), 0.0), 7: Heard((1.5, 75.8), (0.0, 0.0), 0.0)}
    levels = antenna_levels(4, p, 0.0, known, (3, 4, 7), 7, 11, lim, walls, 0.5, Tuning())
    sol = solve(levels, p, 1.5)
    assert sol.v[0] > 1.0, sol


def test_a_way_pointed_into_a_corner_the_node_is_held_off_by_goes_round_it() -> None:
    """u-turn seed 514: antenna-4 6 m from the divider's end, its way to antenna-1 passing
    0.05 m from the end (not crossing it): the pull pointed radially into the end and the node
    crept at 3 cm/s for 28 s.  It now takes the detour point past the end."""
    tasks = detour_tasks((-3.7, 74.7), (6.0, 62.6), U_TURN, 6.0, 0.5, Tuning(), reach=12.0)
    assert [t.name for t in tasks] == ["detour"]
    assert tasks[0].goal == pytest.approx((0.0, 77.0))  # type: ignore[union-attr]


def test_a_node_standing_off_a_corner_slides_round_it_without_a_detour() -> None:
    """u-turn seed 525: 6.9 m from the end, the way passing 3.1 m from it: the pull slides
    the node round the end by itself (a detour would send it back to the detour point)."""
    assert detour_tasks((1.0, 76.8), (6.0, 62.0), U_TURN, 6.0, 0.5, Tuning(), reach=12.0) == []


def test_a_body_dead_ahead_is_passed_beside_it() -> None:
    """room-door seed 505: the robot 3 m below the base, its via point straight behind it,
    held on the base's rim for 219 s.  It steps aside, to its left when dead ahead."""
    beside = round_body((0.0, -3.0), (0.0, 28.0), [((0.0, 0.0), 3.0)])
    assert beside == pytest.approx((-4.0, 0.0))
    right = round_body((0.5, -3.0), (0.5, 28.0), [((0.0, 0.0), 3.0)])  # centre left of the way
    assert right is not None and right[0] > 0.0
    assert round_body((2.0, -3.0), (2.0, 28.0), [((0.0, 0.0), 3.0)]) is None  # passes by
    assert round_body((0.0, -9.0), (0.0, 28.0), [((0.0, 0.0), 3.0)]) is None  # not held yet
    assert round_body((0.0, -3.0), (0.0, 2.0), [((0.0, 0.0), 3.0)]) is None  # it is the target


def test_right_of_way_runs_from_the_agent_down_the_chain_then_spares_then_the_rest() -> None:
    order, agent = (4, 2, 7, 5), 9  # agent's antenna 7 (hook 2): 5 is a spare
    ranks = [chain_rank(j, order, 2, agent) for j in (agent, 7, 2, 4, 5, 3)]
    assert ranks == sorted(ranks, reverse=True) and len(set(ranks)) == len(ranks)
    # spares in chain order: each advances toward the one before it, and gives way to it
    # (room-door seed 704: the other way round, the last spare pushed the ones before it
    # into the door the agent's chain needed, and the door jammed for 162 s)
    order = (4, 2, 7, 5, 6, 1)
    ranks = [chain_rank(j, order, 2, agent) for j in (agent, 7, 2, 4, 5, 6, 1, 3)]
    assert ranks == sorted(ranks, reverse=True) and len(set(ranks)) == len(ranks)


def test_an_antenna_gives_way_to_the_agents_antenna_in_a_door() -> None:
    """room-door seed 515: a spare below the door, the agent's antenna 6 m from it, both
    pulled through: the spare backs off (give-way active, moving away), the other does not."""
    lim = {i: Limits(16.0, 6.0, 24.0, 1.5) for i in range(9)}
    order, agent = (3, 1, 6), 8
    spare, hook = (9.5, 14.0), (3.5, 14.0)
    others = {3: Heard((0.0, 2.0), (0.0, 0.0), 0.0), agent: Heard((6.8, 29.8), (0.0, 0.0), 0.0)}
    known = {**others, 1: Heard(hook, (0.0, 0.0), 0.0)}
    lv = antenna_levels(6, spare, 0.0, known, order, 1, agent, lim, (), 0.5, Tuning())
    assert any(t.name == "give-way-1" for level in lv for t in level)
    sol = solve(lv, spare, 1.5)
    assert sol.v[0] > 0.0  # away from antenna-1 (the door is at x = 0)
    known = {**others, 6: Heard(spare, (0.0, 0.0), 0.0)}
    lv = antenna_levels(1, hook, 0.0, known, order, 1, agent, lim, (), 0.5, Tuning())
    assert not any(t.name.startswith("give-way") for level in lv for t in level)


def test_a_spare_behind_a_taut_member_passes_it_in_a_lane() -> None:
    """u-turn seed 709: spares below chain member 8 in the usable 8 m of a corridor kept
    1.5 d_min from it and could not pass (375 s).  Behind a member held by its base-side
    link (away from the node it is pulled to) a spare keeps only d_min from it and moves up;
    ahead of it, it gives way."""
    lim = {i: Limits(16.0, 6.0, 24.0, 1.5) for i in range(11)}
    order, agent = (1, 6, 8, 4, 2), 10  # hook 4 (index 3): 2 is a spare
    walls = ((-20.0, -20.0, -20.0, 90.0), (0.0, 20.0, 0.0, 70.0))
    known = {8: Heard((-6.7, 45.9), (0.0, 0.0), 0.0), 4: Heard((-8.2, 61.3), (0.0, 0.0), 0.0),
             6: Heard((-6.0, 30.4), (0.0, 0.0), 0.0)}
    behind = (-14.0, 40.7)
    lv = antenna_levels(2, behind, 0.0, known, order, 4, agent, lim, walls, 0.5, Tuning())
    assert not any(t.name == "give-way-8" for level in lv for t in level)
    assert solve(lv, behind, 1.5).v[1] > 0.5  # up the lane, toward antenna-4
    ahead = (-13.0, 52.0)
    lv = antenna_levels(2, ahead, 0.0, known, order, 4, agent, lim, walls, 0.5, Tuning())
    assert any(t.name == "give-way-8" for level in lv for t in level)
    # room-door seed 904: with slack behind it (12 m to antenna-6), the member could move
    # on but for what holds it, which may be this spare: it is given way as before
    slack = {**known, 6: Heard((-6.5, 33.9), (0.0, 0.0), 0.0)}
    lv = antenna_levels(2, behind, 0.0, slack, order, 4, agent, lim, walls, 0.5, Tuning())
    assert any(t.name == "give-way-8" for level in lv for t in level)


def test_a_corner_wall_is_implied_by_its_nearer_neighbour_even_at_a_rounded_end() -> None:
    """zig-zag seed 518: beside the corridor's entrance corner the hall wall's closest point
    is the corner, on the corridor wall: one task (the nearer wall), not two near-parallel
    rows that fix the plane.  Fractional coordinates, where a + 1.0 (b - a) != b."""
    from manet_mesh.control.policy import wall_tasks

    corner = (12.1, 20.3)
    hall = (20.7, 20.3, *corner)  # ends at the corner (its b end)
    side = (*corner, 12.1, 116.3)  # the corridor wall, starting at the corner
    p = (8.1, 21.6)
    tasks = wall_tasks(p, (hall, side), 4.0, 0.5, Tuning())
    assert [t.name for t in tasks] == ["avoid-wall-1"]
    inside = wall_tasks((12.0, 25.0), ((8.0, 20.0, 8.0, 40.0), (8.0, 20.0, 30.0, 20.0)),
                        6.0, 0.5, Tuning())  # an inside corner: both walls keep a task
    assert len(inside) == 2


ROOM_DOOR = ((-6.5, 20.0, -20.0, 20.0), (-20.0, 20.0, -20.0, -20.0), (-20.0, -20.0, 20.0, -20.0),
             (20.0, -20.0, 20.0, 20.0), (20.0, 20.0, 6.5, 20.0), (-20.0, 20.0, -20.0, 60.0),
             (-20.0, 60.0, 20.0, 60.0), (20.0, 60.0, 20.0, 20.0))


def test_a_member_giving_way_into_a_wall_backs_off_along_its_base_side_link() -> None:
    """room-door seed 3016: antenna-6 (chain position 4) 6 m below the door's left end and
    6 m from antenna-1, the next member, which has the right of way and stood 6 m from the
    door's right end.  Giving way pushed antenna-6 straight into its end of the door, and
    neither moved for 164 s.  It now backs off toward antenna-5, its base-side neighbour,
    which frees the door; with the next member far off (no give-way push), nothing changes."""
    lim = {i: Limits(16.0, 6.0, 24.0, 1.5) for i in range(9)}
    order, agent = (3, 7, 4, 5, 6, 1, 2), 8
    me, p = 6, (-1.22, 17.14)
    known = {5: Heard((-7.28, 7.98), (0.0, 0.0), 0.0), 1: Heard((4.15, 14.48), (0.0, 0.0), 0.0),
             2: Heard((7.33, 29.65), (0.0, 0.0), 0.0), 8: Heard((10.5, 44.82), (0.0, 0.0), 0.0)}
    lv = antenna_levels(me, p, 0.0, known, order, 2, agent, lim, ROOM_DOOR, 0.5, Tuning())
    assert [t.name for t in lv[3]] == ["retreat"]
    v = solve(lv, p, 1.5).v
    to_prev = (known[5].pos[0] - p[0], known[5].pos[1] - p[1])
    assert v[0] * to_prev[0] + v[1] * to_prev[1] > 0.5 * math.hypot(*to_prev), v  # backs off
    away = {**known, 1: Heard((4.15, 4.0), (0.0, 0.0), 0.0)}  # 14 m off: nothing to give way
    lv = antenna_levels(me, p, 0.0, away, order, 2, agent, lim, ROOM_DOOR, 0.5, Tuning())
    assert not any(t.name == "retreat" for level in lv for t in level)


# zigzag's walls near its first baffle: the corridor x = -12 .. 12 and a baffle from the left
# wall to (-2, 44)
ZIGZAG_FIRST_BAFFLE: tuple[Segment, ...] = (
    (-12, 20, -12, 116), (12, 20, 12, 116), (-12, 44, -2, 44),
)


def test_with_los_the_follower_judges_the_line_to_a_wall_with_the_wider_guard() -> None:
    """zigzag seed 810 with `--los`: the robot (-1.0, 48.4) crept 11 s round the baffle end
    (-2, 44), stopped where its line to antenna-7 (-0.7, 37.7), 10.6 m long, would come within
    los_guard of the end (then that link's bound is los_factor x d_max = 8 m).  The line
    passed 1.2 m from the end, so antenna-7 saw the full bound and felt no pull.  It now
    judges the line with los_follow_guard, pulls at the attenuated bound, and heads round the
    baffle end; the robot's own bound, judged with los_guard, is unchanged."""
    lim = {i: Limits(16.0, 6.0, 24.0, 1.5) for i in range(10)}
    tuning = Tuning(los_factor=0.5)
    order, agent, me = (1, 4, 6, 5, 2, 8, 3, 7), 9, 7
    p = (-0.7, 37.7)
    known = {3: Heard((2.5, 27.4), (0.0, 0.0), 0.0), agent: Heard((-1.0, 48.4), (0.0, 0.0), 0.0)}
    lv = antenna_levels(me, p, 0.0, known, order, me, agent, lim, ZIGZAG_FIRST_BAFFLE, 0.5,
                        tuning)
    assert any(t.name == "detour" for level in lv for t in level)  # pulled: round the end
    v = solve(lv, p, 1.5).v
    assert v[0] > 1.0 and v[1] > 0.0, v  # east round the baffle end, at speed
    one = Tuning(los_factor=0.5, los_follow_guard=tuning.los_guard)  # one guard: the stall
    lv = antenna_levels(me, p, 0.0, known, order, me, agent, lim, ZIGZAG_FIRST_BAFFLE, 0.5, one)
    pulls = [t for level in lv for t in level if t.name == "keep-agent"]
    assert [t.hi for t in pulls] == [pytest.approx(16.0 - one.follow_margin)]
    assert math.hypot(*solve(lv, p, 1.5).v) < 0.5  # it crept
