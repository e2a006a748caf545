"""The pose stream: JSON Lines, one versioned object per frame (docs/formats.md, "Pose stream").

One function writes a :class:`~imageglove.pose.HandPose` as a record (:func:`pose_to_record`)
and one reads it back (:func:`pose_from_record`, behind :func:`read_poses`); every output
that speaks the format (``--out``, ``--ws``, ``render``'s ground truth) goes through them,
and a pose written and read back is equal to the one written: the record holds radians
and positions as full-precision floats (``repr``, which round-trips), and ``null`` for NaN,
so the file is strict JSON. Version-1 records (main f392012 and before) still read.

Every line is flushed as it is written, so a run that stops early leaves a valid file up
to its last whole frame; the reader ignores a torn last line.

:class:`PoseStream` is a whole stream as arrays over frames, built from poses, for the
functions that work on all frames at once (``evaluation.score``, the BVH export).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from imageglove.errors import InputError
from imageglove.hand import DIGITS, JOINT_NAMES, HandModel
from imageglove.pose import (
    DigitPose,
    DigitStatus,
    HandPose,
    PalmPose,
    PalmSource,
    PalmStatus,
    TruthFrame,
)

FORMAT_NAME = "imageglove-poses"
FORMAT_VERSION = 2
#: Versions this reader reads.
READABLE_VERSIONS = (1, 2)
#: ``HandPose.method`` of a version-1 record, which does not say.
V1_METHOD = "unknown"
#: ``HandPose.method`` of the ground truth ``render`` and the bench write.
TRUTH_METHOD = "truth"

#: digit statuses of version 1, read as today's
V1_DIGIT_STATUSES = {"tracked": DigitStatus.SEEN.value}

#: A record as it is in the file: a JSON object (the JSON boundary of this module).
Record = dict[str, Any]


# --------------------------------------------------------------------------- writing


def _json_array(a: np.ndarray) -> list[Any] | None:
    """Nested lists of floats with None for NaN; None when every entry is NaN."""
    nan = np.isnan(a)
    if nan.all():
        return None
    if np.isinf(a).any():
        raise ValueError("the pose stream holds finite numbers or NaN, not infinities")
    out = a.astype(object)
    out[nan] = None
    return out.tolist()


def _json_float(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def pose_to_record(pose: HandPose) -> Record:
    """The version-2 record of one pose (docs/formats.md, "Pose stream"); the only writer.

    Every number is the pose's own float (``json`` writes its ``repr``, which reads back
    exactly); NaN, in arrays or alone, is written ``None`` (JSON null), and an array that
    is NaN throughout is one null.
    """
    digits: Record = {}
    for d in pose.digits:
        digits[d.name] = {
            "status": d.status.value,
            "confidence": float(d.confidence),
            "angles_rad": {
                j: float(a) for j, a in zip(JOINT_NAMES[d.name], d.angles_rad, strict=True)
            },
            "joints_palm_mm": _json_array(d.joints_palm),
            "joints_camera_mm": _json_array(d.joints_camera),
            "tip_px": _json_array(d.tip_px),
            "gap_mm": _json_float(d.gap_mm),
            "ik_residual_mm": _json_float(d.ik_residual_mm),
            "ik_iterations": int(d.ik_iterations),
        }
    palm = pose.palm
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "frame": int(pose.frame_index),
        "timestamp_s": float(pose.timestamp_s),
        "method": pose.method,
        "palm": {
            "status": palm.status.value,
            "T_camera_palm": None if palm.T_camera_palm is None else palm.T_camera_palm.tolist(),
            "marker_error_px": _json_float(palm.marker_error_px),
            "source": None if palm.source is None else palm.source.value,
        },
        "digits": digits,
        "timings_ms": {k: float(v) for k, v in pose.timings_ms.items()},
    }


def truth_to_record(truth: TruthFrame) -> Record:
    """The record of a ground-truth frame: its pose's record and a ``truth`` member."""
    rec = pose_to_record(truth.pose)
    rec["truth"] = {
        "cap_visible_fraction": {
            n: float(v) for n, v in zip(DIGITS, truth.cap_visible_fraction, strict=True)
        },
        "marker_visible_fraction": float(truth.marker_visible_fraction),
    }
    return rec


