"""The pose stream: JSON Lines, one versioned object per frame (docs/formats.md).

Written by ``track``, ``demo`` and ``render`` (the ground truth, with a ``truth`` member),
read by ``score``. Every line is flushed as it is written, so a run that stops early leaves
a valid file up to its last whole frame; the reader ignores a torn last line.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from imageglove.errors import InputError
from imageglove.hand import DIGITS, JOINT_NAMES

FORMAT_NAME = "imageglove-poses"
FORMAT_VERSION = 1

PALM_STATUSES = ("measured", "predicted", "lost")
DIGIT_STATUSES = ("seen", "predicted", "lost", "fixed")
#: statuses of earlier versions, read as today's
OLD_DIGIT_STATUSES = {"tracked": "seen"}


def _list(a: np.ndarray | None, digits: int = 4) -> list | None:
    if a is None:
        return None
    arr = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        return None
    return np.round(arr, digits).tolist()


def pose_record(
    *,
    frame_index: int,
    timestamp_s: float,
    palm_status: str,
    T_camera_palm: np.ndarray | None,
    digit_statuses: Sequence[str],
    confidences: Sequence[float],
    tips_px: np.ndarray,
    tips_camera: np.ndarray,
    angles_rad: np.ndarray,
    marker_error_px: float = math.nan,
    palm_source: str | None = None,
    timings_ms: dict[str, float] | None = None,
    truth: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One frame as the stream's JSON object.

    ``tips_px`` (5, 2) pixels; ``tips_camera`` (5, 3) mm camera frame; ``angles_rad`` (5, 4)
    radians chain order (written in degrees, by joint name); NaN entries are written null.
    """
    digits: dict[str, Any] = {}
    deg = np.degrees(np.asarray(angles_rad, dtype=np.float64))
    for i, name in enumerate(DIGITS):
        digits[name] = {
            "status": str(digit_statuses[i]),
            "confidence": round(float(confidences[i]), 4),
            "tip_px": _list(tips_px[i], 3),
            "tip_camera_mm": _list(tips_camera[i], 3),
            "joints_deg": {j: round(float(deg[i, k]), 3) for k, j in enumerate(JOINT_NAMES[name])},
        }
    rec: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "frame": int(frame_index),
        "timestamp_s": round(float(timestamp_s), 6),
        "palm": {
            "status": palm_status,
            "T_camera_palm": _list(T_camera_palm, 7),
            "marker_error_px": (
                round(float(marker_error_px), 4) if math.isfinite(marker_error_px) else None
            ),
            "source": palm_source,
        },
        "digits": digits,
    }
    if timings_ms is not None:
        rec["timings_ms"] = {k: round(float(v), 4) for k, v in timings_ms.items()}
    if truth is not None:
        rec["truth"] = truth
    return rec


