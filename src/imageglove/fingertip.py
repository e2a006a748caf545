"""Fingertip 3D from one camera ray and the digit's fingertip trajectory (thesis §4.3, §4.5).

A cap's image centroid defines a ray ``L(t) = C + t·e`` (eq. 4.2) in the palm frame. Under
the digit's couplings its tip moves on one curve r(θ2) (eq. 4.6), approximated by line
segments ``P + s·d, 0 ≤ s ≤ 1`` (eq. 4.7). The fingertip is the point of the ray nearest the
curve (eqs. 4.11–4.14).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    # per-segment constants of eqs. 4.11-4.14, computed once per trajectory
    segment_vectors: np.ndarray = field(init=False, repr=False, compare=False)
    segment_lengths_sq: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.theta2_rad, dtype=np.float64)
        p = np.asarray(self.points_palm, dtype=np.float64)
        if t.ndim != 1 or p.shape != (t.size, 3) or t.size < 2:
            raise ValueError("a trajectory needs M >= 2 angles and (M, 3) points")
        d = np.diff(p, axis=0)
        dd = np.einsum("ij,ij->i", d, d)
        for a in (t, p, d, dd):
            a.setflags(write=False)
        object.__setattr__(self, "theta2_rad", t)
        object.__setattr__(self, "points_palm", p)
        object.__setattr__(self, "segment_vectors", d)
        object.__setattr__(self, "segment_lengths_sq", dd)

    @property
    def starts(self) -> np.ndarray:
        """(M-1, 3) mm: each segment's start P."""
        return self.points_palm[:-1]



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

    Notes
    -----
    Where the ray meets the curve twice, the global minimum decides, as in the thesis.
    Preferring the crossing nearest the previous frame's θ2 (plain or constant-velocity,
    at weights of 10–60 mm per radian) was tried and made the bench worse: once a
    partly hidden cap pushes the choice onto the wrong crossing, continuity keeps it there
    (open hand p95 fingertip error 1.4 → 33 mm).
    """
    P = traj.starts
    d = traj.segment_vectors
    CP = P - C
    ee = float(e @ e)
    dd = traj.segment_lengths_sq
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


# ------------------------------------------------------------------ beyond the thesis
#
# With abduction free, the coupled tip sweeps a surface of revolution about the base's z
# axis: the trajectory's profile (reach(θ2), height(θ2)) turned through the abduction
# angle. Each profile segment sweeps a cone frustum; a ray meets a cone in a quadratic.


@dataclass(frozen=True)
class SurfaceHit:
    """One intersection of a ray with a digit's coupled-tip surface.

    ``theta0_rad`` the DH abduction angle (anatomical = θ0 · abduction_sign);
    ``theta2_rad`` the second flexion; ``point_base`` (3,) mm, base frame; ``t_mm`` along
    the ray; ``crossing`` the sine of the angle between the ray's and the profile's
    directions in the (reach, height) half-plane (near 0: grazing, poorly determined).
    """

    theta0_rad: float
    theta2_rad: float
    point_base: np.ndarray
    t_mm: float
    crossing: float


@dataclass(frozen=True)
class Profile:
    """A digit's coupled tip in its flexion plane: ``reach_mm``, ``height_mm`` (M,) and
    ``theta2_rad`` (M,), for abduction zero."""

    theta2_rad: np.ndarray
    reach_mm: np.ndarray
    height_mm: np.ndarray


def digit_profile(digit: DigitModel, *, samples: int = 64) -> Profile:
    lo, hi = digit.limits_rad[2]
    theta2 = np.linspace(lo, hi, samples)
    angles = digit.clamp(digit.coupled_angles(theta2, 0.0))
    p = digit.joint_points_base(angles)[:, 3, :]
    return Profile(theta2, p[:, 0].copy(), p[:, 2].copy())


def surface_hits(c: np.ndarray, e: np.ndarray, profile: Profile) -> list[SurfaceHit]:
    """Every intersection of the ray ``c + t·e`` (base frame, t > 0) with the surface.

    Parameters
    ----------
    c : (3,) mm, base frame; the camera centre
    e : (3,) unit, base frame; the ray direction
    profile : the digit's coupled-tip profile
    """
    r0, z0 = profile.reach_mm[:-1], profile.height_mm[:-1]
    dr, dz = np.diff(profile.reach_mm), np.diff(profile.height_mm)
    A = c[0] ** 2 + c[1] ** 2
    B = c[0] * e[0] + c[1] * e[1]
    Cq = e[0] ** 2 + e[1] ** 2
    cone = np.abs(dz) > 1e-9
    dz_safe = np.where(cone, dz, 1.0)
    # cone segments: reach on the segment's line as a function of height, squared
    m = np.where(cone, dr / dz_safe, 0.0)
    a0 = r0 + m * (c[2] - z0)
    a1 = m * e[2]
    qa = Cq - a1 * a1
    qb = 2.0 * (B - a0 * a1)
    qc = A - a0 * a0
    disc = qb * qb - 4.0 * qa * qc
    ok = cone & (disc >= 0.0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    linear = np.abs(qa) < 1e-12
    qa_safe = np.where(linear, 1.0, qa)
    qb_safe = np.where(np.abs(qb) > 1e-12, qb, np.inf)
    roots = np.stack([np.where(linear, -qc / qb_safe, (-qb - sq) / (2 * qa_safe)),
                      np.where(linear, np.nan, (-qb + sq) / (2 * qa_safe))])
    seg = np.broadcast_to(np.arange(r0.size), roots.shape)
    s_all = (c[2] + roots * e[2] - z0) / dz_safe
    valid = (ok & (roots > 0.0) & (s_all >= -1e-9) & (s_all <= 1.0 + 1e-9))
    hits = [_hit(c, e, float(t), float(np.clip(sv, 0.0, 1.0)), int(k), profile, dr, dz)
            for t, sv, k in zip(roots[valid], s_all[valid], seg[valid], strict=True)]
    # flat segments (constant height): the plane z = z0 and a reach interval
    for k in np.flatnonzero(~cone):
        if abs(e[2]) < 1e-12 or abs(dr[k]) < 1e-12:
            continue
        t = (z0[k] - c[2]) / e[2]
        if t <= 0.0:
            continue
        rho = np.hypot(c[0] + t * e[0], c[1] + t * e[1])
        for reach in (rho, -rho):
            sv = (reach - r0[k]) / dr[k]
            if 0.0 <= sv <= 1.0:
                hits.append(_hit(c, e, t, float(sv), int(k), profile, dr, dz))
    return hits


def _hit(c: np.ndarray, e: np.ndarray, t: float, s: float, k: int, profile: Profile,
         dr: np.ndarray, dz: np.ndarray) -> SurfaceHit:
    p = c + t * e
    reach = profile.reach_mm[k] + s * dr[k]
    theta0 = float(np.arctan2(p[1], p[0])) if reach >= 0 else float(np.arctan2(-p[1], -p[0]))
    # crossing angle in the (reach, height) half-plane: the ray's local direction there is
    # (d rho/dt, e_z); the profile's is (dr, dz)
    rho = float(np.hypot(p[0], p[1]))
    drho = float((p[0] * e[0] + p[1] * e[1]) / rho) if rho > 1e-9 else 0.0
    sgn = 1.0 if reach >= 0 else -1.0
    u = np.array([sgn * drho, e[2]])
    v = np.array([dr[k], dz[k]])
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    crossing = float(abs(u[0] * v[1] - u[1] * v[0]) / (nu * nv)) if nu * nv > 0 else 0.0
    th = profile.theta2_rad
    return SurfaceHit(theta0, float(th[k] + s * (th[k + 1] - th[k])), p, float(t), crossing)


def nearest_surface_point(c: np.ndarray, e: np.ndarray, profile: Profile,
                          theta0_range: tuple[float, float]
                          ) -> tuple[float, float, float]:
    """Where the ray misses the surface: the (θ0, θ2) whose tip is nearest the ray.

    Returns ``(theta0_rad, theta2_rad, gap_mm)``; θ0 is limited to ``theta0_range``.
    """
    th0 = np.linspace(theta0_range[0], theta0_range[1], 41)
    c0, s0 = np.cos(th0)[:, None], np.sin(th0)[:, None]
    heights = np.broadcast_to(profile.height_mm, (th0.size, profile.height_mm.size))
    pts = np.stack([c0 * profile.reach_mm, s0 * profile.reach_mm, heights], axis=-1)
    rel = pts - c
    t = np.clip(rel @ e, 0.0, None)
    d = np.linalg.norm(rel - t[..., None] * e, axis=-1)
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(th0[i]), float(profile.theta2_rad[j]), float(d[i, j])
