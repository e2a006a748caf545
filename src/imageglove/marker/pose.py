"""The marker's 6-DoF pose: the ``MarkerPose`` result, and the pose from four corners with
the planar mirror ambiguity resolved (``estimate_pose``).

``cv2.solvePnPGeneric`` with ``SOLVEPNP_IPPE_SQUARE`` gives both solutions of a square's
two-fold ambiguity. Unless the better one explains the corners clearly better than its
mirror, the one closest in rotation to the previous pose wins, so the pose does not flip
between frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.geometry import apply_transform, rotation_angle_rad, transform_from_rotvec
from imageglove.marker.params import DEFAULT_MARKER_PARAMS

if TYPE_CHECKING:  # glove.py reads MarkerParams from this package
    from imageglove.glove import MarkerSpec

# Errors below this are zero for the ratio's denominator.
_RMS_EPS_PX = 1e-9
_HOMOGENEOUS_ROW = np.array([0.0, 0.0, 0.0, 1.0])


class MarkerSource(Enum):
    """What a ``MarkerPose`` was measured from."""

    #: ArUco found the whole marker; the pose is from its four refined corners (with
    #: ``MarkerDetector``'s ``track_partial``: refined on the printed pattern's edges where
    #: they confirm the corners).
    DETECTED = "detected"
    #: ArUco found the marker, but its corners disagree with the printed pattern's edges (a
    #: corner or an outline edge is covered): the pose is fitted to the visible edges.
    PARTIAL = "partial"
    #: ArUco did not find the marker; the pose is fitted to the visible edges, starting from
    #: the pose of the frame before.
    TRACKED = "tracked"


@dataclass(frozen=True)
class MarkerPose:
    """The palm marker seen in one frame.

    Parameters
    ----------
    T_camera_palm : (4, 4) float64, mm
        Maps palm-frame points into the camera frame.
    corners_px : (4, 2) float64, pixels (u, v)
        The corners the pose was estimated from, in ArUco order (top-left, top-right,
        bottom-right, bottom-left of the printed marker).
    reprojection_error_px : float, pixels
        RMS over the four corners of the distance between ``corners_px`` and the chosen
        pose's projection of the marker's corners.
    ambiguity_ratio : float
        RMS error of the worse IPPE solution over that of the better one (>= 1). Near 1
        the two mirror poses explain the corners equally well.
    source : MarkerSource
        What the pose was measured from. For ``PARTIAL`` and ``TRACKED`` poses, fitted to
        the printed pattern's edges, ``corners_px`` are where the pose puts the corners,
        ``reprojection_error_px`` is the RMS normal distance of the fitted edge points to
        the pose's edges, and ``ambiguity_ratio`` is 1 (not evaluated: the fit continues
        the pose it started from).
    visible_fraction_estimate : float in [0, 1]
        Fraction of the marker's cells that read the printed ink or paper at the pose (1
        when not checked).
    edge_inliers : int, >= 0
        Edge points of the printed pattern that fit the pose (0 when not checked).
    """

    T_camera_palm: np.ndarray
    corners_px: np.ndarray
    reprojection_error_px: float
    ambiguity_ratio: float
    source: MarkerSource = MarkerSource.DETECTED
    visible_fraction_estimate: float = 1.0
    edge_inliers: int = 0

    def __post_init__(self) -> None:
        T = np.array(self.T_camera_palm, dtype=np.float64)
        c = np.array(self.corners_px, dtype=np.float64)
        if T.shape != (4, 4) or np.abs(T[3] - _HOMOGENEOUS_ROW).max() > 1e-9:
            raise InputError(
                "T_camera_palm must be a 4x4 homogeneous transform (last row "
                f"0, 0, 0, 1), got shape {T.shape}"
            )
        if c.shape != (4, 2):
            raise InputError(f"corners_px must have shape (4, 2), got {c.shape}")
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(c))):
            raise InputError("T_camera_palm and corners_px must be finite")
        err, ratio = float(self.reprojection_error_px), float(self.ambiguity_ratio)
        if not (math.isfinite(err) and err >= 0.0):
            raise InputError(f"reprojection_error_px must be finite and >= 0, got {err}")
        if not ratio >= 1.0:
            raise InputError(f"ambiguity_ratio must be >= 1, got {ratio}")
        if not isinstance(self.source, MarkerSource):
            choices = ", ".join(f"MarkerSource.{m.name}" for m in MarkerSource)
            raise InputError(f"source must be one of {choices}, got {self.source!r}")
        visible = float(self.visible_fraction_estimate)
        if not 0.0 <= visible <= 1.0:
            raise InputError(f"visible_fraction_estimate must be in [0, 1], got {visible}")
        inliers = int(self.edge_inliers)
        if inliers != self.edge_inliers or inliers < 0:
            raise InputError(f"edge_inliers must be a whole number >= 0, got {self.edge_inliers!r}")
        T.setflags(write=False)
        c.setflags(write=False)
        object.__setattr__(self, "T_camera_palm", T)
        object.__setattr__(self, "corners_px", c)
        object.__setattr__(self, "reprojection_error_px", err)
        object.__setattr__(self, "ambiguity_ratio", ratio)
        object.__setattr__(self, "visible_fraction_estimate", visible)
        object.__setattr__(self, "edge_inliers", inliers)

    @property
    def R_camera_palm(self) -> np.ndarray:
        """(3, 3) float64, rotation of the palm frame in the camera frame."""
        return self.T_camera_palm[:3, :3]

    @property
    def t_camera_palm_mm(self) -> np.ndarray:
        """(3,) float64, mm, camera frame: the marker's centre."""
        return self.T_camera_palm[:3, 3]


