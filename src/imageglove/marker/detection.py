"""Finding the printed ArUco square: ``cv2.aruco`` on the frame, or on the region around
last frame's marker, keeping only the spec's marker id.

Detection leaves corners unrefined (``CORNER_REFINE_NONE``): they are contour vertices,
integer pixels about 0.5 px inside the true outline, and ``refinement.refine_corners``
measures the real edges. OpenCV's own refinements cost time (``CORNER_REFINE_APRILTAG``)
or add bias (``CORNER_REFINE_SUBPIX``, ``CONTOUR``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.marker.params import DEFAULT_MARKER_PARAMS, MarkerParams

if TYPE_CHECKING:  # glove.py reads MarkerParams from this package
    from imageglove.glove import MarkerSpec

# Corner indices: the next one (edge k runs from corner k to corner _NEXT[k]).
_NEXT = np.array([1, 2, 3, 0])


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

    Parameters
    ----------
    spec : MarkerSpec
    threshold_window_px : int, optional
        None keeps OpenCV's scan of three adaptive-threshold windows (3, 13 and 23 px), the
        most robust. One odd window (e.g. 9) thresholds once: faster, for slightly fewer
        detections of small, blurred markers (``MarkerParams.threshold_window_px``).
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
    return max(found, key=lambda c: abs(signed_area(c)))


def detect_corners_near(
    gray: np.ndarray,
    aruco_detector: cv2.aruco.ArucoDetector,
    marker_id: int,
    last_corners_px: np.ndarray,
    *,
    params: MarkerParams = DEFAULT_MARKER_PARAMS,
) -> np.ndarray | None:
    """``detect_corners`` on the region around last frame's corners only.

    The region is the corners' bounding box grown by one marker side (at least
    ``params.roi_margin_min_px``) on every side: a hand moving 1 m/s at 450 mm moves a
    40 mm marker by about half its side per 30 fps frame. Detection cost scales with the
    area searched, and background clutter far from the hand no longer produces candidates.
    Returns None when the marker is not in the region (the caller then searches the whole
    frame).
    """
    h, w = gray.shape
    lo = last_corners_px.min(axis=0)
    hi = last_corners_px.max(axis=0)
    margin = max(float(np.max(hi - lo)), params.roi_margin_min_px)
    x0, y0 = (max(int(v), 0) for v in np.floor(lo - margin))
    x1, y1 = int(min(np.ceil(hi[0] + margin) + 1, w)), int(min(np.ceil(hi[1] + margin) + 1, h))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    found = detect_corners(np.ascontiguousarray(gray[y0:y1, x0:x1]), aruco_detector, marker_id)
    return None if found is None else found + np.array([x0, y0], dtype=np.float64)


def as_gray(image: np.ndarray, camera: CameraModel) -> np.ndarray:
    """``image`` as (H, W) uint8 gray, checked against ``camera``'s size.

    Raises
    ------
    InputError
        ``image`` of the wrong type, dtype, shape or size.
    """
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


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area (px²) of a (4, 2) quadrilateral, positive for clockwise on screen (v
    down), as ArUco orders corners."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * y[_NEXT] - x[_NEXT] * y))
