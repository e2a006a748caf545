"""Inverse kinematics: Cyclic Coordinate Descent (Welman 1993) as in thesis §4.6.

From the last joint to the root, each joint turns so the tip-from-joint vector points at the
goal; the turn is clamped to the joint's range and to a per-joint damping step; a turn that
leaves the tip farther from the goal is undone. Sweeps repeat until the tip is within
tolerance or an iteration cap is hit. The start is the previous frame's pose (warm start).

The three flexion axes of a digit are parallel, so with the abduction fixed the chain is
planar: the solver works in the digit's flexion plane with scalar arithmetic (a few
microseconds per sweep), and optionally turns the abduction joint about ``z_base`` too.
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
    """``max_iterations`` sweeps; ``tolerance_mm`` stop distance; ``max_step_rad`` the
    largest turn of one joint in one visit before damping weights; ``solve_abduction``
    lets the root joint move (the thesis keeps it fixed).

    The small default step is what makes the damping work: with every joint's turn capped
    in proportion to the coupling's slopes, a warm-started sweep moves the joints together
    along the S-curve. With a 25° cap the first joint visited (DIP) takes most of the motion
    and the finger drifts off the coupled pose (measured on a closing index finger: DIP
    median error 15° at a 25° cap, 5.6° at 1°).
    """

    max_iterations: int = 60
    tolerance_mm: float = 0.05
    max_step_rad: float = math.radians(1.0)
    solve_abduction: bool = False


def damping_weights(digit: DigitModel, theta2_rad: float) -> tuple[float, float, float]:
    """Per-flexion-joint step weights from the coupling's local slopes (thesis §4.6).

    MCP moves at most ``slope(θ2)`` and DIP at most ``δ`` per unit of PIP motion, so CCD's
    steps follow the S-curve instead of whichever joint happens to be visited first.
    """
    slope = max(float(digit.coupling.flexion1_slope(theta2_rad)), 0.05)
    w = (slope, 1.0, max(digit.coupling.delta, 0.05))
    m = max(w)
    return w[0] / m, w[1] / m, w[2] / m


def _planar_points(L: np.ndarray, a1: float, a2: float, a3: float
                   ) -> tuple[tuple[float, float], ...]:
    """Joint 1, joint 2, joint 3 and tip in the flexion plane (reach, height)."""
    p1 = a1
    p2 = a1 + a2
    p3 = p2 + a3
    x1, y1 = L[0] * math.cos(p1), L[0] * math.sin(p1)
    x2, y2 = x1 + L[1] * math.cos(p2), y1 + L[1] * math.sin(p2)
    x3, y3 = x2 + L[2] * math.cos(p3), y2 + L[2] * math.sin(p3)
    return (0.0, 0.0), (x1, y1), (x2, y2), (x3, y3)


def solve_ccd(digit: DigitModel, goal_palm: np.ndarray, start_rad: np.ndarray, *,
              options: CCDOptions = CCDOptions()) -> IKResult:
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
    lim = digit.limits_rad
    L = digit.lengths_mm
    sign = digit.abduction_sign
    a = [float(v) for v in digit.clamp(np.asarray(start_rad, dtype=np.float64))]

    def plane_goal(abd: float) -> tuple[float, float, float]:
        th0 = sign * abd
        c, s = math.cos(th0), math.sin(th0)
        return c * gx + s * gy, gz, -s * gx + c * gy  # reach, height, out of plane

    def distance(angles: list[float]) -> float:
        rg, hg, og = plane_goal(angles[0])
        tx, ty = _planar_points(L, angles[1], angles[2], angles[3])[3]
        return math.sqrt((tx - rg) ** 2 + (ty - hg) ** 2 + og * og)

    best = distance(a)
    it = 0
    while it < options.max_iterations and best > options.tolerance_mm:
        it += 1
        steps = [options.max_step_rad * wi for wi in damping_weights(digit, a[2])]
        for j in (3, 2, 1):
            rg, hg, _ = plane_goal(a[0])
            pts = _planar_points(L, a[1], a[2], a[3])
            px, py = pts[j - 1]
            ex, ey = pts[3][0] - px, pts[3][1] - py
            Gx, Gy = rg - px, hg - py
            turn = math.atan2(ex * Gy - ey * Gx, ex * Gx + ey * Gy)
            turn = max(-steps[j - 1], min(steps[j - 1], turn))
            old = a[j]
            a[j] = min(max(old + turn, lim[j, 0]), lim[j, 1])
            d = distance(a)
            if d > best:
                a[j] = old  # undo a turn that made things worse
            else:
                best = d
        if options.solve_abduction:
            tip_reach = _planar_points(L, a[1], a[2], a[3])[3][0]
            if abs(tip_reach) > 1e-6:
                th0 = sign * a[0]
                turn = math.atan2(gy, gx) - th0 if tip_reach > 0 else math.atan2(-gy, -gx) - th0
                turn = (turn + math.pi) % (2.0 * math.pi) - math.pi
                old = a[0]
                a[0] = min(max(old + sign * turn, lim[0, 0]), lim[0, 1])
                d = distance(a)
                if d > best:
                    a[0] = old
                else:
                    best = d
    return IKResult(angles_rad=np.array(a), residual_mm=best, iterations=it,
                    converged=best <= options.tolerance_mm)
