"""The palm marker: find the printed ArUco square, refine its corners, estimate its 6-DoF pose,
and keep the pose while fingers cover part of the marker.

Four stages, each of pure functions, and a thin shell (``MarkerDetector``) that holds the
OpenCV detector, the previous pose and what tracking needs:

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
4. Partial views (``marker_pattern``, ``fit_pattern_pose``, ``accept_pattern_fit``): ArUco
   needs the whole outline, and a fingertip over one corner either loses the marker or,
   worse, bends that corner and the pose with it (on the synthetic glove up to 58 mm and
   80° off, with the reprojection error of a good pose). Every black/white boundary of the
   printed cells is a straight edge at a known place in the palm frame; from a pose near
   the truth (ArUco's, or last frame's moved on by last frame's motion, or where optical
   flow of the pattern's corners puts it, ``flow_start_pose``) each edge is searched along
   its image normal, steps without the print's ink and paper on their two sides (an
   occluder's) are dropped, and the pose is fitted point-to-line by robust Gauss-Newton,
   turning about the marker's centre. Model points are always the printed ones, so
   nothing drifts. A fit counts only when enough well-spread edges pin it down, its
   covariance is small, and the cells read the print; else the answer is None. About
   1.4 ms a fit (92 edge points of a 4×4 marker), 2.5–2.8 ms a tracked frame in all, on
   one thread.

On rendered glove sequences (fist, scissors, free, curl; 90 frames, 3 seeds each) the pose
is within 5 mm / 3° on every frame with at least half of the marker visible, counted from
the first frame with a pose (median errors 0.04–0.14 mm, 0.02–0.06°; ArUco alone finds the
marker in 2–41 % of those frames, within 5 mm / 3° in 0–19 %); painted occluders in the
glove cloth's grey are tracked up to about half of the marker; no pose more than 5 mm or
3° off was returned on any frame.

Corner accuracy, for the record (synthetic ×4-supersampled renders, 300–800 mm, 0–60° tilt,
default camera; mean signed radial offset, positive outward): ``CORNER_REFINE_NONE``
−0.55 px, ``CONTOUR`` −0.77 px, ``SUBPIX`` −0.26 px, ``cv2.cornerSubPix`` −0.18 px,
``APRILTAG`` unbiased radially but shifted by about (+0.45, +0.45) px (it counts pixels
from their corner, not their centre) and 50–90 ms on a full frame; the edge fit here
−0.002 px, with an RMS corner error of 0.04 px and at most 0.11 px.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache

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

#: A detection is trusted without the pattern fit (``MarkerDetector._consistent``) when
#: its corners' RMS reprojection error is at most this (pixels)...
TRUST_RMS_PX = 0.08
#: ...its mirror solution explains the corners at least this many times worse...
TRUST_RATIO = 5.0
#: ...and it moved at most this far and turned at most this much since last frame.
TRUST_STEP_MM = 25.0
TRUST_TURN_RAD = math.radians(8.0)

#: The smallest margin (pixels) around last frame's marker searched first.
ROI_MARGIN_MIN_PX = 24.0

#: Near last frame's marker, ArUco thresholds once, with a window about one cell of that
#: marker wide (odd, at least this), instead of scanning three windows: on the bench's
#: five motions (450 frames) 0.6 ms less per frame with the same palm error (median
#: 0.131 mm, max 2.67 mm); six detections of 305 became tracked ones.
NEAR_WINDOW_MIN_PX = 3

# Errors below this are zero for the ratio's denominator.
_RMS_EPS_PX = 1e-9
_HOMOGENEOUS_ROW = np.array([0.0, 0.0, 0.0, 1.0])


class CornerRefinement(Enum):
    """How ``MarkerDetector`` refines the detector's corners."""

    #: Sub-pixel edge lines, intersected (``refine_corners``).
    EDGES = "edges"
    #: ArUco's contour corners as they are (integer pixels, about 0.5 px inside).
    NONE = "none"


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


def aruco_dictionary(spec: MarkerSpec) -> cv2.aruco.Dictionary:
    """The OpenCV predefined dictionary that ``spec`` names."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))


def cells_per_side(spec: MarkerSpec) -> int:
    """Cells across the printed square: the dictionary's bits plus a one-cell black border."""
    return int(aruco_dictionary(spec).markerSize) + 2


def make_aruco_detector(
    spec: MarkerSpec, *, threshold_window_px: int | None = None
) -> cv2.aruco.ArucoDetector:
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
            raise InputError(
                "threshold_window_px must be an odd whole number of pixels >= 3, "
                f"got {threshold_window_px!r}"
            )
        params.adaptiveThreshWinSizeMin = window
        params.adaptiveThreshWinSizeMax = window
    return cv2.aruco.ArucoDetector(aruco_dictionary(spec), params)


def detect_corners(
    gray: np.ndarray, aruco_detector: cv2.aruco.ArucoDetector, marker_id: int
) -> np.ndarray | None:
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
    found = [
        np.asarray(c, dtype=np.float64).reshape(4, 2)
        for c, i in zip(corners, ids.reshape(-1), strict=True)
        if int(i) == marker_id
    ]
    if not found:
        return None
    return max(found, key=lambda c: abs(_signed_area(c)))


def detect_corners_near(
    gray: np.ndarray,
    aruco_detector: cv2.aruco.ArucoDetector,
    marker_id: int,
    last_corners_px: np.ndarray,
) -> np.ndarray | None:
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
    found = detect_corners(np.ascontiguousarray(gray[y0:y1, x0:x1]), aruco_detector, marker_id)
    return None if found is None else found + np.array([x0, y0], dtype=np.float64)


def refine_corners(
    gray: np.ndarray, corners_px: np.ndarray, camera: CameraModel, *, cells: int
) -> np.ndarray:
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


def estimate_pose(
    corners_px: np.ndarray,
    spec: MarkerSpec,
    camera: CameraModel,
    previous: MarkerPose | None = None,
    *,
    ambiguity_ratio_max: float = AMBIGUITY_RATIO_MAX,
    ambiguity_floor_px: float = AMBIGUITY_FLOOR_PX,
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
    ambiguity_floor_px : float, pixels, >= 0

    Returns
    -------
    MarkerPose
    """
    corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    object_points = spec.object_points()
    poses = _square_poses(corners, spec, camera)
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
        chosen = min(
            range(len(poses)),
            key=lambda k: rotation_angle_rad(poses[k][:3, :3], previous.R_camera_palm),
        )
    return MarkerPose(poses[chosen], corners, float(errors[chosen]), ratio)


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (radians, 0..π) of the rotation taking ``R_b`` to ``R_a``, both (3, 3)."""
    cos = (float(np.trace(R_a.T @ R_b)) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cos)))


# --------------------------------------------------------------------------- partial views
#
# ArUco needs the whole outline and a decodable inside, so a finger over one corner loses the
# marker (or, worse, bends a corner and with it the pose). The printed face itself is a
# known picture: every black/white boundary of its cells is a straight edge whose place in
# the palm frame is exact. From a pose close to the truth (last frame's, or ArUco's corner
# pose) each edge is searched along its image normal, edges whose two sides do not look like
# ink and paper are dropped, and the pose is fitted to the remaining ones, point to line, by
# robust Gauss-Newton. The model points are always the printed ones, so nothing accumulates
# from frame to frame; and a pose is accepted only when the edges found pin it down
# (``accept_pattern_fit``), so that a bad fit is None rather than a confident wrong pose.

#: Positions of the edge points along each cell-side segment of a boundary, as fractions of
#: the segment: clear of the segment's ends, where the perpendicular edges' blur is.
SEGMENT_FRACTIONS = (0.3, 0.7)
#: Search along the normal in the first pass, as a fraction of the local cell size: an edge
#: of the same polarity is at least two cells away, one of the other polarity one cell.
COARSE_REACH_CELLS = 0.45
#: Search in the later passes, pixels (at most ``COARSE_REACH_CELLS`` of a cell).
FINE_REACH_PX = 1.5
#: Most passes of search-and-fit in ``fit_pattern_pose``...
FIT_MAX_PASSES = 5
#: ...which stops after a fine pass that moved the marker's corners by less than this, px.
SETTLED_PX = 0.05
#: Gauss-Newton (re-weighted) iterations per pass.
GAUSS_NEWTON_ITERATIONS = 4
#: Points per search profile.
FIT_PROFILE_POINTS = 17
#: Where an edge's two sides are read, in cells from the edge (cell centres are at 0.5).
SIDE_SAMPLE_CELLS = 0.3
#: The two sides must match the print's ink and paper levels within this fraction of their
#: contrast; the glove's cloth next to ink is darker than paper by about 26 % of it.
LEVEL_TOLERANCE = 0.2
#: An edge point fits the pose when its normal distance to the projected edge is below this.
INLIER_PX = 0.75

