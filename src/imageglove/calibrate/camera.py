"""Camera intrinsics from views of a calibration board: detection, view quality, coverage,
and OpenCV's ``calibrateCamera``.

Chessboard views are detected exactly as OpenCV's own calibration test does
(``findChessboardCorners`` with its default flags, then ``cornerSubPix`` with a 5×5 window,
30 iterations / eps 0.1), so OpenCV's sample photos reproduce its reference calibration.
ChArUco views use ``cv2.aruco.CharucoDetector``.

A view is used only if the board was found with enough corners, its edges are sharp, and
it is not a near-duplicate of a view already kept (sharpest views are kept first). After
calibrating, views whose reprojection error stands out are listed as outliers.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from imageglove.calibrate.board import CalibrationBoard
from imageglove.camera import CameraFileFormat, CameraModel, save_camera
from imageglove.errors import InputError

#: Image files a folder argument contributes (case-insensitive suffixes).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")

#: OpenCV's calibration-test corner refinement (reference.json's "procedure").
SUBPIX_WINDOW = (5, 5)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)


class CalibFlag(enum.Enum):
    """``calibrateCamera`` options (OpenCV's ``CALIB_*`` flags); none by default."""

    FIX_ASPECT_RATIO = "fix-aspect-ratio"
    FIX_PRINCIPAL_POINT = "fix-principal-point"
    ZERO_TANGENT_DIST = "zero-tangent-dist"
    FIX_K3 = "fix-k3"
    RATIONAL_MODEL = "rational-model"

    @property
    def cv_flag(self) -> int:
        return int(getattr(cv2, "CALIB_" + self.name))


@dataclass(frozen=True)
class ViewCriteria:
    """What makes a view usable.

    Parameters
    ----------
    max_edge_px : float, pixels
        Largest accepted edge width (``edge_width_px``); a sharp webcam photo measures 2–3.5,
        a Gaussian blur of sigma 2 px about 6.
    min_corners : int or None
        Fewest board corners a view must show; default a quarter of the board's corners,
        at least 6.
    duplicate_px : float, pixels
        Views whose shared corners moved less than this on average (RMS) are duplicates.
    min_views : int
        Fewest usable views to calibrate from.
    outlier_factor : float
        A view is an outlier when its RMS error exceeds this many times the median view's
        and ``outlier_min_px``.
    outlier_min_px : float, pixels
    """

    max_edge_px: float = 5.0
    min_corners: int | None = None
    duplicate_px: float = 12.0
    min_views: int = 4
    outlier_factor: float = 3.0
    outlier_min_px: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_edge_px) and self.max_edge_px > 0):
            raise InputError(f"max_edge_px must be positive, got {self.max_edge_px}")
        if self.min_corners is not None and self.min_corners < 4:
            raise InputError(f"min_corners must be at least 4, got {self.min_corners}")
        if not (math.isfinite(self.duplicate_px) and self.duplicate_px >= 0):
            raise InputError(f"duplicate_px must be zero or more, got {self.duplicate_px}")
        if self.min_views < 1:
            raise InputError(f"min_views must be at least 1, got {self.min_views}")
        if not (self.outlier_factor > 1 and self.outlier_min_px >= 0):
            raise InputError("outlier_factor must exceed 1 and outlier_min_px be >= 0")

    def corners_needed(self, board: CalibrationBoard) -> int:
        if self.min_corners is not None:
            return min(self.min_corners, board.corner_count)
        return min(board.corner_count, max(6, math.ceil(board.corner_count / 4)))


