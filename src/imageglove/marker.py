"""The palm marker: find the printed ArUco square, refine its corners, estimate its 6-DoF pose.

Three stages, each a pure function, and a thin shell (``MarkerDetector``) that holds the
OpenCV detector and the previous pose:

1. ``detect_corners``: ``cv2.aruco`` on the full frame with ``CORNER_REFINE_NONE``,
   keeping only the spec's marker id: about 1 ms on a plain 640×480 frame, 2–6 ms on a
   noisy or cluttered one (``threshold_window_px`` buys 2–3× of that back). These corners
   are contour vertices: integer pixels about 0.5 px inside the true outline, which puts
   the hand 0.5–2.5 % too far from the camera.
2. ``refine_corners`` (~0.3 ms): sub-pixel corners from the marker's four outer edges,
   read on the marker's region only. Each edge is sampled across at a dozen places; each
   profile's dark-to-light gradient centroid, taken around its steepest rise, is an edge
   point; a weighted total-least-squares line through those points (in undistorted
   normalised coordinates, so lens distortion does not bend it) is the edge; consecutive
   lines intersect in the corners. A gradient centroid does not move under a symmetric
   blur, and intersecting lines ignores the blurred tips of the corners, which pull
   corner-only methods (``cv2.cornerSubPix``, ``CORNER_REFINE_SUBPIX``) inward.
3. ``estimate_pose``: ``cv2.solvePnPGeneric`` with ``SOLVEPNP_IPPE_SQUARE`` gives both
   solutions of the planar two-fold ambiguity. Unless the better one explains the corners
   clearly better than its mirror, the one closest in rotation to the previous pose wins,
   so the pose does not flip between frames.

Corner accuracy, for the record (synthetic ×4-supersampled renders, 300–800 mm, 0–60° tilt,
default camera; mean signed radial offset, positive outward): ``CORNER_REFINE_NONE``
−0.55 px, ``CONTOUR`` −0.77 px, ``SUBPIX`` −0.26 px, ``cv2.cornerSubPix`` −0.18 px,
``APRILTAG`` unbiased radially but shifted by about (+0.45, +0.45) px (it counts pixels
from their corner, not their centre) and 50–90 ms on a full frame; the edge fit here
−0.002 px, with an RMS corner error of 0.04 px and at most 0.11 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.glove import MarkerSpec

#: Profiles sampled across each edge.
EDGE_SAMPLES = 16
#: Points per profile, spread evenly over ``[-(h + r), h + r]`` px across the edge (``h``
#: half the black border's width, ``r = EDGE_SEARCH_PX``).
PROFILE_POINTS = 21
#: How far beyond ``h`` the profiles reach: ArUco's contour corners sit up to ~1.5 px off
#: the true edges at steep tilts.
EDGE_SEARCH_PX = 1.5
#: Re-centrings of each profile's window on its gradient centroid (at least 1).
WINDOW_ITERATIONS = 2
#: A refined corner further than this from the detector's is a failed refinement.
MAX_REFINE_SHIFT_PX = 3.0

#: Default ambiguity rule of ``estimate_pose``: the lower-error IPPE solution wins outright
#: only when its mirror's RMS error is at least this many times larger...
AMBIGUITY_RATIO_MAX = 3.0
#: ...and at least this large (pixels). Below it both solutions explain the corners within
#: the noise of sub-pixel corners, whatever their ratio: on 40 mm markers at 300–800 mm with
#: 0.05–0.3 px corner noise, 1.4 % of the lower-error picks with ratio ≥ 3 were the mirror,
#: 0.1 % once the mirror's error must also exceed 0.5 px.
AMBIGUITY_FLOOR_PX = 0.5

#: The smallest margin (pixels) around last frame's marker searched first.
ROI_MARGIN_MIN_PX = 24.0

# Errors below this are zero for the ratio's denominator.
_RMS_EPS_PX = 1e-9
_HOMOGENEOUS_ROW = np.array([0.0, 0.0, 0.0, 1.0])


class CornerRefinement(Enum):
    """How ``MarkerDetector`` refines the detector's corners."""

    #: Sub-pixel edge lines, intersected (``refine_corners``).
    EDGES = "edges"
    #: ArUco's contour corners as they are (integer pixels, about 0.5 px inside).
    NONE = "none"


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
    """

    T_camera_palm: np.ndarray
    corners_px: np.ndarray
    reprojection_error_px: float
    ambiguity_ratio: float

    def __post_init__(self) -> None:
        T = np.array(self.T_camera_palm, dtype=np.float64)
        c = np.array(self.corners_px, dtype=np.float64)
        if T.shape != (4, 4) or np.abs(T[3] - _HOMOGENEOUS_ROW).max() > 1e-9:
            raise InputError("T_camera_palm must be a 4x4 homogeneous transform (last row "
                             f"0, 0, 0, 1), got shape {T.shape}")
        if c.shape != (4, 2):
            raise InputError(f"corners_px must have shape (4, 2), got {c.shape}")
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(c))):
            raise InputError("T_camera_palm and corners_px must be finite")
        err, ratio = float(self.reprojection_error_px), float(self.ambiguity_ratio)
        if not (math.isfinite(err) and err >= 0.0):
            raise InputError(f"reprojection_error_px must be finite and >= 0, got {err}")
        if not ratio >= 1.0:
            raise InputError(f"ambiguity_ratio must be >= 1, got {ratio}")
        T.setflags(write=False)
        c.setflags(write=False)
        object.__setattr__(self, "T_camera_palm", T)
        object.__setattr__(self, "corners_px", c)
        object.__setattr__(self, "reprojection_error_px", err)
        object.__setattr__(self, "ambiguity_ratio", ratio)

    @property
    def R_camera_palm(self) -> np.ndarray:
        """(3, 3) float64, rotation of the palm frame in the camera frame."""
        return self.T_camera_palm[:3, :3]

    @property
    def t_camera_palm_mm(self) -> np.ndarray:
        """(3,) float64, mm, camera frame: the marker's centre."""
        return self.T_camera_palm[:3, 3]


