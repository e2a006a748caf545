"""A calibration applied to frames of another size: scaled for the same aspect ratio,
refused (with what to do) for another, the same decision in ``track`` and ``doctor``."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.camera import CameraModel, camera_for_frames, default_camera
from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.io.posestream import read_truth
from pose_factory import as_stream, read_stream

DISTORTED = CameraModel(
    np.array([[612.0, 0.0, 322.5], [0.0, 611.0, 236.0], [0.0, 0.0, 1.0]]),
    np.array([0.08, -0.2, 0.001, -0.002, 0.1]),
    640,
    480,
)


def test_scaled_to_matches_supersampling_convention() -> None:
    # scaled(k) is pinned to pixel centres (tests/test_synth.py); scaled_to must agree
    for k in (2, 3):
        a = DISTORTED.scaled_to(640 * k, 480 * k)
        b = DISTORTED.scaled(k)
        np.testing.assert_allclose(a.camera_matrix, b.camera_matrix, rtol=0, atol=1e-12)
        assert (a.width, a.height) == (b.width, b.height)
        np.testing.assert_array_equal(a.dist_coeffs, DISTORTED.dist_coeffs)


@pytest.mark.parametrize("size", [(320, 240), (1280, 960), (800, 600)])
def test_scaled_to_projects_where_a_resize_puts_the_pixel(size, rng) -> None:
    width, height = size
    p = np.column_stack([rng.uniform(-150, 150, 50), rng.uniform(-100, 100, 50)])
    p = np.column_stack([p, rng.uniform(300, 900, 50)])
    uv = DISTORTED.project(p)
    # cv2.resize maps pixel centres: u' = (u + 0.5) * sx - 0.5
    sx, sy = width / 640, height / 480
    expected = np.column_stack([(uv[:, 0] + 0.5) * sx - 0.5, (uv[:, 1] + 0.5) * sy - 0.5])
    got = DISTORTED.scaled_to(width, height).project(p)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)  # pixels


def test_camera_for_frames_decides() -> None:
    same, note = camera_for_frames(DISTORTED, 640, 480)
    assert same is DISTORTED and note == ""
    half, note = camera_for_frames(DISTORTED, 320, 240, source="cam.yaml")
    assert (half.width, half.height) == (320, 240) and half.fx == pytest.approx(306.0)
    assert "cam.yaml is calibrated at 640x480" in note and "scaled by 0.5" in note
    # 16:9 modes that round to the pixel (1920x1080 -> 854x480) still scale
    hd = default_camera(1920, 1080)
    small, _ = camera_for_frames(hd, 854, 480)
    assert small.fx == pytest.approx(hd.fx * 854 / 1920)
    assert small.fy == pytest.approx(hd.fy * 480 / 1080)
    with pytest.raises(InputError, match=r"640x480 but the frames are 1280x720.*calibrate"):
        camera_for_frames(DISTORTED, 1280, 720)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """A rendered clip, and its frames at half size and cropped to 16:9."""
    root = tmp_path_factory.mktemp("sizes")
    assert main(["render", "open", "--out", str(root), "--frames", "3", "--no-video"]) == 0
    for name, shape in (("half", (320, 240)), ("wide", (640, 360))):
        (root / name).mkdir()
        for f in sorted((root / "frames").glob("*.png")):
            img = cv2.imread(str(f))
            out = (
                cv2.resize(img, shape, interpolation=cv2.INTER_AREA)
                if name == "half"
                else img[60:420]
            )
            cv2.imwrite(str(root / name / f.name), out)
    return root


def test_track_and_doctor_agree_on_a_scaled_calibration(recordings: Path, capsys) -> None:
    cam = str(recordings / "camera.yaml")
    poses = recordings / "half.jsonl"
    code = main(["track", str(recordings / "half"), "--calibration", cam, "--out", str(poses)])
    _, err = capsys.readouterr()
    assert code == 0
    assert "calibrated at 640x480; the frames are 320x240" in err
    stream = read_stream(poses)
    assert len(stream) == 3
    truth = as_stream(list(read_truth(recordings / "truth.jsonl")))
    # the palm where the truth has it: the scaled intrinsics are the right ones
    seen = ~np.isnan(stream.T_camera_palm[:, 0, 0])
    assert seen.any()
    error_mm = np.linalg.norm(
        stream.T_camera_palm[seen, :3, 3] - truth.T_camera_palm[seen, :3, 3], axis=1
    )
    assert np.max(error_mm) < 15.0  # a marker ~30 px wide at 320x240
    main(["doctor", str(recordings / "half"), "--calibration", cam])
    out, _ = capsys.readouterr()
    assert "[ OK ] resolution:" in out and "scaled by 0.5" in out


def test_track_and_doctor_agree_on_another_aspect_ratio(recordings: Path, capsys) -> None:
    cam = str(recordings / "camera.yaml")
    poses = recordings / "wide.jsonl"
    poses.write_text("kept\n")
    code = main(["track", str(recordings / "wide"), "--calibration", cam, "--out", str(poses)])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "640x480 but the frames are 640x360" in err and "calibrate" in err
    assert poses.read_text() == "kept\n"  # refused before anything was written
    main(["doctor", str(recordings / "wide"), "--calibration", cam])
    out, _ = capsys.readouterr()
    assert "[FAIL] resolution:" in out and "another aspect ratio" in out


def test_track_without_calibration_assumes_a_webcam_of_the_frames_size(
    recordings: Path, tmp_path: Path, capsys
) -> None:
    poses = tmp_path / "p.jsonl"
    assert main(["track", str(recordings / "half"), "--out", str(poses)]) == 0
    capsys.readouterr()
    assert len(read_stream(poses)) == 3
