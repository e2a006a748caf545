"""A calibration board seen by a known camera: exact synthetic views for calibration tests.

Each output pixel's ray (through the lens distortion, undistorted iteratively) is
intersected with the board plane and the printed pattern is sampled there, so lens
distortion, perspective and the pixel-centre convention are all exact; supersampling
averages each pixel's footprint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
from scipy import interpolate

from imageglove.calibrate.board import CalibrationBoard
from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.geometry import matrix_from_rotvec

#: Paper (white) and ink (black) grey levels: a printed page under room light, not 0/255.
PAPER_LEVEL = 215.0
INK_LEVEL = 35.0
#: Texture pre-blur, fine pixels (sigma) at the board's nearest point.
TEXTURE_BLUR = 0.5


def render_board_view(
    board: CalibrationBoard,
    camera: CameraModel,
    T_camera_board: np.ndarray,
    *,
    rng: np.random.Generator | None = None,
    blur_px: float = 0.5,
    noise_sigma: float = 2.0,
    background: np.ndarray | None = None,
    margin_mm: float = 10.0,
    supersample: int = 2,
) -> np.ndarray:
    """The grey image of ``board`` (printed on white paper) posed at ``T_camera_board``.

    Parameters
    ----------
    board : CalibrationBoard
    camera : CameraModel
        Intrinsics and distortion the view is rendered with (the truth a calibration
        should recover).
    T_camera_board : (4, 4) float64
        Board frame (mm; ``CalibrationBoard.object_points``' frame) into the camera frame.
    rng : np.random.Generator, optional
        Source of the sensor noise; needed when ``noise_sigma > 0``.
    blur_px : float, pixels
        Gaussian defocus sigma applied after rendering (0 for none).
    noise_sigma : float, grey levels
        Standard deviation of additive Gaussian noise.
    background : (H, W) uint8, optional
        What is seen around the paper; a flat mid grey if omitted.
    margin_mm : float, mm
        White paper around the pattern.
    supersample : int
        Samples per pixel along each axis.

    Returns
    -------
    (H, W) uint8 grey, H = camera.height, W = camera.width
    """
    T_camera_board = np.asarray(T_camera_board, dtype=np.float64)
    if T_camera_board.shape != (4, 4):
        raise InputError(f"T_camera_board must be 4x4, got shape {T_camera_board.shape}")
    T_board_pattern = np.eye(4)
    T_board_pattern[:2, 3] = -np.asarray(board.origin_mm)
    T = T_camera_board @ T_board_pattern
    if noise_sigma > 0 and rng is None:
        raise InputError("render_board_view needs an rng when noise_sigma > 0")
    k = int(supersample)
    if k < 1:
        raise InputError(f"supersample must be at least 1, got {supersample}")
    fine = camera.scaled(k) if k > 1 else camera
    w_mm, h_mm = board.size_mm
    # Texture resolution: at least ~2 texels per fine pixel where the board is closest.
    depth_min = float(
        np.min(
            (T[:3, :3] @ np.array([[0, w_mm, 0, w_mm], [0, 0, h_mm, h_mm], [0, 0, 0, 0]]))[2]
            + T[2, 3]
        )
    )
    if depth_min <= 0:
        raise InputError("the board must be in front of the camera (positive depth)")
    texels_per_px = 2.0
    ppm = float(np.clip(texels_per_px * fine.fx / depth_min, 2.0, 24.0))
    # Whole texels per square and per margin: the square edges, which define the corners,
    # then fall on texel boundaries instead of being rounded to the nearest texel.
    ppm = math.ceil(ppm * board.square_mm) / board.square_mm
    margin_mm = round(margin_mm * ppm) / ppm
    texture: np.ndarray = board.image(ppm, margin_mm=margin_mm).astype(np.float32)
    texture = INK_LEVEL + (PAPER_LEVEL - INK_LEVEL) * texture / 255.0
    # Point samples of a hard edge quantise its position to the sample spacing; a ramp about
    # one fine pixel wide lets the box average encode sub-sample edge positions.
    texture = cv2.GaussianBlur(texture, (0, 0), TEXTURE_BLUR * ppm * depth_min / fine.fx)

    xn, yn = _normalized_grid(fine)
    R, t = T[:3, :3], T[:3, 3]
    n = R[:, 2]
    denom = n[0] * xn + n[1] * yn + n[2]  # n . (x, y, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n @ t) / denom  # depth of the ray's hit on the board plane
    valid = np.isfinite(s) & (s > 0)
    s = np.where(valid, s, 0.0)
    dx, dy, dz = s * xn - t[0], s * yn - t[1], s - t[2]  # p_camera - t
    # p_board = R^T (p_camera - t); only x and y are needed.
    bx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    by = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    map_x = np.where(valid, (bx + margin_mm) * ppm - 0.5, -1e6).astype(np.float32)
    map_y = np.where(valid, (by + margin_mm) * ppm - 0.5, -1e6).astype(np.float32)
    shape = (fine.height, fine.width)
    img: np.ndarray = cv2.remap(
        texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
    )
    paper = (
        valid
        & (bx >= -margin_mm)
        & (bx < w_mm + margin_mm)
        & (by >= -margin_mm)
        & (by < h_mm + margin_mm)
    ).astype(np.float32)
    bg: np.ndarray
    if background is None:
        bg = np.full(shape, 110.0, dtype=np.float32)
    else:
        bg_in = np.asarray(background)
        if bg_in.shape != (camera.height, camera.width):
            raise InputError(
                f"background must be {camera.height}x{camera.width} grey, got shape {bg_in.shape}"
            )
        bg = cv2.resize(
            bg_in.astype(np.float32), (fine.width, fine.height), interpolation=cv2.INTER_NEAREST
        )
    img = img + (1.0 - paper) * bg
    if k > 1:
        img = img.reshape(camera.height, k, camera.width, k).mean(axis=(1, 3))
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(blur_px))
    if noise_sigma > 0:
        assert rng is not None
        img = img + rng.normal(0.0, noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _normalized_grid(camera: CameraModel, step: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised coordinates (x/z, y/z) of every pixel, two (H, W) float64.

    The iterative undistortion runs on every ``step``-th pixel only; the map is smooth, so
    a bicubic spline through those nodes is exact to far below a pixel (1e-7 px).
    """
    h, w = camera.height, camera.width
    rows, cols = np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64)
    if not camera.has_distortion:
        return (
            np.broadcast_to((cols - camera.cx) / camera.fx, (h, w)),
            np.broadcast_to(((rows - camera.cy) / camera.fy)[:, None], (h, w)),
        )
    # Nodes span three steps beyond the image, away from the spline's boundary effects.
    nu = np.arange(-3 * step, w + 4 * step, step, dtype=np.float64)
    nv = np.arange(-3 * step, h + 4 * step, step, dtype=np.float64)
    gu, gv = np.meshgrid(nu, nv)
    nodes = camera.normalized(np.column_stack((gu.ravel(), gv.ravel())))
    nodes = nodes.reshape(len(nv), len(nu), 2)
    xn, yn = (
        interpolate.RectBivariateSpline(nv, nu, nodes[..., c], kx=3, ky=3, s=0)(rows, cols)
        for c in range(2)
    )
    return xn, yn


