"""The pose stream as a CSV table: one row per frame, one column per number (docs/formats.md).

For spreadsheets and data-frame libraries: the header row names every column with its unit
(:data:`COLUMNS`), the palm pose is a position and a quaternion ``(x, y, z, w)`` (scipy's
order), joint angles are degrees by name, and a value the pose does not have (NaN) is an empty
cell. :class:`PoseTableWriter` flushes every row, like the JSON Lines writer, so a run that
stops leaves a valid table up to its last whole row.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from pathlib import Path
from typing import IO

import numpy as np
from scipy.spatial.transform import Rotation

from imageglove.errors import InputError
from imageglove.hand import DIGITS, JOINT_NAMES
from imageglove.pose import HandPose


def _digit_columns(name: str) -> list[str]:
    return [
        f"{name}_status",
        f"{name}_confidence",
        f"{name}_tip_u_px",
        f"{name}_tip_v_px",
        f"{name}_tip_x_mm",
        f"{name}_tip_y_mm",
        f"{name}_tip_z_mm",
        *(f"{name}_{j}_deg" for j in JOINT_NAMES[name]),
    ]


#: The header row, in order.
COLUMNS: tuple[str, ...] = (
    "frame",
    "timestamp_s",
    "palm_status",
    "palm_source",
    "palm_marker_error_px",
    "palm_x_mm",
    "palm_y_mm",
    "palm_z_mm",
    "palm_quat_x",
    "palm_quat_y",
    "palm_quat_z",
    "palm_quat_w",
    *(c for name in DIGITS for c in _digit_columns(name)),
)


def _num(x: float | None, digits: int) -> str:
    if x is None:
        return ""
    v = float(x)
    if not math.isfinite(v):
        return ""
    return repr(round(v, digits) + 0.0)  # + 0.0 turns -0.0 into 0.0


def pose_row(pose: HandPose) -> list[str]:
    """One frame's cells, in :data:`COLUMNS` order."""
    T = pose.T_camera_palm
    if T is not None:
        # canonical: w >= 0, so equal rotations give equal cells
        quat_xyzw = Rotation.from_matrix(T[:3, :3]).as_quat(canonical=True)
        palm = [_num(v, 4) for v in T[:3, 3]] + [_num(v, 8) for v in quat_xyzw]
    else:
        palm = [""] * 7
    source = pose.palm.source
    row = [
        str(pose.frame_index),
        _num(pose.timestamp_s, 6),
        pose.palm.status.value,
        "" if source is None else source.value,
        _num(pose.palm.marker_error_px, 4),
        *palm,
    ]
    for d in pose.digits:
        row += [
            d.status.value,
            _num(d.confidence, 4),
            *(_num(v, 3) for v in d.tip_px),
            *(_num(v, 3) for v in d.tip_camera),
            *(_num(v, 6) for v in np.degrees(d.angles_rad)),
        ]
    return row


def _open(path: str | Path) -> IO[str]:
    try:
        return Path(path).open("w", encoding="utf-8", newline="")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the CSV table ({exc.strerror})") from None


class PoseTableWriter:
    """Writes the header, then one row per pose, each flushed as written."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = _open(self.path)
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._csv.writerow(COLUMNS)
        self._file.flush()
        self.rows_written = 0

    def write(self, pose: HandPose) -> None:
        """Append one frame."""
        self._csv.writerow(pose_row(pose))
        self._file.flush()
        self.rows_written += 1

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> PoseTableWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_csv(poses: Iterable[HandPose], path: str | Path) -> int:
    """Write poses (``io.posestream.read_poses``, or a tracker's) as a CSV table; returns
    the number of rows (frames).

    Raises
    ------
    InputError
        The file cannot be written (or, from ``read_poses``, the stream has a bad line).
    """
    n = 0
    try:
        with _open(path) as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(COLUMNS)
            for pose in poses:
                w.writerow(pose_row(pose))
                n += 1
    except OSError as exc:
        raise InputError(f"{path}: cannot write the CSV table ({exc.strerror})") from None
    return n