def estimate_pose(
    corners_px: np.ndarray,
    spec: MarkerSpec,
    camera: CameraModel,
    previous: MarkerPose | None = None,
    *,
    ambiguity_ratio_max: float = DEFAULT_MARKER_PARAMS.ambiguity_ratio_max,
    ambiguity_floor_px: float = DEFAULT_MARKER_PARAMS.ambiguity_floor_px,
) -> MarkerPose:
    """The marker's pose from its four corners, resolving the planar mirror ambiguity.

    Both ``SOLVEPNP_IPPE_SQUARE`` solutions are scored by their RMS reprojection error.
    The lower-error one wins outright when its mirror's error is at least
    ``ambiguity_ratio_max`` times larger and at least ``ambiguity_floor_px``, or when there
    is no ``previous``; otherwise the solution whose rotation is closest to
    ``previous``'s wins, so the pose does not flip between frames.

    Parameters
    ----------
    corners_px : (4, 2) float, pixels (u, v), ArUco order
    spec : MarkerSpec
    camera : CameraModel
    previous : MarkerPose, optional
        The pose in the last frame (or a tracker's prediction for this one).
    ambiguity_ratio_max : float, >= 1
        Default ``MarkerParams.ambiguity_ratio_max``.
    ambiguity_floor_px : float, pixels, >= 0
        Default ``MarkerParams.ambiguity_floor_px``.

    Returns
    -------
    MarkerPose
    """
    corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    object_points = spec.object_points()
    poses = square_poses(corners, spec, camera)
    points_camera = np.concatenate([apply_transform(T, object_points) for T in poses])
    residual = camera.project(points_camera).reshape(len(poses), 4, 2) - corners
    errors = np.sqrt(np.mean(np.sum(residual * residual, axis=2), axis=1))
    best = int(np.argmin(errors))
    e_best = float(errors[best])
    # IPPE_SQUARE returns both solutions; a lone one would have no mirror to fear.
    e_mirror = float(np.max(errors)) if len(poses) > 1 else math.inf
    ratio = max(1.0, e_mirror / max(e_best, _RMS_EPS_PX))
    ambiguous = ratio < ambiguity_ratio_max or e_mirror < ambiguity_floor_px
    chosen = best
    if ambiguous and previous is not None:
        chosen = min(
            range(len(poses)),
            key=lambda k: rotation_angle_rad(poses[k][:3, :3], previous.R_camera_palm),
        )
    return MarkerPose(poses[chosen], corners, float(errors[chosen]), ratio)


def square_poses(corners_px: np.ndarray, spec: MarkerSpec, camera: CameraModel) -> list[np.ndarray]:
    """Both ``SOLVEPNP_IPPE_SQUARE`` poses (4, 4) float64, mm, of the marker's four corners
    ``corners_px`` (4, 2) px, ArUco order."""
    if camera.is_fisheye:
        # solvePnP knows only the pinhole lens: solve on the undistorted normalised
        # corners (what solvePnP itself does with a pinhole's distortion).
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
            spec.object_points(),
            np.ascontiguousarray(camera.normalized(corners_px)),
            np.eye(3),
            None,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
        return [transform_from_rotvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)]
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        spec.object_points(),
        np.ascontiguousarray(corners_px, dtype=np.float64),
        camera.camera_matrix,
        camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    return [transform_from_rotvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)]


def corner_rms_px(
    T_camera_palm: np.ndarray, corners_px: np.ndarray, spec: MarkerSpec, camera: CameraModel
) -> float:
    """RMS distance (px) of the marker's corners projected at a pose to ``corners_px``."""
    p = apply_transform(T_camera_palm, spec.object_points())
    residual = camera.project(p) - corners_px
    return float(np.sqrt(np.mean(np.sum(residual * residual, axis=1))))
