"""The whole home set-up of issue 4, end to end through the command line, on synthetic data.

A webcam that is not the default one (other focal length, lens distortion), a warm lamp that
defeats the nominal cap colours, and a hand smaller than the default profile. The user
prints the kit, calibrates the camera from board photos, writes a profile, learns the cap
colours, fits the hand and asks the doctor; tracking with the files those steps wrote must
then beat tracking with the defaults by a wide margin.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.bench import render_sequence
from imageglove.calibrate.board import default_board
from imageglove.camera import CameraModel, load_camera, save_camera
from imageglove.cli import main
from imageglove.evaluation import score
from imageglove.glove import default_glove
from imageglove.io.posestream import PoseStreamWriter, read_truth
from imageglove.synth.board import board_poses, render_board_views
from imageglove.synth.render import SceneOptions
from pose_factory import as_stream, read_stream

pytestmark = pytest.mark.slow

#: The user's webcam: not the default (f = 600 px, no distortion).
WEBCAM = CameraModel(
    np.array([[560.0, 0.0, 328.0], [0.0, 561.0, 236.0], [0.0, 0.0, 1.0]]),
    np.array([-0.12, 0.05, 0.0, 0.0, 0.0]),
    640,
    480,
)
#: The user's lamp and hand.
LAMP = SceneOptions(color_temperature_k=3000.0)
HAND_MM = 185.0 * 0.88


def _write_frames(folder: Path, images) -> Path:
    folder.mkdir(parents=True)
    for i, img in enumerate(images):
        assert cv2.imwrite(str(folder / f"{i:04d}.png"), img)
    return folder


def _cli(args: list[str], capsys) -> tuple[int, str]:
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.out + captured.err


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> dict[str, Path]:
    """The user's recordings: board photos, a few seconds for the colours, the calibration
    motion for the hand, and a fist to track; plus the truth of the fist."""
    root = tmp_path_factory.mktemp("home")
    rng = np.random.default_rng(7)
    board = default_board()
    views = render_board_views(board, WEBCAM, board_poses(board, WEBCAM, rng, count=12), rng)
    hand = default_glove("right", HAND_MM)
    colors = render_sequence("free", WEBCAM, hand, frames=24, seed=1, scene=LAMP)
    # the calibration motion takes about 19 s (docs/calibration-hand.md); 10 fps is plenty
    calib = render_sequence("calibrate", WEBCAM, hand, frames=186, fps=10.0, seed=2, scene=LAMP)
    fist = render_sequence("fist", WEBCAM, hand, frames=40, seed=3, scene=LAMP)
    with PoseStreamWriter(root / "truth.jsonl") as w:
        for frame in fist.truth:
            w.write(frame)
    return {
        "root": root,
        "board": _write_frames(root / "board", views),
        "colors": _write_frames(root / "colors", colors.images),
        "calibrate": _write_frames(root / "calibrate", calib.images),
        "fist": _write_frames(root / "fist", fist.images),
        "truth": root / "truth.jsonl",
    }


def test_the_whole_set_up_beats_the_defaults(home: dict[str, Path], capsys) -> None:
    root = home["root"]
    kit, camera, glove = root / "kit.pdf", root / "camera.yaml", root / "glove.toml"

    code, out = _cli(["kit", "--out", str(kit)], capsys)
    assert code == 0 and kit.stat().st_size > 0, out

    code, out = _cli(["calibrate", "camera", str(home["board"]), "--out", str(camera)], capsys)
    assert code == 0, out
    cam = load_camera(camera)
    assert cam.fx == pytest.approx(WEBCAM.fx, rel=0.01)
    assert cam.fy == pytest.approx(WEBCAM.fy, rel=0.01)

    code, out = _cli(["glove", "init", "--hand", "right", "--out", str(glove)], capsys)
    assert code == 0, out
    defaults = root / "defaults.toml"
    shutil.copy(glove, defaults)

    code, out = _cli(
        [
            "calibrate",
            "colors",
            str(home["colors"]),
            "--glove",
            str(glove),
            "--calibration",
            str(camera),
        ],
        capsys,
    )
    assert code == 0, out
    code, out = _cli(
        [
            "calibrate",
            "hand",
            str(home["calibrate"]),
            "--glove",
            str(glove),
            "--calibration",
            str(camera),
            "--fps",
            "10",
            "--out",
            str(glove),
        ],
        capsys,
    )
    assert code == 0, out

    code, out = _cli(
        [
            "doctor",
            str(home["fist"]),
            "--calibration",
            str(camera),
            "--glove",
            str(glove),
            "--json",
        ],
        capsys,
    )
    assert code == 0, out
    checks = {c["name"]: c["status"] for c in json.loads(out)["checks"]}
    assert checks["marker"] == "ok" and checks["caps"] in ("ok", "warn")
    assert checks["cap colours"] == "ok" and checks["hand"] == "ok"

    default_camera_file = root / "default-camera.yaml"
    save_camera(
        CameraModel(
            np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]), np.zeros(5), 640, 480
        ),
        default_camera_file,
    )
    results = {}
    for name, cam_file, profile in (
        ("defaults", default_camera_file, defaults),
        ("calibrated", camera, glove),
    ):
        poses = root / f"{name}.jsonl"
        code, out = _cli(
            [
                "track",
                str(home["fist"]),
                "--calibration",
                str(cam_file),
                "--glove",
                str(profile),
                "--out",
                str(poses),
            ],
            capsys,
        )
        assert code == 0, out
        results[name] = score(read_stream(poses), as_stream(list(read_truth(home["truth"]))))
    before, after = results["defaults"], results["calibrated"]
    print(
        f"focal {cam.fx:.2f} / {cam.fy:.2f} px (true {WEBCAM.fx:g} / {WEBCAM.fy:g}); "
        f"defaults: tracked {before['tracked_fraction']}, tips "
        f"{before['fingertip_error_mm_median']} mm; calibrated: tracked "
        f"{after['tracked_fraction']:.3f}, tips {after['fingertip_error_mm_median']:.2f} / "
        f"{after['fingertip_error_mm_p95']:.2f} mm, palm "
        f"{after['palm_translation_error_mm_median']:.2f} mm"
    )
    assert before["tracked_fraction"] < 0.2  # the lamp defeats the nominal colours
    assert after["tracked_fraction"] > 0.95
    assert after["fingertip_error_mm_median"] < 3.0
    assert after["fingertip_error_mm_p95"] < 10.0
    # 1 % of focal length is 4.5 mm of depth at 450 mm: the palm's error is the camera's
    assert after["palm_translation_error_mm_median"] < 5.0