def aruco_dictionary(spec: MarkerSpec) -> cv2.aruco.Dictionary:
    """The OpenCV predefined dictionary that ``spec`` names."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))


def cells_per_side(spec: MarkerSpec) -> int:
    """Cells across the printed square: the dictionary's bits plus a one-cell black border."""
    return int(aruco_dictionary(spec).markerSize) + 2


def make_aruco_detector(spec: MarkerSpec, *,
                        threshold_window_px: int | None = None) -> cv2.aruco.ArucoDetector:
    """An ArUco detector for ``spec``'s dictionary that leaves corners unrefined.

    Unrefined corners are all ``refine_corners`` needs, and OpenCV's own refinements cost
    time (``CORNER_REFINE_APRILTAG``: 50–90 ms per 640×480 frame) or add bias.

    Parameters
    ----------
    spec : MarkerSpec
    threshold_window_px : int, optional
        None keeps OpenCV's scan of three adaptive-threshold windows (3, 13 and 23 px), the
        most robust. One odd window (e.g. 9) thresholds once: two to three times faster
        (synthetic 640×480 glove frames: 0.5 instead of 1.5 ms on a plain background, 2.1
        instead of 5.4 ms on clutter), for slightly fewer detections of small, blurred
        markers (242 instead of 245 of 300 hard random views).
    """
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    if threshold_window_px is not None:
        window = int(threshold_window_px)
        if window != threshold_window_px or window < 3 or window % 2 == 0:
            raise InputError("threshold_window_px must be an odd whole number of pixels >= 3, "
                             f"got {threshold_window_px!r}")
        params.adaptiveThreshWinSizeMin = window
        params.adaptiveThreshWinSizeMax = window
    return cv2.aruco.ArucoDetector(aruco_dictionary(spec), params)


