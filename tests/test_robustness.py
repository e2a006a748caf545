"""The catalogue of bad and awkward inputs to every command (docs/robustness.md).

Each row runs one command line on tiny inputs and checks what a user would: the exit code
(0 success, 1 a check failed, 2 bad input, 130 Ctrl-C, 141 a closed pipe), one line on
stderr for an error, never a traceback, every input byte for byte as it was, an existing
output byte for byte as it was after a failure, and no half-written file left behind.

Most rows run in this process (``imageglove.cli.main``); closed pipes, signals and a few
full disks need a process of their own. ``IMAGEGLOVE_WRITE_ROBUSTNESS=1 pytest
tests/test_robustness.py`` rewrites docs/robustness.md from the rows' results; without it
the table's rows are checked against the catalogue.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.cli import main
from imageglove.io.outputs import PARTIAL_PREFIX
from imageglove.io.posestream import read_poses

DOC = Path(__file__).resolve().parents[1] / "docs" / "robustness.md"
WRITE_ENV = "IMAGEGLOVE_WRITE_ROBUSTNESS"
SENTINEL = b"an existing output that a failed run must not touch\n"
CLIP_FRAMES = 10


# --------------------------------------------------------------------------- the inputs


def _camera_yaml(fx: float, cx: float, *, w: int = 640, h: int = 480, extra: str = "") -> str:
    return (
        "%YAML:1.0\n---\n"
        f"image_width: {w}\nimage_height: {h}\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        f"   data: [ {fx}, 0., {cx}, 0., {fx}, 239.5, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        "   data: [ 0., 0., 0., 0., 0. ]\n" + extra
    )


def _damage(video: Path, out: Path) -> None:
    """Overwrite a stretch in the middle of the video's data with noise."""
    data = bytearray(video.read_bytes())
    rng = np.random.default_rng(1)
    start = int(len(data) * 0.5)
    data[start : start + 4000] = rng.integers(0, 256, 4000, dtype=np.uint8).tobytes()
    out.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def kit(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every input the rows name, made once."""
    from imageglove.calibrate.board import default_board
    from imageglove.camera import CameraModel
    from imageglove.io.sources import iter_frames
    from imageglove.synth.board import board_poses, render_board_view

    root = tmp_path_factory.mktemp("robustness")
    p: dict[str, Path] = {"root": root}
    for name, args in (
        ("clip", ["fist", "--frames", str(CLIP_FRAMES)]),
        ("clip_open", ["open", "--frames", str(CLIP_FRAMES), "--no-video"]),
        ("clip25", ["fist", "--frames", str(CLIP_FRAMES), "--fps", "25", "--no-video"]),
    ):
        assert main(["render", *args, "--out", str(root / name), "--seed", "2"]) == 0
    clip = root / "clip"
    p |= {
        "clip": clip,
        "frames": clip / "frames",
        "video": clip / "video.mp4",
        "cam": clip / "camera.yaml",
        "glove": clip / "glove.toml",
        "truth": clip / "truth.jsonl",
        "truth_open": root / "clip_open" / "truth.jsonl",
        "truth25": root / "clip25" / "truth.jsonl",
        "image": clip / "frames" / "000000.png",
        "missing": root / "no-such-file.mp4",
    }
    poses = root / "poses.jsonl"
    assert main(["track", str(p["video"]), "--out", str(poses)]) == 0
    p["poses"] = poses
    raw = poses.read_bytes()
    lines = raw.splitlines(keepends=True)

    def put(name: str, data: bytes | str) -> None:
        f = root / name
        f.write_bytes(data.encode() if isinstance(data, str) else data)
        p[name.replace(".", "_").replace("-", "_")] = f

    put("damaged.mp4", b"")
    _damage(p["video"], p["damaged_mp4"])
    damaged: list[int] = []
    assert len(list(iter_frames(p["damaged_mp4"], damaged=damaged))) < CLIP_FRAMES
    assert damaged, "the damaged video decodes whole: damage it elsewhere"
    put("truncated.mp4", p["video"].read_bytes()[: p["video"].stat().st_size // 2])
    put("text.mp4", "this is not a video\n")
    put("empty.mp4", b"")
    put("empty.jsonl", b"")
    put("garbage.jsonl", b"\x00\xff\x10 not json at all\n")
    put("torn_mid.jsonl", lines[0] + lines[1][:60] + b"\n" + b"".join(lines[2:]))
    put("torn_end.jsonl", b"".join(lines[:-1]) + lines[-1][:80])
    put("v99.jsonl", re.sub(rb'"version":\d+', b'"version":99', lines[0], count=1))
    put("list.jsonl", b"[1, 2, 3]\n")
    put("badstatus.jsonl", lines[0].replace(b'"status":"seen"', b'"status":"happy"', 1))
    put("short.jsonl", b"".join(lines[:3]))
    put("utf16.jsonl", raw[:2000].decode("utf-8", "replace").encode("utf-16"))
    put("cam_empty.yaml", b"")
    put("cam_garbage.yaml", "camera_matrix: [this is: not, opencv\n")
    put("cam_nokeys.yaml", "%YAML:1.0\n---\nimage_width: 640\n")
    put("cam_mm.yaml", _camera_yaml(3.6, 319.5))
    put("cam_negative.yaml", _camera_yaml(-600.0, 319.5))
    put("cam_pp_out.yaml", _camera_yaml(600.0, 5000.0))
    put("cam_size.yaml", _camera_yaml(600.0, 319.5, w=0, h=-5))
    put("cam_320.yaml", _camera_yaml(300.0, 159.5, w=320, h=240))
    put("cam_fisheye.yaml", _camera_yaml(600.0, 319.5, extra="distortion_model: fisheye\n"))
    put("cam.txt", "fx=600 fy=600\n")
    glove_text = p["glove"].read_text()
    put("glove_empty.toml", b"")
    put("glove_garbage.toml", "[hand\nlength = \n")
    put("glove_nohand.toml", "[marker]\nsize_mm = 40\n")
    put(
        "glove_negative.toml",
        re.sub(r"hand_length_mm = [0-9.]+", "hand_length_mm = -5", glove_text),
    )
    put(
        "glove_string.toml",
        re.sub(r"hand_length_mm = [0-9.]+", 'hand_length_mm = "big"', glove_text),
    )
    put(
        "glove_huge.toml", re.sub(r"hand_length_mm = [0-9.]+", "hand_length_mm = 1e300", glove_text)
    )
    put("glove_binary.toml", bytes(range(256)))
    # frames: corrupt in the middle, the wrong size, not images
    for name in ("corrupt_mid", "small", "empty_dir", "txt_dir", "mixed"):
        (root / name).mkdir()
        p[name] = root / name
    for k, f in enumerate(sorted(p["frames"].glob("*.png"))):
        shutil.copyfile(f, root / "corrupt_mid" / f.name)
        img = cv2.imread(str(f))
        assert cv2.imwrite(str(root / "small" / f.name), cv2.resize(img, (320, 240)))
        if k < 3:
            shutil.copyfile(f, root / "mixed" / f.name)
    (root / "corrupt_mid" / "000005.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    (root / "txt_dir" / "notes.txt").write_text("no images here\n")
    cv2.imwrite(str(root / "mixed" / "000003.png"), np.zeros((240, 320, 3), np.uint8))
    # board photos for calibrate camera
    cam = CameraModel(
        np.array([[602.0, 0.0, 324.5], [0.0, 598.0, 236.0], [0.0, 0.0, 1.0]]),
        np.array([-0.15, 0.08, 0.0008, -0.0005, 0.0]),
        640,
        480,
    )
    rng = np.random.default_rng(4)
    board = default_board()
    (root / "board").mkdir()
    for i, T in enumerate(board_poses(board, cam, rng, count=8)):
        img = render_board_view(board, cam, T, rng=rng, blur_px=0.6, noise_sigma=2.0)
        assert cv2.imwrite(str(root / "board" / f"view{i:02d}.png"), img)
    p["board"] = root / "board"
    p["board_one"] = root / "board" / "view00.png"
    (root / "noboard").mkdir()
    for k in range(3):
        shutil.copyfile(p["frames"] / f"{k:06d}.png", root / "noboard" / f"{k}.png")
    p["noboard"] = root / "noboard"
    # a long folder for a run to be interrupted in
    (root / "long").mkdir()
    src = sorted(p["frames"].glob("*.png"))
    for k in range(600):
        os.link(src[k % len(src)], root / "long" / f"{k:06d}.png")
    p["long"] = root / "long"
    return p


# --------------------------------------------------------------------------- the rows


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@dataclass(frozen=True)
class Case:
    """One row: ``args`` with ``{name}`` for the kit's inputs and ``{o}`` for the row's own
    folder; ``exit`` the code it must end with; ``existing`` outputs (in ``{o}``) made
    before the run that a failure must leave byte for byte; ``links`` (name in ``{o}``,
    kit input, "sym" or "hard") made before the run; ``how``: "inproc", "pipe" (stdout a
    closed pipe), "sigint" (Ctrl-C once the run is under way), "fsize:N" (a file-size
    limit of N bytes, in this process), "fsize-sub:N" (the same in a process of its own),
    "ctrl-c:MODULE:ATTR" (that function raises KeyboardInterrupt); ``streams``: the
    ``--out`` pose stream is replaced by the valid stream of the frames read before a
    failure (it is streamed live); ``check`` more to assert after the run."""

    command: str
    situation: str
    args: tuple[str, ...]
    exit: int
    existing: tuple[str, ...] = ()
    links: tuple[tuple[str, str, str], ...] = ()
    how: str = "inproc"
    streams: bool = False
    check: Callable[[Path, str, str], None] | None = None
    xfail: str = ""


def _poses_ok(n: int) -> Callable[[Path, str, str], None]:
    def check(o: Path, out: str, err: str) -> None:
        assert len(list(read_poses(o / "p.jsonl"))) == n

    return check


def _exists(*names: str) -> Callable[[Path, str, str], None]:
    def check(o: Path, out: str, err: str) -> None:
        for n in names:
            assert (o / n).is_file() and (o / n).stat().st_size > 0, n
            assert (o / n).read_bytes() != SENTINEL, n

    return check


def _frames_are(n: int) -> Callable[[Path, str, str], None]:
    def check(o: Path, out: str, err: str) -> None:
        assert len(list((o / "r" / "frames").glob("*.png"))) == n, "stale frames left"

    return check


def _says(text: str) -> Callable[[Path, str, str], None]:
    def check(o: Path, out: str, err: str) -> None:
        assert text in out + err, (text, out, err)

    return check


CAMERA_OWNER = "camera files are validated in camera.py (another engineer's area)"
GLOVE_OWNER = "glove profiles are validated in glove.py (another engineer's area)"

T = "track"
CASES: list[Case] = []


def add(*cases: Case) -> None:
    CASES.extend(cases)


# track: sources
add(
    Case(
        T,
        "a video, tracked",
        ("track", "{video}", "--out", "{o}/p.jsonl"),
        0,
        check=_poses_ok(CLIP_FRAMES),
    ),
    Case(
        T,
        "an image folder, tracked",
        ("track", "{frames}", "--out", "{o}/p.jsonl"),
        0,
        check=_poses_ok(CLIP_FRAMES),
    ),
    Case(
        T,
        "a video and an annotated video",
        ("track", "{video}", "--out", "{o}/p.jsonl", "--video", "{o}/a.mp4"),
        0,
        existing=("a.mp4",),
        check=_exists("a.mp4"),
    ),
    Case(
        T,
        "--frames 3 of a video",
        ("track", "{video}", "--out", "{o}/p.jsonl", "--frames", "3"),
        0,
        check=_poses_ok(3),
    ),
    Case(
        T, "input missing", ("track", "{missing}", "--out", "{o}/p.jsonl"), 2, existing=("p.jsonl",)
    ),
    Case(
        T,
        "input an empty file",
        ("track", "{empty_mp4}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "input a text file named .mp4",
        ("track", "{text_mp4}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "input a truncated video",
        ("track", "{truncated_mp4}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "input a video damaged in the middle",
        ("track", "{damaged_mp4}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
        streams=True,
        check=_says("could not be decoded"),
    ),
    Case(
        T,
        "damaged video, with --video",
        ("track", "{damaged_mp4}", "--out", "{o}/p.jsonl", "--video", "{o}/a.mp4"),
        2,
        existing=("p.jsonl", "a.mp4"),
        streams=True,
    ),
    Case(
        T,
        "input an empty folder",
        ("track", "{empty_dir}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "input a folder without images",
        ("track", "{txt_dir}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "an image corrupt in the middle of a folder",
        ("track", "{corrupt_mid}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
        streams=True,
    ),
    Case(
        T,
        "frames of 320x240 and no calibration (a webcam of that size is assumed)",
        ("track", "{small}", "--out", "{o}/p.jsonl"),
        0,
        check=_poses_ok(CLIP_FRAMES),
    ),
    Case(
        T,
        "a folder whose sizes change midway",
        ("track", "{mixed}", "--out", "{o}/p.jsonl"),
        2,
        existing=("p.jsonl",),
        streams=True,
    ),
    Case(
        T,
        "frames of 320x240 with a 320x240 calibration",
        ("track", "{small}", "--calibration", "{cam_320_yaml}", "--out", "{o}/p.jsonl"),
        0,
        check=_poses_ok(CLIP_FRAMES),
    ),
    Case(T, "a single image as input", ("track", "{image}", "--out", "{o}/p.jsonl"), 0),
    Case(T, "nothing to write", ("track", "{video}"), 2),
    Case(T, "no input at all", ("track", "--out", "{o}/p.jsonl"), 2),
    Case(
        T,
        "input and --camera both",
        ("track", "{video}", "--camera", "0", "--out", "{o}/p.jsonl"),
        2,
    ),
    Case(
        T,
        "--width without a camera",
        ("track", "{video}", "--width", "320", "--out", "{o}/p.jsonl"),
        2,
    ),
    Case(
        T,
        "--realtime with a camera",
        ("track", "--camera", "0", "--realtime", "--out", "{o}/p.jsonl"),
        2,
    ),
    Case(T, "--fps 0", ("track", "{frames}", "--fps", "0", "--out", "{o}/p.jsonl"), 2),
    Case(T, "--fps nan", ("track", "{frames}", "--fps", "nan", "--out", "{o}/p.jsonl"), 2),
    Case(T, "--frames -1", ("track", "{video}", "--frames", "-1", "--out", "{o}/p.jsonl"), 2),
    Case(
        T, "--method unknown", ("track", "{video}", "--method", "magic", "--out", "{o}/p.jsonl"), 2
    ),
    Case(
        T,
        "--camera given a calibration file",
        ("track", "--camera", "{cam}", "--out", "{o}/p.jsonl"),
        2,
    ),
    Case(T, "--osc without a port", ("track", "{video}", "--osc", "localhost"), 2),
    Case(T, "--ws port out of range", ("track", "{video}", "--ws", "70000"), 2),
    Case(T, "--view port not a number", ("track", "{video}", "--view", "eighty"), 2),
    Case(T, "unknown option", ("track", "{video}", "--out", "{o}/p.jsonl", "--colour", "red"), 2),
)
add(
    Case(
        T,
        "a damaged video played as a camera",
        ("track", "{damaged_mp4}", "--realtime", "--out", "{o}/p.jsonl", "--video", "{o}/a.mp4"),
        2,
        existing=("p.jsonl", "a.mp4"),
        streams=True,
    ),
)
# track: outputs over inputs
add(
    Case(
        T,
        "--out is the input video",
        ("track", "{o}/in.mp4", "--out", "{o}/in.mp4"),
        2,
        links=(("in.mp4", "video", "copy"),),
    ),
    Case(
        T,
        "--out a symlink to the input",
        ("track", "{video}", "--out", "{o}/l.mp4"),
        2,
        links=(("l.mp4", "video", "sym"),),
    ),
    Case(
        T,
        "--out a hard link to the input",
        ("track", "{o}/in.mp4", "--out", "{o}/h.mp4"),
        2,
        links=(("in.mp4", "video", "copy"), ("h.mp4", "in.mp4", "hard")),
    ),
    Case(T, "--out sub/../input", ("track", "{video}", "--out", "{clip}/frames/../video.mp4"), 2),
    Case(
        T,
        "--video is the input",
        ("track", "{video}", "--out", "{o}/p.jsonl", "--video", "{video}"),
        2,
    ),
    Case(
        T,
        "--out is the calibration",
        ("track", "{video}", "--calibration", "{o}/c.yaml", "--out", "{o}/c.yaml"),
        2,
        links=(("c.yaml", "cam", "copy"),),
    ),
    Case(
        T,
        "--out is the glove profile",
        ("track", "{video}", "--glove", "{o}/g.toml", "--out", "{o}/g.toml"),
        2,
        links=(("g.toml", "glove", "copy"),),
    ),
    Case(
        T,
        "--out is an image of the input folder",
        ("track", "{o}/f", "--out", "{o}/f/000003.png"),
        2,
        links=(("f", "frames", "copytree"),),
    ),
    Case(
        T,
        "--out and --video the same file",
        ("track", "{video}", "--out", "{o}/x", "--video", "{o}/x"),
        2,
        existing=("x",),
    ),
    Case(T, "--out is a folder", ("track", "{video}", "--out", "{o}"), 2),
    Case(T, "--out in a missing folder", ("track", "{video}", "--out", "{o}/no/such/p.jsonl"), 2),
    Case(
        T,
        "--video in a missing folder",
        ("track", "{video}", "--out", "{o}/p.jsonl", "--video", "{o}/no/a.mp4"),
        2,
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "--out under a file, not a folder",
        ("track", "{video}", "--out", "{o}/ro/p.jsonl"),
        2,
        links=(("ro", "", "file"),),
    ),
)
# track: calibration and glove
for name, exit_, why in (
    ("missing", 2, ""),
    ("cam_empty_yaml", 2, ""),
    ("cam_garbage_yaml", 2, ""),
    ("cam_nokeys_yaml", 2, ""),
    ("cam_txt", 2, ""),
    ("cam_mm_yaml", 2, CAMERA_OWNER),
    ("cam_negative_yaml", 2, ""),
    ("cam_pp_out_yaml", 2, CAMERA_OWNER),
    ("cam_size_yaml", 2, ""),
    ("cam_fisheye_yaml", 2, CAMERA_OWNER),
    ("cam_320_yaml", 0, ""),  # 320x240 of the same aspect: scaled to the 640x480 frames
):
    add(
        Case(
            T,
            f"--calibration {name}",
            ("track", "{video}", "--calibration", "{" + name + "}", "--out", "{o}/p.jsonl"),
            exit_,
            existing=("p.jsonl",),
            xfail=why,
        )
    )
for name, exit_, why in (
    ("missing", 2, ""),
    ("glove_empty_toml", 2, ""),
    ("glove_garbage_toml", 2, ""),
    ("glove_nohand_toml", 2, ""),
    ("glove_negative_toml", 2, ""),
    ("glove_string_toml", 2, ""),
    ("glove_huge_toml", 2, GLOVE_OWNER),
    ("glove_binary_toml", 2, ""),
    ("cam", 2, ""),
):
    add(
        Case(
            T,
            f"--glove {name}",
            ("track", "{video}", "--glove", "{" + name + "}", "--out", "{o}/p.jsonl"),
            exit_,
            existing=("p.jsonl",),
            xfail=why,
        )
    )

# render and demo
R = "render"
add(
    Case(
        R,
        "a short clip",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        0,
        check=_exists("r/video.mp4", "r/truth.jsonl", "r/frames/000001.png"),
    ),
    Case(
        R,
        "over an older, longer render",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        0,
        links=(("r", "clip", "copytree"),),
        check=_frames_are(2),
    ),
    Case(R, "--no-video", ("render", "open", "--frames", "2", "--no-video", "--out", "{o}/r"), 0),
    Case(R, "unknown motion", ("render", "wave", "--out", "{o}/r"), 2),
    Case(R, "--frames 0", ("render", "open", "--frames", "0", "--out", "{o}/r"), 2),
    Case(R, "--frames a word", ("render", "open", "--frames", "many", "--out", "{o}/r"), 2),
    Case(R, "--fps -30", ("render", "open", "--fps", "-30", "--out", "{o}/r"), 2),
    Case(R, "--distance-mm inf", ("render", "open", "--distance-mm", "inf", "--out", "{o}/r"), 2),
    Case(R, "--noise -1", ("render", "open", "--noise", "-1", "--out", "{o}/r"), 2),
    Case(
        R,
        "--out is a file",
        ("render", "open", "--frames", "2", "--out", "{o}/f"),
        2,
        existing=("f",),
    ),
    Case(
        R,
        "--out under a file, not a folder",
        ("render", "open", "--frames", "2", "--out", "{o}/ro/r"),
        2,
        links=(("ro", "", "file"),),
    ),
    Case(R, "no --out", ("render", "open"), 2),
    Case(
        R,
        "full disk (64 kB file limit)",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        2,
        how="fsize:65536",
        existing=("r/truth.jsonl", "r/video.mp4"),
    ),
    Case(
        R,
        "full disk (2 kB file limit)",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        2,
        how="fsize:2048",
        existing=("r/glove.toml",),
    ),
    Case(
        R,
        "full disk, in a process of its own",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        2,
        how="fsize-sub:200000",
        existing=("r/video.mp4",),
    ),
    Case(
        R,
        "Ctrl-C while rendering",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        130,
        how="ctrl-c:imageglove.bench:render_sequence",
        existing=("r/truth.jsonl",),
    ),
    Case(
        R,
        "stdout a closed pipe",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        141,
        how="pipe",
    ),
    Case("demo", "--frames 0", ("demo", "--frames", "0", "--out", "{o}/d"), 2),
    Case("demo", "--method unknown", ("demo", "--method", "x", "--out", "{o}/d"), 2),
    Case(
        "demo", "--out is a file", ("demo", "--frames", "2", "--out", "{o}/f"), 2, existing=("f",)
    ),
    Case(
        "demo",
        "full disk (64 kB file limit)",
        ("demo", "--frames", "2", "--out", "{o}/d"),
        2,
        how="fsize:65536",
        existing=("d/poses.jsonl", "d/annotated.mp4"),
    ),
)
# track: full disk, Ctrl-C, pipes
add(
    Case(
        T,
        "full disk under the pose stream",
        ("track", "{video}", "--out", "{o}/p.jsonl"),
        2,
        how="fsize:12000",
        existing=("p.jsonl",),
        streams=True,
    ),
    Case(
        T,
        "full disk under --video",
        ("track", "{video}", "--out", "{o}/p.jsonl", "--video", "{o}/a.mp4"),
        2,
        how="fsize:60000",
        existing=("a.mp4",),
        streams=True,
    ),
    Case(
        T,
        "full disk under --video, own process",
        ("track", "{video}", "--out", "{o}/p.jsonl", "--video", "{o}/a.mp4"),
        2,
        how="fsize-sub:60000",
        existing=("a.mp4",),
        streams=True,
    ),
    Case(
        T,
        "Ctrl-C before the first frame",
        ("track", "{video}", "--out", "{o}/p.jsonl"),
        130,
        how="ctrl-c:imageglove.camera:default_camera",
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "Ctrl-C in the middle (clean stop)",
        ("track", "{long}", "--out", "{o}/p.jsonl"),
        0,
        how="sigint",
    ),
    Case(
        T,
        "stdout a closed pipe",
        ("track", "{video}", "--out", "{o}/p.jsonl"),
        141,
        how="pipe",
        check=_poses_ok(CLIP_FRAMES),
    ),
)

# score
S = "score"
add(
    Case(S, "poses against their truth", ("score", "{poses}", "{truth}"), 0),
    Case(S, "--json", ("score", "{poses}", "{truth}", "--json"), 0),
    Case(S, "poses of another motion", ("score", "{poses}", "{truth_open}"), 2),
    Case(S, "truth at another frame rate", ("score", "{poses}", "{truth25}"), 2),
    Case(S, "poses as the truth", ("score", "{poses}", "{poses}"), 2),
    Case(
        S,
        "the first 3 frames only",
        ("score", "{short_jsonl}", "{truth}"),
        0,
        check=_says("scored the 3 frames"),
    ),
    Case(S, "a stream cut mid-line at the end", ("score", "{torn_end_jsonl}", "{truth}"), 0),
    Case(S, "poses missing", ("score", "{missing}", "{truth}"), 2),
    Case(S, "truth missing", ("score", "{poses}", "{missing}"), 2),
    Case(S, "poses empty", ("score", "{empty_jsonl}", "{truth}"), 2),
    Case(S, "poses not JSON", ("score", "{garbage_jsonl}", "{truth}"), 2),
    Case(S, "poses torn in the middle", ("score", "{torn_mid_jsonl}", "{truth}"), 2),
    Case(S, "poses of version 99", ("score", "{v99_jsonl}", "{truth}"), 2),
    Case(S, "a JSON list, not a pose", ("score", "{list_jsonl}", "{truth}"), 2),
    Case(S, "an unknown digit status", ("score", "{badstatus_jsonl}", "{truth}"), 2),
    Case(S, "poses in UTF-16", ("score", "{utf16_jsonl}", "{truth}"), 2),
    Case(S, "a video as the poses", ("score", "{video}", "{truth}"), 2),
    Case(S, "a folder as the poses", ("score", "{frames}", "{truth}"), 2),
    Case(S, "one argument only", ("score", "{poses}"), 2),
    Case(S, "stdout a closed pipe", ("score", "{poses}", "{truth}"), 141, how="pipe"),
)

# export-csv and export-bvh
for cmd, ext in (("export-csv", "csv"), ("export-bvh", "bvh")):
    out = "{o}/x." + ext
    add(
        Case(
            cmd,
            "a pose stream",
            (cmd, "{poses}", "--out", out),
            0,
            existing=(f"x.{ext}",),
            check=_exists(f"x.{ext}"),
        ),
        Case(
            cmd,
            "--out is the input",
            (cmd, "{o}/p.jsonl", "--out", "{o}/p.jsonl"),
            2,
            links=(("p.jsonl", "poses", "copy"),),
        ),
        Case(
            cmd,
            "--out a symlink to the input",
            (cmd, "{poses}", "--out", "{o}/l"),
            2,
            links=(("l", "poses", "sym"),),
        ),
        Case(
            cmd,
            "--out a hard link to the input",
            (cmd, "{o}/p.jsonl", "--out", "{o}/h"),
            2,
            links=(("p.jsonl", "poses", "copy"), ("h", "p.jsonl", "hard")),
        ),
        Case(cmd, "input missing", (cmd, "{missing}", "--out", out), 2, existing=(f"x.{ext}",)),
        Case(cmd, "input empty", (cmd, "{empty_jsonl}", "--out", out), 2, existing=(f"x.{ext}",)),
        Case(
            cmd, "input not JSON", (cmd, "{garbage_jsonl}", "--out", out), 2, existing=(f"x.{ext}",)
        ),
        Case(
            cmd,
            "input torn in the middle",
            (cmd, "{torn_mid_jsonl}", "--out", out),
            2,
            existing=(f"x.{ext}",),
        ),
        Case(cmd, "input a video", (cmd, "{video}", "--out", out), 2, existing=(f"x.{ext}",)),
        Case(cmd, "--out in a missing folder", (cmd, "{poses}", "--out", "{o}/no/x"), 2),
        Case(cmd, "--out is a folder", (cmd, "{poses}", "--out", "{o}"), 2),
        Case(
            cmd,
            "full disk (4 kB file limit)",
            (cmd, "{poses}", "--out", out),
            2,
            how="fsize:4096",
            existing=(f"x.{ext}",),
        ),
        Case(cmd, "stdout a closed pipe", (cmd, "{poses}", "--out", out), 141, how="pipe"),
    )
add(
    Case(
        "export-bvh",
        "--glove of another hand",
        ("export-bvh", "{poses}", "--glove", "{o}/left.toml", "--out", "{o}/x.bvh"),
        2,
        existing=("x.bvh",),
        links=(("left.toml", "", "left-glove"),),
    ),
    Case(
        "export-bvh",
        "--glove is the --out",
        ("export-bvh", "{poses}", "--glove", "{o}/g.toml", "--out", "{o}/g.toml"),
        2,
        links=(("g.toml", "glove", "copy"),),
    ),
    Case("export-bvh", "--fps 0", ("export-bvh", "{poses}", "--fps", "0", "--out", "{o}/x.bvh"), 2),
)

# glove
G = "glove"
add(
    Case(
        G,
        "init a left hand",
        ("glove", "init", "--hand", "left", "--out", "{o}/g.toml"),
        0,
        existing=("g.toml",),
        check=_exists("g.toml"),
    ),
    Case(G, "init without --hand", ("glove", "init", "--out", "{o}/g.toml"), 2),
    Case(
        G,
        "init --hand-length-mm 0",
        ("glove", "init", "--hand", "right", "--hand-length-mm", "0", "--out", "{o}/g.toml"),
        2,
    ),
    Case(
        G,
        "init --hand-length-mm nan",
        ("glove", "init", "--hand", "right", "--hand-length-mm", "nan", "--out", "{o}/g.toml"),
        2,
    ),
    Case(
        G,
        "init --marker-size-mm -40",
        ("glove", "init", "--hand", "right", "--marker-size-mm", "-40", "--out", "{o}/g.toml"),
        2,
    ),
    Case(
        G,
        "init an unknown marker dictionary",
        (
            "glove",
            "init",
            "--hand",
            "right",
            "--marker-dictionary",
            "DICT_9X9",
            "--out",
            "{o}/g.toml",
        ),
        2,
        existing=("g.toml",),
    ),
    Case(
        G,
        "init --marker-id 9999",
        ("glove", "init", "--hand", "right", "--marker-id", "9999", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(G, "init --out a folder", ("glove", "init", "--hand", "right", "--out", "{o}"), 2),
    Case(
        G,
        "init --out in a missing folder",
        ("glove", "init", "--hand", "right", "--out", "{o}/no/g.toml"),
        2,
    ),
    Case(
        G,
        "init, full disk (1 kB file limit)",
        ("glove", "init", "--hand", "right", "--out", "{o}/g.toml"),
        2,
        how="fsize:1024",
        existing=("g.toml",),
    ),
    Case(
        G,
        "init, stdout a closed pipe",
        ("glove", "init", "--hand", "right", "--out", "{o}/g.toml"),
        141,
        how="pipe",
    ),
    Case(G, "check a valid profile", ("glove", "check", "{glove}"), 0),
    Case(G, "check, stdout a closed pipe", ("glove", "check", "{glove}"), 141, how="pipe"),
)
for name, why in (
    ("missing", ""),
    ("glove_empty_toml", ""),
    ("glove_garbage_toml", ""),
    ("glove_nohand_toml", ""),
    ("glove_negative_toml", ""),
    ("glove_string_toml", ""),
    ("glove_huge_toml", GLOVE_OWNER),
    ("glove_binary_toml", ""),
    ("cam", ""),
    ("frames", ""),
):
    add(Case(G, f"check {name}", ("glove", "check", "{" + name + "}"), 2, xfail=why))

# calibrate camera
CC = "calibrate camera"
add(
    Case(
        CC,
        "8 board photos",
        ("calibrate", "camera", "{board}", "--out", "{o}/c.yaml"),
        0,
        existing=("c.yaml",),
        check=_exists("c.yaml"),
    ),
    Case(
        CC,
        "--out is one of the photos",
        ("calibrate", "camera", "{o}/b", "--out", "{o}/b/view03.png"),
        2,
        links=(("b", "board", "copytree"),),
    ),
    Case(
        CC,
        "--out a symlink to a photo",
        ("calibrate", "camera", "{board}", "--out", "{o}/l.png"),
        2,
        links=(("l.png", "board_one", "sym"),),
    ),
    Case(
        CC,
        "--out is a photo given by name",
        ("calibrate", "camera", "{o}/v.png", "{board}", "--out", "{o}/v.png"),
        2,
        links=(("v.png", "board_one", "copy"),),
    ),
    Case(
        CC,
        "photos without a board",
        ("calibrate", "camera", "{noboard}", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "one photo",
        ("calibrate", "camera", "{board_one}", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "an empty folder",
        ("calibrate", "camera", "{empty_dir}", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "a corrupt photo",
        ("calibrate", "camera", "{corrupt_mid}", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "photos missing",
        ("calibrate", "camera", "{missing}", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "a video as the photos",
        ("calibrate", "camera", "{video}", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(CC, "no photos and no camera", ("calibrate", "camera", "--out", "{o}/c.yaml"), 2),
    Case(
        CC,
        "photos and --camera",
        ("calibrate", "camera", "{board}", "--camera", "0", "--out", "{o}/c.yaml"),
        2,
    ),
    Case(
        CC,
        "--views without a camera",
        ("calibrate", "camera", "{board}", "--views", "5", "--out", "{o}/c.yaml"),
        2,
    ),
    Case(
        CC,
        "a board spec that is not one",
        ("calibrate", "camera", "{board}", "--board", "hexagon:3", "--out", "{o}/c.yaml"),
        2,
    ),
    Case(
        CC,
        "the wrong board size",
        (
            "calibrate",
            "camera",
            "{board}",
            "--board",
            "charuco:5x5:25:18:DICT_5X5_100",
            "--out",
            "{o}/c.yaml",
        ),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "an unknown --flag",
        ("calibrate", "camera", "{board}", "--flag", "magic", "--out", "{o}/c.yaml"),
        2,
    ),
    Case(
        CC,
        "--min-views 0",
        ("calibrate", "camera", "{board}", "--min-views", "0", "--out", "{o}/c.yaml"),
        2,
    ),
    Case(
        CC,
        "--min-views 50",
        ("calibrate", "camera", "{board}", "--min-views", "50", "--out", "{o}/c.yaml"),
        2,
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "--out in a missing folder",
        ("calibrate", "camera", "{board}", "--out", "{o}/no/c.yaml"),
        2,
    ),
    Case(
        CC,
        "full disk (200 byte file limit)",
        ("calibrate", "camera", "{board}", "--out", "{o}/c.yaml"),
        2,
        how="fsize:200",
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "full disk, in a process of its own",
        ("calibrate", "camera", "{board}", "--out", "{o}/c.yaml"),
        2,
        how="fsize-sub:200",
        existing=("c.yaml",),
    ),
)

# calibrate colors
CO = "calibrate colors"
add(
    Case(
        CO,
        "a video, --out a new profile",
        (
            "calibrate",
            "colors",
            "{video}",
            "--glove",
            "{glove}",
            "--out",
            "{o}/g.toml",
            "--frames",
            "3",
        ),
        0,
        existing=("g.toml",),
        check=_exists("g.toml"),
    ),
    Case(
        CO,
        "in place, keeping a .bak",
        ("calibrate", "colors", "{video}", "--glove", "{o}/g.toml", "--frames", "3"),
        0,
        links=(("g.toml", "glove", "copy"),),
        check=_exists("g.toml.bak"),
    ),
    Case(
        CO,
        "--out is the video",
        ("calibrate", "colors", "{o}/v.mp4", "--glove", "{glove}", "--out", "{o}/v.mp4"),
        2,
        links=(("v.mp4", "video", "copy"),),
    ),
    Case(
        CO,
        "--out is the calibration",
        (
            "calibrate",
            "colors",
            "{video}",
            "--glove",
            "{glove}",
            "--calibration",
            "{o}/c.yaml",
            "--out",
            "{o}/c.yaml",
        ),
        2,
        links=(("c.yaml", "cam", "copy"),),
    ),
    Case(
        CO,
        "--out a symlink to the video",
        ("calibrate", "colors", "{video}", "--glove", "{glove}", "--out", "{o}/l.mp4"),
        2,
        links=(("l.mp4", "video", "sym"),),
    ),
    Case(
        CO,
        "--out is an image given",
        ("calibrate", "colors", "{o}/i.png", "--glove", "{glove}", "--out", "{o}/i.png"),
        2,
        links=(("i.png", "image", "copy"),),
    ),
    Case(
        CO,
        "input missing",
        ("calibrate", "colors", "{missing}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "input not a video",
        ("calibrate", "colors", "{text_mp4}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "a damaged video (the frames it samples decode)",
        (
            "calibrate",
            "colors",
            "{damaged_mp4}",
            "--glove",
            "{glove}",
            "--out",
            "{o}/g.toml",
            "--frames",
            "3",
        ),
        0,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "input an empty folder",
        ("calibrate", "colors", "{empty_dir}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "frames without the marker",
        (
            "calibrate",
            "colors",
            "{noboard}/0.png",
            "--glove",
            "{glove}",
            "--calibration",
            "{cam_320_yaml}",
            "--out",
            "{o}/g.toml",
        ),
        2,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "--glove missing",
        ("calibrate", "colors", "{video}", "--glove", "{missing}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "--glove garbage",
        (
            "calibrate",
            "colors",
            "{video}",
            "--glove",
            "{glove_garbage_toml}",
            "--out",
            "{o}/g.toml",
        ),
        2,
        existing=("g.toml",),
    ),
    Case(
        CO,
        "--frames 0",
        ("calibrate", "colors", "{video}", "--glove", "{glove}", "--frames", "0"),
        2,
    ),
    Case(
        CO,
        "full disk (1 kB file limit)",
        (
            "calibrate",
            "colors",
            "{video}",
            "--glove",
            "{glove}",
            "--out",
            "{o}/g.toml",
            "--frames",
            "3",
        ),
        2,
        how="fsize:1024",
        existing=("g.toml",),
    ),
)

# calibrate hand
CH = "calibrate hand"
add(
    Case(
        CH,
        "--out is the recording",
        ("calibrate", "hand", "{o}/v.mp4", "--glove", "{glove}", "--out", "{o}/v.mp4"),
        2,
        links=(("v.mp4", "video", "copy"),),
    ),
    Case(
        CH,
        "--out a symlink to the calibration",
        (
            "calibrate",
            "hand",
            "{video}",
            "--glove",
            "{glove}",
            "--calibration",
            "{cam}",
            "--out",
            "{o}/l.yaml",
        ),
        2,
        links=(("l.yaml", "cam", "sym"),),
    ),
    Case(
        CH,
        "recording missing",
        ("calibrate", "hand", "{missing}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CH,
        "recording not a video",
        ("calibrate", "hand", "{text_mp4}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CH,
        "recording an empty folder",
        ("calibrate", "hand", "{empty_dir}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CH,
        "recording damaged in the middle",
        ("calibrate", "hand", "{damaged_mp4}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CH,
        "a recording too short to fit",
        ("calibrate", "hand", "{video}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(
        CH,
        "--glove garbage",
        ("calibrate", "hand", "{video}", "--glove", "{glove_garbage_toml}", "--out", "{o}/g.toml"),
        2,
        existing=("g.toml",),
    ),
    Case(CH, "no --out", ("calibrate", "hand", "{video}", "--glove", "{glove}"), 2),
    Case(
        CH,
        "--fps 0",
        (
            "calibrate",
            "hand",
            "{frames}",
            "--glove",
            "{glove}",
            "--fps",
            "0",
            "--out",
            "{o}/g.toml",
        ),
        2,
    ),
)

# kit
K = "kit"
add(
    Case(K, "a PDF", ("kit", "--out", "{o}/k.pdf"), 0, existing=("k.pdf",), check=_exists("k.pdf")),
    Case(K, "--out .txt", ("kit", "--out", "{o}/k.txt"), 2, existing=("k.txt",)),
    Case(K, "--paper a3", ("kit", "--paper", "a3", "--out", "{o}/k.pdf"), 2),
    Case(K, "--dpi 0", ("kit", "--dpi", "0", "--out", "{o}/k.png"), 2),
    Case(
        K,
        "--dpi 100000",
        ("kit", "--dpi", "100000", "--out", "{o}/k.png"),
        2,
        existing=("k-1.png",),
    ),
    Case(K, "--board nonsense", ("kit", "--board", "nonsense", "--out", "{o}/k.pdf"), 2),
    Case(
        K,
        "--glove garbage",
        ("kit", "--glove", "{glove_garbage_toml}", "--out", "{o}/k.pdf"),
        2,
        existing=("k.pdf",),
    ),
    Case(
        K,
        "--out is the --glove",
        ("kit", "--glove", "{o}/g.pdf", "--out", "{o}/g.pdf"),
        2,
        links=(("g.pdf", "glove", "copy"),),
    ),
    Case(K, "--out in a missing folder", ("kit", "--out", "{o}/no/k.pdf"), 2),
    Case(
        K,
        "full disk (8 kB file limit)",
        ("kit", "--out", "{o}/k.pdf"),
        2,
        how="fsize:8192",
        existing=("k.pdf",),
    ),
)

# doctor
D = "doctor"
add(
    Case(
        D,
        "a rendered clip",
        ("doctor", "{video}", "--calibration", "{cam}", "--glove", "{glove}"),
        0,
    ),
    Case(D, "input missing", ("doctor", "{missing}"), 2),
    Case(D, "input not a video", ("doctor", "{text_mp4}"), 2),
    Case(D, "input an empty folder", ("doctor", "{empty_dir}"), 2),
    Case(
        D, "--calibration garbage", ("doctor", "{video}", "--calibration", "{cam_garbage_yaml}"), 2
    ),
    Case(D, "--glove garbage", ("doctor", "{video}", "--glove", "{glove_garbage_toml}"), 2),
    Case(D, "--frames 0", ("doctor", "{video}", "--frames", "0"), 2),
    Case(D, "input and --camera", ("doctor", "{video}", "--camera", "0"), 2),
    Case(D, "--json, stdout a closed pipe", ("doctor", "{video}", "--json"), 141, how="pipe"),
)

# a camera that cannot be opened or is unplugged mid-run (a stand-in for cv2.VideoCapture)
add(
    Case(
        T,
        "--camera that cannot be opened",
        ("track", "--camera", "0", "--out", "{o}/p.jsonl"),
        2,
        how="camera:-1",
        existing=("p.jsonl",),
    ),
    Case(
        T,
        "--camera unplugged after 5 frames",
        ("track", "--camera", "0", "--out", "{o}/p.jsonl"),
        1,
        how="camera:5",
        existing=("p.jsonl",),
        streams=True,
        check=None,
    ),
    Case(
        T,
        "--camera that never sends a frame",
        ("track", "--camera", "0", "--out", "{o}/p.jsonl"),
        2,
        how="camera:0",
        existing=("p.jsonl",),
    ),
    Case(
        CC,
        "--camera that cannot be opened",
        ("calibrate", "camera", "--camera", "0", "--out", "{o}/c.yaml"),
        2,
        how="camera:-1",
        existing=("c.yaml",),
    ),
    Case(
        CC,
        "--camera unplugged after 3 frames",
        ("calibrate", "camera", "--camera", "0", "--out", "{o}/c.yaml"),
        2,
        how="camera:3",
        existing=("c.yaml",),
    ),
    Case(D, "--camera that cannot be opened", ("doctor", "--camera", "0"), 1, how="camera:-1"),
)
# Ctrl-C in the middle of the other commands, and stderr a closed pipe
add(
    Case(
        "export-csv",
        "Ctrl-C while writing",
        ("export-csv", "{poses}", "--out", "{o}/x.csv"),
        130,
        how="ctrl-c:imageglove.io.table:write_csv",
        existing=("x.csv",),
    ),
    Case(
        S,
        "Ctrl-C while scoring",
        ("score", "{poses}", "{truth}"),
        130,
        how="ctrl-c:imageglove.evaluation:score",
    ),
    Case(
        CC,
        "Ctrl-C while calibrating",
        ("calibrate", "camera", "{board}", "--out", "{o}/c.yaml"),
        130,
        how="ctrl-c:imageglove.cli.calibrate_camera:calibrate_images",
        existing=("c.yaml",),
    ),
    Case(
        CO,
        "Ctrl-C while learning",
        ("calibrate", "colors", "{video}", "--glove", "{glove}", "--out", "{o}/g.toml"),
        130,
        how="ctrl-c:imageglove.calibrate.colors:calibrate_colors",
        existing=("g.toml",),
    ),
    Case(
        K,
        "Ctrl-C while drawing",
        ("kit", "--out", "{o}/k.pdf"),
        130,
        how="ctrl-c:imageglove.kit:write_kit",
        existing=("k.pdf",),
    ),
    Case(
        R,
        "stderr a closed pipe (progress lines)",
        ("render", "open", "--frames", "2", "--out", "{o}/r"),
        141,
        how="pipe-err",
        existing=("r/truth.jsonl",),
    ),
    Case(
        T,
        "stderr a closed pipe, an error to report",
        ("track", "{missing}", "--out", "{o}/p.jsonl"),
        2,
        how="pipe-err",
        existing=("p.jsonl",),
    ),
    Case(
        "demo",
        "two frames per experiment",
        ("demo", "--frames", "2", "--out", "{o}/d"),
        0,
        check=_exists("d/poses.jsonl", "d/annotated.mp4"),
    ),
)

add(Case(D, "a video damaged in the frames it looks at", ("doctor", "{damaged_mp4}"), 2))

# view, bench, bench-latency, the program itself
add(
    Case("view", "poses missing", ("view", "{missing}"), 2),
    Case("view", "poses not JSON", ("view", "{garbage_jsonl}", "--port", "0"), 2),
    Case("view", "--port 70000", ("view", "{poses}", "--port", "70000"), 2),
    Case("view", "--speed 0", ("view", "{poses}", "--speed", "0"), 2),
    Case("view", "--glove garbage", ("view", "{poses}", "--glove", "{glove_garbage_toml}"), 2),
    Case("view", "play once", ("view", "{poses}", "--port", "0", "--once", "--speed", "20"), 0),
    Case("bench", "--frames 1", ("bench", "--frames", "1"), 2),
    Case("bench", "an unknown --method", ("bench", "--method", "x"), 2),
    Case("bench", "--frames and --quick", ("bench", "--frames", "3", "--quick"), 2),
    Case(
        "bench",
        "--json, stdout a closed pipe",
        ("bench", "--json", "--frames", "2", "--conditions", "--method", "thesis"),
        141,
        how="pipe",
    ),
    Case("bench-latency", "--seconds 0", ("bench-latency", "--seconds", "0"), 2),
    Case("bench-latency", "--fps -1", ("bench-latency", "--fps", "-1"), 2),
    Case(
        "bench-latency",
        "Ctrl-C stops it and its receivers",
        ("bench-latency", "--seconds", "120", "--recording-frames", "3"),
        130,
        how="sigint",
    ),
    Case("imageglove", "no command", (), 2),
    Case("imageglove", "an unknown command", ("fly",), 2),
    Case("imageglove", "--help, stdout a closed pipe", ("--help",), 0, how="pipe"),
    Case("imageglove", "--version", ("--version",), 0),
)

IDS = [f"{i + 1:03d}" for i in range(len(CASES))]
RESULTS: dict[str, str] = {}


# --------------------------------------------------------------------------- running a row


def _fill(text: str, kit: dict[str, Path], o: Path) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: str(o if m.group(1) == "o" else kit[m.group(1)]), text)


def _digest(path: Path) -> dict[str, str]:
    """Hashes of a file, or of every file under a folder."""
    if path.is_dir():
        out: dict[str, str] = {}
        for f in sorted(path.rglob("*")):
            if f.is_file() and not f.is_symlink():
                out |= _digest(f)
        return out
    if path.is_file():
        return {str(path): hashlib.sha256(path.read_bytes()).hexdigest()}
    return {}


def _setup(case: Case, kit: dict[str, Path], o: Path) -> list[Path]:
    """Make the row's links and existing outputs; returns the inputs to watch."""
    watch: list[Path] = []
    for name, target, kind in case.links:
        dest = o / name
        if kind == "file":
            dest.write_bytes(SENTINEL)
            watch.append(dest)
            continue
        if kind == "left-glove":
            assert main(["glove", "init", "--hand", "left", "--out", str(dest)]) == 0
            watch.append(dest)
            continue
        src = kit[target] if target in kit else o / target
        if kind == "sym":
            dest.symlink_to(src)
        elif kind == "hard":
            os.link(src, dest)
        elif kind == "copy":
            shutil.copyfile(src, dest)
        elif kind == "copytree":
            shutil.copytree(src, dest)
        # a copy the row overwrites on success is an output; on failure, an input
        watch += [src] + ([dest] if case.exit != 0 else [])
    for name in case.existing:
        (o / name).parent.mkdir(parents=True, exist_ok=True)
        (o / name).write_bytes(SENTINEL)
    for arg in case.args:
        if "{" in arg and "{o}" not in arg:
            watch.append(Path(_fill(arg, kit, o)))
    return watch


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _subprocess(case: Case, argv: list[str], o: Path) -> tuple[int, str, str]:
    cmd = [sys.executable, "-m", "imageglove.cli", *argv]
    if case.how == "pipe":
        r, w = os.pipe()
        os.close(r)  # nobody reads: the first write meets a closed pipe
        try:
            p = subprocess.run(cmd, stdout=w, stderr=subprocess.PIPE, env=_env(), timeout=300)
        finally:
            os.close(w)
        return p.returncode, "", p.stderr.decode()
    if case.how == "pipe-err":
        r, w = os.pipe()
        os.close(r)
        try:
            p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=w, env=_env(), timeout=300)
        finally:
            os.close(w)
        # nothing can be read from a closed stderr: what matters is the exit code, the
        # files, and that no traceback reached stdout
        return p.returncode, p.stdout.decode(), "imageglove: (stderr closed)"
    if case.how.startswith("fsize-sub:"):
        limit = int(case.how.split(":")[1])

        def limit_files() -> None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        p = subprocess.run(
            cmd, capture_output=True, preexec_fn=limit_files, env=_env(), timeout=300
        )
        return p.returncode, p.stdout.decode(), p.stderr.decode()
    assert case.how == "sigint"
    # Ctrl-C reaches the whole process group: a session of its own, signalled as one
    # as from a terminal: Ctrl-C delivered, even when this test runs where SIGINT is
    # ignored (a background job), which its children would otherwise inherit
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_env(),
        start_new_session=True,
        preexec_fn=_default_sigint,
    )
    try:
        out_file = o / "p.jsonl"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if "--out" in argv and out_file.exists() and out_file.read_bytes().count(b"\n") >= 3:
                break
            if "--out" not in argv and _children(proc.pid):
                time.sleep(1.0)  # the receivers are up; the bench is under way
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
    time.sleep(0.5)
    left = [pid for pid in _session(proc.pid) if _alive(pid)]
    assert not left, f"processes left running after Ctrl-C: {left}"
    return proc.returncode, out.decode(), err.decode()


