"""Camera files in the layouts existing calibrations come in: OpenCV FileStorage with current
and older key names (YAML, XML, JSON), ROS camera_info (read and write), fisheye lenses
through cv2.fisheye, and random damage to any of them (never a traceback)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imageglove.camera import (
    CameraModel,
    camera_to_ros_yaml,
    default_camera,
    load_camera,
    save_camera,
)
from imageglove.cli import main
from imageglove.errors import InputError

K = np.array([[612.0, 0.0, 322.4], [0.0, 615.5, 241.8], [0.0, 0.0, 1.0]])
DIST5 = np.array([-0.21, 0.08, 0.0012, -0.0007, -0.01])
DIST8 = np.array([-0.21, 0.08, 0.0012, -0.0007, -0.01, 0.02, -0.01, 0.003])
FISHEYE_K = np.array([[290.0, 0.0, 318.0], [0.0, 291.0, 243.0], [0.0, 0.0, 1.0]])
FISHEYE_D = np.array([0.08, -0.04, 0.012, -0.002])
FISHEYE = CameraModel(FISHEYE_K, FISHEYE_D, 640, 480, "fisheye")


def write_filestorage(path: Path, fields: dict[str, object]) -> Path:
    """A camera file as cv2.FileStorage writes it (the format comes from the suffix)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    assert fs.isOpened()
    for key, value in fields.items():
        fs.write(key, value)
    fs.release()
    return path


def points_in_view(rng: np.random.Generator, n: int = 300, half_angle_deg: float = 60.0):
    theta = np.radians(rng.uniform(0.0, half_angle_deg, n))
    phi = rng.uniform(0.0, 2 * np.pi, n)
    z = rng.uniform(200.0, 900.0, n)
    r = np.tan(theta) * z
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


# ----------------------------------------------------------------------------- OpenCV keys


@pytest.mark.parametrize("suffix", [".yaml", ".xml", ".json"])
@pytest.mark.parametrize(
    "matrix_key, dist_key, width_key, height_key",
    [
        ("camera_matrix", "distortion_coefficients", "image_width", "image_height"),
        ("Camera_Matrix", "Distortion_Coefficients", "image_Width", "image_Height"),
        ("cameraMatrix", "distCoeffs", "imageWidth", "imageHeight"),
        ("K", "D", "width", "height"),
    ],
)
def test_reads_opencv_key_names_old_and_new(
    tmp_path: Path, suffix: str, matrix_key: str, dist_key: str, width_key: str, height_key: str
) -> None:
    path = write_filestorage(
        tmp_path / f"cam{suffix}",
        {width_key: 640, height_key: 480, matrix_key: K, dist_key: DIST5.reshape(-1, 1)},
    )
    cam = load_camera(path)
    np.testing.assert_array_equal(cam.camera_matrix, K)
    np.testing.assert_array_equal(cam.dist_coeffs, DIST5)
    assert (cam.width, cam.height, cam.model) == (640, 480, "pinhole")


def test_reads_the_old_opencv_tutorial_xml(tmp_path: Path) -> None:
    # the layout of OpenCV's camera_calibration tutorial output before the keys went
    # lower case (its documentation's out_camera_data.xml)
    path = tmp_path / "out_camera_data.xml"
    path.write_text(
        '<?xml version="1.0"?>\n<opencv_storage>\n'
        '<calibration_Time>"Sat 16 Apr 2011 09:51:41"</calibration_Time>\n'
        "<nrOfFrames>25</nrOfFrames>\n<image_Width>640</image_Width>\n"
        "<image_Height>480</image_Height>\n<board_Width>9</board_Width>\n"
        '<Camera_Matrix type_id="opencv-matrix">\n<rows>3</rows>\n<cols>3</cols>\n<dt>d</dt>\n'
        "<data>\n 6.5746697944293521e+002 0. 3.1950000000000000e+002 0.\n"
        " 6.5746697944293521e+002 2.3950000000000000e+002 0. 0. 1.</data></Camera_Matrix>\n"
        '<Distortion_Coefficients type_id="opencv-matrix">\n<rows>5</rows>\n<cols>1</cols>\n'
        "<dt>d</dt>\n<data>\n -4.1802327176423804e-001 5.0715244063187526e-001 0. 0.\n"
        " -5.7843597214487474e-001</data></Distortion_Coefficients>\n"
        "<Avg_Reprojection_Error>3.9259109564815858e-001</Avg_Reprojection_Error>\n"
        "</opencv_storage>\n"
    )
    cam = load_camera(path)
    assert cam.fx == pytest.approx(657.46697944293521)
    np.testing.assert_allclose(cam.dist_coeffs[[0, 4]], [-0.41802327176423804, -0.57843597])


