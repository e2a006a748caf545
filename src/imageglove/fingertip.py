"""Fingertip 3D from one camera ray and the digit's fingertip trajectory (thesis §4.3, §4.5).

A cap's image centroid defines a ray ``L(t) = C + t·e`` (eq. 4.2) in the palm frame. Under
the digit's couplings its tip moves on one curve r(θ2) (eq. 4.6), approximated by line
segments ``P + s·d, 0 ≤ s ≤ 1`` (eq. 4.7). The fingertip is the point of the ray nearest the
curve (eqs. 4.11–4.14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imageglove.geometry import ray_in_frame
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


def digit_trajectory(
    digit: DigitModel, *, samples: int = 48, abduction_rad: float = 0.0
) -> Trajectory:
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


def ray_in_palm(T_camera_palm: np.ndarray, ray_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre C and unit ray direction e in the palm frame (eq. 4.2;
    ``geometry.ray_in_frame``).

    Parameters
    ----------
    T_camera_palm : (4, 4) float64, mm
    ray_camera : (3,) or (N, 3) float64, unit, camera frame

    Returns
    -------
    C : (3,) mm, palm frame
    e : (3,) or (N, 3) unit, palm frame
    """
    return ray_in_frame(T_camera_palm, ray_camera)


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
    (the open hand's worst frames most of all).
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
    return RayHit(
        point_palm=Q[k],
        trajectory_point_palm=R[k],
        gap_mm=float(gaps[k]),
        theta2_rad=theta2,
        t_mm=float(t[k] * np.sqrt(ee)),
        segment=k,
    )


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
class _Segments:
    """A profile's (M-1,) per-segment constants for ``surface_hits``."""

    r0: np.ndarray
    z0: np.ndarray
    dr: np.ndarray
    dz: np.ndarray
    cone: np.ndarray
    dz_safe: np.ndarray
    slope: np.ndarray
    index: np.ndarray
    flat: np.ndarray


@dataclass(frozen=True)
class Profile:
    """A digit's coupled tip in its flexion plane: ``reach_mm``, ``height_mm`` (M,) and
    ``theta2_rad`` (M,), for abduction zero."""

    theta2_rad: np.ndarray
    reach_mm: np.ndarray
    height_mm: np.ndarray
    _segments: _Segments = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # computed once per profile rather than once per ray
        r, z = np.asarray(self.reach_mm, float), np.asarray(self.height_mm, float)
        dr, dz = np.diff(r), np.diff(z)
        cone = np.abs(dz) > 1e-9
        dz_safe = np.where(cone, dz, 1.0)
        object.__setattr__(
            self,
            "_segments",
            _Segments(
                r[:-1],
                z[:-1],
                dr,
                dz,
                cone,
                dz_safe,
                np.where(cone, dr / dz_safe, 0.0),
                np.arange(r.size - 1),
                np.flatnonzero(~cone),
            ),
        )


def digit_profile(digit: DigitModel, *, samples: int = 64) -> Profile:
    lo, hi = digit.limits_rad[2]
    theta2 = np.linspace(lo, hi, samples)
    angles = digit.clamp(digit.coupled_angles(theta2, 0.0))
    p = digit.joint_points_base(angles)[:, 3, :]
    return Profile(theta2, p[:, 0].copy(), p[:, 2].copy())


@dataclass(frozen=True)
class ProfileSet:
    """Several digits' profiles (one segment count) with their segment constants stacked
    (D, M-1), so that one ray per digit meets its own surface in one vectorised pass
    (``surface_hits_each``): a tracker finds all five digits' intersections at once."""

    profiles: tuple[Profile, ...]
    _segments: _Segments = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        sizes = {p.theta2_rad.size for p in self.profiles}
        if len(sizes) != 1:
            raise ValueError(f"ProfileSet: profiles of one size only, not {sorted(sizes)}")
        segs = [p._segments for p in self.profiles]
        stacked = {
            f: np.stack([getattr(sg, f) for sg in segs])
            for f in ("r0", "z0", "dr", "dz", "cone", "dz_safe", "slope")
        }
        object.__setattr__(
            self,
            "_segments",
            _Segments(**stacked, index=segs[0].index, flat=np.empty(0, dtype=np.intp)),
        )


def surface_hits(c: np.ndarray, e: np.ndarray, profile: Profile) -> list[SurfaceHit]:
    """Every intersection of the ray ``c + t·e`` (base frame, t > 0) with the surface.

    Parameters
    ----------
    c : (3,) mm, base frame; the camera centre
    e : (3,) unit, base frame; the ray direction
    profile : the digit's coupled-tip profile
    """
    return _hits_each(np.reshape(c, (1, 3)), np.reshape(e, (1, 3)), (profile,), profile._segments)[
        0
    ]


def surface_hits_each(c: np.ndarray, e: np.ndarray, profiles: ProfileSet) -> list[list[SurfaceHit]]:
    """``surface_hits`` for D digits at once: ray d (rows of ``c``, ``e``: (D, 3), each in
    its digit's base frame) against ``profiles.profiles[d]``. A row of NaN has no hits
    (a digit whose cap was not seen)."""
    return _hits_each(c, e, profiles.profiles, profiles._segments)


def _hits_each(
    c: np.ndarray, e: np.ndarray, profiles: tuple[Profile, ...], seg_: _Segments
) -> list[list[SurfaceHit]]:
    # seg_'s arrays are (M-1,) for one profile or (D, M-1) stacked; rays are (D, 3)
    r0, z0 = seg_.r0, seg_.z0
    cone, dz_safe, m = seg_.cone, seg_.dz_safe, seg_.slope
    c0, c1, c2 = c[:, 0:1], c[:, 1:2], c[:, 2:3]
    e0, e1, e2 = e[:, 0:1], e[:, 1:2], e[:, 2:3]
    A = c0 * c0 + c1 * c1
    B = c0 * e0 + c1 * e1
    Cq = e0 * e0 + e1 * e1
    # cone segments: reach on the segment's line as a function of height, squared
    a0 = r0 + m * (c2 - z0)
    a1 = m * e2
    qa = Cq - a1 * a1
    qb = 2.0 * (B - a0 * a1)
    qc = A - a0 * a0
    disc = qb * qb - 4.0 * qa * qc
    ok = cone & (disc >= 0.0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    linear = np.abs(qa) < 1e-12
    qa_safe = np.where(linear, 1.0, qa)
    qb_safe = np.where(np.abs(qb) > 1e-12, qb, np.inf)
    roots = np.stack(
        [
            np.where(linear, -qc / qb_safe, (-qb - sq) / (2 * qa_safe)),
            np.where(linear, np.nan, (-qb + sq) / (2 * qa_safe)),
        ]
    )
    s_all = (c2 + roots * e2 - z0) / dz_safe
    valid = ok & (roots > 0.0) & (s_all >= -1e-9) & (s_all <= 1.0 + 1e-9)
    hits: list[list[SurfaceHit]] = [[] for _ in profiles]
    # in (root, digit, segment) order: per digit, every segment's first root, then second
    _, rows, segs = np.nonzero(valid)
    for t, sv, d, k in zip(
        roots[valid].tolist(), s_all[valid].tolist(), rows.tolist(), segs.tolist(), strict=True
    ):
        sd = profiles[d]._segments
        hits[d].append(_hit(c[d], e[d], t, min(max(sv, 0.0), 1.0), k, profiles[d], sd.dr, sd.dz))
    # flat segments (constant height): the plane z = z0 and a reach interval
    for d, profile in enumerate(profiles):
        sd, cd, ed = profile._segments, c[d], e[d]
        for k in sd.flat:
            if abs(ed[2]) < 1e-12 or abs(sd.dr[k]) < 1e-12:
                continue
            t = (sd.z0[k] - cd[2]) / ed[2]
            if not t > 0.0:
                continue
            rho = np.hypot(cd[0] + t * ed[0], cd[1] + t * ed[1])
            for reach in (rho, -rho):
                sv = (reach - sd.r0[k]) / sd.dr[k]
                if 0.0 <= sv <= 1.0:
                    hits[d].append(_hit(cd, ed, t, float(sv), int(k), profile, sd.dr, sd.dz))
    return hits


def _hit(
    c: np.ndarray,
    e: np.ndarray,
    t: float,
    s: float,
    k: int,
    profile: Profile,
    dr: np.ndarray,
    dz: np.ndarray,
) -> SurfaceHit:
    # scalar arithmetic: this runs for every intersection of every digit in every frame
    ex, ey, ez = float(e[0]), float(e[1]), float(e[2])
    px, py, pz = float(c[0]) + t * ex, float(c[1]) + t * ey, float(c[2]) + t * ez
    drk, dzk = float(dr[k]), float(dz[k])
    reach = float(profile.reach_mm[k]) + s * drk
    sgn = 1.0 if reach >= 0 else -1.0
    theta0 = math.atan2(sgn * py, sgn * px)
    # crossing angle in the (reach, height) half-plane: the ray's local direction there is
    # (d rho/dt, e_z); the profile's is (dr, dz)
    rho = math.hypot(px, py)
    u0 = sgn * (px * ex + py * ey) / rho if rho > 1e-9 else 0.0
    nu, nv = math.hypot(u0, ez), math.hypot(drk, dzk)
    crossing = abs(u0 * dzk - ez * drk) / (nu * nv) if nu * nv > 0 else 0.0
    th = profile.theta2_rad
    theta2 = float(th[k]) + s * (float(th[k + 1]) - float(th[k]))
    return SurfaceHit(theta0, theta2, np.array([px, py, pz]), float(t), crossing)


def nearest_surface_point(
    c: np.ndarray, e: np.ndarray, profile: Profile, theta0_range: tuple[float, float]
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


@dataclass(frozen=True)
class SurfaceEstimate:
    """A digit's coupled pose from one ray (the full method).

    ``angles_rad`` (4,) anatomical chain order, on the couplings; ``gap_mm`` 0 when the ray
    meets the surface, else the miss distance; ``geometry`` in [0, 1], low when the ray
    grazes the surface (depth along the ray poorly determined) or two solutions compete;
    ``solutions`` how many intersections there were.
    """

    angles_rad: np.ndarray
    gap_mm: float
    geometry: float
    solutions: int


#: Near a fold two intersections a few degrees apart explain the pixel equally (a relaxed
#: open finger at PIP 10° and its mirror at 20°); this much cost per radian of flexion tips
#: the choice toward the more open finger. Chosen on rendered sets of the four
#: experiments: it removes the open hand's mirror-branch errors and leaves fist and
#: scissors as they were (with ``estimators.full.VELOCITY_GUESS_GAIN`` 0.5).
OPEN_PRIOR = 0.3

#: Crossing sine at and above which a ray–surface intersection counts as well conditioned.
GOOD_CROSSING = 0.25
#: Two intersections whose (abduction, θ2) are closer than this (radians, summed) are the
#: same solution seen twice at a segment joint.
SAME_SOLUTION_RAD = math.radians(1.0)
#: Abduction outside its limits by less than this still counts (then clamped).
ABDUCTION_SLACK_RAD = math.radians(3.0)


def _coupled_tip_base(
    L: tuple[float, float, float], cp: tuple[float, float, float, float], th0: float, th2: float
) -> tuple[float, float, float]:
    """Tip in the base frame on the couplings (scalar eq. 4.3 with eqs. 4.4–4.5)."""
    a, b, g, dl = cp
    t1 = ((a * th2 + b) * th2 + g) * th2
    p2 = t1 + th2
    p3 = p2 + dl * th2
    reach = L[0] * math.cos(t1) + L[1] * math.cos(p2) + L[2] * math.cos(p3)
    height = L[0] * math.sin(t1) + L[1] * math.sin(p2) + L[2] * math.sin(p3)
    return math.cos(th0) * reach, math.sin(th0) * reach, height


def refine_on_surface(
    digit: DigitModel,
    c: np.ndarray,
    e: np.ndarray,
    theta0_rad: float,
    theta2_rad: float,
    *,
    iterations: int = 6,
) -> tuple[float, float, float]:
    """Gauss–Newton from (θ0, θ2) to the surface point nearest the ray, on the smooth
    surface (not the polyline): exact where a grazing ray slips between the chords, and
    local, so started from the previous frame it stays on that frame's branch.

    Parameters
    ----------
    c, e : (3,) the ray in the base frame (``e`` unit)
    theta0_rad, theta2_rad : the start (DH abduction, second flexion)

    Returns
    -------
    (theta0_rad, theta2_rad, distance_mm), both within their joint limits
    """
    L = (float(digit.lengths_mm[0]), float(digit.lengths_mm[1]), float(digit.lengths_mm[2]))
    cpl = digit.coupling
    cp = (cpl.alpha, cpl.beta, cpl.gamma, cpl.delta)
    lo2, hi2 = float(digit.limits_rad[2, 0]), float(digit.limits_rad[2, 1])
    a_lo, a_hi = sorted(digit.abduction_sign * float(v) for v in digit.limits_rad[0])
    cx, cy, cz = (float(v) for v in c)
    ex, ey, ez = (float(v) for v in e)

    def residual(t0: float, t2: float) -> tuple[float, float, float]:
        x, y, z = _coupled_tip_base(L, cp, t0, t2)
        dx, dy, dz = x - cx, y - cy, z - cz
        k = dx * ex + dy * ey + dz * ez
        return dx - k * ex, dy - k * ey, dz - k * ez

    t0, t2 = min(max(float(theta0_rad), a_lo), a_hi), min(max(float(theta2_rad), lo2), hi2)
    r = residual(t0, t2)
    h = 1e-4
    for _ in range(iterations):
        ra, rb = residual(t0 + h, t2), residual(t0, t2 + h)
        j0 = [(ra[i] - r[i]) / h for i in range(3)]
        j2 = [(rb[i] - r[i]) / h for i in range(3)]
        a11 = sum(v * v for v in j0) + 1e-9
        a22 = sum(v * v for v in j2) + 1e-9
        a12 = sum(j0[i] * j2[i] for i in range(3))
        g0 = sum(j0[i] * r[i] for i in range(3))
        g2 = sum(j2[i] * r[i] for i in range(3))
        det = a11 * a22 - a12 * a12
        d0 = -(a22 * g0 - a12 * g2) / det
        d2 = -(a11 * g2 - a12 * g0) / det
        step = math.hypot(d0, d2)
        if step > 0.2:  # keep each step local (radians)
            d0, d2 = d0 * 0.2 / step, d2 * 0.2 / step
        n0, n2 = min(max(t0 + d0, a_lo), a_hi), min(max(t2 + d2, lo2), hi2)
        rn = residual(n0, n2)
        if rn[0] ** 2 + rn[1] ** 2 + rn[2] ** 2 >= r[0] ** 2 + r[1] ** 2 + r[2] ** 2:
            break
        t0, t2, r = n0, n2, rn
        if step < 1e-7:
            break
    return t0, t2, math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)


#: Where the polyline has no intersection, a local refinement from the previous pose that
#: meets the ray within this (mm) is taken before a global search.
LOCAL_FIT_MM = 0.5


def estimate_on_surface(
    digit: DigitModel,
    profile: Profile,
    C_palm: np.ndarray,
    e_palm: np.ndarray,
    previous_rad: np.ndarray,
    *,
    start_rad: np.ndarray | None = None,
    hits: list[SurfaceHit] | None = None,
) -> SurfaceEstimate:
    """Abduction and θ2 from the ray's intersection with the coupled-tip surface; the
    other two joints follow from the couplings (closed form along the trajectory
    parameters — no iterative IK).

    Parameters
    ----------
    digit, profile : the digit and its ``digit_profile``
    C_palm, e_palm : (3,) the ray in the palm frame (``ray_in_palm``)
    previous_rad : (4,) the last estimate; of several intersections the nearest wins
    start_rad : (4,) where the local fit starts when the ray meets no intersection
        (default ``previous_rad``): along a ray that misses the surface the fit barely
        moves from its start, so a start that drifts makes the estimate drift
    hits : the ray's ``surface_hits`` when they were found already (a tracker finds every
        digit's at once, ``surface_hits_each``)

    Notes
    -----
    Two intersections are common (the cap of an extended finger and of a curled one can
    project to one pixel); continuity with the previous frame chooses, and when the
    runner-up is close in the (abduction, θ2) sense as well as in the image the geometry
    score drops.
    """
    T = digit.T_palm_base
    R = T[:3, :3]
    c = R.T @ (C_palm - T[:3, 3])
    e = R.T @ e_palm
    sign = digit.abduction_sign
    lo, hi = digit.limits_rad[0]
    if hits is None:
        hits = surface_hits(c, e, profile)
    hits = [
        h
        for h in hits
        if lo - ABDUCTION_SLACK_RAD <= sign * h.theta0_rad <= hi + ABDUCTION_SLACK_RAD
    ]
    prev_abd, prev_t2 = float(previous_rad[0]), float(previous_rad[2])
    if hits:  # the intersection nearest the previous pose
        cost = np.array(
            [
                abs(sign * h.theta0_rad - prev_abd)
                + abs(h.theta2_rad - prev_t2)
                + OPEN_PRIOR * h.theta2_rad
                for h in hits
            ]
        )
        order = np.argsort(cost)
        best = hits[int(order[0])]
        distinct = [hits[int(order[0])]]
        for k in order[1:]:
            h = hits[int(k)]
            if all(
                abs(h.theta0_rad - d.theta0_rad) + abs(h.theta2_rad - d.theta2_rad)
                > SAME_SOLUTION_RAD
                for d in distinct
            ):
                distinct.append(h)
        geometry = min(1.0, best.crossing / GOOD_CROSSING)
        if len(distinct) > 1:
            runner = distinct[1]
            margin = (
                abs(sign * runner.theta0_rad - prev_abd) + abs(runner.theta2_rad - prev_t2)
            ) - float(cost[order[0]])
            geometry *= min(1.0, 0.5 + margin / math.radians(20.0))
        # not polished on the smooth surface: along a grazing ray that drifts the depth
        abd, t2, gap, n = sign * best.theta0_rad, best.theta2_rad, 0.0, len(distinct)
    else:  # a grazing ray slipped between the chords, or the model cannot meet it
        start = previous_rad if start_rad is None else start_rad
        l0, l2, lgap = refine_on_surface(digit, c, e, sign * float(start[0]), float(start[2]))
        if lgap <= LOCAL_FIT_MM:
            th0, t2, gap = l0, l2, lgap
        else:
            th0, t2, _ = nearest_surface_point(
                c, e, profile, (sign * lo, sign * hi) if sign > 0 else (sign * hi, sign * lo)
            )
            th0, t2, gap = refine_on_surface(digit, c, e, th0, t2)
        abd, geometry, n = sign * th0, 0.5, 0
    angles = digit.clamp(digit.coupled_angles(np.array([t2]), abd)[0])
    return SurfaceEstimate(angles, float(gap), float(geometry), n)