def _children(pid: int) -> list[int]:
    p = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(x) for x in p.stdout.split()]


def _session(sid: int) -> list[int]:
    p = subprocess.run(["pgrep", "-s", str(sid)], capture_output=True, text=True)
    return [int(x) for x in p.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


class _Camera:
    """Called like ``cv2.VideoCapture``: the clip's frames at 60 fps; ``frames`` < 0 never
    opens, otherwise it unplugs after ``frames`` frames."""

    def __init__(self, images: list[np.ndarray], frames: int) -> None:
        self.images, self.frames, self.given = images, frames, 0

    def __call__(self, *_: object) -> _Camera:
        return self

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self.frames >= 0 and self.given <= self.frames

    def set(self, *_: object) -> bool:
        return True

    def get(self, prop: int) -> float:
        return {cv2.CAP_PROP_FRAME_WIDTH: 640.0, cv2.CAP_PROP_FRAME_HEIGHT: 480.0}.get(
            prop, 60.0 if prop == cv2.CAP_PROP_FPS else 0.0
        )

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self.frames < 0 or self.given >= self.frames:
            self.given = self.frames + 1
            return False, None
        time.sleep(1 / 60)
        self.given += 1
        return True, self.images[(self.given - 1) % len(self.images)].copy()

    def grab(self) -> bool:
        return self.read()[0]

    def release(self) -> None:
        pass

    def getBackendName(self) -> str:  # noqa: N802 - OpenCV's name
        return "FAKE"


def _inprocess(
    case: Case,
    argv: list[str],
    capsys: pytest.CaptureFixture[str],
    mp: pytest.MonkeyPatch,
    kit: dict[str, Path],
) -> tuple[int, str, str]:
    if case.how.startswith("camera:"):
        import functools

        from imageglove.io import webcam

        images = [cv2.imread(str(f)) for f in sorted(kit["frames"].glob("*.png"))]
        fake = _Camera(images, int(case.how.split(":")[1]))
        mp.setattr(cv2, "VideoCapture", fake)
        mp.setattr(
            webcam, "open_webcam", functools.partial(webcam.open_webcam, capture_factory=fake)
        )
    if case.how.startswith("ctrl-c:"):
        _, module, attr = case.how.split(":")

        def interrupted(*_: object, **__: object) -> None:
            raise KeyboardInterrupt

        mp.setattr(f"{module}.{attr}", interrupted)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    try:
        if case.how.startswith("fsize:"):
            resource.setrlimit(resource.RLIMIT_FSIZE, (int(case.how.split(":")[1]), hard))
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --version, usage errors
            code = int(exc.code or 0) if not isinstance(exc.code, str) else 2
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    out, err = capsys.readouterr()
    return code, out, err


_PROGRESS = re.compile(r"^(.*: \d+/\d+|.*\[[# ]*\] \d+/\d+.*)$")


def _message_lines(err: str) -> list[str]:
    """stderr without progress lines."""
    return [
        ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and not _PROGRESS.match(ln)
    ]


def _one_line(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ").strip()


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    [pytest.param(c, id=f"{i}-{c.command}-{c.situation}") for i, c in zip(IDS, CASES, strict=True)],
)
def test_row(
    case: Case,
    kit: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    o = tmp_path / "row"
    o.mkdir()
    watch = _setup(case, kit, o)
    before = {k: v for p in watch for k, v in _digest(p).items()}
    existing = {n: (o / n).read_bytes() for n in case.existing}
    argv = [_fill(a, kit, o) for a in case.args]
    try:
        if case.how == "inproc" or case.how.startswith(("fsize:", "ctrl-c:", "camera:")):
            code, out, err = _inprocess(case, argv, capsys, monkeypatch, kit)
        else:
            code, out, err = _subprocess(case, argv, o)
    finally:
        for p in o.rglob("*"):
            if p.is_dir() and not p.is_symlink():
                p.chmod(0o755)
        o.chmod(0o755)
    key = IDS[CASES.index(case)]
    lines = _message_lines(err)
    ours = [ln for ln in lines if ln.startswith("imageglove")] or lines
    said = ours[0] if ours and code != 0 else (out.strip().splitlines() or ["(no output)"])[0]
    # the same words on every machine: no temporary folders, no timings
    said = said.replace(f"{o}/", "").replace(f"{kit['root']}/", "").replace(str(o), ".")
    RESULTS[key] = _one_line(re.sub(r"\d+\.\d+ ms", "… ms", said))
    try:
        assert "Traceback" not in out + err, err
        assert code == case.exit, f"exit {code}, expected {case.exit}: {err.strip()}"
        if code == 2 or code == 130:
            errors = [
                ln
                for ln in lines
                if ln.startswith("imageglove")
                and not ln.startswith(("imageglove: note", "imageglove: warning"))
            ]
            assert len(errors) == 1, f"expected one line on stderr, got: {lines}"
        if code == 141 or case.how == "pipe":
            assert "BrokenPipe" not in err and "Exception ignored" not in err, err
        after = {k: v for p in watch for k, v in _digest(p).items()}
        assert after == before, "an input changed"
        if code != 0:
            for n, data in existing.items():
                if case.streams and n.endswith(".jsonl"):
                    continue
                assert (o / n).read_bytes() == data, f"{n} changed by a failed run"
        if case.streams and (o / "p.jsonl").exists() and (o / "p.jsonl").read_bytes() != SENTINEL:
            list(read_poses(o / "p.jsonl"))  # what was streamed is a valid stream
        assert PARTIAL_PREFIX not in out + err, "a message names a temporary file"
        partial = [str(p) for p in o.rglob(PARTIAL_PREFIX + "*")]
        partial += [str(p) for p in kit["root"].rglob(PARTIAL_PREFIX + "*")]
        assert not partial, f"left behind: {partial}"
        if case.check is not None and code == 0:
            case.check(o, out, err)
    except AssertionError:
        if case.xfail:
            RESULTS[key] = "xfail: " + case.xfail
            pytest.xfail(case.xfail)
        raise


# --------------------------------------------------------------------------- the helpers


def test_atomic_output_keeps_the_old_file_on_failure_and_its_mode(tmp_path: Path) -> None:
    from imageglove.errors import InputError
    from imageglove.io.outputs import atomic_output

    target = tmp_path / "x.txt"
    target.write_text("old")
    target.chmod(0o640)
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert target.read_text() == "old"
    with pytest.raises(InputError, match=r"x\.txt: broken"), atomic_output(target) as tmp:
        raise InputError(f"{tmp}: broken")  # the message names the user's file
    with atomic_output(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new" and (target.stat().st_mode & 0o777) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_atomic_output_through_a_symlink_replaces_the_file_it_names(tmp_path: Path) -> None:
    from imageglove.io.outputs import atomic_output

    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with atomic_output(link) as tmp:
        tmp.write_text("new")
    assert link.is_symlink() and real.read_text() == "new"


def test_refuse_overwriting_inputs_sees_through_links(tmp_path: Path) -> None:
    from imageglove.errors import InputError
    from imageglove.io.outputs import refuse_overwriting_inputs

    src = tmp_path / "in.mp4"
    src.write_bytes(b"video")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sym").symlink_to(src)
    os.link(src, tmp_path / "hard")
    for out in ("in.mp4", "sym", "hard", "sub/../in.mp4"):
        with pytest.raises(InputError, match="would destroy the input"):
            refuse_overwriting_inputs([("--out", tmp_path / out)], [src])
    refuse_overwriting_inputs([("--out", tmp_path / "new.jsonl")], [src, None])
    with pytest.raises(InputError, match="name the same file"):
        refuse_overwriting_inputs([("--out", tmp_path / "a"), ("--video", tmp_path / "a")], [])


# --------------------------------------------------------------------------- the document


def _expected(case: Case) -> str:
    return {0: "0 ok", 1: "1 failed", 2: "2 error", 130: "130 interrupted", 141: "141 closed pipe"}[
        case.exit
    ]


def _how(case: Case) -> str:
    if case.how.startswith("fsize"):
        return (
            "RLIMIT_FSIZE "
            + case.how.split(":")[1]
            + " B"
            + (", own process" if case.how.startswith("fsize-sub") else "")
        )
    if case.how.startswith("camera:"):
        n = int(case.how.split(":")[1])
        return "no camera" if n < 0 else f"a camera that unplugs after {n} frames"
    return {
        "inproc": "",
        "pipe": "stdout closed",
        "pipe-err": "stderr closed",
        "sigint": "SIGINT to the group",
    }.get(case.how, "Ctrl-C (KeyboardInterrupt)" if case.how.startswith("ctrl-c") else case.how)


def _static_row(i: str, c: Case) -> str:
    args = " ".join(a.replace("{o}/", "").replace("{", "").replace("}", "") for a in c.args)
    cells = [i, c.command, _one_line(c.situation), f"`{_one_line(args)}`", _how(c), _expected(c)]
    return "| " + " | ".join(cells) + " |"


HEADER = """# Robustness: the catalogue of bad inputs

Generated by `tests/test_robustness.py` (`IMAGEGLOVE_WRITE_ROBUSTNESS=1 .venv/bin/python -m
pytest tests/test_robustness.py`); do not edit by hand. Every row runs the command on tiny
inputs (a {frames}-frame rendered clip, its camera file, glove profile, truth and poses, and
damaged, truncated, empty and wrong versions of each) and passes only when:

- the exit code is the expected one: 0 success, 2 bad input, 130 Ctrl-C, 141 stdout a
  closed pipe (`imageglove ... | head`);
- an error is one line on stderr (progress lines aside), and nothing prints a traceback or
  Python's "Exception ignored ... BrokenPipeError";
- every input is byte for byte as it was (hashed before and after), through links too;
- an output that existed before a failed run is byte for byte as it was, except a pose
  stream (`--out poses.jsonl`) that a failure in the middle of a run leaves as the valid
  stream of the frames read (it is streamed live: kill -9 leaves every frame but at most
  the last); no half-written file (`.imageglove-partial-*`) is left behind. (Only a
  process killed outright, kill -9 or a power cut, can leave such a hidden folder beside
  its output: delete it.)

Full disks are a file-size limit (`RLIMIT_FSIZE`) in the test's process or in one of the
command's own; Ctrl-C is a KeyboardInterrupt raised where the row says, or SIGINT sent to a
running command's process group. Rows marked xfail belong to another engineer's area
(camera files, glove profiles) and say so.

{count} rows.

| # | command | situation | arguments | how | expected exit | what it said |
|---|---|---|---|---|---|---|
"""


def _document(results: dict[str, str]) -> str:
    rows = [_static_row(i, c) + f" {results.get(i, '')} |" for i, c in zip(IDS, CASES, strict=True)]
    return HEADER.format(frames=CLIP_FRAMES, count=len(CASES)) + "\n".join(rows) + "\n"


def test_catalogue_is_large_and_distinct() -> None:
    assert len(CASES) >= 150
    keys = [(c.command, c.situation) for c in CASES]
    assert len(set(keys)) == len(keys), "two rows with one name"
    commands = {c.command for c in CASES}
    for name in (
        "demo",
        "render",
        "score",
        "bench",
        "glove",
        "track",
        "export-bvh",
        "export-csv",
        "bench-latency",
        "view",
        "kit",
        "calibrate camera",
        "calibrate colors",
        "calibrate hand",
        "doctor",
    ):
        assert name in commands, name


def test_document_lists_every_row() -> None:
    """docs/robustness.md holds one row per case, as the catalogue names it (its last
    column, what each command said, is written by a run with IMAGEGLOVE_WRITE_ROBUSTNESS)."""
    if os.environ.get(WRITE_ENV):
        pytest.skip("the document is being rewritten (test_write_document)")
    text = DOC.read_text(encoding="utf-8")
    table = [ln for ln in text.splitlines() if re.match(r"^\| \d{3} \|", ln)]
    ours = [_static_row(i, c) for i, c in zip(IDS, CASES, strict=True)]
    assert [ln[: len(s)] for ln, s in zip(table, ours, strict=False)] == ours, (
        f"docs/robustness.md is out of date: run {WRITE_ENV}=1 pytest tests/test_robustness.py"
    )
    assert len(table) == len(ours)


@pytest.mark.slow
def test_write_document() -> None:
    """With IMAGEGLOVE_WRITE_ROBUSTNESS=1, after every row has run: rewrite the document."""
    if not os.environ.get(WRITE_ENV):
        pytest.skip(f"set {WRITE_ENV}=1 to rewrite docs/robustness.md")
    missing = [i for i in IDS if i not in RESULTS]
    assert not missing, f"rows not run in this session: {missing[:10]}"
    DOC.write_text(_document(RESULTS), encoding="utf-8")
    json.dumps(RESULTS)