def board_poses(
    board: CalibrationBoard,
    camera: CameraModel,
    rng: np.random.Generator,
    *,
    count: int = 12,
    fill: tuple[float, float] = (0.35, 0.6),
    max_tilt_rad: float = 0.6,
    margin_px: float = 12.0,
) -> list[np.ndarray]:
    """Well-spread board poses, all fully in view: the board centre is placed over a grid of
    the image (corners, edges, centre), tilted up to ``max_tilt_rad`` about its x and y axes
    (alternating signs, so views differ) and turned about its normal.

    Parameters
    ----------
    board : CalibrationBoard
    camera : CameraModel
    rng : np.random.Generator
    count : int
        Number of poses.
    fill : (lo, hi) float
        Range of the board's size in the image, as a fraction of the image's width or
        height (whichever the board fills first), before tilting.
    max_tilt_rad : float, radians
    margin_px : float, pixels
        Every printed corner of the pattern lies at least this far inside the image.

    Returns
    -------
    list of (4, 4) float64 ``T_camera_board``
    """
    if count < 1:
        raise InputError(f"count must be positive, got {count}")
    w_mm, h_mm = board.size_mm
    ox, oy = board.origin_mm
    centre = np.array([w_mm / 2 - ox, h_mm / 2 - oy, 0.0])  # board frame
    outline = np.array([[0, 0, 0], [w_mm, 0, 0], [w_mm, h_mm, 0], [0, h_mm, 0]], float)
    outline[:, :2] -= (ox, oy)
    grid = [(x, y) for y in (0.0, 0.5, 1.0) for x in (0.0, 1.0, 0.5)]
    poses: list[np.ndarray] = []
    i = 0
    attempts = 0
    while len(poses) < count:
        attempts += 1
        if attempts > 200 * count:
            raise InputError(
                "could not place the board in view; use a smaller board or a wider camera"
            )
        frac = rng.uniform(*fill)
        # Board's larger extent is ``frac`` of the image's matching extent.
        scale_px_per_mm = frac * min(camera.width / w_mm, camera.height / h_mm)
        z = camera.fx / scale_px_per_mm
        half_w = 0.5 * w_mm * scale_px_per_mm + margin_px
        half_h = 0.5 * h_mm * scale_px_per_mm + margin_px
        gx, gy = grid[i % len(grid)]
        gx = float(np.clip(gx + rng.uniform(-0.1, 0.1), 0.0, 1.0))
        gy = float(np.clip(gy + rng.uniform(-0.1, 0.1), 0.0, 1.0))
        u0 = half_w + gx * max(camera.width - 2 * half_w, 0.0)
        v0 = half_h + gy * max(camera.height - 2 * half_h, 0.0)
        sign = 1.0 if (i // len(grid)) % 2 == 0 else -1.0
        # Tilt about the axis that turns the board's face toward the image centre, half the
        # time the other way: views then differ in both position and orientation.
        rx = sign * rng.uniform(0.3, 1.0) * max_tilt_rad * np.sign(v0 - camera.height / 2 + 1e-9)
        ry = -sign * rng.uniform(0.3, 1.0) * max_tilt_rad * np.sign(u0 - camera.width / 2 + 1e-9)
        rz = rng.uniform(-0.35, 0.35) + (np.pi if rng.random() < 0.15 else 0.0)
        R = (
            matrix_from_rotvec(np.array([rx, 0.0, 0.0]))
            @ matrix_from_rotvec(np.array([0.0, ry, 0.0]))
            @ matrix_from_rotvec(np.array([0.0, 0.0, rz]))
        )
        ray = camera.pixel_to_ray(np.array([u0, v0]))
        t = ray / ray[2] * z - R @ centre
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        p = outline @ R.T + t
        if np.any(p[:, 2] <= 0):
            continue
        uv = camera.project(p)
        inside = (
            (uv[:, 0] >= margin_px)
            & (uv[:, 0] <= camera.width - 1 - margin_px)
            & (uv[:, 1] >= margin_px)
            & (uv[:, 1] <= camera.height - 1 - margin_px)
        )
        if not np.all(inside):
            continue
        poses.append(T)
        i += 1
    return poses


def render_board_views(
    board: CalibrationBoard,
    camera: CameraModel,
    poses: Sequence[np.ndarray],
    rng: np.random.Generator,
    *,
    blur_px: float = 0.5,
    noise_sigma: float = 2.0,
) -> list[np.ndarray]:
    """``render_board_view`` for each pose, with noise from ``rng``; (H, W) uint8 each."""
    return [
        render_board_view(board, camera, T, rng=rng, blur_px=blur_px, noise_sigma=noise_sigma)
        for T in poses
    ]