def test_reads_a_json_camera_with_nested_lists_and_image_size(tmp_path: Path) -> None:
    path = tmp_path / "cam.json"
    path.write_text(json.dumps({"K": K.tolist(), "D": DIST5.tolist(), "image_size": [640, 480]}))
    cam = load_camera(path)
    np.testing.assert_array_equal(cam.camera_matrix, K)
    assert (cam.width, cam.height) == (640, 480)


# ----------------------------------------------------------------------------- ROS


ROS_TEXT = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [612.0, 0.0, 322.4, 0.0, 615.5, 241.8, 0.0, 0.0, 1.0]
distortion_model: {model}
distortion_coefficients:
  rows: 1
  cols: {n}
  data: [{d}]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [600.0, 0.0, 320.0, 0.0, 0.0, 600.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def ros_text(model: str, d: np.ndarray) -> str:
    return ROS_TEXT.format(model=model, n=len(d), d=", ".join(repr(float(x)) for x in d))


@pytest.mark.parametrize(
    "model, d, lens",
    [
        ("plumb_bob", DIST5, "pinhole"),
        ("rational_polynomial", DIST8, "pinhole"),
        ("equidistant", FISHEYE_D, "fisheye"),
    ],
)
def test_reads_ros_camera_info(tmp_path: Path, model: str, d: np.ndarray, lens: str) -> None:
    path = tmp_path / "camera_info.yaml"
    path.write_text(ros_text(model, d))
    cam = load_camera(path)
    np.testing.assert_array_equal(cam.camera_matrix, K)
    np.testing.assert_array_equal(cam.dist_coeffs, d)
    assert (cam.width, cam.height, cam.model) == (640, 480, lens)


def test_ros_camera_without_distortion_has_an_empty_d(tmp_path: Path) -> None:
    path = tmp_path / "camera_info.yaml"
    text = ros_text("plumb_bob", DIST5)
    start = text.index("distortion_coefficients:")
    end = text.index("rectification_matrix:")
    path.write_text(
        text[:start] + "distortion_coefficients:\n  rows: 1\n  cols: 0\n  data: []\n" + text[end:]
    )
    cam = load_camera(path)
    assert not cam.has_distortion and cam.dist_coeffs.shape == (5,)


@pytest.mark.parametrize(
    "model, d, says",
    [
        ("plumb_bob", DIST8, "distortion_model 'plumb_bob' takes 4 or 5"),
        ("equidistant", DIST5, "distortion_model 'equidistant' takes 4"),
        ("kannala_brandt8", DIST8, "distortion_model 'kannala_brandt8' is not supported"),
    ],
)
def test_ros_model_and_coefficients_must_agree(
    tmp_path: Path, model: str, d: np.ndarray, says: str
) -> None:
    path = tmp_path / "camera_info.yaml"
    path.write_text(ros_text(model, d))
    with pytest.raises(InputError, match=says):
        load_camera(path)


@pytest.mark.parametrize(
    "camera",
    [
        default_camera(),
        CameraModel(K, DIST5, 640, 480),
        CameraModel(K, DIST5[:4], 640, 480),
        CameraModel(K, DIST8, 640, 480),
        FISHEYE,
    ],
    ids=["ideal", "plumb_bob", "plumb_bob4", "rational", "fisheye"],
)
@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_save_load_round_trip_both_formats(tmp_path: Path, camera: CameraModel, fmt) -> None:
    path = tmp_path / "cam.yaml"
    save_camera(camera, path, format=fmt)
    back = load_camera(path)
    np.testing.assert_allclose(back.camera_matrix, camera.camera_matrix, rtol=0, atol=0)
    n = camera.dist_coeffs.size
    np.testing.assert_allclose(back.dist_coeffs[:n], camera.dist_coeffs, rtol=0, atol=0)
    assert not np.any(back.dist_coeffs[n:])  # ROS plumb_bob pads k1 k2 p1 p2 with k3 = 0
    assert (back.width, back.height, back.model) == (camera.width, camera.height, camera.model)


def test_ros_file_is_what_camera_calibration_parsers_write() -> None:
    cam = CameraModel(K, DIST5, 640, 480)
    text = camera_to_ros_yaml(cam)
    keys = [line.split(":")[0] for line in text.splitlines() if not line.startswith(" ")]
    assert keys == [
        "image_width",
        "image_height",
        "camera_name",
        "camera_matrix",
        "distortion_model",
        "distortion_coefficients",
        "rectification_matrix",
        "projection_matrix",
    ]
    assert "distortion_model: plumb_bob" in text
    # P is the rectified image's camera, as ROS's monocular calibrator computes it
    P_expected, _ = cv2.getOptimalNewCameraMatrix(K, DIST5, (640, 480), 0.0)
    line = text.split("projection_matrix:")[1].split("data: [")[1].split("]")[0]
    P = np.array([float(x) for x in line.split(",")]).reshape(3, 4)
    np.testing.assert_allclose(P[:, :3], P_expected)
    np.testing.assert_array_equal(P[:, 3], 0.0)


def test_ros_cannot_hold_thin_prism_coefficients(tmp_path: Path) -> None:
    cam = CameraModel(K, np.r_[DIST8, 0.0, 0.0, 0.0, 0.0], 640, 480)
    with pytest.raises(InputError, match="no distortion model for 12 coefficients"):
        save_camera(cam, tmp_path / "cam.yaml", format="ros")


# ----------------------------------------------------------------------------- fisheye


def test_fisheye_projection_is_cv2_fisheyes(rng: np.random.Generator) -> None:
    p = points_in_view(rng, half_angle_deg=70.0)
    expected, _ = cv2.fisheye.projectPoints(
        p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), FISHEYE_K, FISHEYE_D
    )
    np.testing.assert_allclose(FISHEYE.project(p), expected.reshape(-1, 2), atol=1e-9)
    # a pinhole model with the same numbers is somewhere else entirely: the lens matters
    pinhole = CameraModel(FISHEYE_K, FISHEYE_D, 640, 480)
    assert np.max(np.abs(pinhole.project(p) - FISHEYE.project(p))) > 50.0