class PoseStreamWriter:
    """Appends one JSON line per frame and flushes it (``with`` closes the file)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: IO[str] = self.path.open("w", encoding="utf-8")
        except OSError as exc:
            raise InputError(
                f"{self.path}: cannot write the pose stream ({exc.strerror})"
            ) from None
        self.frames_written = 0

    def write(self, record: dict[str, Any]) -> None:
        try:
            self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
            self._file.flush()
        except OSError as exc:
            raise InputError(
                f"{self.path}: cannot write the pose stream ({exc.strerror}); "
                f"its first {self.frames_written} frames are complete"
            ) from None
        self.frames_written += 1

    def close(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass  # the failed write was reported; what reached the file is whole lines

    def __enter__(self) -> PoseStreamWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class PoseStream:
    """A whole stream as arrays over frames (N of them).

    ``T_camera_palm`` (N, 4, 4) mm, NaN where the palm has no pose; ``tips_px`` (N, 5, 2);
    ``tips_camera`` (N, 5, 3) mm, NaN where absent; ``angles_rad`` (N, 5, 4);
    ``palm_status`` (N,) str; ``digit_status`` (N, 5) str; ``confidence`` (N, 5);
    ``truth`` the per-frame ``truth`` members (empty dicts for an estimate);
    ``timings`` the per-frame ``timings_ms`` members (empty dicts when absent).
    """

    frames: np.ndarray
    timestamps_s: np.ndarray
    palm_status: np.ndarray
    T_camera_palm: np.ndarray
    digit_status: np.ndarray
    confidence: np.ndarray
    tips_px: np.ndarray
    tips_camera: np.ndarray
    angles_rad: np.ndarray
    truth: tuple[dict[str, Any], ...]
    timings: tuple[dict[str, float], ...]

    def __len__(self) -> int:
        return int(self.frames.size)


def _array(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    if value is None:
        return np.full(shape, np.nan)
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected numbers, got {value!r}") from None
    if a.shape != shape:
        raise InputError(f"{where}: expected shape {shape}, got {a.shape}")
    return a


def _parse(rec: Any, where: str) -> tuple:
    if not isinstance(rec, dict) or rec.get("format") != FORMAT_NAME:
        raise InputError(f"{where}: not an imageglove pose-stream line")
    if rec.get("version") != FORMAT_VERSION:
        raise InputError(
            f"{where}: pose-stream version {rec.get('version')!r} is not "
            f"supported (this imageglove reads version {FORMAT_VERSION})"
        )
    try:
        palm = rec["palm"]
        if palm["status"] not in PALM_STATUSES:
            raise InputError(f"{where}: unknown palm status {palm['status']!r}")
        T = _array(palm["T_camera_palm"], (4, 4), f"{where}: palm.T_camera_palm")
        statuses, conf, px, cam, ang = [], [], [], [], []
        for name in DIGITS:
            d = rec["digits"][name]
            status = OLD_DIGIT_STATUSES.get(d["status"], d["status"])
            if status not in DIGIT_STATUSES:
                raise InputError(f"{where}: digit {name}: unknown status {d['status']!r}")
            statuses.append(status)
            conf.append(float(d["confidence"]))
            px.append(_array(d["tip_px"], (2,), f"{where}: {name}.tip_px"))
            cam.append(_array(d["tip_camera_mm"], (3,), f"{where}: {name}.tip_camera_mm"))
            joints = d["joints_deg"]
            ang.append([math.radians(float(joints[j])) for j in JOINT_NAMES[name]])
        return (
            int(rec["frame"]),
            float(rec["timestamp_s"]),
            palm["status"],
            T,
            statuses,
            conf,
            px,
            cam,
            ang,
            rec.get("truth", {}),
            rec.get("timings_ms", {}),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: missing or malformed field ({exc})") from None


def iter_records(path: str | Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """(line number, object) per whole line; a torn final line (a run cut short) is skipped."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: pose stream not found")
    try:
        lines = p.read_text(encoding="utf-8").splitlines(keepends=True)
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the pose stream ({exc})") from None
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            yield n, json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines) and not line.endswith("\n"):
                return  # the last frame was being written when the run stopped
            raise InputError(f"{p}:{n}: not valid JSON; is this a pose stream?") from None


def read_pose_stream(path: str | Path) -> PoseStream:
    """Read and validate a whole stream."""
    rows = [_parse(rec, f"{path}:{n}") for n, rec in iter_records(path)]
    if not rows:
        raise InputError(f"{path}: the pose stream holds no frames")
    return _stack(rows)


def _stack(rows: Iterable[tuple]) -> PoseStream:
    cols = list(zip(*rows, strict=True))
    return PoseStream(
        frames=np.array(cols[0], dtype=np.int64),
        timestamps_s=np.array(cols[1], dtype=np.float64),
        palm_status=np.array(cols[2]),
        T_camera_palm=np.array(cols[3]),
        digit_status=np.array(cols[4]),
        confidence=np.array(cols[5], dtype=np.float64),
        tips_px=np.array(cols[6]),
        tips_camera=np.array(cols[7]),
        angles_rad=np.array(cols[8], dtype=np.float64),
        truth=tuple(cols[9]),
        timings=tuple(cols[10]),
    )


def stream_from_records(records: Sequence[dict[str, Any]]) -> PoseStream:
    """A PoseStream from in-memory records (what the bench scores without files)."""
    return _stack(_parse(r, f"record {i}") for i, r in enumerate(records))


def hand_pose_record(pose: Any) -> dict[str, Any]:
    """The stream object for a :class:`imageglove.pipeline.HandPose`."""
    return pose_record(
        frame_index=pose.frame_index,
        timestamp_s=pose.timestamp_s,
        palm_status=pose.palm_status.value,
        T_camera_palm=pose.T_camera_palm,
        digit_statuses=[d.status.value for d in pose.digits],
        confidences=[d.confidence for d in pose.digits],
        tips_px=np.stack([d.tip_px for d in pose.digits]),
        tips_camera=np.stack([d.tip_camera for d in pose.digits]),
        angles_rad=pose.angles_rad(),
        marker_error_px=pose.palm.marker_error_px,
        palm_source=None if pose.palm.source is None else pose.palm.source.value,
        timings_ms=pose.timings_ms,
    )