def detect_corners(gray: np.ndarray, aruco_detector: cv2.aruco.ArucoDetector,
                   marker_id: int) -> np.ndarray | None:
    """The corners of the marker ``marker_id``, as the ArUco detector finds them.

    Parameters
    ----------
    gray : (H, W) uint8
    aruco_detector : cv2.aruco.ArucoDetector
        From ``make_aruco_detector`` (or any detector of the right dictionary).
    marker_id : int
        Other ids in view are ignored. If the id appears more than once the largest wins.

    Returns
    -------
    (4, 2) float64, pixels (u, v), ArUco corner order; or None when the marker is not seen
    """
    corners, ids, _ = aruco_detector.detectMarkers(gray)
    if ids is None:
        return None
    found = [np.asarray(c, dtype=np.float64).reshape(4, 2)
             for c, i in zip(corners, ids.reshape(-1), strict=True) if int(i) == marker_id]
    if not found:
        return None
    return max(found, key=lambda c: abs(_signed_area(c)))


def detect_corners_near(gray: np.ndarray, aruco_detector: cv2.aruco.ArucoDetector,
                        marker_id: int, last_corners_px: np.ndarray) -> np.ndarray | None:
    """``detect_corners`` on the region around last frame's corners only.

    The region is the corners' bounding box grown by one marker side (at least
    ``ROI_MARGIN_MIN_PX``) on every side: a hand moving 1 m/s at 450 mm moves a 40 mm marker
    by about half its side per 30 fps frame. Detection cost scales with the area searched,
    and background clutter far from the hand no longer produces candidates, so this is
    several times faster than the full frame on cluttered scenes. Returns None when the
    marker is not in the region (the caller then searches the whole frame).
    """
    h, w = gray.shape
    lo = last_corners_px.min(axis=0)
    hi = last_corners_px.max(axis=0)
    margin = max(float(np.max(hi - lo)), ROI_MARGIN_MIN_PX)
    x0, y0 = (max(int(v), 0) for v in np.floor(lo - margin))
    x1, y1 = int(min(np.ceil(hi[0] + margin) + 1, w)), int(min(np.ceil(hi[1] + margin) + 1, h))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    found = detect_corners(np.ascontiguousarray(gray[y0:y1, x0:x1]), aruco_detector,
                           marker_id)
    return None if found is None else found + np.array([x0, y0], dtype=np.float64)


def refine_corners(gray: np.ndarray, corners_px: np.ndarray, camera: CameraModel, *,
                   cells: int) -> np.ndarray:
    """Sub-pixel corners from lines fitted to the marker's four outer edges.

    ``EDGE_SAMPLES`` profiles cross every edge of the detector's quadrilateral, reaching
    ``h + EDGE_SEARCH_PX`` px to either side, with ``h`` half the black border's width
    (1–3 px). Within ``h`` of each profile's steepest dark-to-light rise, the centroid of
    the rise is an edge point: the window sees the border's outer edge, not the data cells
    or whatever lies beyond the white margin. A gradient-weighted total-least-squares line
    through an edge's points, in undistorted normalised coordinates, is the edge; the
    intersections of consecutive edges are the corners.

    Parameters
    ----------
    gray : (H, W) uint8
    corners_px : (4, 2) float, pixels (u, v)
        Corners within ~2 px of the true ones, ArUco order (as ``detect_corners`` gives).
    camera : CameraModel
        Its distortion, if any, is undone before the lines are fitted.
    cells : int
        Cells across the printed square, border included (``cells_per_side``).

    Returns
    -------
    (4, 2) float64, pixels (u, v), ArUco order. ``corners_px`` unchanged when the edges
    cannot be measured (an edge without contrast, or a corner that would move more than
    ``MAX_REFINE_SHIFT_PX``): a partly hidden marker keeps its unrefined corners.
    """
    start = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    refined = _fit_edges(gray, start, camera, cells)
    if refined is None or np.max(np.linalg.norm(refined - start, axis=1)) > MAX_REFINE_SHIFT_PX:
        return start
    return refined