@dataclass(frozen=True)
class Detection:
    """Board corners found in one image.

    Parameters
    ----------
    corners_px : (N, 2) float64, pixels (u, v)
    ids : (N,) int64
        Row of each corner in ``CalibrationBoard.object_points()``.
    markers : int
        ArUco markers seen (ChArUco; 0 for a chessboard).
    max_marker_id : int
        Largest marker id seen (-1 if none): beyond the board's markers means the printed
        board is bigger than ``--board`` says.
    """

    corners_px: np.ndarray
    ids: np.ndarray
    markers: int = 0
    max_marker_id: int = -1

    def __post_init__(self) -> None:
        c = np.asarray(self.corners_px, dtype=np.float64).reshape(-1, 2)
        i = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        if len(c) != len(i):
            raise InputError(f"{len(c)} corners but {len(i)} ids")
        c.setflags(write=False)
        i.setflags(write=False)
        object.__setattr__(self, "corners_px", c)
        object.__setattr__(self, "ids", i)


@dataclass(frozen=True)
class BoardView:
    """One image's board detection and its sharpness.

    Parameters
    ----------
    name : str
        File name or frame label, for reports.
    detection : Detection
    edge_width_px : float, pixels
        Width of the board's edges (``edge_width_px``); larger is blurrier.
    """

    name: str
    detection: Detection
    edge_width_px: float


@dataclass(frozen=True)
class RejectedView:
    name: str
    reason: str


@dataclass(frozen=True)
class ViewResult:
    """A view used in the calibration.

    Parameters
    ----------
    name : str
    corners : int
    error_px : float, pixels
        RMS reprojection error of this view's corners.
    edge_width_px : float, pixels
    T_camera_board : (4, 4) float64
        The board pose the calibration found for this view (board frame, mm).
    outlier : bool
        Its error stands out from the other views' (``ViewCriteria.outlier_factor``).
    """

    name: str
    corners: int
    error_px: float
    edge_width_px: float
    T_camera_board: np.ndarray
    outlier: bool


#: Names of the 3×3 zones of the image, row-major from the top-left.
ZONE_NAMES = (
    "top-left",
    "top",
    "top-right",
    "left",
    "centre",
    "right",
    "bottom-left",
    "bottom",
    "bottom-right",
)


@dataclass(frozen=True)
class Coverage:
    """How much of the image the used views' corners reach.

    Parameters
    ----------
    cells : (rows, cols) bool
        Grid cells of the image holding at least one used corner.
    fraction : float
        Fraction of cells covered, 0–1.
    missing_zones : tuple of str
        Zones of a 3×3 split of the image (``ZONE_NAMES``) less than half covered.
    verdict : "good", "fair" or "poor"
    """

    cells: np.ndarray
    fraction: float
    missing_zones: tuple[str, ...]
    verdict: str

    #: Covered fraction from which coverage is "good", and below which it is "poor".
    GOOD = 0.7
    POOR = 0.45

    @property
    def message(self) -> str:
        pct = f"{100 * self.fraction:.0f} % of the image"
        if not self.missing_zones:
            return f"coverage {self.verdict}: corners reach {pct}"
        where = _join(self.missing_zones)
        advice = (
            f"few corners near the {where}; add views with the board there, "
            "reaching the image edges"
        )
        if self.verdict == "poor":
            return (
                f"coverage too poor ({pct}): {advice}; distortion away from the "
                "covered area is extrapolated"
            )
        return f"coverage {self.verdict} ({pct}): {advice}"


@dataclass(frozen=True)
class CameraCalibration:
    """Result of ``calibrate_views``.

    Parameters
    ----------
    camera : CameraModel
    rms_px : float, pixels
        RMS reprojection error over all used corners (OpenCV's return value).
    views : tuple of ViewResult
        Used views, in input order.
    rejected : tuple of RejectedView
        Views not used, and why, in input order.
    coverage : Coverage
    board : CalibrationBoard
    flags : tuple of CalibFlag
    std_intrinsics : (K,) float64
        Standard deviations of (fx, fy, cx, cy, k1, k2, p1, p2, k3, ...) from OpenCV, pixels
        and unitless.
    """

    camera: CameraModel
    rms_px: float
    views: tuple[ViewResult, ...]
    rejected: tuple[RejectedView, ...]
    coverage: Coverage
    board: CalibrationBoard
    flags: tuple[CalibFlag, ...] = ()
    std_intrinsics: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def outliers(self) -> tuple[ViewResult, ...]:
        return tuple(v for v in self.views if v.outlier)