def test_fisheye_rays_are_cv2_fisheyes_undistortion(rng: np.random.Generator) -> None:
    uv = np.column_stack([rng.uniform(0, 639, 300), rng.uniform(0, 479, 300)])
    expected = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), FISHEYE_K, FISHEYE_D)
    np.testing.assert_allclose(FISHEYE.normalized(uv), expected.reshape(-1, 2), atol=1e-6)
    p = points_in_view(rng, half_angle_deg=70.0)
    rays = FISHEYE.pixel_to_ray(FISHEYE.project(p))
    along = np.einsum("ij,ij->i", p, rays)
    off = np.linalg.norm(p - along[:, None] * rays, axis=1)
    assert np.max(off / np.linalg.norm(p, axis=1)) < 1e-6


def test_fisheye_scaled_camera_keeps_pixel_centres() -> None:
    fine = FISHEYE.scaled(3)
    p = np.array([[60.0, -40.0, 300.0]])
    assert fine.model == "fisheye"
    np.testing.assert_allclose((fine.project(p)[0] + 0.5) / 3 - 0.5, FISHEYE.project(p)[0])


def test_fisheye_calibrated_by_cv2_fisheye_loads_as_fisheye(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    """cv2.fisheye.calibrate on synthetic board corners, written the way OpenCV's
    calibration sample writes a fisheye result, reads back as the same lens."""
    grid = np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2) * 25.0
    board = np.column_stack([grid - grid.mean(0), np.zeros(len(grid))])
    objects, images = [], []
    for _ in range(12):
        rvec = rng.normal(0, 0.35, 3)
        tvec = np.array([rng.uniform(-60, 60), rng.uniform(-40, 40), rng.uniform(250, 400)])
        R, _ = cv2.Rodrigues(rvec)
        pts = board @ R.T + tvec
        uv = FISHEYE.project(pts)
        if np.any(uv < 0) or np.any(uv[:, 0] > 639) or np.any(uv[:, 1] > 479):
            continue
        objects.append(board.reshape(-1, 1, 3))
        images.append(uv.reshape(-1, 1, 2))
    assert len(objects) >= 6
    rms, K_fit, D_fit, _, _ = cv2.fisheye.calibrate(
        objects,
        images,
        (640, 480),
        None,
        None,
        flags=cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW,
    )
    assert rms < 1e-3
    path = write_filestorage(
        tmp_path / "fisheye.yaml",
        {
            "image_width": 640,
            "image_height": 480,
            "fisheye_model": 1,
            "camera_matrix": K_fit,
            "distortion_coefficients": D_fit,
        },
    )
    cam = load_camera(path)
    assert cam.model == "fisheye"
    p = points_in_view(rng, half_angle_deg=50.0)
    np.testing.assert_allclose(cam.project(p), FISHEYE.project(p), atol=0.05)


