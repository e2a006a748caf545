"""Pinhole and fisheye cameras with OpenCV distortion: projection, back-projection, files.

Camera files (docs/formats.md, "Camera file") are read in every layout an existing
calibration is likely to have: OpenCV FileStorage YAML, XML or JSON with the current or
older key names of OpenCV's calibration samples (``camera_matrix`` / ``Camera_Matrix`` /
``cameraMatrix`` / ``K``, ``distortion_coefficients`` / ``Distortion_Coefficients`` /
``distCoeffs`` / ``D``, ``image_width`` / ``image_Width``), and ROS ``camera_info`` YAML
(``distortion_model`` plumb_bob, rational_polynomial or equidistant). A fisheye lens
(ROS ``equidistant``, OpenCV's ``fisheye_model: 1``) is modelled through ``cv2.fisheye``.

``validate_camera`` is the one plausibility check every command's camera passes (through
``load_camera``): finite numbers, an image size, a principal point inside the image,
focal lengths in pixels and a lens model that does not fold the image over.
"""

from __future__ import annotations

import functools
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from imageglove.errors import InputError

#: Lens models: OpenCV's pinhole with polynomial distortion, or ``cv2.fisheye``'s
#: equidistant model (``dist_coeffs`` k1..k4 of θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸)).
LensModel = Literal["pinhole", "fisheye"]
LENS_MODELS: tuple[LensModel, ...] = ("pinhole", "fisheye")

#: Camera file layouts ``save_camera`` writes: OpenCV FileStorage YAML, or ROS camera_info.
CameraFileFormat = Literal["opencv", "ros"]
CAMERA_FILE_FORMATS: tuple[CameraFileFormat, ...] = ("opencv", "ros")

