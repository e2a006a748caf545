"""Sub-pixel corners from the marker's four outer edges (``refine_corners``).

Each edge of the detector's quadrilateral is sampled across at ``edge_samples`` places;
each profile's dark-to-light gradient centroid, taken around its steepest rise, is an edge
point; a weighted total-least-squares line through those points (in undistorted normalised
coordinates, so lens distortion does not bend it) is the edge; consecutive lines intersect
in the corners. A gradient centroid does not move under a symmetric blur, and intersecting
lines ignores the blurred tips of the corners, which pull corner-only methods
(``cv2.cornerSubPix``, ``CORNER_REFINE_SUBPIX``) inward.

That edge locator, ``gradient_centroid``, is the package's one answer to blur: the
printed pattern's inner edges (``pattern``) are located with it too.
"""

from __future__ import annotations

from enum import Enum
from functools import cache

import numpy as np

from imageglove.camera import CameraModel
from imageglove.marker.detection import signed_area
from imageglove.marker.params import DEFAULT_MARKER_PARAMS, MarkerParams


class CornerRefinement(Enum):
    """How ``MarkerDetector`` refines the detector's corners."""

    #: Sub-pixel edge lines, intersected (``refine_corners``).
    EDGES = "edges"
    #: ArUco's contour corners as they are (integer pixels, about 0.5 px inside).
    NONE = "none"


def refine_corners(
    gray: np.ndarray,
    corners_px: np.ndarray,
    camera: CameraModel,
    *,
    cells: int,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> np.ndarray:
    """Sub-pixel corners from lines fitted to the marker's four outer edges.

    ``params.edge_samples`` profiles cross every edge of the detector's quadrilateral,
    reaching ``h + params.edge_search_px`` px to either side, with ``h`` half the black
    border's width (1–3 px). Within ``h`` of each profile's steepest dark-to-light rise, the
    centroid of the rise is an edge point: the window sees the border's outer edge, not the
    data cells or whatever lies beyond the white margin. A gradient-weighted
    total-least-squares line through an edge's points, in undistorted normalised
    coordinates, is the edge; the intersections of consecutive edges are the corners.

    Parameters
    ----------
    gray : (H, W) uint8
    corners_px : (4, 2) float, pixels (u, v)
        Corners within ~2 px of the true ones, ArUco order (as ``detect_corners`` gives).
    camera : CameraModel
        Its distortion, if any, is undone before the lines are fitted.
    cells : int
        Cells across the printed square, border included (``cells_per_side``).
    params : MarkerParams
        ``edge_samples``, ``profile_points``, ``edge_search_px``, ``window_iterations``,
        ``max_refine_shift_px``.

    Returns
    -------
    (4, 2) float64, pixels (u, v), ArUco order. ``corners_px`` unchanged when the edges
    cannot be measured (an edge without contrast, or a corner that would move more than
    ``params.max_refine_shift_px``): a partly hidden marker keeps its unrefined corners.
    """
    start = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    refined = _fit_edges(gray, start, camera, cells, params)
    if (
        refined is None
        or np.max(np.linalg.norm(refined - start, axis=1)) > params.max_refine_shift_px
    ):
        return start
    return refined


def bilinear(gray: np.ndarray, points_px: np.ndarray) -> np.ndarray:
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


def gradient_centroid(
    rise: np.ndarray, offsets_px: np.ndarray, half_window_px: np.ndarray, *, iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """Where each profile's dark-to-light step is, in a way a symmetric blur does not move.

    The centroid of the profile's rise in a window of ``±half_window_px``, started at the
    steepest rise and moved onto its own centroid ``iterations`` times, so that it sits
    symmetric about the step. Each difference counts with the fraction of its interval
    inside the window: a window that moves by less than a sample step still moves the
    centroid, free of the sampling grid's phase.

    Parameters
    ----------
    rise : (..., P - 1) float64
        Each profile's positive differences between consecutive samples.
    offsets_px : (..., P) float64, pixels
        The samples' positions along their profile (evenly spaced), broadcasting against
        ``rise``'s leading axes.
    half_window_px : (..., 1) float64, pixels
    iterations : int, >= 1

    Returns
    -------
    shift : (..., 1) float64, pixels
        The step's position along its profile.
    weight : (..., 1) float64
        The rise inside the last window (0: no step).
    """
    start, stop = offsets_px[..., :-1], offsets_px[..., 1:]
    mid = 0.5 * (start + stop)
    step = stop[..., :1] - start[..., :1]
    h = half_window_px
    shift = np.take_along_axis(mid, rise.argmax(axis=-1, keepdims=True), axis=-1)
    weight = np.zeros_like(shift)
    for _ in range(iterations):
        inside = np.clip(np.minimum(stop, shift + h) - np.maximum(start, shift - h), 0.0, step)
        windowed = rise * (inside / step)
        weight = windowed.sum(axis=-1, keepdims=True)
        shift = np.where(
            weight > 0.0,
            (windowed * mid).sum(axis=-1, keepdims=True) / np.maximum(weight, 1e-12),
            shift,
        )
    return shift, weight


@cache
def spaced(lo: float, hi: float, n: int) -> np.ndarray:
    """``np.linspace(lo, hi, n)``, computed once per arguments (read-only)."""
    a = np.linspace(lo, hi, n)
    a.setflags(write=False)
    return a


# Corner indices: the next one (edge k runs from corner k to corner _NEXT[k]), the
# previous one, and the opposite one.
_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])
_OPPOSITE = np.array([2, 3, 0, 1])


