"""``geometry``: rotations, rigid transforms and rays, against scipy and OpenCV as oracles,
by round trips and by values known in closed form (mm and radians throughout)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imageglove.geometry import (
    apply_inverse_transform,
    apply_transform,
    closest_point_on_ray,
    closest_points_between_lines,
    compose_transforms,
    frame_from_axes,
    invert_transform,
    is_rigid_transform,
    matrix_from_quat_xyzw,
    matrix_from_rotvec,
    nearest_rotation,
    quat_xyzw_from_matrix,
    ray_in_frame,
    ray_plane_intersection,
    rotate,
    rotation_angle_rad,
    rotvec_from_matrix,
    skew,
    transform_from,
    transform_from_rotvec,
    unit,
)


def _random_transform(rng: np.random.Generator) -> np.ndarray:
    return transform_from(
        Rotation.random(random_state=rng).as_matrix(), rng.uniform(-300.0, 300.0, 3)
    )


# --------------------------------------------------------------------------- rotation angle


@pytest.mark.parametrize(
    "angle_rad",
    [0.0, 1e-12, 1e-8, 1e-4, 0.5, math.pi / 2, 3.0, math.pi - 1e-6, math.pi - 1e-9, math.pi],
)
@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, -2.0, 0.5)])
def test_rotation_angle_known_values_including_near_zero_and_half_turn(
    angle_rad: float, axis: tuple[float, float, float], rng: np.random.Generator
) -> None:
    u = np.array(axis) / np.linalg.norm(axis)
    R_b = Rotation.random(random_state=rng).as_matrix()
    R_a = R_b @ Rotation.from_rotvec(angle_rad * u).as_matrix()  # R_aᵀ R_b turns by -angle
    got = rotation_angle_rad(R_a, R_b)
    # arccos of the trace would read 1e-8 as 0 or 1.5e-8 (error 1e-8); atan2 keeps ~1e-15
    assert abs(float(got) - angle_rad) < 5e-15 + 1e-15 * angle_rad
    assert float(rotation_angle_rad(R_b, R_a)) == pytest.approx(float(got), abs=1e-15)


def test_rotation_angle_matches_scipy_on_stacks(rng: np.random.Generator) -> None:
    a = Rotation.random(500, random_state=rng)
    b = Rotation.random(500, random_state=rng)
    want = (a.inv() * b).magnitude()
    got = rotation_angle_rad(a.as_matrix(), b.as_matrix())
    assert got.shape == (500,)
    np.testing.assert_allclose(got, want, atol=1e-12)
    # broadcasting one rotation against a stack, and (2, 250) leading shapes
    one = rotation_angle_rad(a.as_matrix()[0], b.as_matrix())
    np.testing.assert_allclose(one, (a[0].inv() * b).magnitude(), atol=1e-12)
    grid = rotation_angle_rad(
        a.as_matrix().reshape(2, 250, 3, 3), b.as_matrix().reshape(2, 250, 3, 3)
    )
    np.testing.assert_array_equal(grid.reshape(500), got)


def test_rotation_angle_survives_a_trace_past_three() -> None:
    R = np.eye(3) * (1.0 + 1e-9)  # rounding in a file: trace 3 + 3e-9
    assert float(rotation_angle_rad(R, np.eye(3))) == 0.0


# --------------------------------------------------------------------------- rotation vectors


def test_rotvec_matrix_round_trip_and_scipy(rng: np.random.Generator) -> None:
    for _ in range(200):
        rv = Rotation.random(random_state=rng).as_rotvec()
        R = matrix_from_rotvec(rv)
        np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(rotvec_from_matrix(R), rv, atol=1e-12)
    assert matrix_from_rotvec(np.zeros((3, 1))).shape == (3, 3)
    np.testing.assert_array_equal(matrix_from_rotvec(np.zeros(3)), np.eye(3))
    # a quarter turn about z takes x to y
    np.testing.assert_allclose(
        matrix_from_rotvec([0, 0, math.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )


def test_transform_from_rotvec_is_opencvs_pose(rng: np.random.Generator) -> None:
    rv, tv = rng.normal(size=3), rng.uniform(-100, 100, 3)
    p_b = rng.uniform(-50, 50, (10, 3))
    T = transform_from_rotvec(rv.reshape(3, 1), tv.reshape(3, 1))
    # cv2.projectPoints with the identity camera projects R p + t: the same points, over z
    uv, _ = cv2.projectPoints(p_b, rv, tv, np.eye(3), None)
    p_a = apply_transform(T, p_b)
    np.testing.assert_allclose(p_a[:, :2] / p_a[:, 2:], uv.reshape(-1, 2), rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- quaternions


def test_quat_xyzw_matches_scipy_including_half_turns(rng: np.random.Generator) -> None:
    rots = Rotation.concatenate(
        [
            Rotation.from_quat(rng.normal(size=(2000, 4))),
            Rotation.from_rotvec(np.pi * np.eye(3)),  # half turns: w = 0
            Rotation.from_rotvec((np.pi - 1e-9) * np.eye(3)),
            Rotation.identity(),
        ]
    )
    want = rots.as_quat()
    want[want[:, 3] < 0] *= -1
    got = quat_xyzw_from_matrix(rots.as_matrix())
    assert np.all(got[:, 3] >= 0)
    err = np.minimum(np.abs(got - want).max(1), np.abs(got + want).max(1))  # ±q when w = 0
    assert err.max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-15)
    np.testing.assert_array_equal(quat_xyzw_from_matrix(np.eye(3)), [0.0, 0.0, 0.0, 1.0])


def test_quat_known_value_and_shapes() -> None:
    # a quarter turn about x: (sin 45°, 0, 0, cos 45°)
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    h = math.sqrt(0.5)
    np.testing.assert_allclose(quat_xyzw_from_matrix(R), [h, 0.0, 0.0, h], atol=1e-15)
    np.testing.assert_allclose(matrix_from_quat_xyzw([h, 0.0, 0.0, h]), R, atol=1e-15)
    stack = np.broadcast_to(R, (2, 5, 3, 3))
    assert quat_xyzw_from_matrix(stack).shape == (2, 5, 4)
    assert matrix_from_quat_xyzw(np.tile([0.0, 0.0, 0.0, 2.0], (2, 5, 1))).shape == (2, 5, 3, 3)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)
)
def test_quat_matrix_round_trip(q: list[float]) -> None:
    R = matrix_from_quat_xyzw(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(matrix_from_quat_xyzw(quat_xyzw_from_matrix(R)), R, atol=1e-14)
    u = np.asarray(q) / np.linalg.norm(q)
    back = quat_xyzw_from_matrix(R)
    assert min(np.abs(back - u).max(), np.abs(back + u).max()) < 1e-14


def test_nearest_rotation(rng: np.random.Generator) -> None:
    R = Rotation.random(random_state=rng).as_matrix()
    np.testing.assert_allclose(nearest_rotation(R), R, atol=1e-14)
    drifted = nearest_rotation(R + rng.normal(scale=1e-3, size=(3, 3)))
    np.testing.assert_allclose(drifted @ drifted.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(drifted) == pytest.approx(1.0, abs=1e-14)
    assert float(rotation_angle_rad(drifted, R)) < 5e-3
    mirrored = nearest_rotation(np.diag([1.0, 1.0, -1.0]))  # a reflection: det -1
    assert np.linalg.det(mirrored) == pytest.approx(1.0)


def test_unit_and_skew(rng: np.random.Generator) -> None:
    v = rng.normal(size=(7, 3)) * rng.uniform(0.01, 100.0, size=(7, 1))
    u = unit(v)
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.cross(u, v), 0.0, atol=1e-12)  # same direction...
    assert np.all(np.sum(u * v, axis=-1) > 0)  # ...not the opposite one
    np.testing.assert_array_equal(unit(np.array([0.0, -3.0, 4.0])), [0.0, -0.6, 0.8])
    a, b = v[0], v[1]
    S = skew(a)
    np.testing.assert_allclose(S @ b, np.cross(a, b), atol=1e-12)
    np.testing.assert_array_equal(S, -S.T)
    np.testing.assert_array_equal(
        skew(np.array([1.0, 2.0, 3.0])), [[0, -3, 2], [3, 0, -1], [-2, 1, 0]]
    )


def test_frame_from_axes_known_values_and_gram_schmidt(rng: np.random.Generator) -> None:
    # x along camera x, z hint with a part along x that is dropped: the identity
    np.testing.assert_array_equal(
        frame_from_axes(np.array([2.0, 0.0, 0.0]), [0.5, 0.0, 3.0]), np.eye(3)
    )
    # x down -y, z along +z: y = z × x = +x
    R = frame_from_axes(np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_array_equal(R, [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for _ in range(20):
        x, hint = rng.normal(size=3) * 40.0, rng.normal(size=3)
        R = frame_from_axes(x, hint)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(R[:, 0], x / np.linalg.norm(x), atol=1e-15)
        assert float(R[:, 2] @ hint) > 0  # z on the hint's side
        assert float(rotation_angle_rad(frame_from_axes(R[:, 0], R[:, 2]), R)) < 1e-15


def test_rotate_one_vector_or_one_per_rotation(rng: np.random.Generator) -> None:
    R = Rotation.random(5, random_state=rng).as_matrix()
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(rotate(R, v), np.stack([R[i] @ v[i] for i in range(5)]), atol=1e-14)
    one = rotate(R, v[0])
    assert one.shape == (5, 3)
    np.testing.assert_allclose(one, np.stack([R[i] @ v[0] for i in range(5)]), atol=1e-14)
    np.testing.assert_allclose(rotate(R[0], v[0]), R[0] @ v[0], atol=1e-14)
    # a quarter turn about z takes x to y
    Rz = Rotation.from_rotvec([0.0, 0.0, math.pi / 2]).as_matrix()
    np.testing.assert_allclose(rotate(Rz, np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0], atol=1e-15)


# --------------------------------------------------------------------------- rigid transforms


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_compose_with_inverse_is_identity(seed: int) -> None:
    T_a_b = _random_transform(np.random.default_rng(seed))
    np.testing.assert_allclose(
        compose_transforms(T_a_b, invert_transform(T_a_b)), np.eye(4), atol=1e-12
    )
    np.testing.assert_allclose(
        compose_transforms(invert_transform(T_a_b), T_a_b), np.eye(4), atol=1e-12
    )
    np.testing.assert_allclose(invert_transform(T_a_b), np.linalg.inv(T_a_b), atol=1e-12)


def test_apply_matches_homogeneous_product_and_inner_names_cancel(rng: np.random.Generator) -> None:
    T_a_b, T_b_c = _random_transform(rng), _random_transform(rng)
    p_c = rng.uniform(-100, 100, (20, 3))
    homogeneous = (T_b_c @ np.column_stack([p_c, np.ones(20)]).T).T[:, :3]
    np.testing.assert_allclose(apply_transform(T_b_c, p_c), homogeneous, atol=1e-12)
    p_a = apply_transform(compose_transforms(T_a_b, T_b_c), p_c)
    np.testing.assert_allclose(p_a, apply_transform(T_a_b, apply_transform(T_b_c, p_c)), atol=1e-10)
    np.testing.assert_allclose(
        apply_inverse_transform(T_a_b, apply_transform(T_a_b, p_c)), p_c, atol=1e-10
    )
    np.testing.assert_allclose(
        apply_inverse_transform(T_a_b, p_c),
        apply_transform(invert_transform(T_a_b), p_c),
        atol=1e-10,
    )
    assert apply_transform(T_a_b, p_c[0]).shape == (3,)
    stack = np.stack([T_a_b, T_b_c])
    assert compose_transforms(stack, T_b_c).shape == (2, 4, 4)


def test_transform_from_known_value() -> None:
    # frame b turned a quarter turn about z and 10 mm along x: b's x axis is a's y axis
    T = transform_from(matrix_from_rotvec([0, 0, math.pi / 2]), [10.0, 0.0, 0.0])
    np.testing.assert_allclose(
        apply_transform(T, np.array([1.0, 0.0, 0.0])), [10.0, 1.0, 0.0], atol=1e-14
    )
    np.testing.assert_allclose(
        apply_inverse_transform(T, np.array([10.0, 0.0, 0.0])), [0.0, 0.0, 0.0], atol=1e-14
    )


def test_is_rigid_transform(rng: np.random.Generator) -> None:
    T = _random_transform(rng)
    assert is_rigid_transform(T)
    scaled = T.copy()
    scaled[:3, :3] *= 1.01
    mirrored = T @ np.diag([1.0, 1.0, -1.0, 1.0])
    last_row = T.copy()
    last_row[3, 0] = 0.5
    nan = T.copy()
    nan[0, 3] = np.nan
    for bad in (scaled, mirrored, last_row, nan, np.eye(3)):
        assert not is_rigid_transform(bad)


# --------------------------------------------------------------------------- rays


def test_ray_in_frame_carries_the_cameras_points(rng: np.random.Generator) -> None:
    T_camera_palm = _random_transform(rng)
    e_camera = rng.normal(size=(8, 3))
    e_camera /= np.linalg.norm(e_camera, axis=1, keepdims=True)
    C_palm, e_palm = ray_in_frame(T_camera_palm, e_camera)
    np.testing.assert_allclose(
        C_palm, apply_inverse_transform(T_camera_palm, np.zeros(3)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.norm(e_palm, axis=1), 1.0, atol=1e-15)
    s = rng.uniform(100, 800, 8)
    p_palm = apply_inverse_transform(T_camera_palm, s[:, None] * e_camera)
    np.testing.assert_allclose(C_palm + s[:, None] * e_palm, p_palm, atol=1e-10)
    C1, e1 = ray_in_frame(T_camera_palm, e_camera[0])
    assert e1.shape == (3,)
    np.testing.assert_array_equal(C1, C_palm)
    np.testing.assert_allclose(e1, e_palm[0], atol=1e-15)


def test_ray_plane_intersection(rng: np.random.Generator) -> None:
    n = np.array([0.0, 0.0, 1.0])
    got = ray_plane_intersection(
        np.zeros(3),
        np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
        np.array([5.0, 5.0, 300.0]),
        n,
    )
    np.testing.assert_allclose(got[:2], [[0.0, 0.0, 300.0], [300.0, 0.0, 300.0]], atol=1e-12)
    assert np.all(np.isnan(got[2]))  # parallel to the plane
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    point, origin = rng.uniform(-100, 100, 3), rng.uniform(-100, 100, 3)
    hits = ray_plane_intersection(origin, rng.normal(size=(50, 3)), point, normal)
    np.testing.assert_allclose((hits - point) @ normal, 0.0, atol=1e-9)


def test_closest_point_on_ray() -> None:
    o, d = np.array([1.0, 2.0, 3.0]), np.array([2.0, 0.0, 0.0])
    s, q = closest_point_on_ray(o, d, np.array([[5.0, 7.0, 3.0], [-4.0, 2.0, 0.0]]))
    np.testing.assert_allclose(s, [2.0, 0.0])  # the second lies behind the origin
    np.testing.assert_allclose(q, [[5.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    s1, q1 = closest_point_on_ray(o, d, np.array([3.0, 0.0, 0.0]))
    assert float(s1) == pytest.approx(1.0)
    assert q1.shape == (3,)


def test_closest_points_between_lines(rng: np.random.Generator) -> None:
    # the x axis and a line along y through (0, 0, 10): closest at the origin and (0, 0, 10)
    s, u, p1, p2 = closest_points_between_lines(
        np.zeros(3), np.array([1.0, 0, 0]), np.array([3.0, 5.0, 10.0]), np.array([0, 2.0, 0])
    )
    assert (s, u) == pytest.approx((3.0, -2.5))
    np.testing.assert_allclose(p1, [3.0, 0.0, 0.0])
    np.testing.assert_allclose(p2, [3.0, 0.0, 10.0])
    for _ in range(100):
        o1, d1, o2, d2 = (rng.normal(size=3) * 50 for _ in range(4))
        s, u, p1, p2 = closest_points_between_lines(o1, d1, o2, d2)
        np.testing.assert_allclose([(p1 - p2) @ d1, (p1 - p2) @ d2], 0.0, atol=1e-8)
        n = np.cross(d1, d2)
        assert np.linalg.norm(p1 - p2) == pytest.approx(abs((o1 - o2) @ n) / np.linalg.norm(n))
    # parallel lines: the foot of o1 on line 2, and the lines' distance
    s, u, p1, p2 = closest_points_between_lines(
        np.array([0.0, 4.0, 0]),
        np.array([1.0, 0, 0]),
        np.array([7.0, 0, 0]),
        np.array([-3.0, 0, 0]),
    )
    assert s == 0.0 and u == pytest.approx(7.0 / 3.0)
    assert np.linalg.norm(p1 - p2) == pytest.approx(4.0)
