"""One frame in, one hand pose out: the thesis pipeline (fig. 4.1), for every method.

camera frame → cap centroids (§4.1) + palm marker pose (§4.2) → the palm, filtered and
predicted as the method declares → a ray per cap → the method's estimator
(``imageglove.estimators``: fingertip 3D, §4.5, and joint angles, §4.6) → the temporal
filter and the digits' status → ``pose.HandPose``. ``Tracker`` is the thin stateful shell:
it holds the detectors, the estimator, the filters and the previous frame's pose for warm
starts; it knows the method only through the estimator's ``TrackingPolicy``
(docs/architecture.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from imageglove.camera import CameraModel
from imageglove.color import CapDetector, CapObservations, lut_for
from imageglove.errors import InputError
from imageglove.estimators import (
    DEFAULT_METHOD,
    THESIS_THUMB_DEG,
    Estimate,
    Estimator,
    Method,
    Observations,
    Previous,
    estimator_for,
)
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS
from imageglove.ik import CCDOptions
from imageglove.marker import MarkerDetector, MarkerPose
from imageglove.pose import DigitPose, DigitStatus, HandPose, PalmPose, PalmSource, PalmStatus
from imageglove.tracking import FilterSettings, GapPolicy, OneEuroFilter, PalmFilter

__all__ = [
    "CAP_GATE_MM",
    "THESIS_THUMB_DEG",
    "WORKSPACE_MARGIN_MM",
    "DigitPose",
    "DigitStatus",
    "HandPose",
    "Method",
    "PalmPose",
    "PalmStatus",
    "Tracker",
    "TrackerOptions",
    "check_frame",
    "hand_box",
    "hand_workspace_palm",
]


@dataclass(frozen=True)
class TrackerOptions:
    """``method`` the estimator, by its name in ``estimators.ESTIMATORS`` (the ones that
    ship are ``Method`` members); ``ccd`` the IK settings; ``trajectory_samples`` vertices
    of each fingertip polyline or profile; ``max_gap_mm`` ray-to-trajectory distance above
    which a digit is reported lost rather than snapped onto its curve; ``thumb_fixed_deg``
    the thesis's rigid thumb (and every method's thumb before it is first seen);
    ``filters`` (One Euro, ``tracking.FilterSettings``) and ``gaps`` (how long unseen
    digits and palm are ``predicted``, ``tracking.GapPolicy``) for the methods whose
    ``TrackingPolicy`` asks for them (the full method; the thesis method is run as
    published: no filtering, no prediction)."""

    method: Method | str = DEFAULT_METHOD
    ccd: CCDOptions = field(default_factory=CCDOptions)
    trajectory_samples: int = 48
    max_gap_mm: float = 20.0
    thumb_fixed_deg: tuple[float, float, float, float] = THESIS_THUMB_DEG
    filters: FilterSettings = field(default_factory=FilterSettings)
    gaps: GapPolicy = field(default_factory=GapPolicy)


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

    The thin stateful shell around the method's estimator (``estimators.ESTIMATORS``, by
    ``options.method``): it holds the detectors, the estimator, the previous pose (warm
    starts, continuity, the cap search), and the filters and the time each digit and the
    palm were last seen, used as the estimator's ``TrackingPolicy`` says.
    """

    def __init__(
        self, camera: CameraModel, glove: GloveProfile, *, options: TrackerOptions | None = None
    ) -> None:
        self.camera = camera
        self.glove = glove
        self.options = options or TrackerOptions()
        method = self.options.method
        self._method = str(getattr(method, "value", method))
        self._estimator = estimator_for(method)(camera, glove, self.options)
        self._policy = self._estimator.policy
        self._marker = MarkerDetector(
            glove.marker,
            camera,
            params=glove.marker_params,
            track_partial=self._policy.partial_marker,
        )
        self._caps = CapDetector(lut_for(glove))
        self._workspace_palm = hand_workspace_palm(glove)
        self._thumb = glove.hand.digit("thumb").clamp(
            np.radians(np.array(self.options.thumb_fixed_deg))
        )
        filters = self.options.filters
        self._palm_filter = PalmFilter(filters)
        self._angle_filters = [OneEuroFilter(filters.angles) for _ in DIGITS]
        self.reset()

    @property
    def estimator(self) -> Estimator:
        """The method's estimator (``estimators.ESTIMATORS[options.method]``)."""
        return self._estimator

    @property
    def method(self) -> str:
        """The name of the method this tracker runs (its ``estimators.ESTIMATORS`` key)."""
        return self._method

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
        self._estimator.reset()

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
            rays = self.camera.pixel_to_ray(np.nan_to_num(caps.pixels))
            estimate = self._estimator.estimate(
                Observations(ts, T_meas, caps, rays, palm_weight),
                Previous(self._angles, self._before, self._tracked_last),
            )
            digits = self._digits(estimate, T_out, caps, ts, palm_weight, timings)
            palm = PalmPose(
                palm_status,
                T_out,
                math.nan if marker is None else float(marker.reprojection_error_px),
                None if marker is None else PalmSource(marker.source.value),
            )
        timings["total_ms"] = (time.perf_counter() - t0) * 1e3
        pose = HandPose(self._frame_index, ts, palm, digits, self._method, timings)
        self._frame_index += 1
        return pose

    # ------------------------------------------------------------------ internals

    def _palm(
        self, marker: MarkerPose | None, ts: float
    ) -> tuple[PalmStatus, np.ndarray | None, np.ndarray | None, float]:
        """Status, the pose to measure rays with, the pose to report, and a weight (0–1)
        that scales digit confidences when the palm is only predicted."""
        gap = self.options.gaps
        filtered = self._policy.palm_filter
        if marker is not None:
            self._palm_seen_s = ts
            T = marker.T_camera_palm
            out = self._palm_filter.update(T, ts) if filtered else T
            return PalmStatus.MEASURED, T, out, 1.0
        unseen = ts - self._palm_seen_s
        if filtered and unseen <= gap.predict_s:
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
        estimate: Estimate,
        T_out: np.ndarray,
        caps: CapObservations,
        ts: float,
        palm_weight: float,
        timings: dict[str, float],
    ) -> tuple[DigitPose, ...]:
        """The estimator's digits, filtered over time, as ``DigitPose`` (the estimate's
        measured digits become the previous pose the next frame starts from)."""
        predict = self._policy.predict_digits
        # per digit: the DigitPose fields but the joints, which are computed for all together
        found: list[tuple[DigitStatus, float, np.ndarray, np.ndarray, float, float, int]] = []
        for i, est in enumerate(estimate.digits):
            px = caps.pixels[i].copy()
            if est is not None and est.status is DigitStatus.FIXED:
                found.append(
                    (est.status, est.confidence, px, est.angles_rad, math.nan, math.nan, 0)
                )
                continue
            if est is not None:
                angles = self._filtered(i, est.angles_rad, ts)
                # no velocity across an acquisition: the pose before it is not this finger's
                self._before[i] = self._angles[i] if self._tracked_last[i] else angles
                self._angles[i] = angles
                self._last_seen_s[i] = ts
                found.append(
                    (
                        DigitStatus.SEEN,
                        est.confidence,
                        px,
                        angles.copy(),
                        est.gap_mm,
                        est.ik_residual_mm,
                        est.ik_iterations,
                    )
                )
                continue
            # not seen, or seen where the hand model cannot put it
            if predict:
                c = self.options.gaps.confidence(ts - self._last_seen_s[i]) * palm_weight
                status = DigitStatus.PREDICTED if c > 0.0 else DigitStatus.LOST
            else:
                c, status = 0.0, DigitStatus.LOST
            px = px if caps.seen[i] else _NAN2
            found.append((status, c, px, self._angles[i].copy(), math.nan, math.nan, 0))
        joints = self.glove.hand.joint_points_palm(np.stack([f[3] for f in found]))  # (5, 4, 3)
        joints_camera = joints @ T_out[:3, :3].T + T_out[:3, 3]
        digits = tuple(
            DigitPose(name, status, c, angles, joints[i], joints_camera[i], px, gap, res, it)
            for i, (name, (status, c, px, angles, gap, res, it)) in enumerate(
                zip(DIGITS, found, strict=True)
            )
        )
        timings["fingertip_ms"] = estimate.fingertip_s * 1e3
        timings["ik_ms"] = estimate.ik_s * 1e3
        self._tracked_last = np.array([d.status is DigitStatus.SEEN for d in digits])
        return digits

    def _filtered(self, i: int, raw: np.ndarray, ts: float) -> np.ndarray:
        """The One Euro filter on digit i's angles, where the method's policy has one
        (restarted after a gap)."""
        if not (self._policy.angle_filter and self.options.filters.enabled):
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
