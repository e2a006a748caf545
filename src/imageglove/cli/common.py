"""What every command shares: one-line argument errors, value types, a progress line."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any, NoReturn

EXIT_INPUT = 2


def method_choices() -> list[str]:
    """``--method`` values: the registered estimators (``estimators.ESTIMATORS``), the
    default (``full``) last."""
    from imageglove.estimators import method_names

    return method_names()


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, not a usage dump
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class Progress:
    """A one-line progress bar on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, label: str) -> None:
        self.total, self.label, self.done = max(total, 1), label, 0
        self.tty = sys.stderr.isatty()
        self._last_decile = -1
        self._t0 = time.perf_counter()

    def __call__(self, *_: object) -> None:
        self.done += 1
        frac = min(self.done / self.total, 1.0)
        if self.tty:
            bar = "#" * int(frac * 30)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total}")
            if self.done >= self.total:
                sys.stderr.write(f"  {time.perf_counter() - self._t0:.1f}s\n")
            sys.stderr.flush()
        elif int(frac * 10) != self._last_decile:
            self._last_decile = int(frac * 10)
            sys.stderr.write(f"{self.label}: {self.done}/{self.total}\n")


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return v


def positive_float(text: str) -> float:
    v = finite_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def nonneg_float(text: str) -> float:
    v = finite_float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be zero or more, got {text}")
    return v


# --------------------------------------------------------------------------- the camera
# Two different things are called "camera" on a command line: the device frames come from
# (``--camera 0``, ``--camera /dev/video2``) and the file that describes its lens
# (``--calibration camera.yaml``). Every command uses these two flags for them.

CALIBRATION_SUFFIXES = (".yaml", ".yml", ".xml", ".json")
CALIBRATION_HELP = (
    "OpenCV camera calibration file (YAML, from 'imageglove calibrate camera'; "
    "default: an uncalibrated webcam)"
)


def camera_device(text: str) -> int | str:
    """``--camera``: a camera index (0, 1, …) or a device path (/dev/video0)."""
    t = text.strip()
    if t.lower().endswith(CALIBRATION_SUFFIXES):
        raise argparse.ArgumentTypeError(
            f"{text!r} looks like a calibration file; --camera names the live camera (an "
            f"index such as 0 or a device such as /dev/video0); pass the file as "
            f"--calibration {text}"
        )
    from imageglove.errors import InputError
    from imageglove.io.webcam import parse_device

    try:
        return parse_device(t)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _calibration_moved(text: str) -> str:
    raise argparse.ArgumentTypeError(
        f"this command reads no live camera; pass the calibration file as --calibration {text}"
    )


def add_calibration_arg(p: argparse.ArgumentParser, *, live_camera: bool = False) -> None:
    """``--calibration FILE``; and, for a command that reads no live camera, a hidden
    ``--camera`` that says where the calibration file goes instead."""
    p.add_argument("--calibration", type=Path, metavar="FILE", help=CALIBRATION_HELP)
    if not live_camera:
        p.add_argument("--camera", type=_calibration_moved, help=argparse.SUPPRESS)


def port_number(text: str) -> int:
    """A TCP/UDP port, 1–65535, or 0 for any free one (printed when the server starts)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0-65535 (0: any free port), got {v}")
    return v


# --------------------------------------------------------------------------- files written


def save_camera_checked(camera: Any, path: Path) -> None:
    """Write a camera file and read it back: OpenCV's FileStorage reports no error when the
    disk is full, so a file that does not read back is reported as not written.

    Raises
    ------
    InputError
        The file cannot be written, or what reached it does not read back.
    """
    from imageglove.camera import save_camera

    save_camera(camera, path)
    check_camera_file(path, camera)


def check_camera_file(path: Path, camera: Any) -> None:
    """Raise InputError unless ``path`` reads back as a camera of ``camera``'s size."""
    from imageglove.camera import load_camera
    from imageglove.errors import InputError

    try:
        back = load_camera(path)
    except InputError:
        back = None
    if back is None or (back.width, back.height) != (camera.width, camera.height):
        raise InputError(f"{path}: the camera file was not written whole: is the disk full?")
