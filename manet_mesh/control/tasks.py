"""Task functions sigma = f(p) of one node, with value, Jacobian and CLIK rate (eqs. 4-7).

A node controls only its own planar velocity, so every Jacobian here is taken with respect to
the node's own position: J is 1x2 for a distance, 2x2 (identity) for a position.  Other nodes'
positions are constants of the task at this step: they are what the node last heard.

Band tasks are the set-based tasks of eqs. (15)-(16): sigma must stay in [lo, hi]; the task is
only *active* (a constraint in eq. 8) when the motion chosen without it would approach a bound
faster than the CLIK rate allows, or not leave a violated bound fast enough (see
DistanceTask.needed_bound and srtp.solve).  An active band task then drives sigma to that
bound with the CLIK rate Lambda (bound - sigma), eq. (16)'s sigma_d.

Tasks are values, built afresh every step (about ten per node) and never changed: slots
dataclasses, but not frozen, because a frozen dataclass's __init__ sets each field through
object.__setattr__, which made building them alone about a quarter of the control step
(3.5 us against 0.7 us per DistanceTask, measured under load); and not NamedTuples, whose
field reads are several times slower than a slot's.  A Row is a NamedTuple: srtp.py unpacks
rows as plain (jx, jy, rate) tuples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

Vec = tuple[float, float]

ACTIVATION_TOL = 1e-9  # a band task ignores shortfalls of its rate below this [m/s]


class Row(NamedTuple):
    """One scalar constraint J v = rate at the current configuration."""

    jx: float  # dsigma/dx of the node's own position [1]
    jy: float  # dsigma/dy [1]
    rate: float  # desired dsigma/dt: sigma_d_dot + Lambda * (sigma_d - sigma) [m/s]


@dataclass(slots=True)
class DistanceTask:
    """sigma = ||p - q||: distance to a point q (a neighbour, or an obstacle's closest point).

    Used for obstacle avoidance (eq. 17, band [clearance, inf)), body avoidance ([d_min, inf))
    and the comfort zone (eqs. 14-16, band [lo, hi]).  `q_rate` is q's velocity as last heard,
    used to predict the next value and as the feed-forward sigma_d_dot of eq. (4).
    """

    name: str
    q: Vec  # [m]
    lo: float  # [m], 0 for none
    hi: float  # [m], math.inf for none
    gain: float  # Lambda [1/s]
    fallback: Vec = (1.0, 0.0)  # unit direction used when p == q, so coincident nodes separate
    q_rate: Vec = (0.0, 0.0)  # [m/s]

    def value(self, p: Vec) -> float:
        return math.hypot(p[0] - self.q[0], p[1] - self.q[1])

    def jacobian(self, p: Vec) -> Vec:
        """d||p - q||/dp = (p - q)^T / ||p - q||, the unit vector away from q."""
        dx, dy = p[0] - self.q[0], p[1] - self.q[1]
        r = math.hypot(dx, dy)
        if r < 1e-9:
            return self.fallback
        return dx / r, dy / r

    def needed_bound(self, sigma: float, dsigma: float) -> float | None:
        """The bound this task must hold, given the rate dsigma [m/s] the others would cause.

        The band is kept like a barrier: sigma may approach a bound no faster than the CLIK
        rate Lambda (bound - sigma), so it shrinks the remaining margin by at most a factor
        (1 - Lambda T) per step and is never crossed; outside the band it must recede at least
        that fast.  A task that the other tasks' motion already satisfies stays off (returns
        None), which leaves the node free to move away from an obstacle it is close to.
        A shortfall below ACTIVATION_TOL is rounding, not motion: a node at rest exactly on
        its bound (sigma = lo - 1e-15) would otherwise be held there by a zero-rate row, which
        also forbids leaving the bound, and lock against a wall it is pulled away from.
        """
        lo_rate, hi_rate = self.allowed_rates(sigma)
        if dsigma < lo_rate - ACTIVATION_TOL:
            return self.lo
        if dsigma > hi_rate + ACTIVATION_TOL:
            return self.hi
        return None

    def allowed_rates(self, sigma: float) -> tuple[float, float]:
        """needed_bound's barrier as an interval of dsigma [m/s]: (Lambda (lo - sigma),
        Lambda (hi - sigma)), -inf / inf for a side with no bound.  Also the rate an active
        task asks for, less relative_rate, at that bound (see `rows`)."""
        lo_rate = self.gain * (self.lo - sigma) if self.lo > 0.0 else -math.inf
        hi_rate = self.gain * (self.hi - sigma) if self.hi < math.inf else math.inf
        return lo_rate, hi_rate

    def rows(self, p: Vec, target: float) -> tuple[Row, ...]:
        """J v = Lambda (sigma_d - sigma) + sigma_d_dot, with sigma_d_dot = J q_rate.

        Eq. (4)'s feed-forward term: the bound moves with q, so holding it means matching q's
        motion along J (escaping a body that approaches, following a neighbour that leaves).
        """
        jx, jy = self.jacobian(p)
        return (Row(jx, jy, self.gain * (target - self.value(p)) - self.relative_rate(p)),)

    def relative_rate(self, p: Vec) -> float:
        """dsigma/dt caused by q's own motion (-J q_rate)."""
        jx, jy = self.jacobian(p)
        return -(jx * self.q_rate[0] + jy * self.q_rate[1])

    def band_terms(self, p: Vec) -> tuple[float, float, float, float, float]:
        """(jx, jy, relative_rate, lo_rate, hi_rate) at p: all that srtp.solve needs of a band
        task, from one distance computation (the methods above would take it four times).

        The same floats as jacobian, relative_rate and allowed_rates(value(p)).
        """
        qx, qy = self.q
        vx, vy = self.q_rate
        lo, hi, gain = self.lo, self.hi, self.gain
        dx, dy = p[0] - qx, p[1] - qy
        r = math.hypot(dx, dy)
        jx, jy = self.fallback if r < 1e-9 else (dx / r, dy / r)
        lo_rate = gain * (lo - r) if lo > 0.0 else -math.inf
        hi_rate = gain * (hi - r) if hi < math.inf else math.inf
        return jx, jy, -(jx * vx + jy * vy), lo_rate, hi_rate


@dataclass(slots=True)
class PositionTask:
    """sigma = p, sigma_d = goal: reach a goal or via-point.  J = I (always active)."""

    name: str
    goal: Vec  # [m]
    gain: float  # Lambda [1/s]

    def value(self, p: Vec) -> Vec:
        return p

    def rows(self, p: Vec) -> tuple[Row, ...]:
        return (
            Row(1.0, 0.0, self.gain * (self.goal[0] - p[0])),
            Row(0.0, 1.0, self.gain * (self.goal[1] - p[1])),
        )


Task = DistanceTask | PositionTask
