"""The printed pattern as a measurement: every black/white boundary of the marker's cells
is a straight edge at a known place in the palm frame, so a partly covered marker still
gives a pose.

ArUco needs the whole outline and a decodable inside, so a finger over one corner loses the
marker or, worse, bends a corner and the pose with it. From a pose near the truth (ArUco's
corner pose, last frame's moved on by last frame's motion, or where optical flow puts it)
each edge is searched along its image normal, steps without the print's ink and paper on
their two sides (an occluder's) are dropped, and the pose is fitted to the remaining ones,
point to line, by robust Gauss-Newton, turning about the marker's centre
(``fit_pattern_pose``). The model points are always the printed ones, so nothing drifts
from frame to frame; and a fit counts only when the edges found pin it down
(``accept_pattern_fit``): enough well-spread edges, a small covariance, and cells that
read the print. Otherwise the answer is None rather than a confident wrong pose.

The edges are located as the outer ones are (``refinement.gradient_centroid``): a
windowed gradient centroid, which a symmetric blur does not move.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.geometry import (
    apply_transform,
    matrix_from_rotvec,
    nearest_rotation,
    rotation_angle_rad,
    skew,
)
from imageglove.marker.detection import aruco_dictionary, cells_per_side
from imageglove.marker.params import DEFAULT_MARKER_PARAMS, MarkerParams
from imageglove.marker.refinement import bilinear, gradient_centroid, spaced

if TYPE_CHECKING:  # glove.py reads MarkerParams from this package
    from imageglove.glove import MarkerSpec

# Nearest depth a pattern point may have, mm: a guard against points behind the camera.
_NEAR_MM = 1.0


@dataclass(frozen=True)
class MarkerPattern:
    """The printed face's known geometry: its black/white edges and its cells.

    Built by ``marker_pattern`` from the dictionary's bits; the marker frame is the palm
    frame (docs/conventions.md), the printed square spans ``[-s/2, s/2]²`` on ``z = 0``.

    Parameters
    ----------
    edge_points_palm : (N, 3) float64, mm, palm frame
        Points on the boundaries between black and white cells, ``MarkerParams.segment_fractions``
        along each cell-side segment, the outline against the white margin included.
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
        Those of them within ``inlier_px`` of the fitted pose's edges.
    residuals_px : (N,) float64, pixels
        Signed normal distance of each found edge point to the pose's edge (NaN where not
        found).
    rms_px : float, pixels
        RMS normal distance of the inliers to the fitted pose's edges (inf without inliers).
    covariance : (6, 6) float64
        Of the pose's perturbation ``(ω, v)`` (rad, mm, camera frame: a turn ``ω`` about the
        marker's centre, then a move ``v`` of the centre), for a per-point noise of
        ``max(rms_px, MarkerParams.noise_floor_px)``; inf where the edges do not constrain it.
    hull_fraction : float
        Area of the inliers' convex hull over the marker's area, in the marker plane.
    visible_fraction : float
        Fraction of ``cell_points_palm`` that show the expected ink or paper.
    contradicted_fraction : float
        Fraction of them that show the opposite one.
    inlier_px : float, pixels
        The ``MarkerParams.inlier_px`` the fit was made with: the cap of ``cost_px2``.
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
    inlier_px: float = DEFAULT_MARKER_PARAMS.inlier_px

    @property
    def cost_px2(self) -> float:
        """Mean over all N edge points of the squared normal distance to the pose's edges,
        capped at ``inlier_px²`` (which points not found count), pixels²: lower is better,
        comparable between poses fitted in the same frame."""
        return float(np.mean(_capped_square(self.residuals_px, self.found, self.inlier_px)))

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
def marker_pattern(
    spec: MarkerSpec,
    *,
    segment_fractions: tuple[float, ...] = DEFAULT_MARKER_PARAMS.segment_fractions,
) -> MarkerPattern:
    """The edges and cells of ``spec``'s printed marker (cached per spec and fractions).

    Parameters
    ----------
    spec : MarkerSpec
    segment_fractions : tuple of float in (0, 1)
        Where edge points sit along each cell-side segment (``MarkerParams``).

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
                for f in segment_fractions:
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
    p = apply_transform(T_camera_palm, pattern.cell_points_palm)
    if np.any(p[:, 2] <= 0.0):
        return None
    values = bilinear(gray, camera.project(p))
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
    max_passes: int | None = None,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> PatternFit | None:
    """Fit the marker's pose to the visible edges of its printed pattern.

    Each pass projects the pattern's edge points with the current pose, searches every edge
    along its image normal for its dark-to-light step, keeps the steps with ``levels``'
    ink on their dark side and paper on their light side (an occluder's edge has neither),
    and moves the pose by re-weighted Gauss-Newton (Tukey weights) to put the edges through
    them, point to line. The first pass searches ``params.coarse_reach_cells`` of a cell to
    either side (with ``coarse``), and so does the next while the last moved the pattern by
    more than ``params.fine_reach_px``; then passes search ``params.fine_reach_px`` until one
    moves it by less than ``params.settled_px``.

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
        ``params.fine_reach_px`` of the truth (a pose from ArUco's refined corners).
    max_passes : int, >= 1, optional
        Default ``params.fit_max_passes``.
    params : MarkerParams
        The search, fit and acceptance values (``coarse_reach_cells``, ``fine_reach_px``,
        ``settled_px``, ``inlier_px``, ...).

    Returns
    -------
    PatternFit, or None when the pattern goes behind the camera or too few edges are found
    to move it
    """
    R = np.array(T_start[:3, :3], dtype=np.float64)
    t = np.array(T_start[:3, 3], dtype=np.float64)
    found = None
    passes = params.fit_max_passes if max_passes is None else max_passes
    for _ in range(max(int(passes), 1)):
        found = _find_edges(gray, pattern, camera, R, t, levels, coarse=coarse, params=params)
        if found is None:
            return None
        target_px, normal_px, valid, cell_px = found
        # Graduated Tukey scales: as wide as the search first, so that no edge found is
        # ignored while the pose is still off (a truncated cost has minima there), then
        # ``params.inlier_px`` to drop the edges that are not the pattern's.
        wide = (
            params.coarse_reach_cells * cell_px
            if coarse
            else np.full_like(cell_px, params.fine_reach_px)
        )
        solved = _gauss_newton(pattern, target_px, normal_px, valid, wide, R, t, camera, params)
        if solved is not None:
            solved = _gauss_newton(
                pattern,
                target_px,
                normal_px,
                valid,
                np.full_like(cell_px, params.inlier_px),
                *solved,
                camera,
                params,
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
        if not coarse and moved < params.settled_px:
            break
        coarse = moved > params.fine_reach_px
    # The last pass's edges were found within a fraction of a pixel of the fitted pose:
    # along straight edges, the points a new search would find.
    assert found is not None
    return _pattern_fit(gray, pattern, camera, nearest_rotation(R), t, levels, found, params)


def evaluate_pattern_pose(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    T_camera_palm: np.ndarray,
    levels: PrintLevels,
    *,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> PatternFit | None:
    """How well the printed pattern's visible edges agree with a pose, without fitting.

    Parameters and returns as ``fit_pattern_pose``; the returned pose is ``T_camera_palm``
    and its statistics are those of one fine search around it.
    """
    R = np.array(T_camera_palm[:3, :3], dtype=np.float64)
    t = np.array(T_camera_palm[:3, 3], dtype=np.float64)
    found = _find_edges(gray, pattern, camera, R, t, levels, coarse=False, params=params)
    if found is None:
        return None
    return _pattern_fit(gray, pattern, camera, R, t, levels, found, params)


def pattern_corners(
    fit: PatternFit,
    pattern: MarkerPattern,
    camera: CameraModel,
    *,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> np.ndarray | None:
    """The marker's corners from the edge points a fit found, whatever its pose.

    The homography from the marker plane to undistorted normalised image coordinates that
    puts each of the pattern's edges through the point found on it (one linear equation
    per point: the image line through the found point, along the searched edge, contains
    the mapped model point), solved by SVD and re-weighted twice (Tukey, ``params.inlier_px``),
    maps the printed square's corners into the image. Unlike the fit, it has no pose to get
    stuck at: a fit in the wrong one of the planar pose's two valleys still finds the edges
    where they are, and their homography gives corners for ``estimate_pose``.

    Parameters
    ----------
    fit : PatternFit
    pattern : MarkerPattern
    camera : CameraModel
    params : MarkerParams
        ``min_inliers`` and ``inlier_px``.

    Returns
    -------
    (4, 2) float64, pixels (u, v), ArUco order; or None with fewer than ``params.min_inliers``
    edge points found or a degenerate homography
    """
    ok = fit.found.copy()
    if np.count_nonzero(ok) < params.min_inliers:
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
        u = r * px_per_unit / params.inlier_px
        weight = np.where(ok & (np.abs(u) < 1.0), (1.0 - u * u) ** 2, 0.0)
    corners = np.column_stack([pattern.corners_palm[:, :2] / pattern.size_mm, np.ones(4)])
    mapped = corners @ H.T
    if np.any(np.abs(mapped[:, 2]) < 1e-12):
        return None
    xy = mapped[:, :2] / mapped[:, 2:] / k + centre
    uv = camera.project(np.column_stack([xy, np.ones(4)]))
    return uv if np.all(np.isfinite(uv)) else None


def accept_pattern_fit(
    fit: PatternFit | None, *, params: MarkerParams = DEFAULT_MARKER_PARAMS
) -> bool:
    """Whether ``fit`` pins the pose down well enough to be returned as a measurement.

    Enough edge points fit (``params.min_inliers``), they spread over the marker
    (``min_hull_fraction``) and fit closely (``max_fit_rms_px``), the covariance they give
    is small (``max_position_std_mm``, ``max_rotation_std_rad``), and the cells read the
    printed pattern (``min_visible_fraction``, ``max_contradicted_fraction``).
    """
    return (
        fit is not None
        and fit.inlier_count >= params.min_inliers
        and fit.hull_fraction >= params.min_hull_fraction
        and fit.rms_px <= params.max_fit_rms_px
        and fit.visible_fraction >= params.min_visible_fraction
        and fit.contradicted_fraction <= params.max_contradicted_fraction
        and fit.position_std_mm <= params.max_position_std_mm
        and fit.rotation_std_rad <= params.max_rotation_std_rad
    )


def best_pattern_fit(
    fits: Sequence[PatternFit | None], *, params: MarkerParams = DEFAULT_MARKER_PARAMS
) -> PatternFit | None:
    """The accepted fit (``accept_pattern_fit``) of lowest ``cost_px2``, if it is decisive.

    Fits that agree with it (within ``params.agreement_mm`` and ``params.agreement_rad``)
    are the same answer. Against every other fit, accepted or not, it must cost at most
    ``params.mirror_cost_ratio`` times as much over the edge points either of the two found
    (the points neither found would add the same to both), and the other's ``rms_px`` must
    not be below ``params.mirror_cost_ratio`` times its own; otherwise the edges do not
    decide between them (a covered, nearly frontal marker and its mirror pose) and the
    answer is None.
    """
    present = [f for f in fits if f is not None]
    accepted = [f for f in present if accept_pattern_fit(f, params=params)]
    if not accepted:
        return None
    best = min(accepted, key=lambda f: f.cost_px2)
    cap = params.inlier_px
    for other in present:
        same = (
            np.linalg.norm(other.T_camera_palm[:3, 3] - best.T_camera_palm[:3, 3])
            <= params.agreement_mm
            and rotation_angle_rad(other.T_camera_palm[:3, :3], best.T_camera_palm[:3, :3])
            <= params.agreement_rad
        )
        if same:
            continue
        either = best.found | other.found
        mine = float(np.sum(_capped_square(best.residuals_px, best.found, cap)[either]))
        theirs = float(np.sum(_capped_square(other.residuals_px, other.found, cap)[either]))
        # Nor may the other explain the edges it found much more tightly: where the two
        # found different edges, the costs weigh different evidence.
        ratio = params.mirror_cost_ratio
        if mine > ratio * theirs or other.rms_px < ratio * best.rms_px:
            return None
    return best


_DIAG6 = np.diag_indices(6)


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
            J[:, :, :3] += J[:, :, 3:] @ skew(pivot)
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
        J[:, :, :3] += J[:, :, 3:] @ skew(pivot)
    return uv.reshape(n, 2), J


def _edge_offsets(
    gray: np.ndarray,
    base_px: np.ndarray,
    normal_px: np.ndarray,
    reach_px: np.ndarray,
    half_window_px: np.ndarray,
    params: MarkerParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (N,) px along ``normal_px`` from ``base_px`` (N, 2) to each profile's
    dark-to-light step, and the step's windowed rise (N,) (0: none): ``gradient_centroid``
    within ``half_window_px``, on a profile over ``±(reach_px + half_window_px)``."""
    across = spaced(-1.0, 1.0, params.fit_profile_points)
    offsets = (reach_px + half_window_px)[:, None] * across
    points = base_px[:, None, :] + offsets[..., None] * normal_px[:, None, :]
    rise = np.maximum(np.diff(bilinear(gray, points), axis=1), 0.0)  # (N, P - 1)
    shift, weight = gradient_centroid(
        rise, offsets, half_window_px[:, None], iterations=params.window_iterations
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
    params: MarkerParams,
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
    reach = params.coarse_reach_cells * cell_px
    if not coarse:
        reach = np.minimum(reach, params.fine_reach_px)
    h = np.clip(params.window_cells * cell_px, params.window_min_px, params.window_max_px)
    shift, rise = _edge_offsets(gray, uv, normal, reach, h, params)
    found = uv + shift[:, None] * normal
    side = (params.side_sample_cells * cell_px)[:, None] * normal
    dark, light = bilinear(gray, np.stack([found - side, found + side]))
    tol = params.level_tolerance * levels.contrast
    height, width = gray.shape
    margin = (reach + h + params.side_sample_cells * cell_px)[:, None]
    inside = np.all((uv >= margin) & (uv <= np.array([width - 1.0, height - 1.0]) - margin), axis=1)
    valid = (
        (rise > 0.0)
        & inside
        & (cell_px > params.min_cell_px)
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
    params: MarkerParams,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The pose that puts the projected edges through the points ``target_px`` found on
    them: residuals ``n · (π(R X + t) - target)`` along the normals ``n`` they were found
    along, Tukey weights of scale ``scale_px``, the turn about the marker's centre. The
    normals are those of the pose the search started from; the next pass searches again
    from the new pose. None when fewer than six points keep weight."""
    points = pattern.edge_points_palm
    for _ in range(params.gauss_newton_iterations):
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
        R, t = matrix_from_rotvec(delta[:3]) @ R, t + delta[3:]
        if np.abs(Jr @ delta).max() < params.converged_px:
            break
    return R, t


def _read_cells(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    levels: PrintLevels,
    params: MarkerParams,
) -> tuple[float, float]:
    """Fractions of the cell samples that read the expected colour, and the opposite one."""
    p = pattern.cell_points_palm @ R.T + t
    if np.any(p[:, 2] < _NEAR_MM):
        return 0.0, 1.0
    uv = camera.project(p)
    height, width = gray.shape
    inside = np.all((uv >= 0.0) & (uv <= np.array([width - 1.0, height - 1.0])), axis=1)
    values = bilinear(gray, uv)
    ink = np.abs(values - levels.ink)
    paper = np.abs(values - levels.paper)
    white = pattern.cell_points_white
    match = inside & (np.where(white, paper, ink) <= params.cell_tolerance * levels.contrast)
    opposite = inside & (
        np.where(white, ink, paper) <= params.contradiction_tolerance * levels.contrast
    )
    return float(np.mean(match)), float(np.mean(opposite))


def refreshed_levels(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    T_camera_palm: np.ndarray,
    levels: PrintLevels,
    *,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> PrintLevels:
    """``levels`` re-measured on the cell samples within ``params.level_tolerance`` of them:
    follows the shading of a turning palm without learning an occluder's colour."""
    p = apply_transform(T_camera_palm, pattern.cell_points_palm)
    values = bilinear(gray, camera.project(p))
    tol = params.level_tolerance * levels.contrast
    white = pattern.cell_points_white
    ink = values[~white & (np.abs(values - levels.ink) <= tol)]
    paper = values[white & (np.abs(values - levels.paper) <= tol)]
    if ink.size < params.min_level_samples or paper.size < params.min_level_samples:
        return levels
    new = PrintLevels(float(np.median(ink)), float(np.median(paper)))
    return new if new.contrast > 0.0 else levels


def contradicts(evaluation: PatternFit, *, params: MarkerParams = DEFAULT_MARKER_PARAMS) -> bool:
    """Whether the edges and cells at an unfitted pose (``evaluate_pattern_pose``) say it
    is wrong: fewer than ``params.min_support`` of the edges found with ink and paper beside
    them lie on its edges, or the cells read the pattern's opposite."""
    return (
        evaluation.contradicted_fraction > params.max_contradicted_fraction
        or evaluation.inlier_count < params.min_support * evaluation.found_count
    )


def _pattern_fit(
    gray: np.ndarray,
    pattern: MarkerPattern,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    levels: PrintLevels,
    found: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    params: MarkerParams,
) -> PatternFit:
    """The ``PatternFit`` of pose ``(R, t)`` against edges ``_find_edges`` found."""
    target_px, normal_px, valid, _ = found
    uv, J = _project_jacobian(pattern.edge_points_palm @ R.T + t, camera, pivot=t)
    residual = np.sum(normal_px * (uv - target_px), axis=1)
    inliers = valid & (np.abs(residual) < params.inlier_px)
    count = int(np.count_nonzero(inliers))
    rms = float(np.sqrt(np.mean(residual[inliers] ** 2))) if count else math.inf
    Jr = np.einsum("ni,nij->nj", normal_px[inliers], J[inliers])  # (n, 6)
    H = Jr.T @ Jr
    covariance = np.full((6, 6), math.inf)
    if count >= 6:
        ok, inverse = cv2.invert(H, flags=cv2.DECOMP_SVD)
        if ok > 0 and 1.0 / ok < 1e12:  # cv2.invert returns the inverse condition number
            covariance = max(rms, params.noise_floor_px) ** 2 * inverse
    hull = 0.0
    if count >= 3:
        xy = np.ascontiguousarray(pattern.edge_points_palm[inliers, :2], dtype=np.float32)
        hull = float(cv2.contourArea(cv2.convexHull(xy))) / pattern.size_mm**2
    visible, contradicted = _read_cells(gray, pattern, camera, R, t, levels, params)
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
        params.inlier_px,
    )


def same_start(
    T_a: np.ndarray, T_b: np.ndarray, *, params: MarkerParams = DEFAULT_MARKER_PARAMS
) -> bool:
    """Whether two starting poses (4, 4) are one start: the fit from either ends in the
    same place (``params.same_start_mm``, ``params.same_start_rad``)."""
    return bool(
        np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) <= params.same_start_mm
        and rotation_angle_rad(T_a[:3, :3], T_b[:3, :3]) <= params.same_start_rad
    )


def _capped_square(residuals_px: np.ndarray, found: np.ndarray, cap_px: float) -> np.ndarray:
    """Squared residuals capped at ``cap_px²``, which points not found count (px²)."""
    return np.where(found, np.minimum(np.nan_to_num(residuals_px) ** 2, cap_px**2), cap_px**2)


def cost_at(
    fit: PatternFit, T_camera_palm: np.ndarray, pattern: MarkerPattern, camera: CameraModel
) -> float:
    """``cost_px2`` of the edge points ``fit`` found, measured at another pose (px²): no
    search, so cheaper than a fit or an evaluation at that pose."""
    p = apply_transform(T_camera_palm, pattern.edge_points_palm)
    if np.any(p[:, 2] < _NEAR_MM):
        return math.inf
    residual = np.sum(fit.edge_normals_px * (camera.project(p) - fit.edge_px), axis=1)
    return float(np.mean(_capped_square(residual, fit.found, fit.inlier_px)))