#: ``accept_pattern_fit``: the fewest edge points that must fit...
MIN_INLIERS = 12
#: ...spread over at least this fraction of the marker's area (their convex hull)...
MIN_HULL_FRACTION = 0.3
#: ...with at most this RMS normal distance...
MAX_FIT_RMS_PX = 0.4
#: ...and a covariance of at most these standard deviations (marker centre, mm; rotation,
#: radians), computed with a per-point noise of at least ``NOISE_FLOOR_PX``.
MAX_POSITION_STD_MM = 2.0
MAX_ROTATION_STD_RAD = math.radians(1.25)
NOISE_FLOOR_PX = 0.1
#: Cell samples: at least this fraction must show the expected ink or paper, and at most
#: this fraction the opposite one (a pose a cell off reads the pattern shifted).
MIN_VISIBLE_FRACTION = 0.3
MAX_CONTRADICTED_FRACTION = 0.1

#: ``MarkerDetector``: a detection whose corners lie further than this from where the edge
#: fit puts them has a corner or an outer edge covered; the edge fit replaces it. On
#: synthetic glove sequences the two agree within 0.02 px (median), 0.04 px (95 %) on
#: unoccluded markers...
CORNER_DISAGREEMENT_PX = 0.25
#: ...and in noisier images within about the fit's RMS edge residual (0.29 px against 0.29
#: px on a 27 px marker of OpenCV's ChArUco photo): the threshold is at least this many
#: times that RMS.
CORNER_DISAGREEMENT_RMS = 2.0
#: An ambiguous detection's mirror pose replaces it when its edge fit's cost is below this
#: fraction of the detection's; and of two different accepted fits (``best_pattern_fit``)
#: the cheaper one wins only below this fraction of the other's cost.
MIRROR_COST_RATIO = 0.5
#: Two fits closer than this are the same answer (``best_pattern_fit``).
AGREEMENT_MM = 2.0
AGREEMENT_RAD = math.radians(2.0)
#: Frames a held pose stays a starting point for tracking.
TRACK_MAX_AGE_FRAMES = 2

#: ``flow_start_pose``: Lucas-Kanade window (px) and pyramid levels above the image...
FLOW_WINDOW_PX = 11
FLOW_LEVELS = 2
#: ...the largest forward-backward discrepancy of a followed feature, px...
FLOW_CHECK_PX = 0.5
#: ...and the fewest features that must follow (and fit the homography).
MIN_FLOW_POINTS = 6


@dataclass(frozen=True)
class MarkerPattern:
    """The printed face's known geometry: its black/white edges and its cells.

    Built by ``marker_pattern`` from the dictionary's bits; the marker frame is the palm
    frame (docs/conventions.md), the printed square spans ``[-s/2, s/2]²`` on ``z = 0``.

    Parameters
    ----------
    edge_points_palm : (N, 3) float64, mm, palm frame
        Points on the boundaries between black and white cells, ``SEGMENT_FRACTIONS`` along
        each cell-side segment, the outline against the white margin included.
    edge_tangents_palm : (N, 3) float64, unit, palm frame
        Each boundary's direction.
    edge_normals_palm : (N, 3) float64, unit, palm frame
        In the marker's plane, perpendicular to the boundary, from its black side to its
        white side.
    edge_outline : (N,) bool
        The point is on the marker's outline.
    cell_points_palm : (M, 3) float64, mm, palm frame
        3×3 sample points inside each cell of the printed square (border cells included).
    cell_points_white : (M,) bool
        The sample lies on a white cell.
    corners_palm : (4, 3) float64, mm, palm frame
        The printed square's corners in ArUco order (``MarkerSpec.object_points``).
    feature_points_palm : (K, 3) float64, mm, palm frame
        Cell corners where the black/white boundary turns or crosses (not where it runs
        straight): textured in two directions, so optical flow can follow them.
    cell_mm : float, mm
        Side of one cell.
    size_mm : float, mm
        Side of the printed square.
    """

    edge_points_palm: np.ndarray
    edge_tangents_palm: np.ndarray
    edge_normals_palm: np.ndarray
    edge_outline: np.ndarray
    cell_points_palm: np.ndarray
    cell_points_white: np.ndarray
    corners_palm: np.ndarray
    feature_points_palm: np.ndarray
    cell_mm: float
    size_mm: float


@dataclass(frozen=True)
class PrintLevels:
    """Grey levels of the print's ink and paper in one frame (gray image units).

    Parameters
    ----------
    ink, paper : float, grey levels
        ``paper > ink``.
    """

    ink: float
    paper: float

    @property
    def contrast(self) -> float:
        """``paper - ink``, grey levels."""
        return self.paper - self.ink


@dataclass(frozen=True)
class PatternFit:
    """A pose fitted to the printed pattern's visible edges (``fit_pattern_pose``).

    Parameters
    ----------
    T_camera_palm : (4, 4) float64, mm
    edge_px : (N, 2) float64, pixels (u, v)
        Where the last search found each of ``MarkerPattern``'s edge points.
    edge_normals_px : (N, 2) float64, unit
        The image directions, dark to light, it searched them along.
    found : (N,) bool
        The edge points found with ink and paper on their two sides.
    inliers : (N,) bool
        Those of them within ``INLIER_PX`` of the fitted pose's edges.
    residuals_px : (N,) float64, pixels
        Signed normal distance of each found edge point to the pose's edge (NaN where not
        found).
    rms_px : float, pixels
        RMS normal distance of the inliers to the fitted pose's edges (inf without inliers).
    covariance : (6, 6) float64
        Of the pose's perturbation ``(ω, v)`` (rad, mm, camera frame: a turn ``ω`` about the
        marker's centre, then a move ``v`` of the centre), for a per-point noise of
        ``max(rms_px, NOISE_FLOOR_PX)``; inf where the edges do not constrain it.
    hull_fraction : float
        Area of the inliers' convex hull over the marker's area, in the marker plane.
    visible_fraction : float
        Fraction of ``cell_points_palm`` that show the expected ink or paper.
    contradicted_fraction : float
        Fraction of them that show the opposite one.
    """

    T_camera_palm: np.ndarray
    edge_px: np.ndarray
    edge_normals_px: np.ndarray
    found: np.ndarray
    inliers: np.ndarray
    residuals_px: np.ndarray
    rms_px: float
    covariance: np.ndarray
    hull_fraction: float
    visible_fraction: float
    contradicted_fraction: float

    @property
    def cost_px2(self) -> float:
        """Mean over all N edge points of the squared normal distance to the pose's edges,
        capped at ``INLIER_PX²`` (which points not found count), pixels²: lower is better,
        comparable between poses fitted in the same frame."""
        return float(np.mean(_capped_square(self.residuals_px, self.found)))

    @property
    def found_count(self) -> int:
        return int(np.count_nonzero(self.found))

    @property
    def inlier_count(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def position_std_mm(self) -> float:
        """Largest standard deviation of the marker centre's position, mm."""
        cov = self.covariance[3:, 3:]
        if not np.all(np.isfinite(cov)):
            return math.inf
        return math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))

    @property
    def rotation_std_rad(self) -> float:
        """Largest standard deviation of the rotation, radians."""
        cov = self.covariance[:3, :3]
        if not np.all(np.isfinite(cov)):
            return math.inf
        return math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))