def _fit_edges(
    gray: np.ndarray, corners: np.ndarray, camera: CameraModel, cells: int, params: MarkerParams
) -> np.ndarray | None:
    """``refine_corners``' computation; None when an edge shows no dark-to-light step."""
    samples = params.edge_samples
    chord = corners[_NEXT] - corners
    length = np.hypot(chord[:, 0], chord[:, 1])  # (4,) px
    # Outward normals: ArUco's order runs clockwise on screen for a marker facing the camera.
    outward = np.column_stack([chord[:, 1], -chord[:, 0]]) / length[:, None]
    if signed_area(corners) < 0:
        outward = -outward
    # Distances from each edge to the two far corners, px: together twice the marker's
    # width across that edge, so a quarter of their sum per cell is half the border's width.
    across = np.abs(np.sum((corners[_OPPOSITE] - corners) * outward, axis=1)) + np.abs(
        np.sum((corners[_PREV] - corners) * outward, axis=1)
    )
    half_width = np.minimum(np.maximum(0.25 * across / cells, 1.0), 3.0)  # h, px

    # Profile positions along each edge, evenly spaced in undistorted coordinates, from
    # just clear of the corners' blur (the lines' ends pin the corners).
    reach = half_width + params.edge_search_px
    margin = np.minimum((half_width + 0.5) / length, 0.25)[:, None]
    t = margin + (1.0 - 2.0 * margin) * spaced(0.0, 1.0, samples)  # (4, S)
    xy = camera.normalized(corners)
    xy_base = xy[:, None, :] + t[..., None] * (xy[_NEXT] - xy)[:, None, :]
    base = camera.project(
        np.concatenate([xy_base.reshape(-1, 2), np.ones((4 * samples, 1))], axis=1)
    ).reshape(4, samples, 2)

    offsets = reach[:, None] * spaced(-1.0, 1.0, params.profile_points)  # (4, P) px outward
    points = base[:, :, None, :] + offsets[:, None, :, None] * outward[:, None, None, :]
    rise = np.maximum(np.diff(bilinear(gray, points), axis=2), 0.0)  # (4, S, P - 1)
    # Within ±h of the step: the border's outer edge, not the data cells or whatever lies
    # beyond the white margin.
    shift, weight = gradient_centroid(
        rise, offsets[:, None, :], half_width[:, None, None], iterations=params.window_iterations
    )  # (4, S, 1)
    weight = weight[..., 0]  # (4, S)
    total = weight.sum(axis=1)
    if total.min() <= 0.0:
        return None
    edge_px = base + shift * outward[:, None, :]

    # Gradient-weighted total least squares per edge, in normalised coordinates.
    edge_xy = camera.normalized(edge_px.reshape(-1, 2)).reshape(4, samples, 2)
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
