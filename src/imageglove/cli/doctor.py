"""``imageglove doctor``: check a whole set-up and say what to fix.

Exit codes: 0 when every check is OK or WARN, 1 when any check FAILs, 2 when the doctor
cannot start (a missing or corrupt camera file, glove profile, image or video).
docs/doctor.md lists every check.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path
from typing import Any

from imageglove.cli.common import camera_device, positive_float, positive_int
from imageglove.errors import InputError

#: Frames looked at in a video or folder, and grabbed from a live camera, by default.
DEFAULT_FRAMES = 30
#: Frames a live camera is read and dropped before looking (auto-exposure settles).
LIVE_WARMUP_FRAMES = 10


def register(sub: Any) -> None:
    p = sub.add_parser(
        "doctor",
        help="check a whole set-up and say what to fix",
        description="Check the camera file, the glove profile and a recorded or live view "
        "of the gloved hand: the marker, the caps, the lighting. Exit 0: no FAIL (warnings "
        "allowed); 1: something FAILs; 2: a file cannot be read. See docs/doctor.md.",
    )
    p.add_argument(
        "input",
        type=Path,
        nargs="?",
        help="an image, a video file or a folder of images of the gloved hand",
    )
    p.add_argument(
        "--calibration",
        type=Path,
        metavar="FILE",
        help="OpenCV camera calibration file (YAML, from 'imageglove calibrate "
        "camera'; default: an uncalibrated webcam at the frames' size)",
    )
    p.add_argument(
        "--glove", type=Path, help="glove profile TOML (default: a right hand of 185 mm)"
    )
    p.add_argument(
        "--camera",
        type=camera_device,
        metavar="N|DEVICE",
        help="look through this live camera (index or device path) instead",
    )
    p.add_argument(
        "--frames",
        type=positive_int,
        default=DEFAULT_FRAMES,
        help=f"frames to look at in a video, folder or live camera (default {DEFAULT_FRAMES})",
    )
    p.add_argument(
        "--fps",
        type=positive_float,
        default=30.0,
        help="frame rate of an image folder (its timestamps are not measured)",
    )
    p.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    p.set_defaults(handler=run)


def _read_input(path: Path, frames: int, fps: float) -> tuple[list[Any], bool]:
    """The first ``frames`` frames of an image, folder or video, and whether their
    timestamps were measured (a video's) rather than nominal."""
    from imageglove.io.sources import (
        IMAGE_SUFFIXES,
        Frame,
        damage_message,
        iter_frames,
        read_image,
    )

    if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES:
        return [Frame(0, 0.0, read_image(path))], False
    damaged: list[int] = []
    out = list(itertools.islice(iter_frames(path, fps=fps, damaged=damaged), frames))
    if damaged:  # frames in the stretch looked at that do not decode
        raise InputError(damage_message(path, damaged, 0))
    return out, not path.is_dir()


def grab_live(index: int | str, frames: int) -> tuple[list[Any], str | None]:
    """Up to ``frames`` frames from camera ``index`` with capture-clock timestamps, or no
    frames and why."""
    import cv2

    from imageglove.io.sources import Frame
    from imageglove.io.webcam import capture_target

    # OpenCV logs its own lines when a device is absent; the doctor says it in one.
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        target, api = capture_target(index)
        cap = cv2.VideoCapture(target, api)
        try:
            if not cap.isOpened():
                return [], "OpenCV cannot open it"
            for _ in range(LIVE_WARMUP_FRAMES):
                cap.read()
            out = []
            t0 = time.perf_counter()
            for k in range(frames):
                ok, image = cap.read()
                if not ok or image is None:
                    break
                out.append(Frame(k, time.perf_counter() - t0, image))
            if not out:
                return [], "it opens but gives no frame"
            return out, None
        finally:
            cap.release()
    finally:
        cv2.utils.logging.setLogLevel(level)


def run(a: argparse.Namespace) -> int:
    from imageglove.camera import load_camera
    from imageglove.doctor import camera_unavailable, diagnose
    from imageglove.glove import load_glove

    if a.input is not None and a.camera is not None:
        raise InputError("give either INPUT or --camera N, not both")
    if a.fps <= 0:
        raise InputError(f"--fps must be positive, got {a.fps}")
    camera = load_camera(a.calibration) if a.calibration is not None else None
    glove = load_glove(a.glove) if a.glove is not None else None
    source_checks = []
    measured = False
    where = "frame"
    frames: list[Any] = []
    if a.camera is not None:
        where = f"camera {a.camera}"
        frames, problem = grab_live(a.camera, a.frames)
        measured = True
        if problem is not None:
            source_checks.append(camera_unavailable(a.camera, problem))
    elif a.input is not None:
        where = a.input.name or str(a.input)
        frames, measured = _read_input(a.input, a.frames, a.fps)
    diagnosis = diagnose(
        frames,
        camera=camera,
        glove=glove,
        camera_source=None if a.calibration is None else str(a.calibration),
        glove_source=None if a.glove is None else str(a.glove),
        where=where,
        timestamps_measured=measured,
        source_checks=source_checks,
    )
    if a.json:
        print(json.dumps(diagnosis.as_dict(), indent=2, allow_nan=False))
    else:
        print("\n".join(diagnosis.lines()))
    return diagnosis.exit_code
