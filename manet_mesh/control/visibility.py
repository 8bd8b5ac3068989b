"""The shortest way round the walls: a visibility graph over the walls' convex corners.

Why.  A node pulled toward a neighbour behind a wall must go round the wall, and local obstacle
avoidance cannot find the way: pulled straight at a wall it stops dead on it (no component of
the pull along the wall), and heading for the wall's end point itself it stops at the end's
clearance, still short of where it could see round it (the U-turn stall of issue 12: an
antenna parked 6 m from a divider's end, the chain behind it unused).  So the detour heads for
a point *beyond* a corner, `margin` further than the clearance, from where the node can see
(and be pulled) round it; and it picks the corner on the shortest way to its target through
every wall, not the nearer end of the wall in front (in a U-shaped corridor the nearer end is
a joint that leads back into the hall).

What.  Corners are the points where the walls can be gone round: the free end of a wall, and
a joint whose walls leave an outer angle larger than pi (a convex corner).  A joint between
walls that meet at a T, or continue straight, has none.  Each corner gets a *detour point* on
the bisector of its outer angle, `clearance + margin` from the corner, so also at least that
far from the walls meeting there.  Shortest ways run over the graph of detour points that see
each other (no wall crossed), built once per wall set; each query only adds the node and its
target (O(corners x walls) tests), and only nodes pressed against a wall ask.

Bodies have no corners: `round_body` gives a point beside a body that the way runs straight
into (its avoidance would hold the node on its rim otherwise).

Invariant: the first waypoint returned is visible from the node's position (no wall crossed
by the straight way to it), or None is returned.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

from manet_mesh.geometry import Segment, closest_point_on_segment, distance, segments_cross

Vec = tuple[float, float]

JOIN_TOL = 1e-6  # endpoints closer than this are one joint [m]
ARRIVED = 1.0  # a detour point this close counts as reached: aim at the next one [m]
GRAZE_TOL = 0.5  # a node this close to a corner's clearance is held off by it [m]
GRAZE_SHARE = 0.2  # a way passing a corner closer than this x clearance grazes it [1]
ROUND_MARGIN = 1.0  # round_body's point lies this much beyond the body's bound [m]


@dataclass(frozen=True)
class CornerGraph:
    """Detour points of one wall set and which pairs see each other."""

    walls: tuple[Segment, ...]
    corners: tuple[Vec, ...]  # the convex corners and free ends themselves [m]
    points: tuple[Vec, ...]  # their detour points, in the same order [m]
    edges: tuple[tuple[tuple[int, float], ...], ...]  # per point: (other, distance [m])


def _directions_at(x: float, y: float, walls: Sequence[Segment]) -> list[float]:
    """Angles [rad] of the walls leaving the point (x, y) (both ways through an interior)."""
    out: list[float] = []
    for ax, ay, bx, by in walls:
        if math.hypot(x - ax, y - ay) <= JOIN_TOL:
            out.append(math.atan2(by - ay, bx - ax))
        elif math.hypot(x - bx, y - by) <= JOIN_TOL:
            out.append(math.atan2(ay - by, ax - bx))
        elif closest_point_on_segment(x, y, (ax, ay, bx, by))[2] <= JOIN_TOL:
            a = math.atan2(by - ay, bx - ax)
            out += [a, a + math.pi]
    return out


def outer_bisector(angles: Sequence[float]) -> Vec | None:
    """Unit bisector of the largest angular gap between the wall directions, if > pi."""
    if not angles:
        return None
    s = sorted(a % (2 * math.pi) for a in angles)
    best_gap, best_mid = -1.0, 0.0
    for i, a in enumerate(s):
        nxt = s[(i + 1) % len(s)] + (2 * math.pi if i + 1 == len(s) else 0.0)
        gap = nxt - a
        if gap > best_gap:
            best_gap, best_mid = gap, a + 0.5 * gap
    if best_gap <= math.pi + 1e-6:
        return None
    return math.cos(best_mid), math.sin(best_mid)


def visible(a: Vec, b: Vec, walls: Sequence[Segment]) -> bool:
    """No wall crosses (or touches) the straight way from a to b."""
    way = (a[0], a[1], b[0], b[1])
    return not any(segments_cross(way, w) for w in walls)


@lru_cache(maxsize=32)
def corner_graph(walls: tuple[Segment, ...], offset: float) -> CornerGraph:
    """Detour points `offset` [m] beyond every convex corner, and their visibility graph."""
    ends_done: list[Vec] = []
    corners: list[Vec] = []
    points: list[Vec] = []
    for ax, ay, bx, by in walls:
        for x, y in ((ax, ay), (bx, by)):
            if any(math.hypot(x - ex, y - ey) <= JOIN_TOL for ex, ey in ends_done):
                continue
            ends_done.append((x, y))
            u = outer_bisector(_directions_at(x, y, walls))
            if u is not None:
                corners.append((x, y))
                points.append((x + offset * u[0], y + offset * u[1]))
    edges: list[list[tuple[int, float]]] = [[] for _ in points]
    for i, p in enumerate(points):
        for j in range(i + 1, len(points)):
            q = points[j]
            if visible(p, q, walls):
                d = distance(p, q)
                edges[i].append((j, d))
                edges[j].append((i, d))
    return CornerGraph(walls, tuple(corners), tuple(points), tuple(tuple(e) for e in edges))


def in_the_way(graph: CornerGraph, start: Vec, target: Vec, clearance: float) -> bool:
    """The straight way start -> target crosses a wall, or is pointed nearly straight into a
    corner the node is held off by `clearance` [m] (within clearance + GRAZE_TOL of it).

    Why the second: a way that grazes a wall's end points the pull radially into the end,
    and the avoidance of that end then holds the node (u-turn seed 514: an antenna crept at
    3 cm/s for 28 s).  Passing the corner at d < clearance, the pull keeps d / clearance of
    itself along the avoidance circle and slides the node round; below GRAZE_SHARE of it, the
    corner is gone round by the graph instead.  A node standing off the corner (u-turn seed
    525, 6.9 m from it, the way 3.1 m past it) slides round it by itself.
    """
    if not visible(start, target, graph.walls):
        return True
    way = (start[0], start[1], target[0], target[1])
    for cx, cy in graph.corners:
        if math.hypot(start[0] - cx, start[1] - cy) <= clearance + GRAZE_TOL \
                and closest_point_on_segment(cx, cy, way)[2] < GRAZE_SHARE * clearance:
            return True
    return False


def first_waypoint(graph: CornerGraph, start: Vec, target: Vec,
                   clearance: float = 0.0) -> Vec | None:
    """The first detour point on the shortest way start -> target round the walls.

    None when nothing is `in_the_way` for a node held `clearance` [m] off the walls (no
    detour needed), or no way round exists.  A node within ARRIVED of the detour point it
    would aim at aims at the point after it instead (the target itself, if that point sees
    it), so it does not hold still on a reached one.
    """
    walls = graph.walls
    if not in_the_way(graph, start, target, clearance):
        return None
    pts = graph.points
    n = len(pts)
    # Dijkstra from the target: to_target[i] along seen ways, hop[i] the next point (-1: target)
    to_target = [math.inf] * n
    hop = [-1] * n
    heap: list[tuple[float, int]] = []
    for i, q in enumerate(pts):
        if visible(q, target, walls):
            to_target[i] = distance(q, target)
            heapq.heappush(heap, (to_target[i], i))
    done = [False] * n
    while heap:
        d, i = heapq.heappop(heap)
        if done[i]:
            continue
        done[i] = True
        for j, w in graph.edges[i]:
            if d + w < to_target[j]:
                to_target[j] = d + w
                hop[j] = i
                heapq.heappush(heap, (to_target[j], j))
    best: tuple[float, int] | None = None
    for i, q in enumerate(pts):
        if to_target[i] == math.inf or not visible(start, q, walls):
            continue
        way = distance(start, q) + to_target[i]
        if best is None or way < best[0]:
            best = (way, i)
    if best is None:
        return None
    i = best[1]
    nxt = target if hop[i] < 0 else pts[hop[i]]
    # the point after a reached one is aimed at only when it is in sight from here, not
    # only from the point: 1 m from the divider's end point, across the divider's line, the
    # next point down the far lane lies behind the divider (found by the property test)
    if distance(start, pts[i]) >= ARRIVED or not visible(start, nxt, walls):
        return pts[i]
    return nxt


def round_body(start: Vec, target: Vec, bodies: Sequence[tuple[Vec, float]]) -> Vec | None:
    """A point beside the body the way start -> target runs straight into, or None.

    Walls have corners to go round; a body (the base, an antenna that stands) is a disk of
    radius `lo` (its avoidance bound) and has none, so a node driven straight at one stops on
    its rim: the pull is radial, its avoidance holds it, and nothing moves it sideways
    (room-door seed 505: the robot stood 3 m below the base for 219 s, its via point straight
    behind the base).  For the first body the node is held off by (within lo + GRAZE_TOL)
    whose centre the way passes closer than GRAZE_SHARE x lo, ahead of the node and short of
    the target (a body at the target is where the node is going, not in its way), the point
    `lo + ROUND_MARGIN` from the centre, square to the way, on the node's side of it (the
    left, looking along the way, when it is dead ahead).
    """
    dx, dy = target[0] - start[0], target[1] - start[1]
    length = math.hypot(dx, dy)
    if length <= 0.0:
        return None
    ux, uy = dx / length, dy / length
    for (qx, qy), lo in bodies:
        rx, ry = qx - start[0], qy - start[1]
        ahead = rx * ux + ry * uy  # [m] along the way
        side = ux * ry - uy * rx  # [m] the centre's offset left (+) of the way
        if math.hypot(rx, ry) > lo + GRAZE_TOL or not 0.0 < ahead < length - lo \
                or abs(side) >= GRAZE_SHARE * lo:
            continue
        k = 1.0 if side <= 0.0 else -1.0  # pass on the side away from the centre
        r = lo + ROUND_MARGIN
        return qx - k * uy * r, qy + k * ux * r
    return None