@lru_cache(maxsize=16)
def marker_pattern(spec: MarkerSpec) -> MarkerPattern:
    """The edges and cells of ``spec``'s printed marker (cached per spec).

    Parameters
    ----------
    spec : MarkerSpec

    Returns
    -------
    MarkerPattern
    """
    n = cells_per_side(spec)
    white = (
        cv2.aruco.generateImageMarker(aruco_dictionary(spec), spec.marker_id, n, borderBits=1) > 127
    )
    # One ring of white margin, so that the outline is a boundary like the others.
    grid = np.pad(white, 1, constant_values=True)
    cell = spec.size_mm / n
    half = spec.size_mm / 2.0

    def x_of(col: float) -> float:  # left edge of padded column ``col``, mm
        return -half + (col - 1) * cell

    def y_of(row: float) -> float:  # top edge of padded row ``row``, mm
        return half - (row - 1) * cell

    points, tangents, normals, outline = [], [], [], []
    m = n + 2
    for r in range(m):
        for c in range(m):
            for dr, dc in ((0, 1), (1, 0)):
                r2, c2 = r + dr, c + dc
                if r2 >= m or c2 >= m or grid[r, c] == grid[r2, c2]:
                    continue
                on_outline = not (
                    0 < r < m - 1 and 0 < c < m - 1 and 0 < r2 < m - 1 and 0 < c2 < m - 1
                )
                sign = 1.0 if grid[r2, c2] else -1.0  # toward the white cell
                for f in SEGMENT_FRACTIONS:
                    if dc == 1:  # cells side by side: a vertical boundary
                        points.append((x_of(c2), y_of(r) - f * cell, 0.0))
                        tangents.append((0.0, -1.0, 0.0))
                        normals.append((sign, 0.0, 0.0))
                    else:  # one above the other: a horizontal boundary
                        points.append((x_of(c) + f * cell, y_of(r2), 0.0))
                        tangents.append((1.0, 0.0, 0.0))
                        normals.append((0.0, -sign, 0.0))
                    outline.append(on_outline)

    offsets = (np.array([0.25, 0.5, 0.75]) - 0.5) * cell
    centres = [
        ((x_of(c + 1) + 0.5 * cell), (y_of(r + 1) - 0.5 * cell), bool(white[r, c]))
        for r in range(n)
        for c in range(n)
    ]
    cell_points = np.array(
        [(x + dx, y + dy, 0.0) for x, y, _ in centres for dy in offsets for dx in offsets]
    )
    cell_white = np.repeat(np.array([w for _, _, w in centres]), offsets.size**2)
    # Grid vertex (r, c) of the padded grid is the top-left corner of padded cell (r, c).
    features = []
    for r in range(1, m):
        for c in range(1, m):
            a, b, d, e = grid[r - 1, c - 1], grid[r - 1, c], grid[r, c - 1], grid[r, c]
            straight = (a == b and d == e) or (a == d and b == e)
            if not straight:
                features.append((x_of(c), y_of(r), 0.0))
    pattern = MarkerPattern(
        edge_points_palm=np.array(points),
        edge_tangents_palm=np.array(tangents),
        edge_normals_palm=np.array(normals),
        edge_outline=np.array(outline, dtype=bool),
        cell_points_palm=cell_points,
        cell_points_white=cell_white,
        corners_palm=spec.object_points(),
        feature_points_palm=np.array(features),
        cell_mm=cell,
        size_mm=float(spec.size_mm),
    )
    for value in vars(pattern).values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)  # shared by every detector of this spec (cached)
    return pattern


def print_levels(
    gray: np.ndarray, pattern: MarkerPattern, T_camera_palm: np.ndarray, camera: CameraModel
) -> PrintLevels | None:
    """The ink and paper grey levels of a marker seen at ``T_camera_palm``.

    Medians of the cells' samples by the colour they should have: robust to a covered
    minority of the cells.

    Parameters
    ----------
    gray : (H, W) uint8
    pattern : MarkerPattern
    T_camera_palm : (4, 4) float, mm
    camera : CameraModel

    Returns
    -------
    PrintLevels, or None when the marker is behind the camera or shows no contrast
    """
    p = pattern.cell_points_palm @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
    if np.any(p[:, 2] <= 0.0):
        return None
    values = _bilinear(gray, camera.project(p))
    ink = float(np.median(values[~pattern.cell_points_white]))
    paper = float(np.median(values[pattern.cell_points_white]))
    return PrintLevels(ink, paper) if paper > ink else None


def fit_pattern_pose(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    T_start: np.ndarray,
    levels: PrintLevels,
    *,
    coarse: bool = True,
    max_passes: int = FIT_MAX_PASSES,
) -> PatternFit | None:
    """Fit the marker's pose to the visible edges of its printed pattern.

    Each pass projects the pattern's edge points with the current pose, searches every edge
    along its image normal for its dark-to-light step, keeps the steps with ``levels``'
    ink on their dark side and paper on their light side (an occluder's edge has neither),
    and moves the pose by re-weighted Gauss-Newton (Tukey weights) to put the edges through
    them, point to line. The first pass searches ``COARSE_REACH_CELLS`` of a cell to either
    side (with ``coarse``), and so does the next while the last moved the pattern by more
    than ``FINE_REACH_PX``; then passes search ``FINE_REACH_PX`` until one moves it by less
    than ``SETTLED_PX``.

    Parameters
    ----------
    gray : (H, W) uint8
    pattern : MarkerPattern
    camera : CameraModel
    T_start : (4, 4) float, mm
        A pose within about a third of a cell (in the image) of the truth: last frame's, or
        the pose from ArUco's corners.
    levels : PrintLevels
        The print's ink and paper grey levels (``print_levels``, from an earlier frame).
    coarse : bool
        Start with the wide search; False when ``T_start`` puts the edges within about
        ``FINE_REACH_PX`` of the truth (a pose from ArUco's refined corners).
    max_passes : int, >= 1

    Returns
    -------
    PatternFit, or None when the pattern goes behind the camera or too few edges are found
    to move it
    """
    R = np.array(T_start[:3, :3], dtype=np.float64)
    t = np.array(T_start[:3, 3], dtype=np.float64)
    found = None
    for _ in range(max(int(max_passes), 1)):
        found = _find_edges(gray, pattern, camera, R, t, levels, coarse=coarse)
        if found is None:
            return None
        target_px, normal_px, valid, cell_px = found
        # Graduated Tukey scales: as wide as the search first, so that no edge found is
        # ignored while the pose is still off (a truncated cost has minima there), then
        # ``INLIER_PX`` to drop the edges that are not the pattern's.
        wide = COARSE_REACH_CELLS * cell_px if coarse else np.full_like(cell_px, FINE_REACH_PX)
        solved = _gauss_newton(pattern, target_px, normal_px, valid, wide, R, t, camera)
        if solved is not None:
            solved = _gauss_newton(
                pattern,
                target_px,
                normal_px,
                valid,
                np.full_like(cell_px, INLIER_PX),
                *solved,
                camera,
            )
        if solved is None:
            return None
        moved = float(
            np.max(
                np.linalg.norm(
                    camera.project(pattern.corners_palm @ solved[0].T + solved[1])
                    - camera.project(pattern.corners_palm @ R.T + t),
                    axis=1,
                )
            )
        )
        R, t = solved
        if not coarse and moved < SETTLED_PX:
            break
        coarse = moved > FINE_REACH_PX
    # The last pass's edges were found within a fraction of a pixel of the fitted pose:
    # along straight edges, the points a new search would find.
    assert found is not None
    return _pattern_fit(gray, pattern, camera, _orthonormal(R), t, levels, found)


def evaluate_pattern_pose(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    T_camera_palm: np.ndarray,
    levels: PrintLevels,
) -> PatternFit | None:
    """How well the printed pattern's visible edges agree with a pose, without fitting.

    Parameters and returns as ``fit_pattern_pose``; the returned pose is ``T_camera_palm``
    and its statistics are those of one fine search around it.
    """
    R = np.array(T_camera_palm[:3, :3], dtype=np.float64)
    t = np.array(T_camera_palm[:3, 3], dtype=np.float64)
    found = _find_edges(gray, pattern, camera, R, t, levels, coarse=False)
    return None if found is None else _pattern_fit(gray, pattern, camera, R, t, levels, found)