def estimate_pose(corners_px: np.ndarray, spec: MarkerSpec, camera: CameraModel,
                  previous: MarkerPose | None = None, *,
                  ambiguity_ratio_max: float = AMBIGUITY_RATIO_MAX,
                  ambiguity_floor_px: float = AMBIGUITY_FLOOR_PX) -> MarkerPose:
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
    ambiguity_floor_px : float, pixels, >= 0

    Returns
    -------
    MarkerPose
    """
    corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    object_points = spec.object_points()
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        object_points, corners, camera.camera_matrix, camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE)
    poses = [_transform(r, t) for r, t in zip(rvecs, tvecs, strict=True)]
    points_camera = np.concatenate([object_points @ T[:3, :3].T + T[:3, 3] for T in poses])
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
        chosen = min(range(len(poses)), key=lambda k: rotation_angle_rad(
            poses[k][:3, :3], previous.R_camera_palm))
    return MarkerPose(poses[chosen], corners, float(errors[chosen]), ratio)


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (radians, 0..π) of the rotation taking ``R_b`` to ``R_a``, both (3, 3)."""
    cos = (float(np.trace(R_a.T @ R_b)) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cos)))


class MarkerDetector:
    """Finds the palm marker in frames: detection, corner refinement, pose.

    Holds the OpenCV detector and the last pose it returned, which disambiguates the next
    frame's pose (``estimate_pose``). The pose survives frames where the marker is not
    seen; ``reset`` forgets it (e.g. at a cut in the video).

    Parameters
    ----------
    spec : MarkerSpec
    camera : CameraModel
        Frames must have its size.
    refine : CornerRefinement
        ``EDGES`` (default) or ``NONE`` (the detector's corners, biased ~0.5 px inward).
    ambiguity_ratio_max, ambiguity_floor_px : float
        The ambiguity rule of ``estimate_pose``.
    threshold_window_px : int, optional
        Speed for robustness in the ArUco detection (``make_aruco_detector``).
    """

    def __init__(self, spec: MarkerSpec, camera: CameraModel, *,
                 refine: CornerRefinement = CornerRefinement.EDGES,
                 ambiguity_ratio_max: float = AMBIGUITY_RATIO_MAX,
                 ambiguity_floor_px: float = AMBIGUITY_FLOOR_PX,
                 threshold_window_px: int | None = None) -> None:
        if not isinstance(refine, CornerRefinement):
            choices = ", ".join(f"CornerRefinement.{m.name}" for m in CornerRefinement)
            raise InputError(f"refine must be one of {choices}, got {refine!r}")
        if not (math.isfinite(ambiguity_ratio_max) and ambiguity_ratio_max >= 1.0):
            raise InputError(f"ambiguity_ratio_max must be >= 1, got {ambiguity_ratio_max}")
        if not (math.isfinite(ambiguity_floor_px) and ambiguity_floor_px >= 0.0):
            raise InputError(f"ambiguity_floor_px must be >= 0 px, got {ambiguity_floor_px}")
        self.spec = spec
        self.camera = camera
        self.refine = refine
        self.ambiguity_ratio_max = float(ambiguity_ratio_max)
        self.ambiguity_floor_px = float(ambiguity_floor_px)
        self._aruco = make_aruco_detector(spec, threshold_window_px=threshold_window_px)
        self._cells = cells_per_side(spec)
        self._previous: MarkerPose | None = None
        self._last_corners: np.ndarray | None = None

    @property
    def previous(self) -> MarkerPose | None:
        """The last pose ``detect`` returned, or None."""
        return self._previous

    def reset(self) -> None:
        """Forget the previous pose."""
        self._previous = None
        self._last_corners = None

    def detect(self, image: np.ndarray, *,
               previous: MarkerPose | None = None) -> MarkerPose | None:
        """The marker's pose in one frame.

        Parameters
        ----------
        image : (H, W) uint8 gray or (H, W, 3) uint8 BGR
            H, W the camera's height and width.
        previous : MarkerPose, optional
            Overrides the held previous pose for this frame's disambiguation.

        Returns
        -------
        MarkerPose, or None when the marker is not in view

        Raises
        ------
        InputError
            ``image`` of the wrong type, dtype, shape or size.
        """
        gray = _as_gray(image, self.camera)
        corners = None
        if self._last_corners is not None:
            corners = detect_corners_near(gray, self._aruco, self.spec.marker_id,
                                          self._last_corners)
        if corners is None:
            corners = detect_corners(gray, self._aruco, self.spec.marker_id)
        self._last_corners = corners
        if corners is None:
            return None
        if self.refine is CornerRefinement.EDGES:
            corners = refine_corners(gray, corners, self.camera, cells=self._cells)
        pose = estimate_pose(
            corners, self.spec, self.camera,
            previous if previous is not None else self._previous,
            ambiguity_ratio_max=self.ambiguity_ratio_max,
            ambiguity_floor_px=self.ambiguity_floor_px)
        self._previous = pose
        return pose


