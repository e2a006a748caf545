"""The pose stream as a CSV table: one row per frame, one column per number (docs/formats.md).

For spreadsheets and data-frame libraries: the header row names every column with its unit
(:data:`COLUMNS`), the palm pose is a position and a quaternion ``(x, y, z, w)`` (scipy's
order), joint angles are degrees by name, and a value the stream has as null is an empty
cell. :class:`PoseTableWriter` flushes every row, like the JSON Lines writer, so a run that
stops leaves a valid table up to its last whole row.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from scipy.spatial.transform import Rotation

from imageglove.errors import InputError
from imageglove.hand import DIGITS, JOINT_NAMES
from imageglove.io.posestream import PoseStream, stream_from_records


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


def _num(x: Any, digits: int) -> str:
    if x is None:
        return ""
    v = float(x)
    if not math.isfinite(v):
        return ""
    return repr(round(v, digits) + 0.0)  # + 0.0 turns -0.0 into 0.0


def _row(stream: PoseStream, i: int, source: Any, marker_error_px: Any) -> list[str]:
    T = stream.T_camera_palm[i]
    if np.all(np.isfinite(T)):
        # canonical: w >= 0, so equal rotations give equal cells
        quat_xyzw = Rotation.from_matrix(T[:3, :3]).as_quat(canonical=True)
        palm = [_num(v, 4) for v in T[:3, 3]] + [_num(v, 8) for v in quat_xyzw]
    else:
        palm = [""] * 7
    row = [
        str(int(stream.frames[i])),
        _num(stream.timestamps_s[i], 6),
        str(stream.palm_status[i]),
        "" if source is None else str(source),
        _num(marker_error_px, 4),
        *palm,
    ]
    deg = np.degrees(stream.angles_rad[i])
    for k in range(len(DIGITS)):
        row += [
            str(stream.digit_status[i, k]),
            _num(stream.confidence[i, k], 4),
            *(_num(v, 3) for v in stream.tips_px[i, k]),
            *(_num(v, 3) for v in stream.tips_camera[i, k]),
            *(_num(v, 6) for v in deg[k]),
        ]
    return row


def _palm_extras(rec: Mapping[str, Any]) -> tuple[Any, Any]:
    palm = rec.get("palm", {})
    return palm.get("source"), palm.get("marker_error_px")


def _open(path: str | Path) -> IO[str]:
    try:
        return Path(path).open("w", encoding="utf-8", newline="")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the CSV table ({exc.strerror})") from None


class PoseTableWriter:
    """Writes the header, then one row per pose-stream record, each flushed as written."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = _open(self.path)
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._csv.writerow(COLUMNS)
        self._file.flush()
        self.rows_written = 0

    def write(self, record: Mapping[str, Any]) -> None:
        """Append one frame (a pose-stream object, docs/formats.md); raises InputError
        when it is not one."""
        stream = stream_from_records([dict(record)])
        self._csv.writerow(_row(stream, 0, *_palm_extras(record)))
        self._file.flush()
        self.rows_written += 1

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> PoseTableWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_csv(data: PoseStream | Iterable[Mapping[str, Any]], path: str | Path) -> int:
    """Write a stream as a CSV table; returns the number of rows (frames).

    Parameters
    ----------
    data : a :class:`PoseStream`, or pose-stream records (the objects of the JSON lines).
        Only records carry ``palm.source`` and ``palm.marker_error_px``: from a PoseStream
        those two columns are empty.
    path : the ``.csv`` file to (over)write

    Raises
    ------
    InputError
        A record is not a valid pose-stream object, or the file cannot be written.
    """
    if isinstance(data, PoseStream):
        stream: PoseStream | None = data
        extras: list[tuple[Any, Any]] = [(None, None)] * len(data)
    else:
        records = [dict(r) for r in data]
        stream = stream_from_records(records) if records else None
        extras = [_palm_extras(r) for r in records]
    try:
        with _open(path) as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(COLUMNS)
            if stream is not None:
                for i, (source, err) in enumerate(extras):
                    w.writerow(_row(stream, i, source, err))
    except OSError as exc:
        raise InputError(f"{path}: cannot write the CSV table ({exc.strerror})") from None
    return len(extras)
