from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imageglove.camera import CameraModel, default_camera, load_camera, save_camera
from imageglove.errors import InputError

DISTORTED = CameraModel(
    np.array([[612.0, 0.0, 322.4], [0.0, 615.5, 241.8], [0.0, 0.0, 1.0]]),
    np.array([-0.21, 0.08, 0.0012, -0.0007, -0.01]),
    640,
    480,
)


def random_points(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    z = rng.uniform(250.0, 900.0, n)
    x = rng.uniform(-0.4, 0.4, n) * z
    y = rng.uniform(-0.3, 0.3, n) * z
    return np.column_stack([x, y, z])


@pytest.mark.parametrize("camera", [default_camera(), DISTORTED], ids=["ideal", "distorted"])
def test_project_matches_opencv(camera: CameraModel, rng: np.random.Generator) -> None:
    p = random_points(rng)
    expected, _ = cv2.projectPoints(
        p, np.zeros(3), np.zeros(3), camera.camera_matrix, camera.dist_coeffs
    )
    np.testing.assert_allclose(camera.project(p), expected.reshape(-1, 2), atol=1e-9)


@pytest.mark.parametrize("camera", [default_camera(), DISTORTED], ids=["ideal", "distorted"])
def test_ray_through_projection_hits_the_point(
    camera: CameraModel, rng: np.random.Generator
) -> None:
    p = random_points(rng)
    rays = camera.pixel_to_ray(camera.project(p))
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    # the point lies on its ray: distance from the ray < 1 µm per metre of depth
    along = np.einsum("ij,ij->i", p, rays)
    off = np.linalg.norm(p - along[:, None] * rays, axis=1)
    assert np.max(off / np.linalg.norm(p, axis=1)) < 1e-6


@settings(max_examples=50, deadline=None)
@given(u=st.floats(0, 639), v=st.floats(0, 479))
def test_unproject_project_round_trip(u: float, v: float) -> None:
    ray = DISTORTED.pixel_to_ray(np.array([u, v]))
    np.testing.assert_allclose(DISTORTED.project(ray * 500.0), [u, v], atol=1e-4)


def test_default_camera_principal_point_is_the_image_centre() -> None:
    cam = default_camera()
    # integer pixel coordinates are pixel centres, so the centre of 640 columns is 319.5
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    np.testing.assert_allclose(cam.pixel_to_ray(np.array([319.5, 239.5])), [0, 0, 1])


def test_scaled_camera_keeps_pixel_centres() -> None:
    cam, k = DISTORTED, 4
    fine = cam.scaled(k)
    p = np.array([[30.0, -20.0, 400.0]])
    uv, uv_fine = cam.project(p)[0], fine.project(p)[0]
    np.testing.assert_allclose((uv_fine + 0.5) / k - 0.5, uv, atol=1e-9)


def test_save_load_round_trip(tmp_path) -> None:
    path = tmp_path / "cam.yaml"
    save_camera(DISTORTED, path)
    back = load_camera(path)
    np.testing.assert_allclose(back.camera_matrix, DISTORTED.camera_matrix)
    np.testing.assert_allclose(back.dist_coeffs, DISTORTED.dist_coeffs)
    assert (back.width, back.height) == (640, 480)


def test_loads_a_file_written_by_opencv_calibration_tools(tmp_path) -> None:
    # the layout of OpenCV's samples/cpp/calibration.cpp output, extra fields included
    path = tmp_path / "out_camera_data.yml"
    path.write_text(
        '%YAML:1.0\n---\ncalibration_time: "Thu Jan  1 00:00:00 2009"\n'
        "nr_of_frames: 13\nimage_width: 640\nimage_height: 480\nboard_width: 9\n"
        "board_height: 6\nsquare_size: 1.\nflags: 0\ncamera_matrix: !!opencv-matrix\n"
        "   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 5.3e+02, 0., 3.4e+02, 0., 5.3e+02, 2.3e+02, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
        "   data: [ -0.28, 0.07, 0.001, -0.0002, 0.1 ]\navg_reprojection_error: 0.39\n"
    )
    cam = load_camera(path)
    assert cam.fx == 530.0 and cam.dist_coeffs.shape == (5,)


@pytest.mark.parametrize(
    "text, message",
    [
        ("%YAML:1.0\n---\nimage_width: 640\n", "missing field 'camera_matrix'"),
        ("this is not yaml: [", "not a readable"),
        (
            "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
            "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            "   data: [ -5., 0., 320., 0., 500., 240., 0., 0., 1. ]\n"
            "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
            "   data: [ 0., 0., 0., 0., 0. ]\n",
            "focal lengths must be positive",
        ),
    ],
)
def test_bad_camera_files_say_what_is_wrong(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_camera(path)


def test_missing_camera_file(tmp_path) -> None:
    with pytest.raises(InputError, match="camera file not found"):
        load_camera(tmp_path / "nope.yaml")