# --------------------------------------------------------------------------- internals


def _as_gray(image: np.ndarray, camera: CameraModel) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise InputError(f"frame must be a NumPy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise InputError(f"frame must be uint8 (8-bit gray or BGR), got {image.dtype}; "
                         "convert with np.clip(frame, 0, 255).astype(np.uint8)")
    if image.ndim == 3 and image.shape[2] == 3:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif image.ndim == 2:
        gray = image
    else:
        raise InputError(f"frame must be (H, W) gray or (H, W, 3) BGR, got shape "
                         f"{image.shape}")
    if gray.shape != (camera.height, camera.width):
        raise InputError(f"frame is {gray.shape[1]}x{gray.shape[0]} but the camera model is "
                         f"{camera.width}x{camera.height}; use the calibration of this "
                         "resolution (or CameraModel.scaled)")
    return gray


def _signed_area(polygon: np.ndarray) -> float:
    """Shoelace area, positive for clockwise on screen (v down), as ArUco orders corners."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * y[_NEXT] - x[_NEXT] * y))


def _bilinear(gray: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``gray`` at (..., 2) pixel positions (integers are centres),
    clamped to the image; float64."""
    h, w = gray.shape
    # Clamped just inside the last pixel so that its right and lower neighbours exist.
    u = np.clip(points_px[..., 0], 0.0, w - 1.0 - 1e-6)
    v = np.clip(points_px[..., 1], 0.0, h - 1.0 - 1e-6)
    u0, v0 = u.astype(np.intp), v.astype(np.intp)
    fu, fv = u - u0, v - v0
    flat = gray.reshape(-1)
    i = v0 * w + u0
    p00, p01 = flat.take(i).astype(np.float64), flat.take(i + 1)
    p10, p11 = flat.take(i + w).astype(np.float64), flat.take(i + w + 1)
    top = p00 + (p01 - p00) * fu
    bottom = p10 + (p11 - p10) * fu
    return top + (bottom - top) * fv


# Corner indices: the next one (edge k runs from corner k to corner _NEXT[k]), the
# previous one, and the opposite one.
_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])
_OPPOSITE = np.array([2, 3, 0, 1])
_ALONG = np.linspace(0.0, 1.0, EDGE_SAMPLES)
_ACROSS = np.linspace(-1.0, 1.0, PROFILE_POINTS)


