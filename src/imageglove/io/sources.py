"""Frame sources: a video file or a folder of images, with timestamps."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from imageglove.errors import InputError

# FFmpeg's own log lines ("moov atom not found") would follow our one-line error; OpenCV
# reads this when it first opens a video, so it must be set before that.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Frame:
    """``image_bgr`` (H, W, 3) uint8; ``timestamp_s`` from the source; ``index`` from 0;
    ``arrival_s`` the ``time.perf_counter()`` when a live frame arrived (NaN for files)."""

    index: int
    timestamp_s: float
    image_bgr: np.ndarray
    arrival_s: float = math.nan


def _natural_key(path: Path) -> tuple[list[str | int], str]:
    """Digits compare as numbers: ``frame_2`` before ``frame_10`` (ffmpeg's ``%d``)."""
    parts: list[str | int] = [int(t) if t.isdecimal() else t for t in re.split(r"(\d+)", path.name)]
    return parts, path.name


def image_files(folder: Path) -> list[Path]:
    """The folder's images in name order, numbers in names compared as numbers."""
    files = sorted(
        (p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key
    )
    if not files:
        raise InputError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    return files


def read_image(path: Path) -> np.ndarray:
    """A BGR image, or an InputError naming the file when it is missing or corrupt."""
    data = np.fromfile(path, dtype=np.uint8) if path.is_file() else None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data is not None and data.size else None
    if image is None:
        raise InputError(f"{path}: not a readable image (missing, empty or corrupt)")
    return image


#: Failed reads in a row after which the rest of a video counts as missing (a truncated
#: file fails every read; a damaged stretch in the middle is shorter).
MAX_FAILED_READS = 30


def frame_ranges(frames: list[int]) -> str:
    """``[3, 4, 5, 9]`` as ``"3-5, 9"``."""
    runs: list[list[int]] = []
    for k in frames:
        if runs and k == runs[-1][1] + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def damage_message(path: Path, damaged: list[int], total: int) -> str:
    """One line: which of a video's frames could not be decoded."""
    n = len(damaged)
    of = f" of its {total}" if total else ""
    return (
        f"{path}: {n}{of} frame{'s' if n != 1 or total else ''} could not be decoded (frame"
        f"{'s' if n != 1 else ''} {frame_ranges(damaged)}): the file is damaged; "
        "re-record or re-encode it (e.g. ffmpeg -i IN -c:v libx264 OUT.mp4)"
    )


def iter_frames(
    source: str | Path, *, fps: float = 30.0, damaged: list[int] | None = None
) -> Generator[Frame, None, None]:
    """Frames from a video file or an image folder.

    A folder's images are read in name order (``image_files``) with timestamps
    ``index / fps``; a video's timestamps come from its container (falling back to
    ``index / fps``), and each frame's ``index`` is its number in the container, so a
    frame that cannot be decoded leaves a gap.

    Parameters
    ----------
    damaged : when given, the numbers of a video's frames that cannot be decoded (the
        container lists them, the decoder fails) are appended to it and the frames are
        skipped; when None, such frames raise InputError once the rest has been read.

    Raises
    ------
    InputError
        The path is missing, the video cannot be opened, or an image is corrupt (frames
        before it have already been yielded); without ``damaged``, a video with frames
        that cannot be decoded.
    """
    path = Path(source)
    if not path.exists():
        raise InputError(f"{path}: no such video file or image folder")
    if fps <= 0:
        raise InputError(f"--fps must be positive, got {fps}")
    if path.is_dir():
        for i, f in enumerate(image_files(path)):
            yield Frame(i, i / fps, read_image(f))
        return
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: cannot open this video (unknown format or corrupt file)")
    lost: list[int] = []
    try:
        native = cap.get(cv2.CAP_PROP_FPS)
        rate = native if native and np.isfinite(native) and native > 0 else fps
        listed = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        total = int(listed) if listed and np.isfinite(listed) and listed > 0 else 0
        i = decoded = failed_in_a_row = 0
        while True:
            ok, image = cap.read()
            if not ok:
                if i >= total:
                    break
                # the container lists this frame but it does not decode: skip it, and
                # after many failures in a row count the rest as missing
                failed_in_a_row += 1
                if failed_in_a_row > MAX_FAILED_READS:
                    lost += range(i, total)
                    break
                lost.append(i)
                i += 1
                continue
            failed_in_a_row = 0
            msec = cap.get(cv2.CAP_PROP_POS_MSEC)
            ts = msec / 1e3 if msec and msec > 0 else i / rate
            yield Frame(i, ts, image)
            i += 1
            decoded += 1
        if decoded == 0:
            raise InputError(f"{path}: the video holds no readable frame")
    finally:
        cap.release()
    if lost:
        if damaged is None:
            raise InputError(damage_message(path, lost, total))
        damaged += lost


def first_frame_size(source: str | Path, *, fps: float = 30.0) -> tuple[int, int]:
    """(width, height) in pixels of the first frame of a video file or image folder.

    Raises
    ------
    InputError
        As ``iter_frames``, for a source with no readable first frame.
    """
    frames = iter_frames(source, fps=fps)
    try:
        first = next(frames)
    finally:
        frames.close()
    height, width = first.image_bgr.shape[:2]
    return width, height
