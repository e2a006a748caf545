"""Tracking the marker through occlusion: where to start the fit to the printed pattern
when ArUco does not find the marker.

``MarkerDetector`` tries, in order, last frame's pose moved on by last frame's motion
(``extrapolated_pose``), last frame's pose as it is, and where pyramidal Lucas-Kanade flow
of the pattern's corner features puts the marker (``flow_start_pose``), for motions faster
than the fit's search reaches. A held pose is a start for ``MarkerParams.track_max_age_frames``
frames; after that the whole frame is searched.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.geometry import nearest_rotation, rotation_angle_rad
from imageglove.marker.params import DEFAULT_MARKER_PARAMS, MarkerParams
from imageglove.marker.pattern import MarkerPattern
from imageglove.marker.pose import square_poses

if TYPE_CHECKING:  # glove.py reads MarkerParams from this package
    from imageglove.glove import MarkerSpec

# Nearest depth a feature point may have, mm: a guard against points behind the camera.
_NEAR_MM = 1.0


def extrapolated_pose(T_held: np.ndarray, motion: np.ndarray, frames: int) -> np.ndarray:
    """``T_held`` moved on by ``motion`` ``frames`` times (at least once).

    Parameters
    ----------
    T_held : (4, 4) float, mm
        The last measured pose, ``T_camera_palm``.
    motion : (4, 4) float, mm, camera frame
        The motion over one frame, ``T_camera_palm(k) @ inv(T_camera_palm(k - 1))``.
    frames : int, >= 1

    Returns
    -------
    (4, 4) float64, mm; its rotation re-orthonormalised (products of rotations drift from
    orthonormal, and the extrapolation amplifies it)
    """
    moved = T_held
    for _ in range(max(int(frames), 1)):
        moved = motion @ moved
    moved[:3, :3] = nearest_rotation(moved[:3, :3])
    return moved


def flow_start_pose(
    previous_gray: np.ndarray,
    gray: np.ndarray,
    pattern: MarkerPattern,
    spec: MarkerSpec,
    camera: CameraModel,
    T_previous: np.ndarray,
    *,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> np.ndarray | None:
    """A starting pose for ``fit_pattern_pose`` from the pattern's motion since last frame.

    The pattern's corner features (``feature_points_palm``) where ``T_previous`` puts them
    last frame are followed into this one by pyramidal Lucas-Kanade on the marker's region
    (kept when the backward flow returns within ``params.flow_check_px``); a RANSAC homography from
    the printed plane to the followed points gives the corners, and of their two IPPE poses
    the one nearer ``T_previous`` is returned. For motions faster than the fit's search
    reaches (``params.coarse_reach_cells``), when last frame's motion does not predict this one.

    Parameters
    ----------
    previous_gray, gray : (H, W) uint8
        Last frame and this one.
    pattern : MarkerPattern
    spec : MarkerSpec
    camera : CameraModel
    T_previous : (4, 4) float, mm
        The marker's pose in ``previous_gray``.
    params : MarkerParams
        ``roi_margin_min_px``, ``flow_window_px``, ``flow_levels``, ``flow_check_px``,
        ``min_flow_points``.

    Returns
    -------
    (4, 4) float64, mm; or None when fewer than ``params.min_flow_points`` features follow
    """
    R, t = T_previous[:3, :3], T_previous[:3, 3]
    p = pattern.feature_points_palm @ R.T + t
    if np.any(p[:, 2] < _NEAR_MM):
        return None
    uv = camera.project(p)
    height, width = gray.shape
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    margin = max(float(np.max(hi - lo)), params.roi_margin_min_px)
    x0, y0 = (max(int(v), 0) for v in np.floor(lo - margin))
    x1 = int(min(np.ceil(hi[0] + margin) + 1, width))
    y1 = int(min(np.ceil(hi[1] + margin) + 1, height))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    before = np.ascontiguousarray(previous_gray[y0:y1, x0:x1])
    after = np.ascontiguousarray(gray[y0:y1, x0:x1])
    start = (uv - [x0, y0]).astype(np.float32).reshape(-1, 1, 2)
    window = (params.flow_window_px, params.flow_window_px)
    moved, ok_forward, _ = cv2.calcOpticalFlowPyrLK(
        before, after, start, None, winSize=window, maxLevel=params.flow_levels
    )
    back, ok_backward, _ = cv2.calcOpticalFlowPyrLK(
        after, before, moved, None, winSize=window, maxLevel=params.flow_levels
    )
    ok = (
        (ok_forward.ravel() == 1)
        & (ok_backward.ravel() == 1)
        & (np.linalg.norm((back - start).reshape(-1, 2), axis=1) < params.flow_check_px)
    )
    if np.count_nonzero(ok) < params.min_flow_points:
        return None
    H, inliers = cv2.findHomography(
        pattern.feature_points_palm[ok, :2].astype(np.float32),
        moved.reshape(-1, 2)[ok] + np.array([x0, y0], dtype=np.float32),
        cv2.RANSAC,
        params.flow_check_px * 2.0,
    )
    if H is None or inliers is None or int(inliers.sum()) < params.min_flow_points:
        return None
    corners = cv2.perspectiveTransform(
        pattern.corners_palm[:, :2].reshape(-1, 1, 2).astype(np.float64), H
    ).reshape(4, 2)
    if not np.all(np.isfinite(corners)):
        return None
    poses = square_poses(corners, spec, camera)
    return min(poses, key=lambda T: rotation_angle_rad(T[:3, :3], R)) if poses else None
