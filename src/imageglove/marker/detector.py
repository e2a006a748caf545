"""``MarkerDetector``: the thin stateful shell over the marker's pure functions.

Four stages per frame: ArUco finds the square (``detection``), its corners are refined on
its outer edges (``refinement``), the pose is estimated with the mirror ambiguity resolved
(``pose``), and, with ``track_partial``, the pose is checked against and fitted to the
printed pattern's edges (``pattern``), which also carries it through frames where fingers
cover part of the marker (``tracking``). The detector holds the OpenCV detectors, the last
pose, last frame's motion and image, and the print's grey levels; every tuning value is
in its ``MarkerParams``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, TypedDict

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.geometry import apply_transform, invert_transform, rotation_angle_rad
from imageglove.marker import detection, tracking
from imageglove.marker.detection import as_gray, cells_per_side, make_aruco_detector
from imageglove.marker.params import DEFAULT_MARKER_PARAMS, MarkerParams
from imageglove.marker.pattern import (
    PatternFit,
    PrintLevels,
    accept_pattern_fit,
    best_pattern_fit,
    contradicts,
    cost_at,
    evaluate_pattern_pose,
    fit_pattern_pose,
    marker_pattern,
    pattern_corners,
    print_levels,
    refreshed_levels,
    same_start,
)
from imageglove.marker.pose import (
    MarkerPose,
    MarkerSource,
    corner_rms_px,
    estimate_pose,
    square_poses,
)
from imageglove.marker.refinement import CornerRefinement, refine_corners
from imageglove.marker.tracking import extrapolated_pose

if TYPE_CHECKING:  # glove.py reads MarkerParams from this package
    from imageglove.glove import MarkerSpec


class _ParamOverrides(TypedDict, total=False):
    """The ``MarkerParams`` fields ``MarkerDetector`` also takes as keywords, when given."""

    ambiguity_ratio_max: float
    ambiguity_floor_px: float
    threshold_window_px: int


class MarkerDetector:
    """Finds the palm marker in frames: detection, corner refinement, pose, partial views.

    Holds the OpenCV detector and the last pose it returned, which disambiguates the next
    frame's pose (``estimate_pose``). The pose survives frames where the marker is not
    seen; ``reset`` forgets it (e.g. at a cut in the video).

    With ``track_partial`` (the default) the printed pattern's edges back up ArUco:

    - when ArUco finds the marker, its pose is fitted to the pattern's edges. Where the
      corners cannot choose between the two mirror poses, the edges inside the marker
      choose when one explains them clearly better (``MarkerParams.mirror_cost_ratio``).
      If the fit agrees with the corners (``corner_disagreement_px``,
      ``corner_disagreement_rms``), it is returned as ``MarkerSource.DETECTED`` with
      ArUco's corners: the edges pin the rotation down better than four corners can,
      which are weakest near frontal views. If the edges pin nothing down, the corners'
      pose. If the fit disagrees with the corners, a corner or an outline edge is covered
      and bent them, and the decisive best fit from the corners' pose, from both poses of
      the edges' own corners (``pattern_corners``) and from where tracking would start is
      returned (``MarkerSource.PARTIAL``), or None when no fit decides
      (``best_pattern_fit``);
    - when ArUco does not find it near last frame's marker, the pose is fitted to the
      visible edges, starting from last frame's pose moved on by last frame's motion, then
      from last frame's pose, then from optical flow (``MarkerSource.TRACKED``; for up to
      ``MarkerParams.track_max_age_frames`` frames after the last pose), before the whole
      frame is searched;
    - a fit is returned only if ``accept_pattern_fit`` holds. A marker covered from the
      first frame on has nothing to be tracked from: it is found when ArUco finds it.

    Parameters
    ----------
    spec : MarkerSpec
    camera : CameraModel
        Frames must have its size.
    refine : CornerRefinement
        ``EDGES`` (default) or ``NONE`` (the detector's corners, biased ~0.5 px inward).
    params : MarkerParams
        Every tuning value (``MarkerParams()``: the defaults); a glove profile's
        ``[marker.params]`` gives ``GloveProfile.marker_params``.
    ambiguity_ratio_max, ambiguity_floor_px : float, optional
        The ambiguity rule of ``estimate_pose``; given, they override ``params``' values.
    threshold_window_px : int, optional
        Speed for robustness in the ArUco detection (``make_aruco_detector``); given, it
        overrides ``params.threshold_window_px``.
    track_partial : bool
        Check detections against the printed pattern and track a partly covered marker
        (above); False gives ArUco's corners' poses only.
    """

    def __init__(
        self,
        spec: MarkerSpec,
        camera: CameraModel,
        *,
        refine: CornerRefinement = CornerRefinement.EDGES,
        params: MarkerParams = DEFAULT_MARKER_PARAMS,
        ambiguity_ratio_max: float | None = None,
        ambiguity_floor_px: float | None = None,
        threshold_window_px: int | None = None,
        track_partial: bool = True,
    ) -> None:
        if not isinstance(refine, CornerRefinement):
            choices = ", ".join(f"CornerRefinement.{m.name}" for m in CornerRefinement)
            raise InputError(f"refine must be one of {choices}, got {refine!r}")
        if not isinstance(params, MarkerParams):
            raise InputError(f"params must be a MarkerParams, got {type(params).__name__}")
        if not isinstance(track_partial, bool):
            raise InputError(f"track_partial must be True or False, got {track_partial!r}")
        given: _ParamOverrides = {}
        if ambiguity_ratio_max is not None:
            given["ambiguity_ratio_max"] = ambiguity_ratio_max
        if ambiguity_floor_px is not None:
            given["ambiguity_floor_px"] = ambiguity_floor_px
        if threshold_window_px is not None:
            given["threshold_window_px"] = threshold_window_px
        if given:
            params = replace(params, **given)  # validated by MarkerParams
        self.spec = spec
        self.camera = camera
        self.refine = refine
        self.params = params
        self.track_partial = track_partial
        self._aruco = make_aruco_detector(spec, threshold_window_px=params.threshold_window_px)
        self._near_arucos: dict[int, cv2.aruco.ArucoDetector] = {}
        self._cells = cells_per_side(spec)
        self._pattern = marker_pattern(spec, segment_fractions=params.segment_fractions)
        self._previous: MarkerPose | None = None
        self._last_corners: np.ndarray | None = None
        self._levels: PrintLevels | None = None
        # a trusted frame's pose and grey image, whose levels are read when needed
        self._pending_levels: tuple[np.ndarray, np.ndarray] | None = None
        # Frames since ``_previous`` was measured, and the camera-frame motion into it
        # from the frame before (None unless both were measured, one frame apart).
        self._age = 0
        self._motion: np.ndarray | None = None
        self._last_gray: np.ndarray | None = None

    @property
    def previous(self) -> MarkerPose | None:
        """The last pose ``detect`` returned, or None."""
        return self._previous

    def reset(self) -> None:
        """Forget the previous pose."""
        self._previous = None
        self._last_corners = None
        self._levels = None
        self._pending_levels = None
        self._age = 0
        self._motion = None
        self._last_gray = None

    def detect(self, image: np.ndarray, *, previous: MarkerPose | None = None) -> MarkerPose | None:
        """The marker's pose in one frame.

        Parameters
        ----------
        image : (H, W) uint8 gray or (H, W, 3) uint8 BGR
            H, W the camera's height and width.
        previous : MarkerPose, optional
            Overrides the held previous pose for this frame's disambiguation and, with
            ``track_partial``, as the tracking's starting pose (e.g. a tracker's prediction
            for this frame).

        Returns
        -------
        MarkerPose, or None when the marker is not in view or too little of it is

        Raises
        ------
        InputError
            ``image`` of the wrong type, dtype, shape or size.
        """
        p = self.params
        gray = as_gray(image, self.camera)
        corners = None
        if self._last_corners is not None:
            corners = detection.detect_corners_near(
                gray,
                self._near_aruco(self._last_corners),
                self.spec.marker_id,
                self._last_corners,
                params=p,
            )
        if corners is None:
            # Near last frame's marker but not found whole: covered, most likely. Tracking
            # it is cheaper than searching the whole frame, which follows if it fails.
            tracked = self._tracked(gray, previous)
            if tracked is not None:
                return self._keep(tracked, tracked.corners_px, gray)
            corners = detection.detect_corners(gray, self._aruco, self.spec.marker_id)
        if corners is None:
            self._miss(gray)
            return None
        found = corners
        if self.refine is CornerRefinement.EDGES:
            corners = refine_corners(gray, corners, self.camera, cells=self._cells, params=p)
        pose = estimate_pose(
            corners,
            self.spec,
            self.camera,
            previous if previous is not None else self._previous,
            ambiguity_ratio_max=p.ambiguity_ratio_max,
            ambiguity_floor_px=p.ambiguity_floor_px,
        )
        trusted = self.track_partial and self._consistent(pose, previous)
        if self.track_partial and not trusted:
            checked = self._checked(gray, pose, previous)
            if checked is None:
                self._miss(gray)
                return None
            pose = checked
        kept = self._keep(pose, found, gray)
        if trusted and self._last_gray is not None:
            # trusted as it is; the print's grey levels are read from this frame when
            # tracking next needs them (most frames it does not)
            self._pending_levels = (pose.T_camera_palm, self._last_gray)
        return kept

    # ------------------------------------------------------------------ internals

    def _near_aruco(self, last_corners_px: np.ndarray) -> cv2.aruco.ArucoDetector:
        """The detector for the search near last frame's marker
        (``MarkerParams.near_window_min_px``); the configured one when a threshold window
        was given."""
        p = self.params
        if p.threshold_window_px is not None:
            return self._aruco
        side_px = float(np.max(last_corners_px.max(axis=0) - last_corners_px.min(axis=0)))
        window = max(p.near_window_min_px, int(side_px / self._cells) | 1)
        detector = self._near_arucos.get(window)
        if detector is None:
            detector = make_aruco_detector(self.spec, threshold_window_px=window)
            self._near_arucos[window] = detector
        return detector

    def _consistent(self, pose: MarkerPose, previous: MarkerPose | None) -> bool:
        """A detection that needs no fit to the printed pattern: its four corners fit a
        square closely (``MarkerParams.trust_rms_px``: a covered corner bends them), its
        mirror solution is clearly worse (``trust_ratio``), and it continues last frame's
        measured pose (``trust_step_mm``, ``trust_turn_rad``)."""
        p = self.params
        last = previous if previous is not None else self._previous
        if last is None or self._age != 0:
            return False
        if pose.reprojection_error_px > p.trust_rms_px or pose.ambiguity_ratio < p.trust_ratio:
            return False
        step_mm = float(np.linalg.norm(pose.t_camera_palm_mm - last.t_camera_palm_mm))
        turn = float(rotation_angle_rad(pose.R_camera_palm, last.R_camera_palm))
        return step_mm <= p.trust_step_mm and turn <= p.trust_turn_rad

    def _current_levels(self) -> PrintLevels | None:
        """The print's grey levels, read now from the last trusted frame if it is newer."""
        if self._pending_levels is not None:
            T, gray = self._pending_levels
            self._pending_levels = None
            levels = print_levels(gray, self._pattern, T, self.camera)
            if levels is not None:
                self._levels = levels
        return self._levels

    def _tracked(self, gray: np.ndarray, previous: MarkerPose | None) -> MarkerPose | None:
        """The marker tracked from the last pose (or ``previous``), or None."""
        p = self.params
        levels = self._current_levels()
        if levels is None:
            return None
        tracked = None
        for start in self._tracking_starts(previous):
            tracked = self._fitted_pose(
                fit_pattern_pose(gray, self._pattern, self.camera, start, levels, params=p),
                MarkerSource.TRACKED,
            )
            if tracked is not None:
                break
        if (
            tracked is None
            and previous is None
            and self._age == 0
            and self._previous is not None
            and self._last_gray is not None
        ):
            flow_start = tracking.flow_start_pose(
                self._last_gray,
                gray,
                self._pattern,
                self.spec,
                self.camera,
                self._previous.T_camera_palm,
                params=p,
            )
            if flow_start is not None:
                tracked = self._fitted_pose(
                    fit_pattern_pose(
                        gray, self._pattern, self.camera, flow_start, levels, params=p
                    ),
                    MarkerSource.TRACKED,
                )
        if tracked is not None:
            self._levels = refreshed_levels(
                gray, self._pattern, self.camera, tracked.T_camera_palm, levels, params=p
            )
        return tracked

    def _tracking_starts(self, previous: MarkerPose | None) -> list[np.ndarray]:
        """Poses to start tracking from: the given one, or the held one moved on by the
        last motion and as it is; none without a recent pose or the print's levels."""
        p = self.params
        if not self.track_partial or self._current_levels() is None:
            return []
        if previous is not None:
            return [previous.T_camera_palm]
        if self._previous is None or self._age >= p.track_max_age_frames:
            return []
        held = self._previous.T_camera_palm
        if self._motion is None:
            return [held]
        return [extrapolated_pose(held, self._motion, self._age + 1), held]

    def _fitted_pose(self, fit: PatternFit | None, source: MarkerSource) -> MarkerPose | None:
        p = self.params
        if fit is None or not accept_pattern_fit(fit, params=p):
            return None
        T = fit.T_camera_palm
        corners = self.camera.project(apply_transform(T, self.spec.object_points()))
        return MarkerPose(
            T, corners, fit.rms_px, 1.0, source, fit.visible_fraction, fit.inlier_count
        )

    def _checked(
        self, gray: np.ndarray, pose: MarkerPose, previous: MarkerPose | None
    ) -> MarkerPose | None:
        """A detection checked against the pattern's edges: as it is (or its mirror), the
        best edge fit (``PARTIAL``), or None when the edges contradict its corners."""
        p = self.params
        levels = print_levels(gray, self._pattern, pose.T_camera_palm, self.camera)
        if levels is None:
            return pose
        self._levels, self._pending_levels = levels, None
        fit = fit_pattern_pose(
            gray, self._pattern, self.camera, pose.T_camera_palm, levels, coarse=False, params=p
        )
        mirror = self._ambiguous_mirror(pose)
        if mirror is not None:
            # The corners cannot tell the two poses apart, so the previous pose chose; the
            # edges inside the marker can, when one explains them clearly better. The two
            # put the edges within a fraction of a pixel of each other: the edges the fit
            # found score the mirror too, and only a better-scoring one is fitted.
            if fit is None:
                there = evaluate_pattern_pose(
                    gray, self._pattern, self.camera, mirror.T_camera_palm, levels, params=p
                )
                promising = there is not None
            else:
                promising = (
                    cost_at(fit, mirror.T_camera_palm, self._pattern, self.camera)
                    < p.mirror_cost_ratio * fit.cost_px2
                )
            if promising:
                other = fit_pattern_pose(
                    gray,
                    self._pattern,
                    self.camera,
                    mirror.T_camera_palm,
                    levels,
                    coarse=False,
                    params=p,
                )
                if (
                    other is not None
                    and accept_pattern_fit(other, params=p)
                    and (
                        fit is None
                        or not accept_pattern_fit(fit, params=p)
                        or other.cost_px2 < p.mirror_cost_ratio * fit.cost_px2
                    )
                ):
                    pose, fit = mirror, other
        if fit is not None and accept_pattern_fit(fit, params=p) and self._agrees(fit, pose):
            # The edges confirm the corners, and pin the rotation down better than four
            # points can (near frontal views a few degrees move the corners by a tenth of
            # a pixel): the refined pose, with ArUco's corners.
            T = fit.T_camera_palm
            return MarkerPose(
                T,
                pose.corners_px,
                corner_rms_px(T, pose.corners_px, self.spec, self.camera),
                pose.ambiguity_ratio,
                MarkerSource.DETECTED,
                fit.visible_fraction,
                fit.inlier_count,
            )
        # A covered corner bent ArUco's corners, and the fit from their pose may sit in
        # the wrong valley of the planar ambiguity: start again from both poses of the
        # corners the found edges give, and from where tracking would start.
        candidates = [fit]
        found = (
            fit
            if fit is not None
            else evaluate_pattern_pose(
                gray, self._pattern, self.camera, pose.T_camera_palm, levels, params=p
            )
        )
        corners = (
            None if found is None else pattern_corners(found, self._pattern, self.camera, params=p)
        )
        starts = [] if corners is None else square_poses(corners, self.spec, self.camera)
        starts += self._tracking_starts(previous)
        for T0 in starts:
            # a start at a pose already fitted would only find that fit again (one of the
            # square poses of the found fit's own corners is that fit)
            if not any(
                f is not None and same_start(f.T_camera_palm, T0, params=p) for f in candidates
            ):
                candidates.append(
                    fit_pattern_pose(gray, self._pattern, self.camera, T0, levels, params=p)
                )
        best = best_pattern_fit(candidates, params=p)
        if best is not None and not self._agrees(best, pose):
            return self._fitted_pose(best, MarkerSource.PARTIAL)
        if any(
            f is not None and accept_pattern_fit(f, params=p) and not self._agrees(f, pose)
            for f in candidates
        ):
            # The edges pin down a pose whose corners are not ArUco's, but cannot choose
            # between it and another: neither the corners' pose nor a guess.
            return None
        # The edges agree with the corners (or pin nothing down: a small, blurred or far
        # marker): keep the corners' pose unless the edges at it contradict it.
        here = evaluate_pattern_pose(
            gray, self._pattern, self.camera, pose.T_camera_palm, levels, params=p
        )
        if here is not None and contradicts(here, params=p):
            return None
        return pose

    def _agrees(self, fit: PatternFit, pose: MarkerPose) -> bool:
        """Whether the fit puts the marker's corners within
        ``MarkerParams.corner_disagreement_px`` (or ``corner_disagreement_rms`` times the
        fit's RMS, if more) of the detection's (``edge_search_px`` more for unrefined
        corners)."""
        p = self.params
        tolerance = max(p.corner_disagreement_px, p.corner_disagreement_rms * fit.rms_px)
        if self.refine is CornerRefinement.NONE:
            tolerance += p.edge_search_px  # how far off ArUco's own corners may sit
        T = fit.T_camera_palm
        corners = self.camera.project(apply_transform(T, self.spec.object_points()))
        return bool(np.max(np.linalg.norm(corners - pose.corners_px, axis=1)) <= tolerance)

    def _ambiguous_mirror(self, pose: MarkerPose) -> MarkerPose | None:
        """The other IPPE pose of ``pose``'s corners when ``estimate_pose``'s ambiguity rule
        could not choose between them (``ambiguity_ratio_max``, ``ambiguity_floor_px``)."""
        p = self.params
        solutions = square_poses(pose.corners_px, self.spec, self.camera)
        if len(solutions) < 2:
            return None
        errors = [corner_rms_px(T, pose.corners_px, self.spec, self.camera) for T in solutions]
        if not (pose.ambiguity_ratio < p.ambiguity_ratio_max or max(errors) < p.ambiguity_floor_px):
            return None
        k = max(
            range(len(solutions)),
            key=lambda i: rotation_angle_rad(solutions[i][:3, :3], pose.R_camera_palm),
        )
        return MarkerPose(solutions[k], pose.corners_px, errors[k], pose.ambiguity_ratio)

    def _keep(self, pose: MarkerPose, corners_px: np.ndarray, gray: np.ndarray) -> MarkerPose:
        held = self._previous
        self._motion = (
            pose.T_camera_palm @ invert_transform(held.T_camera_palm)
            if held is not None and self._age == 0
            else None
        )
        self._previous = pose
        self._age = 0
        self._last_corners = corners_px
        self._remember(gray)
        return pose

    def _miss(self, gray: np.ndarray) -> None:
        self._last_corners = None
        self._age += 1
        self._remember(gray)

    def _remember(self, gray: np.ndarray) -> None:
        # A copy: the caller may reuse its frame buffer.
        self._last_gray = gray.copy() if self.track_partial else None
