"""Fingertip 3D from one camera ray and the digit's fingertip trajectory (thesis §4.3, §4.5).

A cap's image centroid defines a ray ``L(t) = C + t·e`` (eq. 4.2) in the palm frame. Under
the digit's couplings its tip moves on one curve r(θ2) (eq. 4.6), approximated by line
segments ``P + s·d, 0 ≤ s ≤ 1`` (eq. 4.7). The fingertip is the point of the ray nearest the
curve (eqs. 4.11–4.14).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imageglove.hand import DigitModel


@dataclass(frozen=True)
class Trajectory:
    """A digit's fingertip trajectory as a polyline in the palm frame.

    Parameters
    ----------
    theta2_rad : (M,) float64, radians; the second flexion angle at each vertex, increasing
    points_palm : (M, 3) float64, mm, palm frame; the tip at each vertex
    """

    theta2_rad: np.ndarray
    points_palm: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.theta2_rad, dtype=np.float64)
        p = np.asarray(self.points_palm, dtype=np.float64)
        if t.ndim != 1 or p.shape != (t.size, 3) or t.size < 2:
            raise ValueError("a trajectory needs M >= 2 angles and (M, 3) points")
        for a in (t, p):
            a.setflags(write=False)
        object.__setattr__(self, "theta2_rad", t)
        object.__setattr__(self, "points_palm", p)

    @property
    def starts(self) -> np.ndarray:
        return self.points_palm[:-1]

    @property
    def directions(self) -> np.ndarray:
        return np.diff(self.points_palm, axis=0)


def digit_trajectory(digit: DigitModel, *, samples: int = 48,
                     abduction_rad: float = 0.0) -> Trajectory:
    """The coupled fingertip trajectory of ``digit`` with abduction fixed (thesis: the
    centre of its range, 0)."""
    theta2, tips = digit.trajectory_palm(samples, abduction_rad=abduction_rad)
    return Trajectory(theta2, tips)


@dataclass(frozen=True)
class RayHit:
    """The point of a ray nearest a trajectory.

    ``point_palm`` is Q on the ray (the thesis's fingertip F); ``trajectory_point_palm`` is R
    on the curve; ``gap_mm = |Q − R|`` says how well the ray meets the model; ``theta2_rad``
    is interpolated along the hit segment; ``t_mm`` is the distance along the ray.
    """

    point_palm: np.ndarray
    trajectory_point_palm: np.ndarray
    gap_mm: float
    theta2_rad: float
    t_mm: float
    segment: int


def ray_in_palm(T_camera_palm: np.ndarray, ray_camera: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre C and unit ray direction e in the palm frame (eq. 4.2).

    Parameters
    ----------
    T_camera_palm : (4, 4) float64, mm
    ray_camera : (3,) float64, unit, camera frame

    Returns
    -------
    C : (3,) mm, palm frame
    e : (3,) unit, palm frame
    """
    R = T_camera_palm[:3, :3]
    t = T_camera_palm[:3, 3]
    return -R.T @ t, R.T @ ray_camera


def nearest_on_trajectory(C: np.ndarray, e: np.ndarray, traj: Trajectory) -> RayHit:
    """Eqs. 4.11–4.14 over every segment at once; the hit with the smallest |QR| wins.

    Parameters
    ----------
    C : (3,) mm, palm frame; the ray's origin
    e : (3,) palm frame; the ray's direction (need not be unit)
    traj : the digit's trajectory
    """
    P = traj.starts
    d = traj.directions
    CP = P - C
    ee = float(e @ e)
    dd = np.einsum("ij,ij->i", d, d)
    ed = d @ e
    cpe = CP @ e
    cpd = np.einsum("ij,ij->i", CP, d)
    den = ee * dd - ed * ed
    ok = den > 1e-12 * ee * np.maximum(dd, 1e-12)
    safe = np.where(ok, den, 1.0)
    s = np.where(ok, (ed * cpe - ee * cpd) / safe, 0.0)  # eq. 4.12
    t = np.where(ok, (dd * cpe - ed * cpd) / safe, cpe / ee)  # eq. 4.11
    clamp = (s < 0.0) | (s > 1.0) | ~ok
    s = np.clip(s, 0.0, 1.0)
    R = P + s[:, None] * d
    # eq. 4.14: with R clamped to a segment end, the foot of the perpendicular on the ray
    t = np.where(clamp, ((R - C) @ e) / ee, t)
    Q = C + t[:, None] * e
    gaps = np.linalg.norm(Q - R, axis=1)
    k = int(np.argmin(gaps))
    th = traj.theta2_rad
    theta2 = float(th[k] + s[k] * (th[k + 1] - th[k]))
    return RayHit(point_palm=Q[k], trajectory_point_palm=R[k], gap_mm=float(gaps[k]),
                  theta2_rad=theta2, t_mm=float(t[k] * np.sqrt(ee)), segment=k)
