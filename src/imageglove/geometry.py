"""Rotations, rigid transforms and rays, each written once.

Frames and names follow docs/conventions.md: ``T_a_b`` is a (4, 4) float64 homogeneous
matrix mapping points from frame ``b`` into frame ``a`` (``p_a = T_a_b @ p_b``), rotations
are (3, 3) matrices inside, a quaternion's name says its order (``quat_xyzw``, scalar last,
scipy's and Unity's order), lengths are millimetres and angles radians. Points are row
vectors: a stack of points is ``(N, 3)``, and ``p @ R.T`` is ``R @ p`` for each row.

Where ``scipy.spatial.transform.Rotation`` does the job it does it (quaternions). Rotation
vectors go through ``cv2.Rodrigues``, the function OpenCV's own pose solvers make and read
them with, so a pose taken from ``cv2.solvePnP`` and turned back is OpenCV's to the last
bit. The rest is a line or two of NumPy whose operation order is the one the tracker has
always used, so that calling these instead of writing them out changes no result.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

# --------------------------------------------------------------------------- rotations


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle (radians, 0…π) of the rotation ``R_aᵀ R_b`` that takes ``R_b`` to ``R_a``.

    Parameters
    ----------
    R_a, R_b : (..., 3, 3) float64, rotation matrices of one frame in a common frame
        (broadcast against each other)

    Returns
    -------
    (...) float64, radians (a NumPy scalar for two single rotations)

    Notes
    -----
    ``atan2(|v|/2, (tr M - 1)/2)`` with ``v`` the skew part of ``M = R_aᵀ R_b`` (``|v|/2``
    is ``sin θ``), not ``arccos`` of the trace alone: arccos loses all precision near 0
    (an angle of 1e-8 rad reads as 0 or 1.5e-8) and near π, and rounding (a file's
    digits, a product of rotations) can push the trace past 3, where arccos has no value.
    """
    M = np.einsum("...ji,...jk->...ik", R_a, R_b)
    c = (np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0
    v = np.stack(
        [
            M[..., 2, 1] - M[..., 1, 2],
            M[..., 0, 2] - M[..., 2, 0],
            M[..., 1, 0] - M[..., 0, 1],
        ],
        axis=-1,
    )
    return np.arctan2(np.linalg.norm(v, axis=-1) / 2.0, c)


def matrix_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis × angle), by ``cv2.Rodrigues``.

    Parameters
    ----------
    rotvec : (3,) or (3, 1) float, radians; unit axis times angle, in the frame the
        rotation acts in (OpenCV's ``rvec``)

    Returns
    -------
    (3, 3) float64 rotation matrix
    """
    return cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64).reshape(3))[0]


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis × angle, radians, angle in 0…π) of a rotation matrix, by
    ``cv2.Rodrigues``.

    Parameters
    ----------
    R : (3, 3) float64 rotation matrix

    Returns
    -------
    (3,) float64, radians
    """
    return cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].reshape(3)


