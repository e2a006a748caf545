"""Pinhole camera with OpenCV distortion: projection, back-projection, calibration files.

Files are OpenCV FileStorage YAML as written by OpenCV's calibration tools
(``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``), so an
existing calibration can be reused as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from imageglove.errors import InputError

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
        OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]); N in {4, 5, 8, 12, 14}.
    width, height : int, pixels
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    width: int
    height: int
    _has_distortion: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = np.array(self.camera_matrix, dtype=np.float64)
        d = np.array(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3):
            raise InputError(f"camera_matrix must be 3x3, got shape {K.shape}")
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
        object.__setattr__(self, "_has_distortion", bool(np.any(d != 0)))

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
        return self._has_distortion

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
        if self._has_distortion:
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

    def normalized(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalised image coordinates (x/z, y/z) of pixels, shape (N, 2)."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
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
        return CameraModel(K, self.dist_coeffs, self.width * factor, self.height * factor)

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
        return CameraModel(K, self.dist_coeffs, width, height)


def _undistort_iter(src: np.ndarray, K: np.ndarray, d: np.ndarray, criteria: tuple) -> np.ndarray:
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


def save_camera(camera: CameraModel, path: str | Path) -> None:
    """Write an OpenCV FileStorage YAML camera file."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise InputError(f"{path}: cannot write the camera file; check the folder exists")
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("camera_matrix", camera.camera_matrix)
    fs.write("distortion_coefficients", camera.dist_coeffs.reshape(1, -1))
    fs.release()


def load_camera(path: str | Path) -> CameraModel:
    """Read an OpenCV FileStorage (YAML/XML/JSON) camera file.

    Raises
    ------
    InputError
        The file is missing, unreadable, or lacks one of the four fields.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(
            f"{p}: camera file not found; pass --calibration with an OpenCV YAML file "
            "or run 'imageglove calibrate camera'"
        )
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise InputError(
            f"{p}: not a readable OpenCV FileStorage file ({_first_line(exc)})"
        ) from None
    try:
        if not fs.isOpened():
            raise InputError(f"{p}: not a readable OpenCV FileStorage file")
        values: dict[str, Any] = {}
        for name in ("camera_matrix", "distortion_coefficients", "image_width", "image_height"):
            node = fs.getNode(name)
            if node.empty():
                raise InputError(f"{p}: missing field '{name}'")
            values[name] = node.mat() if name.endswith(("matrix", "coefficients")) else node.real()
            if values[name] is None:
                raise InputError(f"{p}: field '{name}' is not a matrix")
    finally:
        fs.release()
    w, h = values["image_width"], values["image_height"]
    if not (float(w).is_integer() and float(h).is_integer()):
        raise InputError(f"{p}: image_width and image_height must be whole numbers")
    try:
        return CameraModel(
            values["camera_matrix"], values["distortion_coefficients"], int(w), int(h)
        )
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[-1] if text else type(exc).__name__