def encode_pose(item: HandPose | TruthFrame) -> str:
    """One line of the stream (without its newline): the record as compact strict JSON."""
    rec = truth_to_record(item) if isinstance(item, TruthFrame) else pose_to_record(item)
    return json.dumps(rec, separators=(",", ":"), allow_nan=False)


class PoseStreamWriter:
    """Appends one JSON line per pose and flushes it (``with`` closes the file)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: IO[str] = self.path.open("w", encoding="utf-8")
        except OSError as exc:
            raise InputError(
                f"{self.path}: cannot write the pose stream ({exc.strerror})"
            ) from None
        self.frames_written = 0

    def write(self, item: HandPose | TruthFrame) -> None:
        """Append one frame: a tracked pose, or a ground-truth frame (``render``)."""
        line = encode_pose(item) + "\n"
        try:
            self._file.write(line)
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


# --------------------------------------------------------------------------- reading


def _array(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    """An array from nested lists (None entries NaN); None is all NaN."""
    if value is None:
        return np.full(shape, np.nan)
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected numbers, got {value!r}") from None
    if a.shape != shape:
        raise InputError(f"{where}: expected shape {shape}, got {a.shape}")
    return a


def _float(value: Any, where: str) -> float:
    """A number; None is NaN."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    return float(value)


def _enum(cls: Any, value: Any, where: str) -> Any:
    try:
        return cls(value)
    except ValueError:
        raise InputError(f"{where}: unknown value {value!r}") from None


def _palm(palm: Mapping[str, Any], where: str) -> PalmPose:
    status = _enum(PalmStatus, palm["status"], f"{where}: palm.status")
    T_raw = palm["T_camera_palm"]
    T = None if T_raw is None else _array(T_raw, (4, 4), f"{where}: palm.T_camera_palm")
    if (status is PalmStatus.LOST) != (T is None):
        raise InputError(f"{where}: palm.T_camera_palm must be null exactly when the palm is lost")
    source = palm.get("source")
    return PalmPose(
        status,
        T,
        _float(palm.get("marker_error_px"), f"{where}: palm.marker_error_px"),
        None if source is None else _enum(PalmSource, source, f"{where}: palm.source"),
    )


def _angles(value: Any, names: tuple[str, ...], where: str) -> np.ndarray:
    if not isinstance(value, Mapping):
        raise InputError(f"{where}: expected an object of joint angles by name")
    return np.array([_float(value[j], f"{where}.{j}") for j in names])


def _digit_v2(name: str, d: Mapping[str, Any], where: str) -> DigitPose:
    w = f"{where}: digits.{name}"
    return DigitPose(
        name,
        _enum(DigitStatus, d["status"], f"{w}.status"),
        _float(d["confidence"], f"{w}.confidence"),
        _angles(d["angles_rad"], JOINT_NAMES[name], f"{w}.angles_rad"),
        _array(d["joints_palm_mm"], (4, 3), f"{w}.joints_palm_mm"),
        _array(d["joints_camera_mm"], (4, 3), f"{w}.joints_camera_mm"),
        _array(d["tip_px"], (2,), f"{w}.tip_px"),
        _float(d.get("gap_mm"), f"{w}.gap_mm"),
        _float(d.get("ik_residual_mm"), f"{w}.ik_residual_mm"),
        int(d.get("ik_iterations", 0)),
    )