def pattern_corners(
    fit: PatternFit, pattern: MarkerPattern, camera: CameraModel
) -> np.ndarray | None:
    """The marker's corners from the edge points a fit found, whatever its pose.

    The homography from the marker plane to undistorted normalised image coordinates that
    puts each of the pattern's edges through the point found on it (one linear equation
    per point: the image line through the found point, along the searched edge, contains
    the mapped model point), solved by SVD and re-weighted twice (Tukey, ``INLIER_PX``),
    maps the printed square's corners into the image. Unlike the fit, it has no pose to get
    stuck at: a fit in the wrong one of the planar pose's two valleys still finds the edges
    where they are, and their homography gives corners for ``estimate_pose``.

    Parameters
    ----------
    fit : PatternFit
    pattern : MarkerPattern
    camera : CameraModel

    Returns
    -------
    (4, 2) float64, pixels (u, v), ArUco order; or None with fewer than ``MIN_INLIERS``
    edge points found or a degenerate homography
    """
    ok = fit.found.copy()
    if np.count_nonzero(ok) < MIN_INLIERS:
        return None
    m = fit.edge_px
    along = np.column_stack([-fit.edge_normals_px[:, 1], fit.edge_normals_px[:, 0]])
    x = camera.normalized(m)
    d = camera.normalized(m + along) - x
    normal = np.column_stack([-d[:, 1], d[:, 0]])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-15)
    # Hartley normalisation on both sides.
    centre = x[ok].mean(axis=0)
    spread = math.sqrt(float(np.mean(np.sum((x[ok] - centre) ** 2, axis=1))))
    if spread <= 0.0:
        return None
    k = 1.0 / spread
    lines = np.column_stack([normal, -k * np.sum(normal * (x - centre), axis=1)])
    model = np.column_stack([pattern.edge_points_palm[:, :2] / pattern.size_mm, np.ones(len(m))])
    rows = (lines[:, :, None] * model[:, None, :]).reshape(-1, 9)
    px_per_unit = spread * camera.fx  # normalised-and-scaled units to pixels, roughly
    weight = ok.astype(np.float64)
    H = np.eye(3)
    for _ in range(3):
        use = weight > 0.0
        if np.count_nonzero(use) < 8:
            return None
        _, _, vt = np.linalg.svd(rows[use] * weight[use, None])
        H = vt[-1].reshape(3, 3)
        mapped = model @ H.T
        if np.any(np.abs(mapped[:, 2]) < 1e-12):
            return None
        r = np.sum(lines[:, :2] * mapped[:, :2] / mapped[:, 2:], axis=1) + lines[:, 2]
        u = r * px_per_unit / INLIER_PX
        weight = np.where(ok & (np.abs(u) < 1.0), (1.0 - u * u) ** 2, 0.0)
    corners = np.column_stack([pattern.corners_palm[:, :2] / pattern.size_mm, np.ones(4)])
    mapped = corners @ H.T
    if np.any(np.abs(mapped[:, 2]) < 1e-12):
        return None
    xy = mapped[:, :2] / mapped[:, 2:] / k + centre
    uv = camera.project(np.column_stack([xy, np.ones(4)]))
    return uv if np.all(np.isfinite(uv)) else None


def accept_pattern_fit(fit: PatternFit | None) -> bool:
    """Whether ``fit`` pins the pose down well enough to be returned as a measurement.

    Enough edge points fit (``MIN_INLIERS``), they spread over the marker
    (``MIN_HULL_FRACTION``) and fit closely (``MAX_FIT_RMS_PX``), the covariance they give
    is small (``MAX_POSITION_STD_MM``, ``MAX_ROTATION_STD_RAD``), and the cells read the
    printed pattern (``MIN_VISIBLE_FRACTION``, ``MAX_CONTRADICTED_FRACTION``).
    """
    return (
        fit is not None
        and fit.inlier_count >= MIN_INLIERS
        and fit.hull_fraction >= MIN_HULL_FRACTION
        and fit.rms_px <= MAX_FIT_RMS_PX
        and fit.visible_fraction >= MIN_VISIBLE_FRACTION
        and fit.contradicted_fraction <= MAX_CONTRADICTED_FRACTION
        and fit.position_std_mm <= MAX_POSITION_STD_MM
        and fit.rotation_std_rad <= MAX_ROTATION_STD_RAD
    )


def flow_start_pose(
    previous_gray: np.ndarray,
    gray: np.ndarray,
    pattern: MarkerPattern,
    spec: MarkerSpec,
    camera: CameraModel,
    T_previous: np.ndarray,
) -> np.ndarray | None:
    """A starting pose for ``fit_pattern_pose`` from the pattern's motion since last frame.

    The pattern's corner features (``feature_points_palm``) where ``T_previous`` puts them
    last frame are followed into this one by pyramidal Lucas-Kanade on the marker's region
    (kept when the backward flow returns within ``FLOW_CHECK_PX``); a RANSAC homography from
    the printed plane to the followed points gives the corners, and of their two IPPE poses
    the one nearer ``T_previous`` is returned. For motions faster than the fit's search
    reaches (``COARSE_REACH_CELLS``), when last frame's motion does not predict this one.

    Parameters
    ----------
    previous_gray, gray : (H, W) uint8
        Last frame and this one.
    pattern : MarkerPattern
    spec : MarkerSpec
    camera : CameraModel
    T_previous : (4, 4) float, mm
        The marker's pose in ``previous_gray``.

    Returns
    -------
    (4, 4) float64, mm; or None when fewer than ``MIN_FLOW_POINTS`` features follow
    """
    R, t = T_previous[:3, :3], T_previous[:3, 3]
    p = pattern.feature_points_palm @ R.T + t
    if np.any(p[:, 2] < _NEAR_MM):
        return None
    uv = camera.project(p)
    height, width = gray.shape
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    margin = max(float(np.max(hi - lo)), ROI_MARGIN_MIN_PX)
    x0, y0 = (max(int(v), 0) for v in np.floor(lo - margin))
    x1 = int(min(np.ceil(hi[0] + margin) + 1, width))
    y1 = int(min(np.ceil(hi[1] + margin) + 1, height))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    before = np.ascontiguousarray(previous_gray[y0:y1, x0:x1])
    after = np.ascontiguousarray(gray[y0:y1, x0:x1])
    start = (uv - [x0, y0]).astype(np.float32).reshape(-1, 1, 2)
    window = (FLOW_WINDOW_PX, FLOW_WINDOW_PX)
    moved, ok_forward, _ = cv2.calcOpticalFlowPyrLK(
        before, after, start, None, winSize=window, maxLevel=FLOW_LEVELS
    )
    back, ok_backward, _ = cv2.calcOpticalFlowPyrLK(
        after, before, moved, None, winSize=window, maxLevel=FLOW_LEVELS
    )
    ok = (
        (ok_forward.ravel() == 1)
        & (ok_backward.ravel() == 1)
        & (np.linalg.norm((back - start).reshape(-1, 2), axis=1) < FLOW_CHECK_PX)
    )
    if np.count_nonzero(ok) < MIN_FLOW_POINTS:
        return None
    H, inliers = cv2.findHomography(
        pattern.feature_points_palm[ok, :2].astype(np.float32),
        moved.reshape(-1, 2)[ok] + np.array([x0, y0], dtype=np.float32),
        cv2.RANSAC,
        FLOW_CHECK_PX * 2.0,
    )
    if H is None or inliers is None or int(inliers.sum()) < MIN_FLOW_POINTS:
        return None
    corners = cv2.perspectiveTransform(
        pattern.corners_palm[:, :2].reshape(-1, 1, 2).astype(np.float64), H
    ).reshape(4, 2)
    if not np.all(np.isfinite(corners)):
        return None
    poses = _square_poses(corners, spec, camera)
    return min(poses, key=lambda T: rotation_angle_rad(T[:3, :3], R)) if poses else None