def _fit_edges(gray: np.ndarray, corners: np.ndarray, camera: CameraModel,
               cells: int) -> np.ndarray | None:
    """``refine_corners``' computation; None when an edge shows no dark-to-light step."""
    chord = corners[_NEXT] - corners
    length = np.hypot(chord[:, 0], chord[:, 1])  # (4,) px
    # Outward normals: ArUco's order runs clockwise on screen for a marker facing the camera.
    outward = np.column_stack([chord[:, 1], -chord[:, 0]]) / length[:, None]
    if _signed_area(corners) < 0:
        outward = -outward
    # Distances from each edge to the two far corners, px: together twice the marker's
    # width across that edge, so a quarter of their sum per cell is half the border's width.
    across = (np.abs(np.sum((corners[_OPPOSITE] - corners) * outward, axis=1))
              + np.abs(np.sum((corners[_PREV] - corners) * outward, axis=1)))
    half_width = np.minimum(np.maximum(0.25 * across / cells, 1.0), 3.0)  # h, px

    # Profile positions along each edge, evenly spaced in undistorted coordinates, from
    # just clear of the corners' blur (the lines' ends pin the corners).
    reach = half_width + EDGE_SEARCH_PX
    margin = np.minimum((half_width + 0.5) / length, 0.25)[:, None]
    t = margin + (1.0 - 2.0 * margin) * _ALONG  # (4, S)
    xy = camera.normalized(corners)
    xy_base = xy[:, None, :] + t[..., None] * (xy[_NEXT] - xy)[:, None, :]
    base = camera.project(np.concatenate(
        [xy_base.reshape(-1, 2), np.ones((4 * EDGE_SAMPLES, 1))], axis=1)
    ).reshape(4, EDGE_SAMPLES, 2)

    offsets = reach[:, None] * _ACROSS  # (4, P) px along the outward normal
    points = base[:, :, None, :] + offsets[:, None, :, None] * outward[:, None, None, :]
    rise = np.maximum(np.diff(_bilinear(gray, points), axis=2), 0.0)  # (4, S, P - 1)
    # Each profile's edge: the gradient centroid in a window of ±h, started at the steepest
    # rise and moved onto its own centroid, so that it sits symmetric about the edge and
    # reaches neither the data cells nor beyond the white margin. Each difference counts
    # with the fraction of its interval inside the window: a window that moves by less than
    # a sample step still moves the centroid, free of the sampling grid's phase.
    start, stop = offsets[:, None, :-1], offsets[:, None, 1:]  # (4, 1, P - 1)
    mid = 0.5 * (start + stop)
    step = stop[..., :1] - start[..., :1]
    h = half_width[:, None, None]
    shift = np.take_along_axis(mid, rise.argmax(axis=2, keepdims=True), axis=2)  # (4, S, 1)
    for _ in range(WINDOW_ITERATIONS):
        inside = np.clip(np.minimum(stop, shift + h) - np.maximum(start, shift - h), 0.0, step)
        windowed = rise * (inside / step)
        weight = windowed.sum(axis=2, keepdims=True)  # (4, S, 1)
        shift = np.where(weight > 0.0, (windowed * mid).sum(axis=2, keepdims=True)
                         / np.maximum(weight, 1e-12), shift)
    weight = weight[..., 0]  # (4, S)
    total = weight.sum(axis=1)
    if total.min() <= 0.0:
        return None
    edge_px = base + shift * outward[:, None, :]

    # Gradient-weighted total least squares per edge, in normalised coordinates.
    edge_xy = camera.normalized(edge_px.reshape(-1, 2)).reshape(4, EDGE_SAMPLES, 2)
    w = weight / total[:, None]
    centroid = (w[..., None] * edge_xy).sum(axis=1)  # (4, 2)
    dx = edge_xy[..., 0] - centroid[:, :1]
    dy = edge_xy[..., 1] - centroid[:, 1:]
    sxx, syy, sxy = (w * dx * dx).sum(axis=1), (w * dy * dy).sum(axis=1), (w * dx * dy).sum(1)
    direction = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    normal = np.column_stack([-np.sin(direction), np.cos(direction)])
    lines = np.column_stack([normal, -np.sum(normal * centroid, axis=1)])
    # Corner k starts edge k and ends edge k - 1: the lines' homogeneous cross product.
    a, b = lines[_PREV], lines
    w_meet = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    if np.min(np.abs(w_meet)) < 1e-12:
        return None
    x_meet = (a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]) / w_meet
    y_meet = (a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]) / w_meet
    refined = camera.project(np.column_stack([x_meet, y_meet, np.ones(4)]))
    return refined if np.all(np.isfinite(refined)) else None


def _transform(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T
