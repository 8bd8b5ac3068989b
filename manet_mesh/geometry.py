"""Planar geometry for walls (segments) and bodies (points).

Two flavours on purpose: scalar functions on plain floats for the per-node control step,
where numpy's per-call overhead would dominate a handful of 2-vectors, and vectorised numpy
functions for analysing whole logs.  Tests cross-check one against the other.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Segment = tuple[float, float, float, float]  # (ax, ay, bx, by) [m]
FloatArray = NDArray[np.float64]


def distance(p: tuple[float, float], q: tuple[float, float]) -> float:
    """||p - q|| [m]: the same float as math.dist(p, q) (both are CPython's vector_norm of
    the two differences), without building the two sequences that math.dist takes, which
    compiled code (manet_mesh/_core.py) would box for every call."""
    return math.hypot(p[0] - q[0], p[1] - q[1])


def closest_point_on_segment(
    px: float, py: float, seg: Segment
) -> tuple[float, float, float]:
    """Closest point (cx, cy) of `seg` to (px, py) and the distance to it [m]."""
    ax, ay, bx, by = seg
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    if den <= 0.0:
        cx, cy = ax, ay
    else:
        s = ((px - ax) * dx + (py - ay) * dy) / den
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        cx, cy = ax + s * dx, ay + s * dy
    return cx, cy, math.hypot(px - cx, py - cy)


def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def segments_cross(p: Segment, q: Segment) -> bool:
    """True when the closed segments p and q share a point (touching counts)."""
    ax, ay, bx, by = p
    cx, cy, dx, dy = q
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    if ((o1 > 0) != (o2 > 0)) and ((o3 > 0) != (o4 > 0)) and o1 != 0 and o2 != 0:
        return True

    def on_seg(x0: float, y0: float, x1: float, y1: float, x: float, y: float) -> bool:
        return min(x0, x1) <= x <= max(x0, x1) and min(y0, y1) <= y <= max(y0, y1)

    return (
        (o1 == 0 and on_seg(ax, ay, bx, by, cx, cy))
        or (o2 == 0 and on_seg(ax, ay, bx, by, dx, dy))
        or (o3 == 0 and on_seg(cx, cy, dx, dy, ax, ay))
        or (o4 == 0 and on_seg(cx, cy, dx, dy, bx, by))
    )


def as_segment_array(segments: Sequence[Segment]) -> FloatArray:
    """Segments as an (M, 4) float array (an empty scene gives shape (0, 4))."""
    return np.asarray(segments, dtype=np.float64).reshape(-1, 4)


def point_segment_distances(points: FloatArray, segments: FloatArray) -> FloatArray:
    """(N, M) distances [m] from N points (N, 2) to M segments (M, 4)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    segs = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    a = segs[None, :, 0:2]
    d = segs[None, :, 2:4] - a
    rel = pts[:, None, :] - a
    den = np.einsum("nmk,nmk->nm", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(den > 0.0, np.einsum("nmk,nmk->nm", rel, d) / np.where(den > 0, den, 1), 0.0)
    s = np.clip(s, 0.0, 1.0)
    diff = rel - s[..., None] * d
    return np.asarray(np.hypot(diff[..., 0], diff[..., 1]))


def moves_cross_segments(
    starts: FloatArray, ends: FloatArray, segments: FloatArray
) -> NDArray[np.bool_]:
    """(N, M) True where the straight move starts[n] -> ends[n] touches segment m."""
    p = np.asarray(starts, dtype=np.float64).reshape(-1, 1, 2)
    r = np.asarray(ends, dtype=np.float64).reshape(-1, 1, 2) - p
    segs = np.asarray(segments, dtype=np.float64).reshape(1, -1, 4)
    q = segs[..., 0:2]
    s = segs[..., 2:4] - q

    def cross(u: FloatArray, v: FloatArray) -> FloatArray:
        return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])

    rxs = cross(r, s)
    qp = q - p
    r_len = np.hypot(r[..., 0], r[..., 1])
    s_len = np.hypot(s[..., 0], s[..., 1])
    parallel = np.abs(rxs) <= 1e-12 * r_len * s_len
    with np.errstate(invalid="ignore", divide="ignore"):
        t = cross(qp, s) / rxs
        u = cross(qp, r) / rxs
    proper = ~parallel & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    # Parallel and on one line (offset scaled by the move length), with overlapping spans.
    offset = np.abs(cross(qp, r)) / np.where(r_len > 0, r_len, 1.0)
    collinear = parallel & (r_len > 0) & (offset <= 1e-9)
    rr = r_len**2
    with np.errstate(invalid="ignore", divide="ignore"):
        t0 = np.einsum("...k,...k->...", qp, r) / rr
        # from the wall's far end itself, not t0 + s.r / rr: the sum rounds (3,3)->(3,0)
        # against (3,-4)-(3,0) to 1 + 2e-16, missing the shared endpoint
        t1 = np.einsum("...k,...k->...", qp + s, r) / rr
    overlap = collinear & (np.maximum(t0, t1) >= 0) & (np.minimum(t0, t1) <= 1)
    # A node that did not move crosses nothing unless it sits on the wall.
    still = (r_len == 0) & (point_segment_distances(p.reshape(-1, 2), segs.reshape(-1, 4))
                            <= 1e-9)
    # A zero-length wall is a point: crossed when the move passes through it.
    point_wall = (s_len == 0) & (point_segment_distances(
        segs.reshape(-1, 4)[:, :2], np.hstack([p.reshape(-1, 2), (p + r).reshape(-1, 2)])
    ).T <= 1e-9)
    return np.asarray(proper | overlap | still | point_wall)