#: Focal length of the documented default camera: a 640×480 webcam with a horizontal field
#: of view of about 56° (2·atan(320/600)), between the common 55° (Logitech C270-class)
#: and 78°-diagonal (C920-class) lenses. Calibrate (``imageglove calibrate camera``) for mm
#: accuracy; an uncalibrated focal length scales every distance by its relative error.
DEFAULT_FOCAL_PX = 600.0


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and distortion of one camera at one resolution.

    Parameters
    ----------
    camera_matrix : (3, 3) float64, pixels
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; integer pixel coordinates are centres.
    dist_coeffs : (N,) float64
        Pinhole: OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]), N in
        {4, 5, 8, 12, 14}. Fisheye: ``cv2.fisheye``'s (k1, k2, k3, k4).
    width, height : int, pixels
    model : LensModel
        ``"pinhole"`` (``cv2.projectPoints``) or ``"fisheye"`` (``cv2.fisheye``).
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    width: int
    height: int
    model: LensModel = "pinhole"
    _has_distortion: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = np.array(self.camera_matrix, dtype=np.float64)
        d = np.array(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3):
            raise InputError(f"camera_matrix must be 3x3, got shape {K.shape}")
        if self.model not in LENS_MODELS:
            raise InputError(f"lens model must be 'pinhole' or 'fisheye', got {self.model!r}")
        if self.model == "fisheye" and d.size != 4:
            raise InputError(
                f"fisheye distortion_coefficients must have 4 values (k1..k4), got {d.size}"
            )
        if d.size not in (4, 5, 8, 12, 14):
            raise InputError(
                f"distortion_coefficients must have 4, 5, 8, 12 or 14 values, got {d.size}"
            )
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(d))):
            raise InputError("camera_matrix and distortion_coefficients must be finite")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0 or K[0, 1] != 0:
            raise InputError("camera_matrix must be [[fx,0,cx],[0,fy,cy],[0,0,1]]")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InputError(f"image size must be positive, got {self.width}x{self.height}")
        K.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "dist_coeffs", d)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        # A fisheye lens with k = 0 is still equidistant (r = f·θ), never a pinhole.
        object.__setattr__(self, "_has_distortion", self.model == "fisheye" or bool(np.any(d != 0)))

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    @property
    def has_distortion(self) -> bool:
        """True unless pixels are an ideal pinhole's (a fisheye lens always distorts)."""
        return self._has_distortion

    @property
    def is_fisheye(self) -> bool:
        return self.model == "fisheye"

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixels of points in the camera frame.

        Parameters
        ----------
        points_camera : (N, 3) or (3,) float, mm, camera frame; z > 0

        Returns
        -------
        (N, 2) or (2,) float64, pixels (u, v)
        """
        p = np.asarray(points_camera, dtype=np.float64)
        single = p.ndim == 1
        p = np.ascontiguousarray(p.reshape(-1, 3))  # cv2.projectPoints needs contiguous rows
        if self.model == "fisheye":
            uv, _ = cv2.fisheye.projectPoints(
                p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.camera_matrix, self.dist_coeffs
            )
            uv = uv.reshape(-1, 2)
        elif self._has_distortion:
            uv, _ = cv2.projectPoints(
                p, np.zeros(3), np.zeros(3), self.camera_matrix, self.dist_coeffs
            )
            uv = uv.reshape(-1, 2)
        else:
            z = p[:, 2]
            uv = np.empty((p.shape[0], 2))
            uv[:, 0] = self.fx * p[:, 0] / z + self.cx
            uv[:, 1] = self.fy * p[:, 1] / z + self.cy
        return uv[0] if single else uv

    def project_with_jacobian(self, points_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of (N, 3) camera-frame points (mm) and their Jacobian (N, 2, 6) with
        respect to a pose perturbation ``(rvec, tvec)`` at zero (``cv2.projectPoints``'
        first six columns; ``cv2.fisheye.projectPoints``' om and T columns)."""
        p = np.ascontiguousarray(np.asarray(points_camera, dtype=np.float64).reshape(-1, 3))
        n = p.shape[0]
        if self.model == "fisheye":
            uv, J = cv2.fisheye.projectPoints(
                p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.camera_matrix, self.dist_coeffs
            )
            J6 = J[:, 8:14]  # columns: f (2), c (2), k (4), om (3), T (3), alpha
        else:
            uv, J = cv2.projectPoints(
                p, np.zeros(3), np.zeros(3), self.camera_matrix, self.dist_coeffs
            )
            J6 = J[:, :6]
        return uv.reshape(n, 2), J6.reshape(n, 2, 6)

    def normalized(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalised image coordinates (x/z, y/z) of pixels, shape (N, 2)."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self.model == "fisheye":
            xy = cv2.fisheye.undistortPoints(
                np.ascontiguousarray(uv.reshape(-1, 1, 2)),
                self.camera_matrix,
                self.dist_coeffs,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
            )
            return xy.reshape(-1, 2)
        if self._has_distortion:
            xy = _undistort_iter(
                uv.reshape(-1, 1, 2),
                self.camera_matrix,
                self.dist_coeffs,
                (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
            )
            return xy.reshape(-1, 2)
        return np.column_stack(((uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy))

    def pixel_to_ray(self, pixels: np.ndarray) -> np.ndarray:
        """Unit direction, in the camera frame, of the ray through each pixel.

        Parameters
        ----------
        pixels : (N, 2) or (2,) float, pixels (u, v)

        Returns
        -------
        (N, 3) or (3,) float64, unit vectors, camera frame
        """
        single = np.asarray(pixels).ndim == 1
        xy = self.normalized(pixels)
        rays = np.column_stack((xy, np.ones(len(xy))))
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return rays[0] if single else rays

    def scaled(self, factor: int) -> CameraModel:
        """The same camera sampled ``factor`` times finer (for supersampled rendering).

        With integer pixel centres, fine pixel ``j`` sits at coarse ``(j + 0.5)/k - 0.5``,
        so averaging each k×k block lands exactly on the coarse pixel centre.
        """
        k = float(factor)
        K = self.camera_matrix.copy()
        K[0, 0] *= k
        K[1, 1] *= k
        K[0, 2] = k * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = k * (K[1, 2] + 0.5) - 0.5
        return CameraModel(
            K, self.dist_coeffs, self.width * factor, self.height * factor, self.model
        )

    def scaled_to(self, width: int, height: int) -> CameraModel:
        """The same camera delivering frames of ``width`` x ``height`` (a webcam mode or a
        resized recording of the whole sensor): fx, cx scale by ``width / self.width``, fy,
        cy by ``height / self.height``, about pixel centres as in ``scaled``; distortion,
        in normalised coordinates, is unchanged. Only meaningful for the same aspect ratio
        (``camera_for_frames`` checks that)."""
        sx, sy = width / self.width, height / self.height
        K = self.camera_matrix.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return CameraModel(K, self.dist_coeffs, width, height, self.model)


def _undistort_iter(
    src: np.ndarray, K: np.ndarray, d: np.ndarray, criteria: tuple[int, int, float]
) -> np.ndarray:
    """Iterate undistortion to convergence (OpenCV's default stops after 5 iterations):
    OpenCV 4 spells it ``undistortPointsIter``, OpenCV 5 ``undistortPoints(..., criteria)``."""
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(src, K, d, None, None, criteria)
    return cv2.undistortPoints(src, K, d, None, np.eye(3), np.eye(3), criteria)


def default_camera(width: int = 640, height: int = 480) -> CameraModel:
    """An uncalibrated webcam: focal length ``DEFAULT_FOCAL_PX`` scaled to ``width``,
    principal point at the image centre, no distortion."""
    f = DEFAULT_FOCAL_PX * width / 640.0
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return CameraModel(K, np.zeros(5), width, height)


def camera_for_frames(
    camera: CameraModel, width: int, height: int, *, source: str = "the camera file"
) -> tuple[CameraModel, str]:
    """The camera model for frames of ``width`` x ``height``, and a line saying what was
    done ("" when the sizes match). ``track`` and ``doctor`` both decide with this.

    A calibration at another size of the same aspect ratio (to within a pixel) applies
    scaled (``CameraModel.scaled_to``); another aspect ratio means a cropped or padded
    sensor, which no scaling undoes.

    Raises
    ------
    InputError
        The aspect ratios differ; the message says what to do.
    """
    if (camera.width, camera.height) == (width, height):
        return camera, ""
    sx, sy = width / camera.width, height / camera.height
    if abs(sx - sy) * max(camera.width, camera.height) > 1.0:
        raise InputError(
            f"{source} is for {camera.width}x{camera.height} but the frames are "
            f"{width}x{height}, another aspect ratio (a cropped or padded image, which no "
            f"scaling undoes): record at {camera.width}x{camera.height} or a size of the "
            f"same shape, or calibrate at {width}x{height} ('imageglove calibrate camera') "
            "and pass that file"
        )
    factor = f"{sx:.4g}" if sx == sy else f"{sx:.4g} (x) and {sy:.4g} (y)"
    return camera.scaled_to(width, height), (
        f"{source} is calibrated at {camera.width}x{camera.height}; the frames are "
        f"{width}x{height}, the same aspect ratio, so fx, fy, cx, cy are scaled by {factor}"
    )


# --------------------------------------------------------------------------- validation

#: Image sizes a camera file may describe, pixels (a thermal sensor to a 20k still camera).
IMAGE_SIZE_RANGE_PX = (8, 20000)
#: Focal lengths a camera file may hold, as multiples of the image's larger side: below
#: 0.1 (a 170° field of view even for a fisheye) a file is almost surely in millimetres,
#: above 100 (under 0.6° across) in some other unit or for another resolution.
FOCAL_RANGE_PER_SIDE = (0.1, 100.0)
#: Directions (from the principal point) and angles off the axis along which
#: ``validate_camera`` follows the lens model across the image looking for a fold.
_FOLD_DIRECTIONS = 24
_FOLD_ANGLES_DEG = np.linspace(0.0, 89.0, 301)[1:]
#: Radial scale distortion may apply anywhere in the image, relative to the undistorted
#: lens (pinhole f·tan θ, fisheye f·θ): real lenses stay well within it.
DISTORTION_SCALE_RANGE = (0.2, 5.0)


def validate_camera(camera: CameraModel, *, where: str = "camera file") -> None:
    """Refuse a camera no tracker could use, naming the key and the allowed range.

    ``CameraModel`` itself guarantees shapes, finite numbers and positive focal lengths;
    this adds what needs the whole camera: an image size in ``IMAGE_SIZE_RANGE_PX``, the
    principal point inside the image, focal lengths in pixels (``FOCAL_RANGE_PER_SIDE``)
    and distortion that keeps the projection one-to-one over the image (the Jacobian of
    the lens model stays positive from the principal point out to the image's border).

    Raises
    ------
    InputError
        One line: ``where``, the key, its value and what it should be.
    """
    lo, hi = IMAGE_SIZE_RANGE_PX
    for key, v in (("image_width", camera.width), ("image_height", camera.height)):
        if not lo <= v <= hi:
            raise InputError(f"{where}: {key} = {v} is outside {lo}..{hi} px")
    side = max(camera.width, camera.height)
    f_lo, f_hi = (k * side for k in FOCAL_RANGE_PER_SIDE)
    for key, f in (("fx", camera.fx), ("fy", camera.fy)):
        if f < f_lo:
            raise InputError(
                f"{where}: camera_matrix {key} = {f:g} is below {FOCAL_RANGE_PER_SIDE[0]:g} x "
                f"the image's {side} px side ({f_lo:g} px): looks like millimetres; focal "
                "lengths must be in pixels (recalibrate with 'imageglove calibrate camera')"
            )
        if f > f_hi:
            raise InputError(
                f"{where}: camera_matrix {key} = {f:g} is above {FOCAL_RANGE_PER_SIDE[1]:g} x "
                f"the image's {side} px side ({f_hi:g} px); focal lengths must be in pixels "
                "for this image size"
            )
    for key, c, n, axis in (
        ("cx", camera.cx, camera.width, "wide"),
        ("cy", camera.cy, camera.height, "high"),
    ):
        if not -0.5 <= c <= n - 0.5:
            raise InputError(
                f"{where}: camera_matrix {key} = {c:g} is outside the {n} px {axis} image "
                f"(-0.5..{n - 0.5:g} px); the principal point must lie in the image (is the "
                "file for another resolution?)"
            )
    if camera.has_distortion:
        problem = _lens_problem(camera)
        if problem is not None:
            raise InputError(
                f"{where}: distortion_coefficients {problem} (the {camera.model} lens model "
                f"across the {camera.width}x{camera.height} image); recalibrate with board "
                "views reaching the corners, or with fewer distortion terms"
            )


def _lens_problem(camera: CameraModel) -> str | None:
    """What makes the lens model unusable over the image, or None.

    The model is followed outward from the principal point along ``_FOLD_DIRECTIONS``
    rays, up to and including the first sample outside the image; along the way the
    Jacobian of (x/z, y/z) → pixels must stay finite and positive (no fold), and the
    distortion's radial scale (pixel radius over the undistorted model's: f·tan θ for a
    pinhole, f·θ for a fisheye) within ``DISTORTION_SCALE_RANGE``.
    """
    phi = np.linspace(0.0, 2.0 * np.pi, _FOLD_DIRECTIONS, endpoint=False)
    theta = np.radians(_FOLD_ANGLES_DEG)
    r = np.tan(theta)
    x = np.outer(np.cos(phi), r)
    y = np.outer(np.sin(phi), r)
    p = np.column_stack((x.ravel(), y.ravel(), np.ones(x.size)))
    K, d = camera.camera_matrix, camera.dist_coeffs
    with np.errstate(all="ignore"):
        if camera.is_fisheye:
            uv, J = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, d)
            d_xy = J[:, 11:13]  # d(u, v)/d(tx, ty): cv2.fisheye's columns f, c, k, om, T
            ideal = theta
        else:
            uv, J = cv2.projectPoints(p, np.zeros(3), np.zeros(3), K, d)
            d_xy = J[:, 3:5]  # d(u, v)/d(tx, ty) = d(u, v)/d(x, y) at z = 1
            ideal = r
        shape = (len(phi), len(r))
        uv = uv.reshape(*shape, 2)
        jac = d_xy.reshape(-1, 2, 2)
        det = (jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]).reshape(shape)
        u, v = uv[..., 0], uv[..., 1]
        radius = np.hypot(u - camera.cx, v - camera.cy)
        f = np.hypot(camera.fx * np.cos(phi), camera.fy * np.sin(phi))[:, None]
        scale = radius / (f * ideal[None, :])
        finite = np.isfinite(radius) & np.isfinite(det)
        inside = (u >= -0.5) & (u <= camera.width - 0.5) & (v >= -0.5)
        inside &= v <= camera.height - 0.5
    lo, hi = DISTORTION_SCALE_RANGE
    for k in range(len(phi)):
        out = np.flatnonzero(~inside[k] & finite[k])
        end = int(out[0]) + 1 if out.size else len(r)
        seen = slice(0, end)
        bad = np.flatnonzero(~finite[k, seen])
        if bad.size:
            return "overflow inside the image"
        fold = np.flatnonzero(det[k, seen] <= 0.0)
        if fold.size:
            at = radius[k, fold[0] - 1] if fold[0] > 0 else 0.0
            return f"fold the image over {at:.0f} px from the principal point"
        odd = np.flatnonzero((scale[k, seen] < lo) | (scale[k, seen] > hi))
        if odd.size:
            j = int(odd[0])
            at = radius[k, j]
            place = f"{at:.0f} px from the principal point" if at < 1e5 else "in the image"
            return f"scale the image by {scale[k, j]:.3g} {place} (allowed {lo:g}..{hi:g})"
    return None


# --------------------------------------------------------------------------- files

#: Largest camera file read: a calibration is a few kB, whatever its layout.
MAX_CAMERA_FILE_BYTES = 1 << 20

#: Keys each field may have, compared without case, ``_`` or ``-``: OpenCV's current
#: samples (``camera_matrix``), its older tutorial (``Camera_Matrix``, ``image_Width``),
#: its C++ variable names (``cameraMatrix``, ``distCoeffs``), ``K``/``D`` (ROS messages,
#: cv2.fisheye code) and ``width``/``height`` (a ``ros2 topic echo`` of CameraInfo).
_FIELD_KEYS: dict[str, tuple[str, ...]] = {
    "camera_matrix": ("cameramatrix", "k", "intrinsicmatrix"),
    "distortion_coefficients": (
        "distortioncoefficients",
        "distcoeffs",
        "distcoeff",
        "distortion",
        "d",
    ),
    "image_width": ("imagewidth", "width"),
    "image_height": ("imageheight", "height"),
}
_SIZE_KEYS = ("imagesize",)
_MODEL_KEYS = ("distortionmodel", "cameramodel")
_FISHEYE_FLAG_KEYS = ("fisheyemodel", "fisheye")

#: ROS ``distortion_model`` names, the lens model and the coefficient counts each allows.
ROS_DISTORTION_MODELS: dict[str, tuple[LensModel, tuple[int, ...]]] = {
    "plumb_bob": ("pinhole", (4, 5)),
    "rational_polynomial": ("pinhole", (8,)),
    "equidistant": ("fisheye", (4,)),
    "fisheye": ("fisheye", (4,)),
}


def _norm_key(key: str) -> str:
    return key.replace("_", "").replace("-", "").lower()


def _numbers(value: Any, where: str, key: str) -> np.ndarray:
    """A matrix field's numbers, flattened: an ``opencv-matrix``, a ROS ``{rows, cols,
    data}`` table, a (nested) list of numbers."""
    rows = cols = None
    if isinstance(value, dict):
        rows, cols = value.get("rows"), value.get("cols")
        value = value.get("data")
    if isinstance(value, np.ndarray):
        a = value.astype(np.float64).reshape(-1)
    else:
        flat: list[Any] = []
        stack = [value]
        while stack:
            v = stack.pop()
            if isinstance(v, list):
                stack.extend(reversed(v))
            else:
                flat.append(v)
        if value is None or not all(isinstance(v, float) for v in flat):
            raise InputError(f"{where}: {key} must be a matrix of numbers")
        a = np.array(flat, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{where}: {key} must hold finite numbers, got {a.tolist()}")
    if isinstance(rows, float) and isinstance(cols, float) and rows * cols != a.size:
        raise InputError(
            f"{where}: {key} says rows {rows:g} x cols {cols:g} but holds {a.size} numbers"
        )
    return a


def _whole(value: Any, where: str, key: str) -> int:
    if not isinstance(value, float) or not value.is_integer():
        raise InputError(f"{where}: {key} must be a whole number of pixels, got {value!r}")
    lo, hi = IMAGE_SIZE_RANGE_PX
    if not lo <= value <= hi:
        raise InputError(f"{where}: {key} = {value:g} is outside {lo}..{hi} px")
    return int(value)


def camera_from_fields(fields: Mapping[str, object], *, where: str = "camera file") -> CameraModel:
    """The camera a parsed camera file describes, validated (``validate_camera``).

    Parameters
    ----------
    fields : dict
        The file's top-level keys and values (numbers as float, matrices as arrays,
        ROS ``{rows, cols, data}`` tables or lists).
    where : str
        Names the file in errors.

    Raises
    ------
    InputError
        A missing or malformed field, an unknown lens model, an implausible camera.
    """
    by_norm: dict[str, object] = {}
    for k, v in fields.items():
        by_norm.setdefault(_norm_key(str(k)), v)

    def find(names: tuple[str, ...]) -> object:
        for n in names:
            if n in by_norm:
                return by_norm[n]
        return None

    K_raw = find(_FIELD_KEYS["camera_matrix"])
    if K_raw is None:
        raise InputError(
            f"{where}: missing field 'camera_matrix' (also read as Camera_Matrix, "
            "cameraMatrix or K); is this a camera calibration file?"
        )
    K = _numbers(K_raw, where, "camera_matrix")
    if K.size != 9:
        raise InputError(f"{where}: camera_matrix must be 3x3 (9 numbers), got {K.size}")
    d_raw = find(_FIELD_KEYS["distortion_coefficients"])
    if d_raw is None:
        raise InputError(
            f"{where}: missing field 'distortion_coefficients' (also read as "
            "Distortion_Coefficients, distCoeffs or D)"
        )
    d = _numbers(d_raw, where, "distortion_coefficients")
    w_raw, h_raw = find(_FIELD_KEYS["image_width"]), find(_FIELD_KEYS["image_height"])
    size = find(_SIZE_KEYS)
    if (w_raw is None or h_raw is None) and size is not None:
        s = _numbers(size, where, "image_size")
        if s.size != 2:
            raise InputError(f"{where}: image_size must be [width, height], got {s.tolist()}")
        w_raw, h_raw = float(s[0]), float(s[1])
    for key, v in (("image_width", w_raw), ("image_height", h_raw)):
        if v is None:
            raise InputError(
                f"{where}: missing field '{key}' (the image size the camera was calibrated at)"
            )
    w = _whole(w_raw, where, "image_width")
    h = _whole(h_raw, where, "image_height")
    model = _lens_model(find(_MODEL_KEYS), find(_FISHEYE_FLAG_KEYS), d.size, where)
    if model == "pinhole" and d.size == 0:
        d = np.zeros(5)  # ROS writes an empty D for a camera without distortion
    try:
        camera = CameraModel(K.reshape(3, 3), d, w, h, model)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    validate_camera(camera, where=where)
    return camera


def _lens_model(name: Any, fisheye_flag: Any, n_coeffs: int, where: str) -> LensModel:
    flagged = isinstance(fisheye_flag, float) and fisheye_flag != 0.0
    if fisheye_flag is not None and not isinstance(fisheye_flag, float):
        raise InputError(f"{where}: fisheye_model must be 0 or 1, got {fisheye_flag!r}")
    if name is None:
        return "fisheye" if flagged else "pinhole"
    if not isinstance(name, str) or name.strip().lower() not in ROS_DISTORTION_MODELS:
        raise InputError(
            f"{where}: distortion_model {name!r} is not supported; imageglove reads "
            + ", ".join(ROS_DISTORTION_MODELS)
        )
    model, counts = ROS_DISTORTION_MODELS[name.strip().lower()]
    if fisheye_flag is not None and flagged != (model == "fisheye"):
        raise InputError(
            f"{where}: fisheye_model {fisheye_flag:g} contradicts distortion_model {name!r}"
        )
    if n_coeffs not in counts and not (model == "pinhole" and n_coeffs == 0):
        raise InputError(
            f"{where}: distortion_model {name!r} takes "
            + " or ".join(str(c) for c in counts)
            + f" distortion_coefficients, got {n_coeffs}"
        )
    return model


#: Most values (numbers, strings, list items, table entries) a camera file may hold.
_MAX_FILE_VALUES = 20000


class _Budget:
    """Counts the values a file's tree expands to: YAML aliases can make a small file
    reference itself or grow exponentially."""

    def __init__(self, where: str) -> None:
        self.left, self.where = _MAX_FILE_VALUES, where

    def take(self, depth: int) -> None:
        self.left -= 1
        if self.left < 0 or depth > 16:
            raise InputError(
                f"{self.where}: too large or too deeply nested for a camera file; "
                "is this the right file?"
            )


def _plain(value: Any, budget: _Budget, depth: int = 0) -> Any:
    """A parsed tree as dicts, lists, floats and strings only (numbers and booleans as
    float; whatever else a YAML file may hold, such as dates, as its text)."""
    budget.take(depth)
    if isinstance(value, dict):
        return {str(k): _plain(v, budget, depth + 1) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v, budget, depth + 1) for v in value]
    if isinstance(value, bool | int | float):
        return float(value)
    if value is None or isinstance(value, str):
        return value
    return str(value)


@functools.lru_cache(maxsize=1)
def _yaml_loader() -> Any:
    import yaml

    class Loader(yaml.SafeLoader):
        """YAML as OpenCV and ROS write it: ``!!opencv-matrix`` tables, floats such as
        ``1e-05`` (YAML 1.2; 1.1 wants a dot), no other tags."""

    def mapping(loader: Any, node: Any) -> Any:
        return loader.construct_mapping(node, deep=True)

    for tag in ("opencv-matrix", "opencv-nd-matrix"):
        Loader.add_constructor(f"tag:yaml.org,2002:{tag}", mapping)
    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?$"),
        list("-+0123456789."),
    )
    return Loader


