"""The time-optimal scaling along a joint path under joint and boresight limits.

The method is time-optimal path parameterization by reachability analysis
(TOPP-RA: H. Pham and Q.-C. Pham, "A New Approach to Time-Optimal Path
Parameterization Based on Reachability Analysis", IEEE Trans. Robotics 34(3),
645-659, 2018), a discrete form of the phase-plane method of J. E. Bobrow,
S. Dubowsky and J. S. Gibson (Int. J. Robotics Research 4(3), 1985) and K. G.
Shin and N. D. McKay (IEEE Trans. Automatic Control 30(6), 1985). On the path's
nodes ``s_k`` the state is ``x_k = (ds/dt)^2`` and the control ``u_k = d2s/dt2``
is constant on each segment, so ``x_{k+1} = x_k + 2 delta_k u_k``. The joint
accelerations ``q' u + q'' x`` (held at both ends of each segment), the joint
speeds ``|q'| sqrt(x)`` and the boresight's rate bound ``(x_k, u_k)`` linearly.
A backward pass finds the largest ``x_k`` from which the goal can still be
reached at rest (the upper end of TOPP-RA's controllable sets), a forward pass
accelerates as hard as allowed below it. With two joints and linear bounds,
each stage's linear program has a closed form: a minimum over the bound rows,
so no LP solver is needed. Where only the boresight limits bind, the result is
the classic trapezoid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from boresight.trajectory.joint_path import JointPath, PathScaling

PLAN_LIMIT_SHARE = 0.98
"""Share of the joint limits the time-optimal scaling plans for (the rest is
room for the cubic between the checked points)."""

#: A bound row whose coefficient of ``u`` is below this share of the largest is taken
#: as having none.
_ZERO_ROW = 1e-12
#: Fractions of each segment's duration where the move is checked.
_CHECK_FRACTIONS = np.linspace(0.0, 1.0, 6)


@dataclass(frozen=True)
class Limits:
    """The limits a move is planned under.

    Attributes
    ----------
    speed, accel : numpy.ndarray, shape (2,)
        Per-joint (pan, tilt) speed and acceleration limits, rad/s and rad/s^2.
    boresight_speed, boresight_accel : float or None
        The boresight's angular speed and acceleration limits, rad/s and
        rad/s^2 (None: unbounded).
    """

    speed: np.ndarray
    accel: np.ndarray
    boresight_speed: float | None
    boresight_accel: float | None


class PhasePlane(PathScaling):
    """A piecewise constant ``s''`` per path segment: the time-optimal scaling.

    Parameters
    ----------
    path : JointPath
        The path it scales.
    x : numpy.ndarray, shape (K+1,)
        ``(ds/dt)^2`` at the nodes.
    u : numpy.ndarray, shape (K,)
        ``d2s/dt2`` on each segment.
    replan : tuple or None
        The ``(limits, x_start, scale, reserve)`` it was planned with.
    """

    def __init__(self, path: JointPath, x: np.ndarray, u: np.ndarray, replan=None):
        self.path = path
        self.x = x
        self.u = u
        self._replan = replan
        delta = path.delta
        root = np.sqrt(x)
        with np.errstate(divide="ignore"):
            dt = np.where(root[:-1] + root[1:] > 0.0, 2.0 * delta / (root[:-1] + root[1:]), 0.0)
        self.t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
        self.sdot0 = root[:-1]
        self.inv_delta = 1.0 / delta
        self.duration_s = float(self.t_nodes[-1])

    @classmethod
    def plan(cls, path: JointPath, limits: Limits, x_start: float, scale=None,
             reserve=None) -> PhasePlane:
        """Plan from ``x_start = (ds/dt)^2`` at s = 0; see :func:`time_optimal`."""
        scale = np.ones(len(path.delta)) if scale is None else scale
        x, u = time_optimal(path, limits, x_start, scale, reserve)
        return cls(path, x, u, (limits, x_start, scale, reserve))

    def stretched(self, factor: float) -> PhasePlane:
        """The same scaling ``factor`` times slower (speeds over ``factor``)."""
        limits, x_start, scale, reserve = self._replan
        return PhasePlane(self.path, self.x / factor**2, self.u / factor**2,
                          (limits, x_start / factor**2, scale / factor**2, reserve))

    def slowed_where(self, times, ratios) -> PhasePlane:
        """Re-planned with the limits of the segments holding ``times`` lowered by ``ratios``**2."""
        limits, x_start, scale, reserve = self._replan
        seg = np.clip(np.searchsorted(self.t_nodes, times, side="right") - 1, 0, len(self.u) - 1)
        worst = np.ones(len(self.u))
        np.maximum.at(worst, seg, ratios)
        # The neighbours too: the excess of a segment is also set by its approach.
        worst = np.maximum(worst, np.maximum(np.r_[worst[1:], 1.0], np.r_[1.0, worst[:-1]]))
        return PhasePlane.plan(self.path, limits, x_start, scale / worst**2, reserve)

    @property
    def start_sdot(self) -> float:
        """``ds/dt`` at t = 0."""
        return float(self.sdot0[0])

    def locate(self, t, seg=None):
        """Segment, ``sigma`` in it, ``ds/dt`` and ``d2s/dt2`` at times ``t`` (clipped).

        ``seg`` (optional) gives the segment of each time (the end of a segment
        is its own, not the next one's); -1 entries are looked up.
        """
        t = np.clip(t, 0.0, self.duration_s)
        found = np.clip(np.searchsorted(self.t_nodes, t, side="right") - 1, 0, len(self.u) - 1)
        seg = found if seg is None else np.where(seg < 0, found, seg)
        tau = t - self.t_nodes[seg]
        u = self.u[seg]
        sigma = (self.sdot0[seg] + 0.5 * u * tau) * tau * self.inv_delta[seg]
        return seg, sigma, self.sdot0[seg] + u * tau, u

    def check_times(self):
        """Times spread over every segment, with the segment of each: (M,), (M,)."""
        seg = np.repeat(np.arange(len(self.u)), len(_CHECK_FRACTIONS))
        dt = np.diff(self.t_nodes)
        return self.t_nodes[seg] + np.tile(_CHECK_FRACTIONS, len(self.u)) * dt[seg], seg


def time_optimal(path: JointPath, limits: Limits, x_start: float, scale: np.ndarray, reserve):
    """The discrete time-optimal scaling: ``x_k = (ds/dt)^2`` at nodes, ``u_k = d2s/dt2``.

    Each segment's ``(x_k, u_k)`` must keep ``|q' u + q'' x| <= accel`` at both of
    its ends (``x = x_k`` and ``x_k + 2 delta u``), ``|q'| sqrt(x) <= speed`` at the
    nodes, and the boresight rate within its limits, all at
    :data:`PLAN_LIMIT_SHARE` of the limits.

    Parameters
    ----------
    path : JointPath
        The path.
    limits : Limits
        The limits.
    x_start : float
        ``(ds/dt)^2`` wanted at s = 0 (lowered to what the goal allows).
    scale : numpy.ndarray, shape (K,)
        Lowers the limits segment by segment (accel times it, speed times its root).
    reserve : tuple or None
        ``(speed (K+1, 2), accel (K, 2))`` taken off the joint limits first (what
        the retarget blend may use there), down to a tenth of them.

    Returns
    -------
    x : numpy.ndarray, shape (K+1,)
    u : numpy.ndarray, shape (K,)
    """
    delta = path.delta
    d1s, d2s, d1e, d2e = path.derivatives_at_nodes
    n_seg = len(delta)
    accel = np.broadcast_to(limits.accel * PLAN_LIMIT_SHARE, (n_seg, 2))
    speed = np.broadcast_to(limits.speed * PLAN_LIMIT_SHARE, (n_seg + 1, 2))
    if reserve is not None:
        speed = np.maximum(speed - reserve[0], 0.1 * speed)
        accel = np.maximum(accel - reserve[1], 0.1 * accel)
    # Six rows per segment: each joint at the segment's start and end, then the
    # boresight at both (unbounded without a boresight limit).
    boresight_accel = math.inf if limits.boresight_accel is None else limits.boresight_accel
    a = np.concatenate([d1s, d1e + 2.0 * delta[:, None] * d2e, path.rate[:-1, None],
                        path.rate[1:, None]], axis=1)
    b = np.concatenate([d2s, d2e, np.zeros((n_seg, 2))], axis=1)
    lim = np.concatenate([accel, accel, np.full((n_seg, 2), boresight_accel)],
                         axis=1) * scale[:, None]
    bounded = a if limits.boresight_accel is not None else a[:, :4]
    zero = np.abs(a) < _ZERO_ROW * max(float(np.max(np.abs(bounded))), 1e-300)
    safe_a = np.where(zero, 1.0, a)
    bound = np.where(zero, np.inf, lim / np.abs(safe_a))   # u within -bound - d x .. bound - d x
    slope = np.where(zero, 0.0, -b / safe_a)
    with np.errstate(divide="ignore", invalid="ignore"):
        # Speed limits at the nodes.
        d1_nodes = np.concatenate([d1s, d1e[-1:]])
        x_speed = np.min(np.where(np.abs(d1_nodes) > 0.0,
                                  (speed / np.abs(d1_nodes)) ** 2, np.inf),
                         axis=1)
        if limits.boresight_speed is not None:
            x_speed = np.minimum(x_speed, (limits.boresight_speed / path.rate) ** 2)
        x_speed[1:-1] *= np.minimum(scale[1:], scale[:-1])
        x_speed[[0, -1]] *= scale[[0, -1]]
        # Rows with no u: |b| x <= lim.
        x_max = np.min(np.where(zero & (np.abs(b) > 0.0), lim / np.abs(b), np.inf), axis=1)
        # Lower bound of row i below upper bound of row j.
        gap = slope[:, :, None] - slope[:, None, :]
        room = bound[:, :, None] + bound[:, None, :]
        x_max = np.minimum(x_max, np.min(np.where(gap > 0.0, room / gap, np.inf), axis=(1, 2)))
    x_max = np.minimum(x_max, np.minimum(x_speed[:-1], np.append(x_speed[1:-1], np.inf)))

    # Backward pass: beta_k, the largest x_k from which x_{k+1} <= beta_{k+1} is
    # reachable, is min(x_max_k, min_i(gain_i beta_{k+1} + offset_i)): rows with
    # slope + h > 0 bound it through the deceleration they allow, rows with
    # slope + h < 0 (a deceleration that would reverse the motion) bound it flat.
    h = (0.5 / delta)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        rising = slope + h > 0.0
        gain = np.where(rising, h / (slope + h), 0.0)
        offset = np.where(rising, bound / (slope + h), np.inf)
        flat = np.min(np.where(slope + h < 0.0, bound / -(slope + h), np.inf), axis=1)
    x_max = np.minimum(x_max, flat)
    # Both passes are sequential: plain floats with the six rows written out,
    # since numpy's per-call cost on six numbers would be most of the plan time.
    beta = [0.0] * (n_seg + 1)
    nxt = 0.0
    for k, m, g0, g1, g2, g3, g4, g5, o0, o1, o2, o3, o4, o5 in zip(
            range(n_seg - 1, -1, -1), x_max[::-1].tolist(), *gain[::-1].T.tolist(),
            *offset[::-1].T.tolist(), strict=True):
        nxt = max(0.0, min(m, g0 * nxt + o0, g1 * nxt + o1, g2 * nxt + o2, g3 * nxt + o3,
                           g4 * nxt + o4, g5 * nxt + o5))
        beta[k] = nxt
    # Forward pass: as much acceleration as the rows allow, never above beta.
    xk = min(x_start, beta[0])
    x = [xk]
    for hk, top, b0, b1, b2, b3, b4, b5, d0, d1, d2, d3, d4, d5 in zip(
            h[:, 0].tolist(), beta[1:], *bound.T.tolist(), *slope.T.tolist(), strict=True):
        upper = min(b0 + d0 * xk, b1 + d1 * xk, b2 + d2 * xk, b3 + d3 * xk, b4 + d4 * xk,
                    b5 + d5 * xk)
        xk = min(max(xk + upper / hk, 0.0), top)
        x.append(xk)
    x = np.array(x)
    return x, np.diff(x) * h[:, 0]