def best_pattern_fit(fits: Sequence[PatternFit | None]) -> PatternFit | None:
    """The accepted fit (``accept_pattern_fit``) of lowest ``cost_px2``, if it is decisive.

    Fits that agree with it (within ``AGREEMENT_MM`` and ``AGREEMENT_RAD``) are the same
    answer. Against every other fit, accepted or not, it must cost at most
    ``MIRROR_COST_RATIO`` times as much over the edge points either of the two found (the
    points neither found would add the same to both), and the other's ``rms_px`` must not
    be below ``MIRROR_COST_RATIO`` times its own; otherwise the edges do not decide between
    them (a covered, nearly frontal marker and its mirror pose) and the answer is None.
    """
    present = [f for f in fits if f is not None]
    accepted = [f for f in present if accept_pattern_fit(f)]
    if not accepted:
        return None
    best = min(accepted, key=lambda f: f.cost_px2)
    for other in present:
        same = (
            np.linalg.norm(other.T_camera_palm[:3, 3] - best.T_camera_palm[:3, 3]) <= AGREEMENT_MM
            and rotation_angle_rad(other.T_camera_palm[:3, :3], best.T_camera_palm[:3, :3])
            <= AGREEMENT_RAD
        )
        if same:
            continue
        either = best.found | other.found
        mine = float(np.sum(_capped_square(best.residuals_px, best.found)[either]))
        theirs = float(np.sum(_capped_square(other.residuals_px, other.found)[either]))
        # Nor may the other explain the edges it found much more tightly: where the two
        # found different edges, the costs weigh different evidence.
        if mine > MIRROR_COST_RATIO * theirs or other.rms_px < MIRROR_COST_RATIO * best.rms_px:
            return None
    return best