def _parse_yaml(text: str, where: str) -> Any:
    import yaml

    # OpenCV's first line, "%YAML:1.0", is its own spelling of a YAML directive.
    lines = text.split("\n", 1)
    if lines[0].startswith("%YAML:"):
        text = "\n" + (lines[1] if len(lines) > 1 else "")
    try:
        return yaml.load(text, Loader=_yaml_loader())  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise InputError(f"{where}: not a readable YAML camera file ({problem}{at})") from None
    except (RecursionError, ValueError, OverflowError) as exc:
        raise InputError(
            f"{where}: not a readable YAML camera file ({type(exc).__name__})"
        ) from None


def _xml_value(el: Any) -> Any:
    """An OpenCV FileStorage XML element as plain data: a table for ``opencv-matrix``
    and nested elements, a list for ``<_>`` items or several numbers, else a number
    or a string."""
    children = list(el)
    if children:
        if all(c.tag == "_" for c in children):
            return [_xml_value(c) for c in children]
        return {c.tag: _xml_value(c) for c in children}
    tokens = (el.text or "").split()
    values: list[Any] = []
    for t in tokens:
        try:
            values.append(float(t))
        except ValueError:
            return (el.text or "").strip().strip('"')
    if el.get("type_id") is None and len(values) == 1:
        return values[0]
    return values