def _digits_v1(
    rec: Mapping[str, Any], palm: PalmPose, hand: HandModel | None, where: str
) -> tuple[DigitPose, ...]:
    """Version 1 held angles in degrees and only each tip's position: the joints are the
    hand model's at those angles when ``hand`` is given, else NaN but the tip."""
    raw = []
    for name in DIGITS:
        d = rec["digits"][name]
        w = f"{where}: digits.{name}"
        status = _enum(DigitStatus, V1_DIGIT_STATUSES.get(d["status"], d["status"]), f"{w}.status")
        deg = _angles(d["joints_deg"], JOINT_NAMES[name], f"{w}.joints_deg")
        tip = _array(d["tip_camera_mm"], (3,), f"{w}.tip_camera_mm")
        px = _array(d["tip_px"], (2,), f"{w}.tip_px")
        raw.append((name, status, _float(d["confidence"], f"{w}.confidence"), deg, tip, px))
    angles = np.radians(np.stack([r[3] for r in raw]))
    T = palm.T_camera_palm
    if hand is not None and np.all(np.isfinite(angles)):
        joints_palm = hand.joint_points_palm(angles)
        joints_camera = (
            np.full((5, 4, 3), np.nan) if T is None else joints_palm @ T[:3, :3].T + T[:3, 3]
        )
    else:
        tips = np.stack([r[4] for r in raw])
        joints_camera = np.full((5, 4, 3), np.nan)
        joints_camera[:, 3] = tips
        joints_palm = np.full((5, 4, 3), np.nan)
        if T is not None:
            # solve, not Rᵀ: the file's rounded R is orthonormal to 1e-7 only
            joints_palm[:, 3] = np.linalg.solve(T[:3, :3], (tips - T[:3, 3]).T).T
    return tuple(
        DigitPose(name, status, conf, angles[i], joints_palm[i], joints_camera[i], px)
        for i, (name, status, conf, _, _, px) in enumerate(raw)
    )


def _check_header(rec: Any, where: str) -> int:
    if not isinstance(rec, dict) or rec.get("format") != FORMAT_NAME:
        raise InputError(f"{where}: not an imageglove pose-stream line")
    version = rec.get("version")
    if version not in READABLE_VERSIONS:
        raise InputError(
            f"{where}: pose-stream version {version!r} is not supported (this imageglove "
            f"reads versions {', '.join(map(str, READABLE_VERSIONS))}); update imageglove"
        )
    return int(version)


def pose_from_record(rec: Any, where: str, *, hand: HandModel | None = None) -> HandPose:
    """The pose of one record (version 2, or version 1: docs/formats.md says how it maps);
    the only reader.

    Parameters
    ----------
    rec : the parsed JSON object
    where : names the record in error messages (``file:line``)
    hand : the hand model the stream was tracked with: version-1 joints are recomputed
        from its angles (``HandModel.joint_points_palm``); without it they are NaN but the
        tip. Version-2 records hold their joints and ignore it.

    Raises
    ------
    InputError
        The object is not a pose-stream record of a readable version, or a field is
        missing or malformed (the message names it).
    """
    version = _check_header(rec, where)
    try:
        palm = _palm(rec["palm"], where)
        if version == 1:
            digits = _digits_v1(rec, palm, hand, where)
            method = V1_METHOD
        else:
            digits = tuple(_digit_v2(n, rec["digits"][n], where) for n in DIGITS)
            method = str(rec["method"])
        timings = rec.get("timings_ms") or {}
        return HandPose(
            int(rec["frame"]),
            _float(rec["timestamp_s"], f"{where}: timestamp_s"),
            palm,
            digits,
            method,
            {str(k): _float(v, f"{where}: timings_ms.{k}") for k, v in timings.items()},
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"{where}: missing or malformed field ({exc})") from None


def truth_from_record(rec: Any, where: str, *, hand: HandModel | None = None) -> TruthFrame:
    """A ground-truth frame: :func:`pose_from_record` and the record's ``truth`` member."""
    pose = pose_from_record(rec, where, hand=hand)
    truth = rec.get("truth")
    if not isinstance(truth, Mapping):
        raise InputError(
            f"{where}: no 'truth' member: this is a tracked pose stream, not the ground "
            "truth that 'imageglove render' writes (truth.jsonl)"
        )
    try:
        caps = truth["cap_visible_fraction"]
        return TruthFrame(
            pose,
            np.array([_float(caps[n], f"{where}: truth.cap_visible_fraction.{n}") for n in DIGITS]),
            _float(truth["marker_visible_fraction"], f"{where}: truth.marker_visible_fraction"),
        )
    except (KeyError, TypeError) as exc:
        raise InputError(f"{where}: missing or malformed truth field ({exc})") from None