def test_fisheye_needs_four_coefficients(tmp_path: Path) -> None:
    path = write_filestorage(
        tmp_path / "cam.yaml",
        {
            "image_width": 640,
            "image_height": 480,
            "fisheye_model": 1,
            "camera_matrix": FISHEYE_K,
            "distortion_coefficients": DIST5,
        },
    )
    with pytest.raises(InputError, match="fisheye distortion_coefficients must have 4 values"):
        load_camera(path)


def test_fisheye_jacobian_matches_finite_differences(rng: np.random.Generator) -> None:
    p = points_in_view(rng, n=20, half_angle_deg=60.0)
    uv, J = FISHEYE.project_with_jacobian(p)
    np.testing.assert_allclose(uv, FISHEYE.project(p), atol=1e-12)
    eps = 1e-6
    for c in range(6):
        step = np.zeros(6)
        step[c] = eps
        R, _ = cv2.Rodrigues(step[:3])
        moved = FISHEYE.project(p @ R.T + step[3:])
        np.testing.assert_allclose((moved - uv) / eps, J[:, :, c], rtol=1e-4, atol=1e-3)


def test_marker_pose_through_a_fisheye_lens() -> None:
    from imageglove.glove import MarkerSpec
    from imageglove.marker import estimate_pose

    spec = MarkerSpec(size_mm=40.0)
    R, _ = cv2.Rodrigues(np.array([0.3, -0.5, 0.2]))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [150.0, -90.0, 320.0]  # far off-axis, where fisheye matters
    corners = FISHEYE.project(spec.object_points() @ R.T + T[:3, 3])
    pose = estimate_pose(corners, spec, FISHEYE)
    np.testing.assert_allclose(pose.T_camera_palm[:3, 3], T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(pose.T_camera_palm[:3, :3], R, atol=1e-8)
    assert pose.reprojection_error_px < 1e-6


@pytest.mark.slow
def test_tracking_through_a_fisheye_lens() -> None:
    """A glove rendered through a fisheye lens tracks to about a millimetre; the same
    numbers read as a pinhole lens (what main did with a fisheye file) miss by cm."""
    from imageglove.bench import render_sequence, track_sequence
    from imageglove.evaluation import score
    from imageglove.glove import default_glove
    from imageglove.io.posestream import PoseStream
    from imageglove.pipeline import Method

    K_wide = np.array([[330.0, 0, 319.5], [0, 330.0, 239.5], [0, 0, 1]])
    D = np.array([0.05, -0.02, 0.004, -0.001])
    fisheye = CameraModel(K_wide, D, 640, 480, "fisheye")
    glove = default_glove()
    seq = render_sequence("open", fisheye, glove, frames=6, seed=0, distance_mm=300)
    truth = PoseStream.from_truth(seq.truth)
    right = score(PoseStream.from_poses(track_sequence(seq, fisheye, glove, Method.FULL)), truth)
    wrong = CameraModel(K_wide, D, 640, 480)
    bad = score(PoseStream.from_poses(track_sequence(seq, wrong, glove, Method.FULL)), truth)
    assert right["palm_translation_error_mm_median"] < 1.0
    assert right["fingertip_error_mm_median"] < 3.0
    assert bad["fingertip_error_mm_median"] > 10 * right["fingertip_error_mm_median"]


# ----------------------------------------------------------------------------- CLI


def test_calibrate_camera_writes_ros(tmp_path: Path, capsys) -> None:
    from imageglove.calibrate.board import default_board
    from imageglove.synth.board import board_poses, render_board_view

    true = CameraModel(K, np.array([-0.15, 0.08, 0.0008, -0.0005, 0.0]), 640, 480)
    rng = np.random.default_rng(4)
    board = default_board()
    folder = tmp_path / "photos"
    folder.mkdir()
    for i, T in enumerate(board_poses(board, true, rng, count=8)):
        img = render_board_view(board, true, T, rng=rng, blur_px=0.6, noise_sigma=2.0)
        assert cv2.imwrite(str(folder / f"view{i:02d}.png"), img)
    out = tmp_path / "camera_info.yaml"
    code = main(["calibrate", "camera", str(folder), "--out", str(out), "--format", "ros"])
    assert code == 0, capsys.readouterr().err
    text = out.read_text()
    assert "distortion_model: plumb_bob" in text and "projection_matrix:" in text
    cam = load_camera(out)
    assert abs(cam.fx / true.fx - 1) < 0.01 and cam.model == "pinhole"


@pytest.mark.realdata
def test_opencv_reference_intrinsics_pass_and_round_trip(shared_data: Path, tmp_path) -> None:
    ref_path = shared_data / "calibration" / "opencv_left" / "reference.json"
    if not ref_path.is_file():
        pytest.skip(f"{ref_path} is not present")
    ref = json.loads(ref_path.read_text())
    w, h = ref["image_size"]
    cam = CameraModel(
        np.array(ref["camera_matrix"]), np.array(ref["distortion_coefficients"]), w, h
    )
    for fmt in ("opencv", "ros"):
        save_camera(cam, tmp_path / f"{fmt}.yaml", format=fmt)  # validates before writing
        back = load_camera(tmp_path / f"{fmt}.yaml")
        np.testing.assert_array_equal(back.dist_coeffs, cam.dist_coeffs)


# ----------------------------------------------------------------------------- damage

VALID_FILES = {
    "opencv.yaml": None,
    "opencv.xml": None,
    "ros.yaml": ros_text("plumb_bob", DIST5),
    "fisheye_ros.yaml": ros_text("equidistant", FISHEYE_D),
    "cam.json": json.dumps({"K": K.tolist(), "D": DIST5.tolist(), "image_size": [640, 480]}),
}


def _valid_texts(folder: Path) -> dict[str, str]:
    texts = {}
    for name, text in VALID_FILES.items():
        if text is None:
            path = write_filestorage(
                folder / name,
                {
                    "image_width": 640,
                    "image_height": 480,
                    "camera_matrix": K,
                    "distortion_coefficients": DIST5.reshape(1, -1),
                },
            )
            text = path.read_text()
        texts[name] = text
    return texts


NUMBERS = st.sampled_from(
    ["nan", ".nan", "inf", "-.inf", "1e300", "-1e300", "0", "-0.", "1e-300", "3.6",
     "4294967296", "99999999999999999999", "-1", "640.5", "1e309", "0x10", "[]", "{}", '""']
)  # fmt: skip
GARBAGE = st.text(
    alphabet=st.sampled_from(list("{}[]:,-!%&*#<>/\"' \n\t\\0123456789.eE+abcdKD_x")), max_size=40
)


@st.composite
def damaged(draw: st.DrawFn, text: str) -> str:
    """``text`` after a few random edits: numbers replaced by odd ones, slices cut,
    garbage inserted, lines duplicated, the file truncated."""
    import re

    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["number", "cut", "insert", "duplicate", "truncate"]))
        if op == "number":
            spans = [m.span() for m in re.finditer(r"-?\d+(\.\d*)?([eE][-+]?\d+)?", text)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                text = text[:a] + draw(NUMBERS) + text[b:]
        elif op == "cut" and text:
            a = draw(st.integers(0, len(text) - 1))
            text = text[:a] + text[a + draw(st.integers(1, 30)) :]
        elif op == "insert":
            a = draw(st.integers(0, len(text)))
            text = text[:a] + draw(GARBAGE) + text[a:]
        elif op == "duplicate":
            lines = text.splitlines(keepends=True)
            if lines:
                i = draw(st.integers(0, len(lines) - 1))
                lines.insert(i, lines[i])
                text = "".join(lines)
        elif op == "truncate":
            text = text[: draw(st.integers(0, len(text)))]
    return text


@pytest.fixture(scope="module")
def valid_texts(tmp_path_factory) -> dict[str, str]:
    return _valid_texts(tmp_path_factory.mktemp("valid"))


def test_undamaged_files_load(valid_texts: dict[str, str], tmp_path: Path) -> None:
    for name, text in valid_texts.items():
        (tmp_path / name).write_text(text)
        load_camera(tmp_path / name)


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_damaged_camera_files_never_crash(
    data: st.DataObject, valid_texts: dict[str, str], tmp_path: Path
) -> None:
    name = data.draw(st.sampled_from(sorted(valid_texts)))
    text = data.draw(damaged(valid_texts[name]))
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    try:
        cam = load_camera(path)
    except InputError as exc:
        message = str(exc)
        assert message and "\n" not in message and "Traceback" not in message
    else:  # a load that succeeds is a camera the validator accepts
        assert cam.width >= 8 and cam.height >= 8
        assert -0.5 <= cam.cx <= cam.width - 0.5 and -0.5 <= cam.cy <= cam.height - 0.5
        assert np.all(np.isfinite(cam.project(np.array([[10.0, 5.0, 400.0]]))))


@settings(max_examples=100, deadline=None)
@given(blob=st.binary(max_size=300))
def test_random_bytes_are_never_a_traceback(blob: bytes, tmp_path_factory) -> None:
    path = tmp_path_factory.mktemp("bytes") / "cam.yaml"
    path.write_bytes(blob)
    try:
        load_camera(path)
    except InputError as exc:
        assert "\n" not in str(exc)


def _laughs() -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 9):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    return "\n".join(lines) + "\ncamera_matrix: *a8\n"


@pytest.mark.parametrize(
    "text, says",
    [
        ('<?xml version="1.0"?><opencv_storage>' + "<a>" * 5000 + "</a>" * 5000
         + "</opencv_storage>", "not a readable XML camera file"),
        ("[" * 100000, "not a readable YAML camera file"),
        ('{"K": ' + "[" * 50000 + "]" * 50000 + "}", "not a readable JSON camera file"),
        ("a: &a [*a, *a]\ncamera_matrix: *a\n", "too large or too deeply nested"),
        (_laughs(), "too large or too deeply nested"),
        ("camera_matrix: !!python/object/apply:os.system ['true']\n", "not a readable YAML"),
        ("%YAML:1.0\n---\na: 1\n---\nb: 2\n", "not a readable YAML"),
    ],
    ids=["deep_xml", "deep_yaml", "deep_json", "self_alias", "billion_laughs", "python_tag",
         "two_documents"],
)  # fmt: skip
def test_hostile_files_are_refused_quickly(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=says):
        load_camera(path)


def test_a_huge_file_is_not_read(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    path.write_bytes(b"#" * (2 << 20))
    with pytest.raises(InputError, match="too big for a camera file"):
        load_camera(path)