def _parse_xml(text: str, where: str) -> Any:
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
        return {c.tag: _xml_value(c) for c in root}
    except (ET.ParseError, ValueError, RecursionError) as exc:
        raise InputError(f"{where}: not a readable XML camera file ({_first_line(exc)})") from None


def _parse_json(text: str, where: str) -> Any:
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise InputError(f"{where}: not a readable JSON camera file ({_first_line(exc)})") from None


def read_camera_fields(path: str | Path) -> dict[str, Any]:
    """The top-level fields of a camera file (YAML, XML or JSON, told apart by content
    as OpenCV does), as plain data.

    Read in Python, not with ``cv2.FileStorage``: its parser corrupts the heap on some
    damaged files (glibc then aborts the process on a later ``free``).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(
            f"{p}: camera file not found; pass --calibration with an OpenCV or ROS "
            "camera file, or run 'imageglove calibrate camera'"
        )
    try:
        size = p.stat().st_size
        if size > MAX_CAMERA_FILE_BYTES:
            raise InputError(
                f"{p}: {size} bytes is too big for a camera file (at most "
                f"{MAX_CAMERA_FILE_BYTES} bytes); is this the right file?"
            )
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read the camera file ({exc.strerror})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file, so not a camera file") from None
    head = text.lstrip()
    where = str(p)
    if head.startswith("<"):
        tree = _parse_xml(text, where)
    elif head.startswith("{"):
        tree = _parse_json(text, where)
    else:
        tree = _parse_yaml(text, where)
    if not isinstance(tree, dict):
        raise InputError(f"{p}: not a camera file (no named fields at its top level)")
    fields = _plain(tree, _Budget(where))
    assert isinstance(fields, dict)
    return fields


def load_camera(path: str | Path) -> CameraModel:
    """Read and validate a camera file: OpenCV FileStorage (YAML/XML/JSON, current and
    older key names) or ROS camera_info YAML.

    Raises
    ------
    InputError
        The file is missing, unreadable, lacks a field, or describes a camera no tracker
        could use (``validate_camera``); one line naming the file and key.
    """
    return camera_from_fields(read_camera_fields(path), where=str(Path(path)))


def save_camera(
    camera: CameraModel, path: str | Path, *, format: CameraFileFormat = "opencv"
) -> None:
    """Write a camera file ``load_camera`` reads back, after ``validate_camera``.

    Parameters
    ----------
    format : {"opencv", "ros"}
        ``"opencv"``: OpenCV FileStorage YAML with the keys OpenCV's calibration samples
        write (plus ``fisheye_model: 1`` for a fisheye lens). ``"ros"``: ROS camera_info
        YAML (camera_calibration_parsers' layout; ``projection_matrix`` is the
        rectified image's, as ROS's monocular calibrator writes it).
    """
    validate_camera(camera, where=str(path))
    if format == "ros":
        try:
            Path(path).write_text(camera_to_ros_yaml(camera), encoding="utf-8")
        except OSError as exc:
            raise InputError(f"{path}: cannot write the camera file ({exc.strerror})") from None
        return
    if format != "opencv":
        raise InputError(f"camera file format must be 'opencv' or 'ros', got {format!r}")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise InputError(f"{path}: cannot write the camera file; check the folder exists")
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    if camera.is_fisheye:
        fs.write("fisheye_model", 1)
    fs.write("camera_matrix", camera.camera_matrix)
    fs.write("distortion_coefficients", camera.dist_coeffs.reshape(1, -1))
    fs.release()


def ros_distortion_model(camera: CameraModel) -> tuple[str, np.ndarray]:
    """The ROS ``distortion_model`` name of a camera and its coefficients in ROS's count.

    Raises
    ------
    InputError
        12 or 14 coefficients (thin prism, tilt): camera_info has no model for them.
    """
    d = camera.dist_coeffs
    if camera.is_fisheye:
        return "equidistant", d
    if d.size in (4, 5):
        return "plumb_bob", np.concatenate([d, np.zeros(5 - d.size)])
    if d.size == 8:
        return "rational_polynomial", d
    raise InputError(
        f"a ROS camera_info file has no distortion model for {d.size} coefficients "
        "(thin prism or tilt terms); write the OpenCV format instead"
    )


def camera_to_ros_yaml(camera: CameraModel, *, name: str = "camera") -> str:
    """ROS camera_info YAML text, the layout of ROS's camera_calibration_parsers."""
    model, d = ros_distortion_model(camera)
    size = (camera.width, camera.height)
    if camera.is_fisheye:
        P3 = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            camera.camera_matrix, camera.dist_coeffs, size, np.eye(3), balance=0.0
        )
    elif camera.has_distortion:
        P3, _ = cv2.getOptimalNewCameraMatrix(camera.camera_matrix, camera.dist_coeffs, size, 0.0)
    else:
        P3 = camera.camera_matrix
    P = np.column_stack([np.asarray(P3, dtype=np.float64), np.zeros(3)])

    def matrix(key: str, m: np.ndarray, rows: int, cols: int) -> list[str]:
        data = ", ".join(repr(float(x)) for x in np.asarray(m).reshape(-1))
        return [f"{key}:", f"  rows: {rows}", f"  cols: {cols}", f"  data: [{data}]"]

    lines = [
        f"image_width: {camera.width}",
        f"image_height: {camera.height}",
        f"camera_name: {name}",
        *matrix("camera_matrix", camera.camera_matrix, 3, 3),
        f"distortion_model: {model}",
        *matrix("distortion_coefficients", d, 1, d.size),
        *matrix("rectification_matrix", np.eye(3), 3, 3),
        *matrix("projection_matrix", P, 3, 4),
    ]
    return "\n".join(lines) + "\n"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[-1] if text else type(exc).__name__