def quat_xyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` with ``w >= 0`` of rotation matrices.

    Parameters
    ----------
    R : (..., 3, 3) float64 rotation matrices (near-orthonormal is fine: scipy returns the
        quaternion of the nearest rotation)

    Returns
    -------
    (..., 4) float64, scalar last; of ``q`` and ``-q`` the one with ``w > 0`` (for a half
    turn, ``w = 0``, the one whose first non-zero component is positive: scipy's
    ``canonical``)
    """
    m = np.asarray(R, dtype=np.float64)
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(canonical=True)
    return q.reshape(m.shape[:-2] + (4,))


def matrix_from_quat_xyzw(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions ``(x, y, z, w)``.

    Parameters
    ----------
    quat_xyzw : (..., 4) float, scalar last; normalised here (any non-zero length)

    Returns
    -------
    (..., 3, 3) float64 rotation matrices
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest ``M`` in the Frobenius sense (SVD, determinant +1).

    Parameters
    ----------
    M : (3, 3) float64, e.g. a product of rotations that has drifted from orthonormal

    Returns
    -------
    (3, 3) float64 rotation matrix
    """
    u, _, vt = np.linalg.svd(M)
    Q: np.ndarray = u @ vt
    if np.linalg.det(Q) < 0.0:
        Q = u @ np.diag([1.0, 1.0, -1.0]) @ vt
    return Q


def unit(v: np.ndarray) -> np.ndarray:
    """Vectors scaled to length 1 along the last axis.

    Parameters
    ----------
    v : (..., 3) float64, non-zero (any unit: the result has none)

    Returns
    -------
    (..., 3) float64, ``v / |v|`` row by row
    """
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]×`` of a vector: ``skew(v) @ w == np.cross(v, w)``.

    Parameters
    ----------
    v : (3,) float64, in the frame the result acts in

    Returns
    -------
    (3, 3) float64, antisymmetric
    """
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def frame_from_axes(x_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """The rotation whose columns are the axes ``x``, ``y = z × x``, ``z`` of a frame, from
    its x direction and a hint of its z direction (Gram–Schmidt: ``z`` is the part of
    ``z_hint`` perpendicular to ``x``).

    Parameters
    ----------
    x_axis : (3,) float64, the frame's x direction in the parent frame (any length)
    z_hint : (3,) float64, not parallel to ``x_axis`` (any length)

    Returns
    -------
    (3, 3) float64 rotation ``R_parent_frame``; exactly the normalised inputs when they
    are already perpendicular
    """
    x = unit(np.asarray(x_axis, dtype=np.float64))
    z_hint = np.asarray(z_hint, dtype=np.float64)
    z = unit(z_hint - np.dot(z_hint, x) * x)
    return np.column_stack([x, np.cross(z, x), z])


def rotate(R_a_b: np.ndarray, v_b: np.ndarray) -> np.ndarray:
    """Directions of frame b in frame a: ``R_a_b @ v`` for each rotation and vector.

    Parameters
    ----------
    R_a_b : (..., 3, 3) float64 rotations
    v_b : (..., 3) float64 directions (broadcast against ``R_a_b``: one vector for a stack
        of rotations, or one per rotation)

    Returns
    -------
    (..., 3) float64, frame a
    """
    return np.einsum("...ij,...j->...i", R_a_b, v_b)


# --------------------------------------------------------------------------- rigid transforms


def transform_from(R_a_b: np.ndarray, t_a_b: np.ndarray) -> np.ndarray:
    """The (4, 4) rigid transform ``T_a_b`` of a rotation and a translation.

    Parameters
    ----------
    R_a_b : (3, 3) float64, the rotation taking frame-b directions into frame a
    t_a_b : (3,) float, mm; frame b's origin in frame a

    Returns
    -------
    (4, 4) float64 ``T_a_b``
    """
    T = np.eye(4)
    T[:3, :3] = R_a_b
    T[:3, 3] = np.asarray(t_a_b, dtype=np.float64).reshape(3)
    return T


def transform_from_rotvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """The (4, 4) rigid transform of an OpenCV pose ``(rvec, tvec)``.

    Parameters
    ----------
    rvec : (3,) or (3, 1) float, radians; rotation vector (``matrix_from_rotvec``)
    tvec : (3,) or (3, 1) float, mm; translation

    Returns
    -------
    (4, 4) float64 ``T_a_b`` with ``p_a = R(rvec) p_b + tvec``; for ``cv2.solvePnP``'s
    output, ``a`` is the camera frame and ``b`` the object-points' frame
    """
    return transform_from(matrix_from_rotvec(rvec), tvec)


def is_rigid_transform(T: np.ndarray, *, atol: float = 1e-6) -> bool:
    """Whether ``T`` is a finite (4, 4) rigid transform: orthonormal rotation (to ``atol``)
    with determinant +1 and last row ``[0, 0, 0, 1]``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])
        and np.allclose(R @ R.T, np.eye(3), atol=atol)
        and np.linalg.det(R) > 0
    )


def invert_transform(T_a_b: np.ndarray) -> np.ndarray:
    """``T_b_a`` from ``T_a_b``, using that the rotation is orthonormal (no general inverse).

    Parameters
    ----------
    T_a_b : (4, 4) float64 rigid transform, mm

    Returns
    -------
    (4, 4) float64 ``T_b_a``: rotation ``Rᵀ``, translation ``-Rᵀ t``
    """
    R, t = T_a_b[:3, :3], T_a_b[:3, 3]
    T_b_a = np.eye(4)
    T_b_a[:3, :3] = R.T
    T_b_a[:3, 3] = -R.T @ t
    return T_b_a


def compose_transforms(T_a_b: np.ndarray, T_b_c: np.ndarray) -> np.ndarray:
    """``T_a_c = T_a_b @ T_b_c``: frame-c points into frame a through frame b.

    Parameters
    ----------
    T_a_b, T_b_c : (..., 4, 4) float64 rigid transforms (broadcast), mm

    Returns
    -------
    (..., 4, 4) float64 ``T_a_c``
    """
    return np.matmul(T_a_b, T_b_c)


def apply_transform(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Points of frame b in frame a: ``p_a = R p_b + t`` for each row.

    Parameters
    ----------
    T_a_b : (4, 4) float64 rigid transform, mm
    p_b : (3,) or (..., 3) float64, mm, frame b

    Returns
    -------
    (3,) or (..., 3) float64, mm, frame a
    """
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def apply_inverse_transform(T_a_b: np.ndarray, p_a: np.ndarray) -> np.ndarray:
    """Points of frame a in frame b, without forming ``T_b_a``: ``p_b = Rᵀ (p_a - t)``.

    Parameters
    ----------
    T_a_b : (4, 4) float64 rigid transform, mm
    p_a : (3,) or (..., 3) float64, mm, frame a

    Returns
    -------
    (3,) or (..., 3) float64, mm, frame b
    """
    return (p_a - T_a_b[:3, 3]) @ T_a_b[:3, :3]


# --------------------------------------------------------------------------- rays


def ray_in_frame(T_camera_f: np.ndarray, ray_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera rays (from the optical centre, as ``CameraModel.pixel_to_ray`` gives them)
    expressed in frame f: origin ``C_f`` and direction ``e_f``, the ray ``C_f + s·e_f``.

    Parameters
    ----------
    T_camera_f : (4, 4) float64 rigid transform, mm; frame f in the camera frame
    ray_camera : (3,) or (N, 3) float64, directions in the camera frame (unit stays unit)

    Returns
    -------
    C_f : (3,) float64, mm, frame f; the camera's optical centre, ``-Rᵀ t``
    e_f : (3,) or (N, 3) float64, frame f; ``Rᵀ e`` for each direction
    """
    R = T_camera_f[:3, :3]
    t = T_camera_f[:3, 3]
    return -R.T @ t, ray_camera @ R  # row vectors: e @ R is Rᵀ e


def ray_plane_intersection(
    origin: np.ndarray,
    directions: np.ndarray,
    plane_point: np.ndarray,
    plane_normal: np.ndarray,
    *,
    min_cos: float = 1e-6,
) -> np.ndarray:
    """Where rays ``origin + s·d`` meet a plane, all in one frame.

    Parameters
    ----------
    origin : (3,) float64, mm; the rays' common origin
    directions : (N, 3) float64; the rays' directions (the distances ``s`` are in their
        units: mm along a unit direction)
    plane_point : (3,) float64, mm; a point of the plane
    plane_normal : (3,) float64, unit; the plane's normal
    min_cos : rays with ``|d · n|`` at most this (nearly parallel to the plane) meet it
        nowhere

    Returns
    -------
    (N, 3) float64, mm; the intersection points, NaN rows where a ray is parallel to the
    plane (behind the origin counts: ``s`` may be negative)
    """
    d = np.atleast_2d(directions)
    denom = d @ plane_normal
    s = np.divide(
        float(plane_normal @ (plane_point - origin)),
        denom,
        out=np.full(len(denom), np.nan),
        where=np.abs(denom) > min_cos,
    )
    return origin + d * s[:, None]


def closest_point_on_ray(
    origin: np.ndarray, direction: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest point of the ray ``origin + s·direction``, ``s >= 0``, to each point.

    Parameters
    ----------
    origin : (3,) float64, mm
    direction : (3,) float64, any non-zero length (``s`` is in units of its length)
    points : (3,) or (N, 3) float64, mm, the same frame

    Returns
    -------
    s : () or (N,) float64, >= 0; where along the ray
    nearest : (3,) or (N, 3) float64, mm; ``origin + s·direction``
    """
    s = np.maximum(((points - origin) @ direction) / float(direction @ direction), 0.0)
    return s, origin + np.multiply.outer(s, direction)


def closest_points_between_lines(
    origin_1: np.ndarray,
    direction_1: np.ndarray,
    origin_2: np.ndarray,
    direction_2: np.ndarray,
    *,
    min_sin_sq: float = 1e-12,
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The closest points ``o1 + s·d1`` and ``o2 + u·d2`` of two lines (parameters of any
    sign: for rays, check ``s, u >= 0``), all in one frame.

    Parameters
    ----------
    origin_1, origin_2 : (3,) float64, mm
    direction_1, direction_2 : (3,) float64, non-zero (``s``, ``u`` are in their lengths)
    min_sin_sq : lines whose directions' squared sine is at most this are parallel; then
        ``s = 0`` and ``u`` is the foot of ``o1`` on line 2

    Returns
    -------
    s, u : float; the parameters of the closest points
    p_1, p_2 : (3,) float64, mm; the closest points (``|p_1 - p_2|`` is the lines' distance)
    """
    w = origin_1 - origin_2
    a = float(direction_1 @ direction_1)
    b = float(direction_1 @ direction_2)
    c = float(direction_2 @ direction_2)
    d = float(direction_1 @ w)
    e = float(direction_2 @ w)
    den = a * c - b * b
    if den <= min_sin_sq * a * c:
        s, u = 0.0, e / c
    else:
        s, u = (b * e - c * d) / den, (a * e - b * d) / den
    return s, u, origin_1 + s * direction_1, origin_2 + u * direction_2