class MarkerDetector:
    """Finds the palm marker in frames: detection, corner refinement, pose, partial views.

    Holds the OpenCV detector and the last pose it returned, which disambiguates the next
    frame's pose (``estimate_pose``). The pose survives frames where the marker is not
    seen; ``reset`` forgets it (e.g. at a cut in the video).

    With ``track_partial`` (the default) the printed pattern's edges back up ArUco:

    - when ArUco finds the marker, its pose is fitted to the pattern's edges. Where the
      corners cannot choose between the two mirror poses, the edges inside the marker
      choose when one explains them clearly better (``MIRROR_COST_RATIO``). If the fit
      agrees with the corners (``CORNER_DISAGREEMENT_PX``, ``CORNER_DISAGREEMENT_RMS``),
      it is returned as ``MarkerSource.DETECTED`` with ArUco's corners (on 2455
      unoccluded synthetic frames a rotation error of 0.18° instead of 0.27° at the 95th
      percentile, the corners' pose being weakest near frontal views); if the edges pin
      nothing down, the corners' pose. If the fit disagrees with the corners, a corner or an
      outline edge is covered and bent them, and the decisive best fit from the corners'
      pose, from both poses of the edges' own corners (``pattern_corners``) and from where
      tracking would start is returned (``MarkerSource.PARTIAL``), or None when no fit
      decides (``best_pattern_fit``);
    - when ArUco does not find it near last frame's marker, the pose is fitted to the
      visible edges, starting from last frame's pose moved on by last frame's motion, then
      from last frame's pose, then from optical flow (``MarkerSource.TRACKED``; for up to
      ``TRACK_MAX_AGE_FRAMES`` frames after the last pose), before the whole frame is
      searched;
    - a fit is returned only if ``accept_pattern_fit`` holds. A marker covered from the
      first frame on has nothing to be tracked from: it is found when ArUco finds it.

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
        ambiguity_ratio_max: float = AMBIGUITY_RATIO_MAX,
        ambiguity_floor_px: float = AMBIGUITY_FLOOR_PX,
        threshold_window_px: int | None = None,
        track_partial: bool = True,
    ) -> None:
        if not isinstance(refine, CornerRefinement):
            choices = ", ".join(f"CornerRefinement.{m.name}" for m in CornerRefinement)
            raise InputError(f"refine must be one of {choices}, got {refine!r}")
        if not (math.isfinite(ambiguity_ratio_max) and ambiguity_ratio_max >= 1.0):
            raise InputError(f"ambiguity_ratio_max must be >= 1, got {ambiguity_ratio_max}")
        if not (math.isfinite(ambiguity_floor_px) and ambiguity_floor_px >= 0.0):
            raise InputError(f"ambiguity_floor_px must be >= 0 px, got {ambiguity_floor_px}")
        if not isinstance(track_partial, bool):
            raise InputError(f"track_partial must be True or False, got {track_partial!r}")
        self.spec = spec
        self.camera = camera
        self.refine = refine
        self.ambiguity_ratio_max = float(ambiguity_ratio_max)
        self.ambiguity_floor_px = float(ambiguity_floor_px)
        self.track_partial = track_partial
        self._aruco = make_aruco_detector(spec, threshold_window_px=threshold_window_px)
        self._threshold_window_px = threshold_window_px
        self._near_arucos: dict[int, cv2.aruco.ArucoDetector] = {}
        self._cells = cells_per_side(spec)
        self._pattern = marker_pattern(spec)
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
        gray = _as_gray(image, self.camera)
        corners = None
        if self._last_corners is not None:
            corners = detect_corners_near(
                gray, self._near_aruco(self._last_corners), self.spec.marker_id, self._last_corners
            )
        if corners is None:
            # Near last frame's marker but not found whole: covered, most likely. Tracking
            # it is cheaper than searching the whole frame, which follows if it fails.
            tracked = self._tracked(gray, previous)
            if tracked is not None:
                return self._keep(tracked, tracked.corners_px, gray)
            corners = detect_corners(gray, self._aruco, self.spec.marker_id)
        if corners is None:
            self._miss(gray)
            return None
        found = corners
        if self.refine is CornerRefinement.EDGES:
            corners = refine_corners(gray, corners, self.camera, cells=self._cells)
        pose = estimate_pose(
            corners,
            self.spec,
            self.camera,
            previous if previous is not None else self._previous,
            ambiguity_ratio_max=self.ambiguity_ratio_max,
            ambiguity_floor_px=self.ambiguity_floor_px,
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
        """The detector for the search near last frame's marker (``NEAR_WINDOW_MIN_PX``);
        the configured one when a threshold window was given."""
        if self._threshold_window_px is not None:
            return self._aruco
        side_px = float(np.max(last_corners_px.max(axis=0) - last_corners_px.min(axis=0)))
        window = max(NEAR_WINDOW_MIN_PX, int(side_px / self._cells) | 1)
        detector = self._near_arucos.get(window)
        if detector is None:
            detector = make_aruco_detector(self.spec, threshold_window_px=window)
            self._near_arucos[window] = detector
        return detector

    def _consistent(self, pose: MarkerPose, previous: MarkerPose | None) -> bool:
        """A detection that needs no fit to the printed pattern (which costs ~1.5 ms): its
        four corners fit a square closely (a covered corner bends them: 0.35 px RMS where
        clean views give 0.005–0.02 px), its mirror solution is clearly worse, and it
        continues last frame's measured pose."""
        last = previous if previous is not None else self._previous
        if last is None or self._age != 0:
            return False
        if pose.reprojection_error_px > TRUST_RMS_PX or pose.ambiguity_ratio < TRUST_RATIO:
            return False
        step_mm = float(np.linalg.norm(pose.t_camera_palm_mm - last.t_camera_palm_mm))
        turn = rotation_angle_rad(pose.R_camera_palm, last.R_camera_palm)
        return step_mm <= TRUST_STEP_MM and turn <= TRUST_TURN_RAD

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
        levels = self._current_levels()
        if levels is None:
            return None
        tracked = None
        for start in self._tracking_starts(previous):
            tracked = self._fitted_pose(
                fit_pattern_pose(gray, self._pattern, self.camera, start, levels),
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
            flow_start = flow_start_pose(
                self._last_gray,
                gray,
                self._pattern,
                self.spec,
                self.camera,
                self._previous.T_camera_palm,
            )
            if flow_start is not None:
                tracked = self._fitted_pose(
                    fit_pattern_pose(gray, self._pattern, self.camera, flow_start, levels),
                    MarkerSource.TRACKED,
                )
        if tracked is not None:
            self._levels = _refreshed_levels(
                gray, self._pattern, self.camera, tracked.T_camera_palm, levels
            )
        return tracked

    def _tracking_starts(self, previous: MarkerPose | None) -> list[np.ndarray]:
        """Poses to start tracking from: the given one, or the held one moved on by the
        last motion and as it is; none without a recent pose or the print's levels."""
        if not self.track_partial or self._current_levels() is None:
            return []
        if previous is not None:
            return [previous.T_camera_palm]
        if self._previous is None or self._age >= TRACK_MAX_AGE_FRAMES:
            return []
        held = self._previous.T_camera_palm
        if self._motion is None:
            return [held]
        moved = held
        for _ in range(self._age + 1):
            moved = self._motion @ moved
        # Products of rotations drift from orthonormal, and the extrapolation amplifies it.
        moved[:3, :3] = _orthonormal(moved[:3, :3])
        return [moved, held]

    def _fitted_pose(self, fit: PatternFit | None, source: MarkerSource) -> MarkerPose | None:
        if fit is None or not accept_pattern_fit(fit):
            return None
        T = fit.T_camera_palm
        corners = self.camera.project(self.spec.object_points() @ T[:3, :3].T + T[:3, 3])
        return MarkerPose(
            T, corners, fit.rms_px, 1.0, source, fit.visible_fraction, fit.inlier_count
        )

    def _checked(
        self, gray: np.ndarray, pose: MarkerPose, previous: MarkerPose | None
    ) -> MarkerPose | None:
        """A detection checked against the pattern's edges: as it is (or its mirror), the
        best edge fit (``PARTIAL``), or None when the edges contradict its corners."""
        levels = print_levels(gray, self._pattern, pose.T_camera_palm, self.camera)
        if levels is None:
            return pose
        self._levels, self._pending_levels = levels, None
        fit = fit_pattern_pose(
            gray, self._pattern, self.camera, pose.T_camera_palm, levels, coarse=False
        )
        mirror = self._ambiguous_mirror(pose)
        if mirror is not None:
            # The corners cannot tell the two poses apart, so the previous pose chose; the
            # edges inside the marker can, when one explains them clearly better. The two
            # put the edges within a fraction of a pixel of each other: the edges the fit
            # found score the mirror too, and only a better-scoring one is fitted.
            if fit is None:
                there = evaluate_pattern_pose(
                    gray, self._pattern, self.camera, mirror.T_camera_palm, levels
                )
                promising = there is not None
            else:
                promising = (
                    _cost_at(fit, mirror.T_camera_palm, self._pattern, self.camera)
                    < MIRROR_COST_RATIO * fit.cost_px2
                )
            if promising:
                other = fit_pattern_pose(
                    gray, self._pattern, self.camera, mirror.T_camera_palm, levels, coarse=False
                )
                if (
                    other is not None
                    and accept_pattern_fit(other)
                    and (
                        fit is None
                        or not accept_pattern_fit(fit)
                        or other.cost_px2 < MIRROR_COST_RATIO * fit.cost_px2
                    )
                ):
                    pose, fit = mirror, other
        if fit is not None and accept_pattern_fit(fit) and self._agrees(fit, pose):
            # The edges confirm the corners, and pin the rotation down better than four
            # points can (near frontal views a few degrees move the corners by a tenth of
            # a pixel): the refined pose, with ArUco's corners.
            T = fit.T_camera_palm
            return MarkerPose(
                T,
                pose.corners_px,
                _corner_rms_px(T, pose.corners_px, self.spec, self.camera),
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
            else evaluate_pattern_pose(gray, self._pattern, self.camera, pose.T_camera_palm, levels)
        )
        corners = None if found is None else pattern_corners(found, self._pattern, self.camera)
        starts = [] if corners is None else _square_poses(corners, self.spec, self.camera)
        starts += self._tracking_starts(previous)
        for T0 in starts:
            # a start at a pose already fitted would only find that fit again (one of the
            # square poses of the found fit's own corners is that fit)
            if not any(f is not None and _same_start(f.T_camera_palm, T0) for f in candidates):
                candidates.append(fit_pattern_pose(gray, self._pattern, self.camera, T0, levels))
        best = best_pattern_fit(candidates)
        if best is not None and not self._agrees(best, pose):
            return self._fitted_pose(best, MarkerSource.PARTIAL)
        if any(
            f is not None and accept_pattern_fit(f) and not self._agrees(f, pose)
            for f in candidates
        ):
            # The edges pin down a pose whose corners are not ArUco's, but cannot choose
            # between it and another: neither the corners' pose nor a guess.
            return None
        # The edges agree with the corners (or pin nothing down: a small, blurred or far
        # marker): keep the corners' pose unless the edges at it contradict it.
        here = evaluate_pattern_pose(gray, self._pattern, self.camera, pose.T_camera_palm, levels)
        if here is not None and _contradicts(here):
            return None
        return pose

    def _agrees(self, fit: PatternFit, pose: MarkerPose) -> bool:
        """Whether the fit puts the marker's corners within ``CORNER_DISAGREEMENT_PX`` (or
        ``CORNER_DISAGREEMENT_RMS`` times the fit's RMS, if more) of the detection's
        (``EDGE_SEARCH_PX`` more for unrefined corners)."""
        tolerance = max(CORNER_DISAGREEMENT_PX, CORNER_DISAGREEMENT_RMS * fit.rms_px)
        if self.refine is CornerRefinement.NONE:
            tolerance += EDGE_SEARCH_PX  # how far off ArUco's own corners may sit
        T = fit.T_camera_palm
        corners = self.camera.project(self.spec.object_points() @ T[:3, :3].T + T[:3, 3])
        return bool(np.max(np.linalg.norm(corners - pose.corners_px, axis=1)) <= tolerance)

    def _ambiguous_mirror(self, pose: MarkerPose) -> MarkerPose | None:
        """The other IPPE pose of ``pose``'s corners when ``estimate_pose``'s ambiguity rule
        could not choose between them (``ambiguity_ratio_max``, ``ambiguity_floor_px``)."""
        solutions = _square_poses(pose.corners_px, self.spec, self.camera)
        if len(solutions) < 2:
            return None
        errors = [_corner_rms_px(T, pose.corners_px, self.spec, self.camera) for T in solutions]
        if not (
            pose.ambiguity_ratio < self.ambiguity_ratio_max or max(errors) < self.ambiguity_floor_px
        ):
            return None
        k = max(
            range(len(solutions)),
            key=lambda i: rotation_angle_rad(solutions[i][:3, :3], pose.R_camera_palm),
        )
        return MarkerPose(solutions[k], pose.corners_px, errors[k], pose.ambiguity_ratio)

    def _keep(self, pose: MarkerPose, corners_px: np.ndarray, gray: np.ndarray) -> MarkerPose:
        held = self._previous
        self._motion = (
            pose.T_camera_palm @ _rigid_inverse(held.T_camera_palm)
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


# --------------------------------------------------------------------------- internals


def _as_gray(image: np.ndarray, camera: CameraModel) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise InputError(f"frame must be a NumPy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise InputError(
            f"frame must be uint8 (8-bit gray or BGR), got {image.dtype}; "
            "convert with np.clip(frame, 0, 255).astype(np.uint8)"
        )
    if image.ndim == 3 and image.shape[2] == 3:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif image.ndim == 2:
        gray = image
    else:
        raise InputError(f"frame must be (H, W) gray or (H, W, 3) BGR, got shape {image.shape}")
    if gray.shape != (camera.height, camera.width):
        raise InputError(
            f"frame is {gray.shape[1]}x{gray.shape[0]} but the camera model is "
            f"{camera.width}x{camera.height}; use the calibration of this "
            "resolution (or CameraModel.scaled)"
        )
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


def _fit_edges(
    gray: np.ndarray, corners: np.ndarray, camera: CameraModel, cells: int
) -> np.ndarray | None:
    """``refine_corners``' computation; None when an edge shows no dark-to-light step."""
    chord = corners[_NEXT] - corners
    length = np.hypot(chord[:, 0], chord[:, 1])  # (4,) px
    # Outward normals: ArUco's order runs clockwise on screen for a marker facing the camera.
    outward = np.column_stack([chord[:, 1], -chord[:, 0]]) / length[:, None]
    if _signed_area(corners) < 0:
        outward = -outward
    # Distances from each edge to the two far corners, px: together twice the marker's
    # width across that edge, so a quarter of their sum per cell is half the border's width.
    across = np.abs(np.sum((corners[_OPPOSITE] - corners) * outward, axis=1)) + np.abs(
        np.sum((corners[_PREV] - corners) * outward, axis=1)
    )
    half_width = np.minimum(np.maximum(0.25 * across / cells, 1.0), 3.0)  # h, px

    # Profile positions along each edge, evenly spaced in undistorted coordinates, from
    # just clear of the corners' blur (the lines' ends pin the corners).
    reach = half_width + EDGE_SEARCH_PX
    margin = np.minimum((half_width + 0.5) / length, 0.25)[:, None]
    t = margin + (1.0 - 2.0 * margin) * _ALONG  # (4, S)
    xy = camera.normalized(corners)
    xy_base = xy[:, None, :] + t[..., None] * (xy[_NEXT] - xy)[:, None, :]
    base = camera.project(
        np.concatenate([xy_base.reshape(-1, 2), np.ones((4 * EDGE_SAMPLES, 1))], axis=1)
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
        shift = np.where(
            weight > 0.0,
            (windowed * mid).sum(axis=2, keepdims=True) / np.maximum(weight, 1e-12),
            shift,
        )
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


#: Tolerances of the cell reading (``_read_cells``), fractions of the print's contrast: a
#: sample shows its cell's colour within ``_CELL_TOLERANCE`` of it (wider than
#: ``LEVEL_TOLERANCE``: samples near a cell's side see some blur), and contradicts it
#: within ``_CONTRADICTION_TOLERANCE`` of the other colour (narrower: the glove's cloth over
#: a black cell is about 0.26 of the contrast darker than paper and must not count).
_CELL_TOLERANCE = 0.3
_CONTRADICTION_TOLERANCE = 0.15
# Half-window of the gradient centroid, as a fraction of a cell, and its limits (px).
_WINDOW_CELLS = 0.25
_WINDOW_MIN_PX, _WINDOW_MAX_PX = 0.75, 2.5
# Nearest depth a pattern point may have, mm.
_NEAR_MM = 1.0
# Edges across cells smaller than this (px) are not searched: too few pixels to tell ink.
_MIN_CELL_PX = 2.0
_FIT_ACROSS = np.linspace(-1.0, 1.0, FIT_PROFILE_POINTS)
# Fewest matching cell samples of each colour to re-measure the print's levels.
_MIN_LEVEL_SAMPLES = 9
# A detection the edge fit cannot confirm is dropped when fewer than this fraction of the
# edges found (ink and paper on their sides) lie on its edges.
_MIN_SUPPORT = 0.5
# Gauss-Newton stops when its step moves no edge by more than this, px.
_CONVERGED_PX = 0.01
_DIAG6 = np.diag_indices(6)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _project_jacobian(
    p_camera: np.ndarray, camera: CameraModel, pivot: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera-frame points and their Jacobian (N, 2, 6) with respect to a
    perturbation ``(ω, v)`` of the pose that turns it by ``ω`` about ``pivot`` (3,) (the
    camera's origin when None) and moves it by ``v``: ``p ← exp(ω) (p - c) + c + v``;
    distortion included. Columns 3:6 are ``∂π/∂p``."""
    if camera.is_fisheye:
        uv, J = camera.project_with_jacobian(p_camera)
        if pivot is not None:
            J[:, :, :3] += J[:, :, 3:] @ _skew(pivot)
        return uv, J
    uv, J = cv2.projectPoints(
        np.ascontiguousarray(p_camera),
        np.zeros(3),
        np.zeros(3),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    n = p_camera.shape[0]
    # At rvec = 0 OpenCV's derivative with respect to rvec is that with respect to ω about
    # the origin; about c it gains ∂π/∂p [c]× (ω × (p - c) = ω × p + c × ω).
    J = J[:, :6].reshape(n, 2, 6)
    if pivot is not None:
        J[:, :, :3] += J[:, :, 3:] @ _skew(pivot)
    return uv.reshape(n, 2), J


def _edge_offsets(
    gray: np.ndarray,
    base_px: np.ndarray,
    normal_px: np.ndarray,
    reach_px: np.ndarray,
    half_window_px: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (N,) px along ``normal_px`` from ``base_px`` (N, 2) to each profile's
    dark-to-light step, and the step's windowed rise (N,) (0: none): the gradient centroid
    within ``half_window_px`` of the steepest rise, re-centred ``WINDOW_ITERATIONS`` times,
    on a profile over ``±(reach_px + half_window_px)``."""
    offsets = (reach_px + half_window_px)[:, None] * _FIT_ACROSS
    points = base_px[:, None, :] + offsets[..., None] * normal_px[:, None, :]
    rise = np.maximum(np.diff(_bilinear(gray, points), axis=1), 0.0)  # (N, P - 1)
    start, stop = offsets[:, :-1], offsets[:, 1:]
    mid = 0.5 * (start + stop)
    step = stop[:, :1] - start[:, :1]
    h = half_window_px[:, None]
    shift = np.take_along_axis(mid, rise.argmax(axis=1, keepdims=True), axis=1)  # (N, 1)
    weight = np.zeros_like(shift)
    for _ in range(WINDOW_ITERATIONS):
        inside = np.clip(np.minimum(stop, shift + h) - np.maximum(start, shift - h), 0.0, step)
        windowed = rise * (inside / step)
        weight = windowed.sum(axis=1, keepdims=True)
        shift = np.where(
            weight > 0.0,
            (windowed * mid).sum(axis=1, keepdims=True) / np.maximum(weight, 1e-12),
            shift,
        )
    return shift[:, 0], weight[:, 0]


def _find_edges(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    levels: PrintLevels,
    *,
    coarse: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Search the pattern's edges around their projection at pose ``(R, t)``.

    Returns the found edge points (N, 2) px, the image normals (N, 2) (unit, dark to light)
    they were searched along, which of them are valid (N,) (a step with ink and paper on
    its sides, inside the image), and the cell's size across each edge (N,) px; None when
    the pattern is behind the camera.
    """
    projected = _edge_projection(pattern, R, t, camera)
    if projected is None:
        return None
    uv, normal, J = projected
    # The in-plane normal's image, px per mm: its component across the edge sizes the cell.
    across = np.einsum("nij,nj->ni", J[:, :, 3:], pattern.edge_normals_palm @ R.T)
    cell_px = np.sum(normal * across, axis=1) * pattern.cell_mm
    reach = COARSE_REACH_CELLS * cell_px
    if not coarse:
        reach = np.minimum(reach, FINE_REACH_PX)
    h = np.clip(_WINDOW_CELLS * cell_px, _WINDOW_MIN_PX, _WINDOW_MAX_PX)
    shift, rise = _edge_offsets(gray, uv, normal, reach, h)
    found = uv + shift[:, None] * normal
    side = (SIDE_SAMPLE_CELLS * cell_px)[:, None] * normal
    dark, light = _bilinear(gray, np.stack([found - side, found + side]))
    tol = LEVEL_TOLERANCE * levels.contrast
    height, width = gray.shape
    margin = (reach + h + SIDE_SAMPLE_CELLS * cell_px)[:, None]
    inside = np.all((uv >= margin) & (uv <= np.array([width - 1.0, height - 1.0]) - margin), axis=1)
    valid = (
        (rise > 0.0)
        & inside
        & (cell_px > _MIN_CELL_PX)
        & (np.abs(dark - levels.ink) <= tol)
        & (np.abs(light - levels.paper) <= tol)
    )
    return found, normal, valid, cell_px


def _edge_projection(
    pattern: MarkerPattern, R: np.ndarray, t: np.ndarray, camera: CameraModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The pattern's edge points projected at pose ``(R, t)``: pixels (N, 2), the unit
    image normals (N, 2) of their edges, dark to light, and the pixels' Jacobian (N, 2, 6)
    with respect to ``(ω, v)`` about the marker's centre ``t``; None behind the camera."""
    p = pattern.edge_points_palm @ R.T + t
    if np.any(p[:, 2] < _NEAR_MM):
        return None
    uv, J = _project_jacobian(p, camera, pivot=t)
    # d(uv)/d(p_camera) is the Jacobian's translation block: it maps directions at each
    # point (the edge's tangent) into the image.
    along = np.einsum("nij,nj->ni", J[:, :, 3:], pattern.edge_tangents_palm @ R.T)
    normal = np.column_stack([along[:, 1], -along[:, 0]])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    light = np.einsum("nij,nj->ni", J[:, :, 3:], pattern.edge_normals_palm @ R.T)
    normal *= np.where(np.sum(normal * light, axis=1) < 0.0, -1.0, 1.0)[:, None]
    return uv, normal, J


def _gauss_newton(
    pattern: MarkerPattern,
    target_px: np.ndarray,
    normal_px: np.ndarray,
    valid: np.ndarray,
    scale_px: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    camera: CameraModel,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The pose that puts the projected edges through the points ``target_px`` found on
    them: residuals ``n · (π(R X + t) - target)`` along the normals ``n`` they were found
    along, Tukey weights of scale ``scale_px``, the turn about the marker's centre. The
    normals are those of the pose the search started from; the next pass searches again
    from the new pose. None when fewer than six points keep weight."""
    points = pattern.edge_points_palm
    for _ in range(GAUSS_NEWTON_ITERATIONS):
        p = points @ R.T + t
        if np.any(p[:, 2] < _NEAR_MM):
            return None
        uv, J = _project_jacobian(p, camera, pivot=t)
        r = np.sum(normal_px * (uv - target_px), axis=1)
        u = r / scale_px
        w = np.where(valid & (np.abs(u) < 1.0), (1.0 - u * u) ** 2, 0.0)
        if np.count_nonzero(w) < 6:
            return None
        Jr = np.einsum("ni,nij->nj", normal_px, J)
        H = Jr.T @ (w[:, None] * Jr)
        # Damping relative to each parameter's own curvature: an absolute one would flatten
        # the planar ambiguity's shallow valley.
        H[_DIAG6] *= 1.0 + 1e-9
        ok, delta = cv2.solve(H, -(Jr.T @ (w * r)).reshape(6, 1), flags=cv2.DECOMP_CHOLESKY)
        if not ok:
            return None
        delta = delta.reshape(6)
        # The pivot is the marker's centre: it turns in place and moves by v.
        R, t = cv2.Rodrigues(delta[:3])[0] @ R, t + delta[3:]
        if np.abs(Jr @ delta).max() < _CONVERGED_PX:
            break
    return R, t


def _read_cells(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    levels: PrintLevels,
) -> tuple[float, float]:
    """Fractions of the cell samples that read the expected colour, and the opposite one."""
    p = pattern.cell_points_palm @ R.T + t
    if np.any(p[:, 2] < _NEAR_MM):
        return 0.0, 1.0
    uv = camera.project(p)
    height, width = gray.shape
    inside = np.all((uv >= 0.0) & (uv <= np.array([width - 1.0, height - 1.0])), axis=1)
    values = _bilinear(gray, uv)
    ink = np.abs(values - levels.ink)
    paper = np.abs(values - levels.paper)
    white = pattern.cell_points_white
    match = inside & (np.where(white, paper, ink) <= _CELL_TOLERANCE * levels.contrast)
    opposite = inside & (np.where(white, ink, paper) <= _CONTRADICTION_TOLERANCE * levels.contrast)
    return float(np.mean(match)), float(np.mean(opposite))


def _refreshed_levels(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    T_camera_palm: np.ndarray,
    levels: PrintLevels,
) -> PrintLevels:
    """``levels`` re-measured on the cell samples within ``LEVEL_TOLERANCE`` of them:
    follows the shading of a turning palm without learning an occluder's colour."""
    p = pattern.cell_points_palm @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
    values = _bilinear(gray, camera.project(p))
    tol = LEVEL_TOLERANCE * levels.contrast
    white = pattern.cell_points_white
    ink = values[~white & (np.abs(values - levels.ink) <= tol)]
    paper = values[white & (np.abs(values - levels.paper) <= tol)]
    if ink.size < _MIN_LEVEL_SAMPLES or paper.size < _MIN_LEVEL_SAMPLES:
        return levels
    new = PrintLevels(float(np.median(ink)), float(np.median(paper)))
    return new if new.contrast > 0.0 else levels


def _contradicts(evaluation: PatternFit) -> bool:
    """Whether the edges and cells at an unfitted pose (``evaluate_pattern_pose``) say it
    is wrong: fewer than ``_MIN_SUPPORT`` of the edges found with ink and paper beside
    them lie on its edges, or the cells read the pattern's opposite."""
    return (
        evaluation.contradicted_fraction > MAX_CONTRADICTED_FRACTION
        or evaluation.inlier_count < _MIN_SUPPORT * evaluation.found_count
    )


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = T[:3, :3].T
    inv[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inv


def _pattern_fit(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    levels: PrintLevels,
    found: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> PatternFit:
    """The ``PatternFit`` of pose ``(R, t)`` against edges ``_find_edges`` found."""
    target_px, normal_px, valid, _ = found
    uv, J = _project_jacobian(pattern.edge_points_palm @ R.T + t, camera, pivot=t)
    residual = np.sum(normal_px * (uv - target_px), axis=1)
    inliers = valid & (np.abs(residual) < INLIER_PX)
    count = int(np.count_nonzero(inliers))
    rms = float(np.sqrt(np.mean(residual[inliers] ** 2))) if count else math.inf
    Jr = np.einsum("ni,nij->nj", normal_px[inliers], J[inliers])  # (n, 6)
    H = Jr.T @ Jr
    covariance = np.full((6, 6), math.inf)
    if count >= 6:
        ok, inverse = cv2.invert(H, flags=cv2.DECOMP_SVD)
        if ok > 0 and 1.0 / ok < 1e12:  # cv2.invert returns the inverse condition number
            covariance = max(rms, NOISE_FLOOR_PX) ** 2 * inverse
    hull = 0.0
    if count >= 3:
        xy = np.ascontiguousarray(pattern.edge_points_palm[inliers, :2], dtype=np.float32)
        hull = float(cv2.contourArea(cv2.convexHull(xy))) / pattern.size_mm**2
    visible, contradicted = _read_cells(gray, pattern, camera, R, t, levels)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return PatternFit(
        T,
        target_px,
        normal_px,
        valid,
        inliers,
        np.where(valid, residual, np.nan),
        rms,
        covariance,
        hull,
        visible,
        contradicted,
    )


def _square_poses(
    corners_px: np.ndarray, spec: MarkerSpec, camera: CameraModel
) -> list[np.ndarray]:
    """Both ``SOLVEPNP_IPPE_SQUARE`` poses (4, 4) of the marker's four corners."""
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
        return [_transform(r, t) for r, t in zip(rvecs, tvecs, strict=True)]
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        spec.object_points(),
        np.ascontiguousarray(corners_px, dtype=np.float64),
        camera.camera_matrix,
        camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    return [_transform(r, t) for r, t in zip(rvecs, tvecs, strict=True)]


#: Two starting poses closer than this are one start (the fit from either ends in the same
#: place: edges are searched ``EDGE_SEARCH_PX`` around the start's projection).
SAME_START_MM = 0.25
SAME_START_RAD = math.radians(0.25)


def _same_start(T_a: np.ndarray, T_b: np.ndarray) -> bool:
    return bool(
        np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) <= SAME_START_MM
        and rotation_angle_rad(T_a[:3, :3], T_b[:3, :3]) <= SAME_START_RAD
    )


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """The rotation nearest ``R`` (3, 3) (SVD)."""
    u, _, vt = np.linalg.svd(R)
    Q = u @ vt
    if np.linalg.det(Q) < 0.0:
        Q = u @ np.diag([1.0, 1.0, -1.0]) @ vt
    return Q


def _corner_rms_px(
    T_camera_palm: np.ndarray, corners_px: np.ndarray, spec: MarkerSpec, camera: CameraModel
) -> float:
    """RMS distance (px) of the marker's corners projected at a pose to ``corners_px``."""
    p = spec.object_points() @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
    residual = camera.project(p) - corners_px
    return float(np.sqrt(np.mean(np.sum(residual * residual, axis=1))))


def _capped_square(residuals_px: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Squared residuals capped at ``INLIER_PX²``, which points not found count (px²)."""
    return np.where(found, np.minimum(np.nan_to_num(residuals_px) ** 2, INLIER_PX**2), INLIER_PX**2)


def _cost_at(
    fit: PatternFit, T_camera_palm: np.ndarray, pattern: MarkerPattern, camera: CameraModel
) -> float:
    """``cost_px2`` of the edge points ``fit`` found, measured at another pose (px²)."""
    p = pattern.edge_points_palm @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
    if np.any(p[:, 2] < _NEAR_MM):
        return math.inf
    residual = np.sum(fit.edge_normals_px * (camera.project(p) - fit.edge_px), axis=1)
    return float(np.mean(_capped_square(residual, fit.found)))
