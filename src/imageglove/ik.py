"""Inverse kinematics: Cyclic Coordinate Descent (Welman 1993) as in thesis §4.6.

From the last joint to the root, each joint turns so the tip-from-joint vector points at the
goal; the turn is clamped to the joint's range and to a per-joint damping step; a turn that
leaves the tip farther from the goal is undone. Sweeps repeat until the tip is within
tolerance or an iteration cap is hit. The start is the previous frame's pose (warm start).

The three flexion axes of a digit are parallel, so with the abduction fixed the chain is
planar: the solver works in the digit's flexion plane with scalar arithmetic (no
matrices per sweep), and optionally turns the abduction joint about ``z_base`` too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imageglove.hand import DigitModel


@dataclass(frozen=True)
class IKResult:
    """``angles_rad`` (4,) anatomical chain order; ``residual_mm`` tip-to-goal distance;
    ``iterations`` sweeps made; ``converged`` residual within tolerance."""

    angles_rad: np.ndarray
    residual_mm: float
    iterations: int
    converged: bool


@dataclass(frozen=True)
class CCDOptions:
    """``max_iterations`` sweeps; ``tolerance_mm`` stop distance (a pixel at 450 mm is
    0.75 mm; a tighter tolerance costs IK time and changes no error);
    ``max_step_rad`` the largest turn of one joint in one visit before damping weights;
    ``solve_abduction`` lets the root joint move (the thesis keeps it fixed).

    The small default step is what makes the damping work: with every joint's turn capped
    in proportion to the coupling's slopes, a warm-started sweep moves the joints together
    along the S-curve. With a large cap (25°) the first joint visited (DIP) takes most of
    the motion and the finger drifts off the coupled pose: a closing index finger's DIP
    error is several times what it is at 1°.
    """

    max_iterations: int = 60
    tolerance_mm: float = 0.2
    max_step_rad: float = math.radians(1.0)
    solve_abduction: bool = False


def damping_weights(digit: DigitModel, theta2_rad: float) -> tuple[float, float, float]:
    """Per-flexion-joint step weights from the coupling's local slopes (thesis §4.6).

    MCP moves at most ``slope(θ2)`` and DIP at most ``δ`` per unit of PIP motion, so CCD's
    steps follow the S-curve instead of whichever joint happens to be visited first.
    """
    c = digit.coupling
    return _weights(3.0 * c.alpha, 2.0 * c.beta, c.gamma, c.delta, theta2_rad)


def _weights(a3: float, b2: float, g: float, delta: float, t: float) -> tuple[float, float, float]:
    slope = max((a3 * t + b2) * t + g, 0.05)
    d = max(delta, 0.05)
    m = max(slope, 1.0, d)
    return slope / m, 1.0 / m, d / m


def solve_ccd(
    digit: DigitModel,
    goal_palm: np.ndarray,
    start_rad: np.ndarray,
    *,
    options: CCDOptions = CCDOptions(),
) -> IKResult:
    """Angles that put the digit's tip at ``goal_palm``.

    Parameters
    ----------
    digit : the digit's kinematics and limits
    goal_palm : (3,) mm, palm frame
    start_rad : (4,) radians, anatomical chain order; the warm start (previous frame)
    options : iteration cap, tolerance, damping and whether abduction moves

    Returns
    -------
    IKResult
    """
    T = digit.T_palm_base
    g = T[:3, :3].T @ (np.asarray(goal_palm, dtype=np.float64) - T[:3, 3])
    gx, gy, gz = float(g[0]), float(g[1]), float(g[2])
    lo = [float(v) for v in digit.limits_rad[:, 0]]
    hi = [float(v) for v in digit.limits_rad[:, 1]]
    L1, L2, L3 = (float(v) for v in digit.lengths_mm)
    sign = float(digit.abduction_sign)
    cp = digit.coupling
    a3, b2, gam, delta = 3.0 * cp.alpha, 2.0 * cp.beta, cp.gamma, cp.delta
    a = [min(max(float(v), lo[k]), hi[k]) for k, v in enumerate(start_rad)]
    tol, cap, max_step = options.tolerance_mm, options.max_iterations, options.max_step_rad

    def plane_goal(abd: float) -> tuple[float, float, float]:
        th0 = sign * abd
        c, s_ = math.cos(th0), math.sin(th0)
        return c * gx + s_ * gy, gz, -s_ * gx + c * gy  # reach, height, out of plane

    def chain(q1: float, q2: float, q3: float) -> tuple[float, float, float, float, float, float]:
        """Joint 2, joint 3 and tip in the flexion plane (joint 1 is the origin)."""
        p2 = q1 + q2
        x1, y1 = L1 * math.cos(q1), L1 * math.sin(q1)
        x2, y2 = x1 + L2 * math.cos(p2), y1 + L2 * math.sin(p2)
        p3 = p2 + q3
        return x1, y1, x2, y2, x2 + L3 * math.cos(p3), y2 + L3 * math.sin(p3)

    rg, hg, og = plane_goal(a[0])
    og2 = og * og
    x1, y1, x2, y2, tx, ty = chain(a[1], a[2], a[3])
    best = math.sqrt((tx - rg) ** 2 + (ty - hg) ** 2 + og2)
    it = 0
    while it < cap and best > tol:
        it += 1
        w = _weights(a3, b2, gam, delta, a[2])
        for j in (3, 2, 1):
            px, py = ((x2, y2), (x1, y1), (0.0, 0.0))[3 - j]
            ex, ey = tx - px, ty - py
            Gx, Gy = rg - px, hg - py
            step = max_step * w[j - 1]
            turn = math.atan2(ex * Gy - ey * Gx, ex * Gx + ey * Gy)
            turn = -step if turn < -step else (step if turn > step else turn)
            old = a[j]
            new = min(max(old + turn, lo[j]), hi[j])
            if new == old:
                continue
            a[j] = new
            c = chain(a[1], a[2], a[3])
            d = math.sqrt((c[4] - rg) ** 2 + (c[5] - hg) ** 2 + og2)
            if d > best:
                a[j] = old  # undo a turn that made things worse
            else:
                best = d
                x1, y1, x2, y2, tx, ty = c
        if options.solve_abduction and abs(tx) > 1e-6:
            th0 = sign * a[0]
            turn = (math.atan2(gy, gx) if tx > 0 else math.atan2(-gy, -gx)) - th0
            turn = (turn + math.pi) % (2.0 * math.pi) - math.pi
            old = a[0]
            a[0] = min(max(old + sign * turn, lo[0]), hi[0])
            nrg, nhg, nog = plane_goal(a[0])
            d = math.sqrt((tx - nrg) ** 2 + (ty - nhg) ** 2 + nog * nog)
            if d > best:
                a[0] = old
            else:
                best = d
                rg, hg, og = nrg, nhg, nog
                og2 = og * og
    return IKResult(angles_rad=np.array(a), residual_mm=best, iterations=it, converged=best <= tol)
