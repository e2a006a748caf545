"""The command line: the documented workflow end to end, and one clear line per bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from imageglove.cli import main
from imageglove.io.posestream import read_truth
from pose_factory import read_stream


def run(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "run"
    assert main(["render", "open", "--out", str(out), "--frames", "8", "--seed", "3"]) == 0
    return out


def test_render_writes_everything_it_promises(rendered: Path) -> None:
    assert len(list((rendered / "frames").glob("*.png"))) == 8
    for name in ("camera.yaml", "glove.toml", "truth.jsonl", "video.mp4"):
        assert (rendered / name).is_file(), name
    truth = list(read_truth(rendered / "truth.jsonl"))
    assert len(truth) == 8 and 0.0 <= truth[0].marker_visible_fraction <= 1.0


def test_render_track_score_round_trip(rendered: Path, tmp_path: Path, capsys) -> None:
    poses = tmp_path / "poses.jsonl"
    code, out, _ = run(
        [
            "track",
            str(rendered / "frames"),
            "--calibration",
            str(rendered / "camera.yaml"),
            "--glove",
            str(rendered / "glove.toml"),
            "--out",
            str(poses),
            "--video",
            str(tmp_path / "a.mp4"),
        ],
        capsys,
    )
    assert code == 0 and "tracked 8 frames" in out
    assert (tmp_path / "a.mp4").stat().st_size > 0
    code, out, _ = run(["score", str(poses), str(rendered / "truth.jsonl"), "--json"], capsys)
    assert code == 0
    summary = json.loads(out)
    assert summary["frames"] == 8
    assert summary["fingertip_error_mm_median"] < 3.0
    assert summary["palm_translation_error_mm_median"] < 1.0
    code, out, _ = run(["score", str(poses), str(rendered / "truth.jsonl")], capsys)
    assert code == 0 and "fingertip error" in out


def test_track_reads_a_video_file(rendered: Path, tmp_path: Path, capsys) -> None:
    code, out, _ = run(
        ["track", str(rendered / "video.mp4"), "--out", str(tmp_path / "p.jsonl")], capsys
    )
    assert code == 0 and len(read_stream(tmp_path / "p.jsonl")) == 8


def test_glove_init_and_check(tmp_path: Path, capsys) -> None:
    path = tmp_path / "glove.toml"
    code, out, _ = run(
        ["glove", "init", "--hand", "left", "--hand-length-mm", "170", "--out", str(path)], capsys
    )
    assert code == 0 and path.is_file()
    code, out, _ = run(["glove", "check", str(path)], capsys)
    assert code == 0 and "left hand, 170 mm" in out


@pytest.mark.slow
def test_bench_json_has_the_promised_summary(capsys) -> None:
    code, out, _ = run(
        ["bench", "--json", "--frames", "4", "--conditions", "still", "sweep", "--population", "0"],
        capsys,
    )
    assert code == 0
    report = json.loads(out)
    assert set(report["summary"]) == {"thesis", "full"}
    for method, s in report["summary"].items():
        for key in (
            "fingertip_error_mm_median",
            "fingertip_error_mm_p95",
            "joint_error_deg_median",
            "joint_error_deg_p95",
            "palm_rotation_error_deg_median",
            "palm_translation_error_mm_median",
            "tracked_fraction",
            "ms_per_frame_median",
            "abduction_error_deg_median",
            "thumb_error_deg_median",
            "jitter_mm_std",
            "lag_frames",
            "hidden_flagged_fraction",
            "palm_available_fraction_partly_covered",
        ):
            assert key in s, (method, key)
        assert set(s["conditions"]) == {"still", "sweep"}
    assert set(report["experiments"]) == {"fist", "scissors", "open", "free"}


def _one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_missing_input(tmp_path: Path, capsys) -> None:
    code, _, err = run(
        ["track", str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "p.jsonl")], capsys
    )
    _one_line_error(code, err, "nope.mp4", "no such video file or image folder")


def test_corrupt_video(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00\x01garbage" * 100)
    code, _, err = run(["track", str(bad), "--out", str(tmp_path / "p.jsonl")], capsys)
    _one_line_error(code, err, "bad.mp4")


def test_corrupt_image_keeps_the_frames_before_it(rendered: Path, tmp_path: Path, capsys) -> None:
    frames = tmp_path / "frames"
    shutil.copytree(rendered / "frames", frames)
    (frames / "000005.png").write_bytes(b"not a png")
    poses = tmp_path / "p.jsonl"
    code, _, err = run(
        ["track", str(frames), "--calibration", str(rendered / "camera.yaml"), "--out", str(poses)],
        capsys,
    )
    _one_line_error(code, err, "000005.png", "corrupt")
    assert len(read_stream(poses)) == 5  # frames 0-4 were written and stay valid


def test_frame_of_the_wrong_size(rendered: Path, tmp_path: Path, capsys) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    img = cv2.imread(str(rendered / "frames" / "000000.png"))
    cv2.imwrite(str(frames / "a.png"), img)
    cv2.imwrite(str(frames / "b.png"), cv2.resize(img, (320, 240)))
    poses = tmp_path / "p.jsonl"
    code, _, err = run(["track", str(frames), "--out", str(poses)], capsys)
    _one_line_error(code, err, "frame 1", "does not match the camera")
    assert len(read_stream(poses)) == 1


@pytest.mark.parametrize(
    "content, needle",
    [
        ("%YAML:1.0\n---\nimage_width: 640\n", "missing field 'camera_matrix'"),
        ("garbage: [", "not a readable"),
    ],
)
def test_bad_camera_file(rendered: Path, tmp_path: Path, capsys, content: str, needle: str) -> None:
    cam = tmp_path / "cam.yaml"
    cam.write_text(content)
    code, _, err = run(
        [
            "track",
            str(rendered / "frames"),
            "--calibration",
            str(cam),
            "--out",
            str(tmp_path / "p.jsonl"),
        ],
        capsys,
    )
    _one_line_error(code, err, "cam.yaml", needle)


def test_bad_glove_profile(rendered: Path, tmp_path: Path, capsys) -> None:
    text = (rendered / "glove.toml").read_text().replace('"DICT_4X4_50"', '"DICT_NOPE"')
    glove = tmp_path / "glove.toml"
    glove.write_text(text)
    code, _, err = run(
        [
            "track",
            str(rendered / "frames"),
            "--glove",
            str(glove),
            "--out",
            str(tmp_path / "p.jsonl"),
        ],
        capsys,
    )
    _one_line_error(code, err, "glove.toml", "unknown marker dictionary 'DICT_NOPE'")


@pytest.mark.parametrize(
    "args, needle",
    [
        (["render", "wave", "--out", "x"], "invalid choice: 'wave'"),
        (["render", "fist", "--out", "x", "--frames", "0"], "must be positive"),
        (
            ["glove", "init", "--hand", "right", "--hand-length-mm", "-3", "--out", "g.toml"],
            "must be a positive number",
        ),
        (["bench", "--frames", "many"], "expected a whole number"),
    ],
)
def test_bad_arguments_get_one_line(args: list[str], needle: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    _one_line_error(exc.value.code, capsys.readouterr().err, needle)


def test_impossible_hand_length(tmp_path: Path, capsys) -> None:
    code, _, err = run(
        [
            "glove",
            "init",
            "--hand",
            "right",
            "--hand-length-mm",
            "900",
            "--out",
            str(tmp_path / "g.toml"),
        ],
        capsys,
    )
    _one_line_error(code, err, "hand length must be between 100 and 300 mm")


def test_console_script_entry_point() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "imageglove.cli", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.startswith("imageglove ")


def test_score_rejects_streams_without_common_frames(
    tmp_path: Path, rendered: Path, capsys
) -> None:
    truth = rendered / "truth.jsonl"
    lines = truth.read_text().splitlines()
    shifted = []
    for line in lines:
        rec = json.loads(line)
        rec["frame"] += 1000
        shifted.append(json.dumps(rec))
    other = tmp_path / "other.jsonl"
    other.write_text("\n".join(shifted) + "\n")
    code, _, err = run(["score", str(other), str(truth)], capsys)
    _one_line_error(code, err, "share no frame")