def _iter_objects(path: str | Path) -> Iterator[tuple[str, Any]]:
    """(``file:line``, parsed object) per whole line; a torn final line (a run cut short)
    is skipped."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: pose stream not found")
    try:
        lines = p.read_text(encoding="utf-8").splitlines(keepends=True)
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the pose stream ({exc})") from None
    n_frames = 0
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines) and not line.endswith("\n"):
                break  # the last frame was being written when the run stopped
            raise InputError(f"{p}:{n}: not valid JSON; is this a pose stream?") from None
        n_frames += 1
        yield f"{p}:{n}", obj
    if n_frames == 0:
        raise InputError(f"{p}: the pose stream holds no frames")


def read_poses(path: str | Path, *, hand: HandModel | None = None) -> Iterator[HandPose]:
    """Every frame of a pose stream, in file order (``list(read_poses(p))`` for all).

    ``hand``: the hand model the stream was tracked with, for version-1 files
    (:func:`pose_from_record`). Raises ``InputError`` naming the file and line of the first
    bad record, or when the file holds no frame at all.
    """
    for where, obj in _iter_objects(path):
        yield pose_from_record(obj, where, hand=hand)


def read_truth(path: str | Path, *, hand: HandModel | None = None) -> Iterator[TruthFrame]:
    """Every frame of a ground-truth stream (``render``'s ``truth.jsonl``)."""
    for where, obj in _iter_objects(path):
        yield truth_from_record(obj, where, hand=hand)


# --------------------------------------------------------------------------- arrays


@dataclass(frozen=True)
class PoseStream:
    """A whole stream as arrays over frames (N of them), for functions of every frame at once.

    ``frames`` (N,) int; ``timestamps_s`` (N,); ``palm_status`` (N,) str (``PalmStatus``
    values); ``T_camera_palm`` (N, 4, 4) mm, NaN where the palm has no pose;
    ``digit_status`` (N, 5) str (``DigitStatus`` values); ``confidence`` (N, 5);
    ``tips_px`` (N, 5, 2) pixels; ``tips_camera`` (N, 5, 3) mm, camera frame, NaN where
    absent; ``angles_rad`` (N, 5, 4); ``timings`` the per-frame ``timings_ms``;
    ``cap_visible_fraction`` (N, 5) and ``marker_visible_fraction`` (N,) from ground truth
    (1 for a tracked stream, which does not know them).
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
    timings: tuple[Mapping[str, float], ...]
    cap_visible_fraction: np.ndarray
    marker_visible_fraction: np.ndarray

    def __len__(self) -> int:
        return int(self.frames.size)

    @classmethod
    def from_poses(cls, poses: Iterable[HandPose]) -> PoseStream:
        """The arrays of tracked poses."""
        p = list(poses)
        n = len(p)
        return cls._build(p, np.ones((n, 5)), np.ones(n))

    @classmethod
    def from_truth(cls, truth: Iterable[TruthFrame]) -> PoseStream:
        """The arrays of ground-truth frames, with their visible fractions."""
        t = list(truth)
        return cls._build(
            [f.pose for f in t],
            np.array([f.cap_visible_fraction for f in t], dtype=np.float64).reshape(-1, 5),
            np.array([f.marker_visible_fraction for f in t], dtype=np.float64),
        )

    @classmethod
    def _build(
        cls, poses: list[HandPose], cap_visible: np.ndarray, marker_visible: np.ndarray
    ) -> PoseStream:
        nan44 = np.full((4, 4), np.nan)
        return cls(
            frames=np.array([p.frame_index for p in poses], dtype=np.int64),
            timestamps_s=np.array([p.timestamp_s for p in poses], dtype=np.float64),
            palm_status=np.array([p.palm.status.value for p in poses], dtype=str),
            T_camera_palm=np.array(
                [nan44 if p.T_camera_palm is None else p.T_camera_palm for p in poses],
                dtype=np.float64,
            ).reshape(-1, 4, 4),
            digit_status=np.array(
                [[d.status.value for d in p.digits] for p in poses], dtype=str
            ).reshape(-1, 5),
            confidence=np.array([p.confidences() for p in poses], dtype=np.float64).reshape(-1, 5),
            tips_px=np.array([p.tips_px() for p in poses], dtype=np.float64).reshape(-1, 5, 2),
            tips_camera=np.array([p.tips_camera() for p in poses], dtype=np.float64).reshape(
                -1, 5, 3
            ),
            angles_rad=np.array([p.angles_rad() for p in poses], dtype=np.float64).reshape(
                -1, 5, 4
            ),
            timings=tuple(p.timings_ms for p in poses),
            cap_visible_fraction=cap_visible,
            marker_visible_fraction=marker_visible,
        )
