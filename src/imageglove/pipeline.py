"""One frame in, one hand pose out: the thesis pipeline (fig. 4.1).

camera frame → cap centroids (§4.1) + palm marker pose (§4.2) → a ray per cap in the palm
frame (§4.3) → fingertip 3D on the digit's trajectory (§4.5) → CCD inverse kinematics
(§4.6). ``Tracker`` is the thin stateful shell: it holds the detectors, the precomputed
trajectories and the previous frame's pose for warm starts.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from imageglove.camera import CameraModel
from imageglove.color import CapDetector, lut_for
from imageglove.errors import InputError
from imageglove.fingertip import (
    ProfileSet,
    SurfaceEstimate,
    Trajectory,
    digit_profile,
    digit_trajectory,
    estimate_on_surface,
    nearest_on_trajectory,
    ray_in_palm,
    surface_hits_each,
)
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS
from imageglove.ik import CCDOptions, solve_ccd
from imageglove.marker import MarkerDetector, MarkerPose
from imageglove.pose import DigitPose, DigitStatus, HandPose, PalmPose, PalmSource, PalmStatus
from imageglove.tracking import (
    BranchPredictor,
    BranchSettings,
    FilterSettings,
    GapPolicy,
    OneEuroFilter,
    PalmFilter,
)


class Method(str, Enum):
    """Which estimator turns rays into joint angles."""

    THESIS = "thesis"  # trajectory + CCD, abduction at mid-range, thumb fixed
    FULL = "full"  # ray ∩ coupled-tip surface: abduction and thumb, filtered over time


#: The thesis keeps the thumb rigid; this is the pose it is held in (degrees, chain order:
#: CM radial, CM palmar, MP, IP) — a relaxed thumb beside the index finger.
THESIS_THUMB_DEG = (20.0, 15.0, 10.0, 10.0)


@dataclass(frozen=True)
class TrackerOptions:
    """``method`` the estimator; ``ccd`` the IK settings; ``trajectory_samples`` vertices of
    each fingertip polyline; ``max_gap_mm`` ray-to-trajectory distance above which a digit
    is reported lost rather than snapped onto its curve; ``thumb_fixed_deg`` the thesis's
    rigid thumb. The full method only: ``filters`` (One Euro, ``tracking.FilterSettings``)
    and ``gaps`` (how long unseen digits and palm are ``predicted``, ``tracking.GapPolicy``).
    The thesis method is run as published: no filtering, no prediction."""

    method: Method = Method.FULL
    ccd: CCDOptions = field(default_factory=CCDOptions)
    trajectory_samples: int = 48
    max_gap_mm: float = 20.0
    thumb_fixed_deg: tuple[float, float, float, float] = THESIS_THUMB_DEG
    filters: FilterSettings = field(default_factory=FilterSettings)
    gaps: GapPolicy = field(default_factory=GapPolicy)


#: The share of last frame's angular velocity carried into where a local fit starts when
#: a ray meets no intersection (``Tracker._fit_start``). Which branch a finger took
#: through a fold is told by ``tracking.BranchPredictor`` instead (it replaced this guess
#: there: fingertip p95 8.2 → 7.2 mm on the bench's four experiments).
VELOCITY_GUESS_GAIN = 0.5

#: How far (mm at the hand's depth) a cap may be from where last frame's pose puts it:
#: a fingertip moving 1.5 m/s at 30 fps moves 50 mm a frame.
CAP_GATE_MM = 50.0

#: Slack around the hand's reachable tips when searching for caps: a cap's radius, plus
#: what couplings and joint limits do not capture of a real hand.
WORKSPACE_MARGIN_MM = 25.0


def hand_box(
    T_camera_palm: np.ndarray,
    workspace_palm: np.ndarray,
    camera: CameraModel,
    *,
    margin_mm: float = WORKSPACE_MARGIN_MM,
) -> tuple[int, int, int, int] | None:
    """The image box the hand can occupy at a palm pose: where caps are searched.

    Parameters
    ----------
    T_camera_palm : (4, 4) mm
    workspace_palm : (N, 3) mm, palm frame; ``hand_workspace_palm`` (or it scaled)
    camera : CameraModel
    margin_mm : the box grows by this much at the workspace's nearest depth

    Returns
    -------
    (x0, y0, x1, y1) pixels, clipped to the image (empty, ``x1 <= x0`` or ``y1 <= y0``,
    when the hand is out of view); None when part of the workspace could be behind the
    camera (less than 50 mm in front): then the whole image is the box.
    """
    p = workspace_palm @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
    z = p[:, 2]
    if np.any(z < 50.0):
        return None
    uv = camera.project(p)
    margin = camera.fx * margin_mm / float(np.min(z))
    lo = np.floor(uv.min(axis=0) - margin)
    hi = np.ceil(uv.max(axis=0) + margin) + 1
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(camera.width, int(hi[0])), min(camera.height, int(hi[1]))
    return x0, y0, x1, y1


def hand_workspace_palm(glove: GloveProfile, *, samples: int = 9) -> np.ndarray:
    """Tips and joints over each digit's whole range, (N, 3) mm, palm frame: the region
    where caps can appear once the palm's pose is known."""
    pts = []
    for d in glove.hand.digits:
        lim = d.limits_rad
        grids = [np.linspace(lo, hi, samples) for lo, hi in lim]
        mesh = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, 4)
        pts.append(d.joint_points_palm(mesh).reshape(-1, 3))
    allp = np.concatenate(pts)
    # a coarse hull is enough: keep the extreme points along many directions
    dirs = np.random.default_rng(0).normal(size=(64, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    idx = np.unique(np.argmax(allp @ dirs.T, axis=0))
    return allp[idx]


_NAN2 = np.full(2, np.nan)
_NAN43 = np.full((4, 3), np.nan)


def check_frame(frame_bgr: object, camera: CameraModel) -> np.ndarray:
    """The frame as a (H, W, 3) uint8 array, or an InputError saying what is wrong."""
    if not isinstance(frame_bgr, np.ndarray):
        raise InputError(f"a frame must be a NumPy array, got {type(frame_bgr).__name__}")
    if frame_bgr.dtype != np.uint8:
        raise InputError(f"a frame must be uint8 BGR, got dtype {frame_bgr.dtype}")
    expected = (camera.height, camera.width, 3)
    if frame_bgr.shape != expected:
        raise InputError(
            f"frame shape {frame_bgr.shape} does not match the camera "
            f"{expected}; use the camera file calibrated at this resolution"
        )
    return frame_bgr


class Tracker:
    """``Tracker(camera, glove).process(frame_bgr, timestamp_s) -> HandPose``.

    The thin stateful shell around the per-frame estimators: it holds the detectors, the
    precomputed trajectories and surfaces, the previous pose (warm starts, continuity, the
    cap search) and, for the full method, the filters and the time each digit and the palm
    were last seen.
    """

    def __init__(
        self, camera: CameraModel, glove: GloveProfile, *, options: TrackerOptions | None = None
    ) -> None:
        self.camera = camera
        self.glove = glove
        self.options = options or TrackerOptions()
        self._full = self.options.method is Method.FULL
        # the thesis detects the whole marker or nothing (ARToolKit); the full method also
        # checks every detection against the printed pattern and tracks it when covered
        self._marker = MarkerDetector(
            glove.marker, camera, params=glove.marker_params, track_partial=self._full
        )
        self._caps = CapDetector(lut_for(glove))
        self._workspace_palm = hand_workspace_palm(glove)
        self._trajectories: tuple[Trajectory, ...] = tuple(
            digit_trajectory(d, samples=self.options.trajectory_samples) for d in glove.hand.digits
        )
        self._profiles = ProfileSet(
            tuple(
                digit_profile(d, samples=self.options.trajectory_samples) for d in glove.hand.digits
            )
        )
        # each digit's base frame: a ray goes palm -> base for all five at once
        self._R_palm_base = np.stack([d.T_palm_base[:3, :3] for d in glove.hand.digits])
        self._t_palm_base = np.stack([d.T_palm_base[:3, 3] for d in glove.hand.digits])
        self._thumb = glove.hand.digit("thumb").clamp(
            np.radians(np.array(self.options.thumb_fixed_deg))
        )
        filters = self.options.filters
        self._palm_filter = PalmFilter(filters)
        self._angle_filters = [OneEuroFilter(filters.angles) for _ in DIGITS]
        self._branches = [BranchPredictor(BranchSettings()) for _ in DIGITS]
        self.reset()

    @property
    def marker_detector(self) -> MarkerDetector:
        """The palm-marker detector this tracker measures with (``calibrate.hand`` reads
        raw marker poses through it)."""
        return self._marker

    @property
    def cap_detector(self) -> CapDetector:
        """The cap detector this tracker measures with (``calibrate.hand`` reads raw cap
        centroids through it)."""
        return self._caps

    def reset(self) -> None:
        """Forget the past (warm starts start again from the open hand)."""
        self._frame_index = 0
        self._marker.reset()
        angles = np.zeros((5, 4))
        angles[0] = self._thumb
        self._angles = angles
        self._before = angles.copy()  # the frame before, for constant-velocity guesses
        self._tracked_last = np.zeros(5, dtype=bool)
        self._last_seen_s = np.full(5, -np.inf)
        self._palm_seen_s = -np.inf
        self._palm_filter.reset()
        for f in self._angle_filters:
            f.reset()
        for b in self._branches:
            b.reset()

    def process(self, frame_bgr: np.ndarray, timestamp_s: float) -> HandPose:
        frame = check_frame(frame_bgr, self.camera)
        ts = float(timestamp_s)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        marker = self._marker.detect(frame)
        t1 = time.perf_counter()
        timings["marker_ms"] = (t1 - t0) * 1e3
        palm_status, T_meas, T_out, palm_weight = self._palm(marker, ts)
        if T_meas is None:
            caps = self._caps.detect(frame)
        else:
            expected, gate = self._expected_caps(T_meas)
            caps = self._caps.detect(
                frame, roi=self._hand_roi(T_meas), expected_px=expected, gate_px=gate
            )
        t2 = time.perf_counter()
        timings["caps_ms"] = (t2 - t1) * 1e3
        if T_meas is None or T_out is None:
            digits = self._lost(caps.pixels, timings)
            palm = PalmPose(PalmStatus.LOST)
        else:
            digits = self._digits(T_meas, T_out, caps, ts, palm_weight, timings)
            palm = PalmPose(
                palm_status,
                T_out,
                math.nan if marker is None else float(marker.reprojection_error_px),
                None if marker is None else PalmSource(marker.source.value),
            )
        timings["total_ms"] = (time.perf_counter() - t0) * 1e3
        pose = HandPose(self._frame_index, ts, palm, digits, self.options.method.value, timings)
        self._frame_index += 1
        return pose

    # ------------------------------------------------------------------ internals

    def _palm(
        self, marker: MarkerPose | None, ts: float
    ) -> tuple[PalmStatus, np.ndarray | None, np.ndarray | None, float]:
        """Status, the pose to measure rays with, the pose to report, and a weight (0–1)
        that scales digit confidences when the palm is only predicted."""
        gap = self.options.gaps
        if marker is not None:
            self._palm_seen_s = ts
            T = marker.T_camera_palm
            out = self._palm_filter.update(T, ts) if self._full else T
            return PalmStatus.MEASURED, T, out, 1.0
        unseen = ts - self._palm_seen_s
        if self._full and unseen <= gap.predict_s:
            T_pred = self._palm_filter.predict(ts, unseen)
            if T_pred is not None:
                return (
                    PalmStatus.PREDICTED,
                    T_pred,
                    T_pred,
                    gap.confidence(unseen) / gap.confidence_start,
                )
        self._palm_filter.reset()
        return PalmStatus.LOST, None, None, 0.0

    def _digits(
        self,
        T_meas: np.ndarray,
        T_out: np.ndarray,
        caps,
        ts: float,
        palm_weight: float,
        timings: dict[str, float],
    ) -> tuple[DigitPose, ...]:
        hand = self.glove.hand
        opts = self.options
        t_fingertip = t_ik = 0.0
        # per digit: the DigitPose fields but the tips, which are computed for all together
        found: list[tuple[DigitStatus, float, np.ndarray, np.ndarray, dict[str, Any]]] = []
        rays = self.camera.pixel_to_ray(np.nan_to_num(caps.pixels))
        if self._full:  # every seen cap's intersections at once, in its digit's base frame
            ta = time.perf_counter()
            C_palm, e_palm = ray_in_palm(T_meas, rays)
            c_base = np.einsum("dji,dj->di", self._R_palm_base, C_palm - self._t_palm_base)
            e_base = np.einsum("dji,dj->di", self._R_palm_base, e_palm)
            e_base[~caps.seen] = np.nan  # no hits for a cap not seen
            hits = surface_hits_each(c_base, e_base, self._profiles)
            t_fingertip += time.perf_counter() - ta
        for i, name in enumerate(DIGITS):
            digit = hand.digits[i]
            px = caps.pixels[i].copy()
            if name == "thumb" and not self._full:
                found.append((DigitStatus.FIXED, 0.0, px, self._thumb.copy(), {}))
                continue
            measured = None
            if caps.seen[i]:
                ta = time.perf_counter()
                if self._full:
                    est = estimate_on_surface(
                        digit,
                        self._profiles.profiles[i],
                        C_palm,
                        e_palm[i],
                        self._continuity_guess(i, ts),
                        start_rad=self._fit_start(i),
                        hits=hits[i],
                    )
                    if est.gap_mm <= opts.max_gap_mm:
                        self._branch_update(i, est, ts)
                    tb = time.perf_counter()
                    gap, quality, raw = est.gap_mm, est.geometry, est.angles_rad
                    residual, iterations = est.gap_mm, 0
                else:
                    C, e = ray_in_palm(T_meas, rays[i])
                    hit = nearest_on_trajectory(C, e, self._trajectories[i])
                    tb = time.perf_counter()
                    result = solve_ccd(digit, hit.point_palm, self._angles[i], options=opts.ccd)
                    gap, quality, raw = hit.gap_mm, 1.0, result.angles_rad
                    residual, iterations = result.residual_mm, result.iterations
                tc = time.perf_counter()
                t_fingertip += tb - ta
                t_ik += tc - tb
                if gap <= opts.max_gap_mm:
                    measured = (raw, gap, quality, residual, iterations)
            if measured is not None:
                raw, gap, quality, residual, iterations = measured
                angles = self._filtered(i, raw, ts)
                confidence = (
                    float(caps.confidence[i])
                    * quality
                    * palm_weight
                    * math.exp(-((gap / (0.25 * opts.max_gap_mm)) ** 2))
                )
                # no velocity across an acquisition: the pose before it is not this finger's
                self._before[i] = self._angles[i] if self._tracked_last[i] else angles
                self._angles[i] = angles
                self._last_seen_s[i] = ts
                found.append(
                    (
                        DigitStatus.SEEN,
                        confidence,
                        px,
                        angles.copy(),
                        {"gap_mm": gap, "ik_residual_mm": residual, "ik_iterations": iterations},
                    )
                )
                continue
            # not seen, or seen where the hand model cannot put it
            if self._full:
                c = opts.gaps.confidence(ts - self._last_seen_s[i]) * palm_weight
                status = DigitStatus.PREDICTED if c > 0.0 else DigitStatus.LOST
            else:
                c, status = 0.0, DigitStatus.LOST
            found.append((status, c, px if caps.seen[i] else _NAN2, self._angles[i].copy(), {}))
        joints = hand.joint_points_palm(np.stack([f[3] for f in found]))  # (5, 4, 3)
        joints_camera = joints @ T_out[:3, :3].T + T_out[:3, 3]
        digits = [
            DigitPose(name, status, c, angles, joints[i], joints_camera[i], px, **extra)
            for i, (name, (status, c, px, angles, extra)) in enumerate(
                zip(DIGITS, found, strict=True)
            )
        ]
        timings["fingertip_ms"] = t_fingertip * 1e3
        timings["ik_ms"] = t_ik * 1e3
        self._tracked_last = np.array([d.status is DigitStatus.SEEN for d in digits])
        return tuple(digits)

    def _continuity_guess(self, i: int, ts: float) -> np.ndarray:
        """Where digit i should be now: its (abduction, θ2) carried at their velocity by
        the branch predictor (``tracking.BranchPredictor``), the other joints as last
        frame's (only abduction and θ2 choose between intersections).

        Where a cap's image path folds back (an extended and a curled finger project to
        one pixel), the two intersections meet and part again; which one the finger took
        is told by its velocity, not its position: the nearest to the last pose is a coin
        toss at the fold. At the fold the ray grazes the surface and the measured angles
        are poor, so the velocity is the predictor's, which weights each frame by its
        geometry, not last frame's difference.
        """
        if not self._tracked_last[i]:
            self._branches[i].reset()  # no velocity across an acquisition
            return self._angles[i]
        pred = self._branches[i].predict(ts)
        if pred is None:
            return self._angles[i]
        lim = self.glove.hand.digits[i].limits_rad
        guess = self._angles[i].copy()
        # only the abduction and θ2 are read (estimate_on_surface); clamped like the angles
        guess[0] = min(max(float(pred[0]), lim[0, 0]), lim[0, 1])
        guess[2] = min(max(float(pred[1]), lim[2, 0]), lim[2, 1])
        return guess

    def _fit_start(self, i: int) -> np.ndarray:
        """Where digit i's local fit starts when its ray meets no intersection: last
        frame's (filtered) angles plus ``VELOCITY_GUESS_GAIN`` of their velocity. Along a
        ray that misses the surface the fit stays near its start, so this must be as
        steady as the output."""
        if not self._tracked_last[i]:
            return self._angles[i]
        guess = self._angles[i] + VELOCITY_GUESS_GAIN * (self._angles[i] - self._before[i])
        return self.glove.hand.digits[i].clamp(guess)

    def _branch_update(self, i: int, est: SurfaceEstimate, ts: float) -> None:
        """Fold digit i's measured (abduction, θ2) into its branch predictor, with the
        noise its geometry implies."""
        bs = self._branches[i].settings
        std = (
            bs.measurement_rad / max(est.geometry, bs.geometry_floor)
            if est.solutions > 0
            else bs.unintersected_rad
        )
        self._branches[i].update(est.angles_rad[[0, 2]], ts, std)

    def _filtered(self, i: int, raw: np.ndarray, ts: float) -> np.ndarray:
        """The full method's One Euro filter on digit i's angles (restarted after a gap)."""
        if not (self._full and self.options.filters.enabled):
            return raw
        f = self._angle_filters[i]
        if ts - self._last_seen_s[i] > self.options.gaps.predict_s:
            f.reset()
        return self.glove.hand.digits[i].clamp(f.filter(raw, ts))

    def _expected_caps(self, T_camera_palm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the last known hand puts each cap under this frame's palm pose, (5, 2) px,
        and how far from it a cap may be, (5,) px: ``CAP_GATE_MM`` for digits tracked last
        frame, anywhere near the hand for the others (reacquisition)."""
        tips = self.glove.hand.tips_palm(self._angles)
        p = tips @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
        if np.any(p[:, 2] < 50.0):
            return np.full((5, 2), np.nan), np.full(5, np.inf)
        gate = np.where(
            self._tracked_last, self.camera.fx * CAP_GATE_MM / float(np.min(p[:, 2])), np.inf
        )
        return self.camera.project(p), gate

    def _hand_roi(self, T_camera_palm: np.ndarray) -> tuple[int, int, int, int] | None:
        """The image box the hand can occupy given the palm pose (None: the whole frame)."""
        return hand_box(T_camera_palm, self._workspace_palm, self.camera)

    def _lost(self, pixels: np.ndarray, timings: dict[str, float]) -> tuple[DigitPose, ...]:
        """Every digit lost with the palm: the last angles, no camera-frame position."""
        joints = self.glove.hand.joint_points_palm(self._angles)
        digits = tuple(
            DigitPose(
                name,
                DigitStatus.LOST,
                0.0,
                self._angles[i].copy(),
                joints[i],
                _NAN43,
                pixels[i].copy(),
            )
            for i, name in enumerate(DIGITS)
        )
        timings.setdefault("fingertip_ms", 0.0)
        timings.setdefault("ik_ms", 0.0)
        self._tracked_last = np.zeros(5, dtype=bool)
        for f in self._angle_filters:
            f.reset()
        return digits