def _join(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


# ----------------------------------------------------------------------------- detection


def detect_board(gray: np.ndarray, board: CalibrationBoard) -> Detection | None:
    """The board's corners in a grey image, or None when the board is not found.

    Parameters
    ----------
    gray : (H, W) uint8
    board : CalibrationBoard

    Returns
    -------
    Detection or None
        For a chessboard, all ``corner_count`` corners in OpenCV's order, refined with
        ``cornerSubPix`` (5×5 window, 30 iterations / eps 0.1); for ChArUco, the corners
        the detector interpolated (possibly fewer than all), and ``markers`` seen — also when
        no corner could be placed, so a mismatched ``--board`` can be told apart.
    """
    g = np.asarray(gray)
    if g.ndim != 2 or g.dtype != np.uint8:
        raise InputError(f"detect_board needs an (H, W) uint8 grey image, got {g.shape} {g.dtype}")
    if board.kind == "chessboard":
        found, corners = cv2.findChessboardCorners(g, board.inner_corners)
        if not found:
            return None
        corners = cv2.cornerSubPix(g, corners, SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
        return Detection(corners.reshape(-1, 2), np.arange(board.corner_count))
    detector = _charuco_detector(board)
    corners, ids, _, marker_ids = detector.detectBoard(g)
    markers = 0 if marker_ids is None else len(marker_ids)
    top = -1 if markers == 0 else int(np.max(marker_ids))
    if ids is None or len(ids) == 0:
        if markers == 0:
            return None
        return Detection(np.zeros((0, 2)), np.zeros(0, np.int64), markers, top)
    return Detection(corners.reshape(-1, 2), ids.reshape(-1), markers, top)


def _charuco_detector(board: CalibrationBoard) -> cv2.aruco.CharucoDetector:
    return cv2.aruco.CharucoDetector(board.cv_board())


def edge_width_px(gray: np.ndarray, corners_px: np.ndarray) -> float:
    """Width of the board's black/white edges, pixels: the board's contrast divided by its
    steepest gradients (97th percentile of |∇I| inside the corners' hull).

    A step edge blurred by a Gaussian of sigma ``s`` measures about ``2.5 s`` (and 2 when
    perfectly sharp); the measure ignores contrast and exposure.

    Parameters
    ----------
    gray : (H, W) uint8
    corners_px : (N, 2) float, pixels, N >= 3

    Returns
    -------
    float, pixels (inf when the region is flat)
    """
    pts = np.asarray(corners_px, dtype=np.float32).reshape(-1, 2)
    if len(pts) < 3:
        return math.inf
    hull = cv2.convexHull(pts)
    x, y, w, h = cv2.boundingRect(hull)
    x0, y0 = max(x - 2, 0), max(y - 2, 0)
    x1, y1 = min(x + w + 2, gray.shape[1]), min(y + h + 2, gray.shape[0])
    roi = np.asarray(gray[y0:y1, x0:x1], dtype=np.float32)
    mask = np.zeros(roi.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.rint(hull.reshape(-1, 2) - (x0, y0)).astype(np.int32), 1)
    inside = mask > 0
    if inside.sum() < 16:
        return math.inf
    gx = cv2.Sobel(roi, cv2.CV_32F, 1, 0, ksize=3) / 8.0  # per-pixel derivative
    gy = cv2.Sobel(roi, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    grad = np.hypot(gx, gy)[inside]
    values = roi[inside]
    contrast = float(np.percentile(values, 95) - np.percentile(values, 5))
    steep = float(np.percentile(grad, 97))
    if contrast <= 0 or steep <= 0:
        return math.inf
    return contrast / steep


def measure_view(name: str, gray: np.ndarray, board: CalibrationBoard) -> BoardView | None:
    """Detect the board in one image and measure its sharpness (None when not found)."""
    det = detect_board(gray, board)
    if det is None:
        return None
    width = edge_width_px(gray, det.corners_px) if len(det.ids) >= 3 else math.inf
    return BoardView(name, det, width)


# ----------------------------------------------------------------------------- selection


def _layouts(board: CalibrationBoard) -> list[np.ndarray]:
    """Maps from detected corner id to physical corner that describe the same view: OpenCV
    may start a chessboard from any of its corners, so a repeated view can come back
    reordered; ChArUco ids are physical."""
    if board.kind != "chessboard":
        return [np.arange(board.corner_count)]
    cx, cy = board.inner_corners
    grid = np.arange(cx * cy).reshape(cy, cx)
    return [grid.ravel(), grid[::-1, ::-1].ravel(), grid[::-1, :].ravel(), grid[:, ::-1].ravel()]


def view_shift_px(a: BoardView, b: BoardView, board: CalibrationBoard) -> float:
    """RMS image distance between the corners two views share, pixels (inf if they share
    fewer than half of either view's corners). For a chessboard, the smallest over the
    orderings OpenCV may return."""
    ia, ib = a.detection.ids, b.detection.ids
    if len(ia) == 0 or len(ib) == 0:
        return math.inf
    best = math.inf
    ca = dict(zip(ia.tolist(), a.detection.corners_px, strict=True))
    for order in _layouts(board):
        # b's k-th corner is physically board corner order[k] under this ordering
        cb = dict(zip(order[ib].tolist(), b.detection.corners_px, strict=True))
        common = ca.keys() & cb.keys()
        if len(common) < 0.5 * max(len(ia), len(ib)):
            continue
        d = np.array([ca[k] - cb[k] for k in common])
        best = min(best, float(np.sqrt(np.mean(np.sum(d * d, axis=1)))))
    return best


def view_verdict(
    view: BoardView, kept: Sequence[BoardView], board: CalibrationBoard, criteria: ViewCriteria
) -> str | None:
    """Why ``view`` should not be used, given the views ``kept`` so far (None: use it)."""
    n = len(view.detection.ids)
    need = criteria.corners_needed(board)
    if n == 0:
        return _markers_only_reason(view.detection, board)
    if n < need:
        return f"only {n} board corners (need {need}); show more of the board"
    if board.kind == "charuco" and board.cv_board().checkCharucoCornersCollinear(
        view.detection.ids.reshape(-1, 1).astype(np.int32)
    ):
        return "the corners found lie on one line; show more of the board"
    if view.edge_width_px > criteria.max_edge_px:
        return (
            f"blurred: edges {view.edge_width_px:.1f} px wide (limit "
            f"{criteria.max_edge_px:g}); hold the board still, add light, refocus"
        )
    for other in kept:
        shift = view_shift_px(view, other, board)
        if shift < criteria.duplicate_px:
            return (
                f"near-duplicate of {other.name} (corners moved {shift:.1f} px); move or "
                "tilt the board between views"
            )
    return None


def _markers_only_reason(det: Detection, board: CalibrationBoard) -> str:
    n_markers = (board.squares_x * board.squares_y) // 2
    if det.max_marker_id >= n_markers:
        return (
            f"marker id {det.max_marker_id} seen but a {board.squares_x}x"
            f"{board.squares_y} board has ids 0-{n_markers - 1}: the --board squares do "
            "not match the printed board"
        )
    return (
        f"{det.markers} board markers but no corners: too blurred or too far, or the "
        f"--board squares ({board.squares_x}x{board.squares_y}) do not match the "
        "printed board"
    )


def select_views(
    views: Sequence[tuple[str, BoardView | None]], board: CalibrationBoard, criteria: ViewCriteria
) -> tuple[list[BoardView], list[RejectedView]]:
    """Split views into usable and rejected ones.

    Sharper views are considered first, so of a pair of near-duplicates the sharper one is
    kept. Both lists come back in input order.
    """

    def width(i: int) -> float:
        v = views[i][1]
        return math.inf if v is None else v.edge_width_px

    kept: dict[int, BoardView] = {}
    reasons: dict[int, str] = {}
    for i in sorted(range(len(views)), key=lambda i: (width(i), i)):
        view = views[i][1]
        if view is None:
            reasons[i] = (
                "no ChArUco board found" if board.kind == "charuco" else "no chessboard found"
            )
            continue
        why = view_verdict(view, list(kept.values()), board, criteria)
        if why is None:
            kept[i] = view
        else:
            reasons[i] = why
    return (
        [kept[i] for i in sorted(kept)],
        [RejectedView(views[i][0], reasons[i]) for i in sorted(reasons)],
    )


def collect_views(
    frames: Iterable[tuple[str, np.ndarray]],
    board: CalibrationBoard,
    *,
    views: int,
    criteria: ViewCriteria = ViewCriteria(),
    on_view: object = None,
) -> list[BoardView]:
    """Live capture's selection: keep each frame whose view is sharp and new until ``views``
    are kept or ``frames`` ends.

    Parameters
    ----------
    frames : iterable of (label, (H, W) uint8 grey)
        Consumed lazily, so a camera generator stops as soon as enough views are kept.
    board : CalibrationBoard
    views : int
        How many views to keep.
    criteria : ViewCriteria
    on_view : callable(BoardView, int), optional
        Called with each kept view and the number kept so far.

    Returns
    -------
    list of BoardView, in capture order
    """
    if views < 1:
        raise InputError(f"views must be positive, got {views}")
    kept: list[BoardView] = []
    for label, gray in frames:
        view = measure_view(label, gray, board)
        if view is None or view_verdict(view, kept, board, criteria) is not None:
            continue
        kept.append(view)
        if callable(on_view):
            on_view(view, len(kept))
        if len(kept) >= views:
            break
    return kept


# ----------------------------------------------------------------------------- coverage


def image_coverage(
    views: Sequence[BoardView], image_size: tuple[int, int], *, columns: int = 8
) -> Coverage:
    """Which parts of the image the views' corners reach.

    Parameters
    ----------
    views : sequence of BoardView
    image_size : (width, height), pixels
    columns : int
        Grid cells across; rows follow the image's aspect ratio.
    """
    w, h = image_size
    rows = max(2, round(columns * h / w))
    cells = np.zeros((rows, columns), dtype=bool)
    for v in views:
        uv = v.detection.corners_px
        c = np.clip(((uv[:, 0] + 0.5) * columns / w).astype(int), 0, columns - 1)
        r = np.clip(((uv[:, 1] + 0.5) * rows / h).astype(int), 0, rows - 1)
        cells[r, c] = True
    fraction = float(cells.mean())
    zr = np.array_split(np.arange(rows), 3)
    zc = np.array_split(np.arange(columns), 3)
    missing = tuple(
        ZONE_NAMES[3 * i + j]
        for i in range(3)
        for j in range(3)
        if cells[np.ix_(zr[i], zc[j])].mean() < 0.5
    )
    verdict = (
        "good"
        if fraction >= Coverage.GOOD and not missing
        else "poor"
        if fraction < Coverage.POOR
        else "fair"
    )
    cells.setflags(write=False)
    return Coverage(cells, fraction, missing, verdict)


# ----------------------------------------------------------------------------- calibration


def calibrate_views(
    views: Sequence[BoardView],
    board: CalibrationBoard,
    image_size: tuple[int, int],
    *,
    flags: Iterable[CalibFlag] = (),
    criteria: ViewCriteria = ViewCriteria(),
    rejected: Sequence[RejectedView] = (),
    drop_outliers: bool = False,
) -> CameraCalibration:
    """Calibrate the camera from usable views (``select_views``' first list).

    Parameters
    ----------
    views : sequence of BoardView
    board : CalibrationBoard
    image_size : (width, height), pixels
    flags : iterable of CalibFlag
        ``calibrateCamera`` options; none (OpenCV's flags=0) by default.
    criteria : ViewCriteria
        ``min_views`` and the outlier rule.
    rejected : sequence of RejectedView
        Views already rejected, carried into the result.
    drop_outliers : bool
        Calibrate once more without the outlier views (they are then listed as rejected).

    Raises
    ------
    InputError
        Fewer than ``criteria.min_views`` views.
    """
    flag_set = tuple(dict.fromkeys(flags))
    cv_flags = 0
    for f in flag_set:
        cv_flags |= f.cv_flag
    if len(views) < criteria.min_views:
        raise InputError(_too_few_message(len(views), criteria.min_views, rejected))
    w, h = image_size
    obj_all = board.object_points()
    obj = [np.ascontiguousarray(obj_all[v.detection.ids], dtype=np.float32) for v in views]
    img = [
        np.ascontiguousarray(v.detection.corners_px, dtype=np.float32).reshape(-1, 1, 2)
        for v in views
    ]
    # Only the ratio fx/fy of the initial matrix matters (CALIB_FIX_ASPECT_RATIO keeps it 1).
    # Otherwise pass no initial guess at all, exactly as OpenCV's reference run does.
    K0: Any = np.eye(3) if CalibFlag.FIX_ASPECT_RATIO in flag_set else None
    no_dist: Any = None
    try:
        (rms, K, dist, rvecs, tvecs, std_intr, _, per_view) = cv2.calibrateCameraExtended(
            obj, img, (w, h), K0, no_dist, flags=cv_flags
        )
    except cv2.error as exc:
        raise InputError(
            f"OpenCV could not calibrate from these {len(views)} views "
            f"({str(exc).strip().splitlines()[-1]}); take views with the board "
            "tilted in different directions"
        ) from None
    errors = np.asarray(per_view, dtype=np.float64).reshape(-1)
    median = float(np.median(errors))
    limit = max(criteria.outlier_factor * median, criteria.outlier_min_px)
    results = []
    for v, rv, tv, e in zip(views, rvecs, tvecs, errors, strict=True):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rv)[0]
        T[:3, 3] = np.asarray(tv).reshape(3)
        T.setflags(write=False)
        results.append(
            ViewResult(v.name, len(v.detection.ids), float(e), v.edge_width_px, T, bool(e > limit))
        )
    if drop_outliers and any(r.outlier for r in results):
        keep = [v for v, r in zip(views, results, strict=True) if not r.outlier]
        dropped = [
            RejectedView(
                r.name, f"outlier: reprojection error {r.error_px:.2f} px (limit {limit:.2f})"
            )
            for r in results
            if r.outlier
        ]
        return calibrate_views(
            keep,
            board,
            image_size,
            flags=flag_set,
            criteria=criteria,
            rejected=[*rejected, *dropped],
            drop_outliers=False,
        )
    n_dist = 8 if CalibFlag.RATIONAL_MODEL in flag_set else 5
    camera = CameraModel(K, np.asarray(dist, dtype=np.float64).reshape(-1)[:n_dist], w, h)
    std = np.asarray(std_intr, dtype=np.float64).reshape(-1)[: 4 + n_dist]
    std.setflags(write=False)
    return CameraCalibration(
        camera,
        float(rms),
        tuple(results),
        tuple(rejected),
        image_coverage(views, image_size),
        board,
        flag_set,
        std,
    )


def _too_few_message(usable: int, need: int, rejected: Sequence[RejectedView]) -> str:
    msg = f"only {usable} usable board view{'s' if usable != 1 else ''} (need {need})"
    if rejected:
        counts: dict[str, int] = {}
        for r in rejected:
            key = r.reason.split(":")[0].split(" (")[0]
            counts[key] = counts.get(key, 0) + 1
        msg += "; rejected: " + ", ".join(f"{n} {k}" for k, n in counts.items())
    return msg + "; take more photos of the board from different angles"


def calibrate_images(
    images: Iterable[tuple[str, np.ndarray]],
    board: CalibrationBoard,
    *,
    flags: Iterable[CalibFlag] = (),
    criteria: ViewCriteria = ViewCriteria(),
    drop_outliers: bool = False,
) -> CameraCalibration:
    """Detect, select and calibrate: the whole of ``imageglove calibrate camera IMAGES``.

    Parameters
    ----------
    images : iterable of (name, (H, W) uint8 grey)
        All the same size.
    board : CalibrationBoard
    flags, criteria, drop_outliers
        As for ``calibrate_views``.

    Raises
    ------
    InputError
        No images, images of different sizes, the board found in none of them (with a hint
        when the board looks mismatched), or too few usable views.
    """
    measured: list[tuple[str, BoardView | None]] = []
    size: tuple[int, int] | None = None
    first = ""
    for name, gray in images:
        g = np.asarray(gray)
        if g.ndim != 2 or g.dtype != np.uint8:
            raise InputError(
                f"{name}: expected an (H, W) uint8 grey image, got {g.shape} {g.dtype}"
            )
        this = (g.shape[1], g.shape[0])
        if size is None:
            size, first = this, name
        elif this != size:
            raise InputError(
                f"{name} is {this[0]}x{this[1]} but {first} is "
                f"{size[0]}x{size[1]}; calibrate one resolution at a time"
            )
        measured.append((name, measure_view(name, g, board)))
    if size is None:
        raise InputError("no images to calibrate from")
    found = [v for _, v in measured if v is not None]
    if not any(len(v.detection.ids) for v in found):
        raise InputError(_not_found_message(board, len(measured), found))
    kept, rejected = select_views(measured, board, criteria)
    return calibrate_views(
        kept,
        board,
        size,
        flags=flags,
        criteria=criteria,
        rejected=rejected,
        drop_outliers=drop_outliers,
    )


def _not_found_message(board: CalibrationBoard, n_images: int, found: Sequence[BoardView]) -> str:
    where = f"in any of the {n_images} images" if n_images > 1 else "in the image"
    if board.kind == "chessboard":
        cx, cy = board.inner_corners
        return (
            f"no chessboard with {cx}x{cy} inner corners found {where}; --board "
            f"chessboard:CXxCY counts INNER corners (a board of {cx + 1}x{cy + 1} squares "
            "is chessboard:"
            f"{cx}x{cy}), and the whole board must be in view"
        )
    if found:
        best = max(found, key=lambda v: v.detection.max_marker_id)
        return f"no ChArUco corners {where}: " + _markers_only_reason(best.detection, board)
    return (
        f"no {board.describe()} found {where}; check --board matches the printed board "
        "and that the board is well lit and in focus"
    )


# ----------------------------------------------------------------------------- files


def image_files(paths: Iterable[str | Path]) -> list[Path]:
    """The image files named, with each folder replaced by its images (sorted by name).

    Raises
    ------
    InputError
        A path does not exist, or a folder holds no images.
    """
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES
            )
            if not found:
                raise InputError(f"{p}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    return out


def read_gray(path: Path) -> np.ndarray:
    """An image file as (H, W) uint8 grey (decoded straight to grey, as OpenCV's
    calibration sample reads its photos).

    Raises
    ------
    InputError
        The file cannot be decoded as an image.
    """
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    gray = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if gray is None:
        raise InputError(
            f"{path}: not a readable image (corrupt or not an image file); "
            "remove it or re-export it"
        )
    return gray


def iter_image_files(paths: Sequence[Path]) -> Iterator[tuple[str, np.ndarray]]:
    """(file name, grey image) for each path, read lazily."""
    for p in paths:
        yield p.name, read_gray(p)


def write_camera_file(
    result: CameraCalibration, path: str | Path, *, format: CameraFileFormat = "opencv"
) -> None:
    """Write the calibrated camera as OpenCV FileStorage YAML or ROS camera_info YAML
    (``load_camera`` reads both)."""
    save_camera(result.camera, path, format=format)
