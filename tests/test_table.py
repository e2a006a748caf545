"""The pose stream as a CSV table, read back with the standard library's csv module."""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imageglove.cli import export, main
from imageglove.errors import InputError
from imageglove.glove import default_glove
from imageglove.hand import DIGITS, JOINT_NAMES
from imageglove.io.posestream import (
    PoseStreamWriter,
    pose_record,
    read_pose_stream,
    stream_from_records,
)
from imageglove.io.table import COLUMNS, PoseTableWriter, write_csv


def _records(rng: np.random.Generator, n: int = 5) -> list[dict]:
    glove = default_glove()
    lim = glove.hand.limits_rad()
    recs = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = rng.uniform([-100, -100, 300], [100, 100, 600])
        angles = rng.uniform(lim[..., 0], lim[..., 1])
        tips_px = rng.uniform(0, 640, (5, 2))
        tips = glove.hand.tips_palm(angles) @ T[:3, :3].T + T[:3, 3]
        statuses = ["fixed", "seen", "predicted", "lost", "seen"]
        palm_status = "measured"
        source: str | None = ["detected", "partial", "seen"][i % 3]
        if i == 2:  # the palm lost: no pose, no tips in the camera frame
            T, tips, palm_status, source = None, np.full((5, 3), np.nan), "lost", None
        tips_px[3] = np.nan  # the lost digit's cap is not seen
        recs.append(
            pose_record(
                frame_index=10 + i,
                timestamp_s=0.5 + i / 30,
                palm_status=palm_status,
                T_camera_palm=T,
                digit_statuses=statuses,
                confidences=[0, 0.9, 0, 0, 0.75],
                tips_px=tips_px,
                tips_camera=tips,
                angles_rad=angles,
                marker_error_px=0.1 * i if T is not None else math.nan,
                palm_source=source,
            )
        )
    return recs


def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="", encoding="utf-8") as f:
        header = next(csv.reader(f))
    with path.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return header, rows


def _value(cell: str) -> float:
    return math.nan if cell == "" else float(cell)


def test_header() -> None:
    assert COLUMNS[:12] == (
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
    )
    assert COLUMNS[12:23] == (
        "thumb_status",
        "thumb_confidence",
        "thumb_tip_u_px",
        "thumb_tip_v_px",
        "thumb_tip_x_mm",
        "thumb_tip_y_mm",
        "thumb_tip_z_mm",
        "thumb_cm_radial_deg",
        "thumb_cm_palmar_deg",
        "thumb_mp_deg",
        "thumb_ip_deg",
    )
    assert "index_pip_deg" in COLUMNS and "little_mcp_abduction_deg" in COLUMNS
    assert len(COLUMNS) == 12 + 5 * 11 == len(set(COLUMNS))


def _check_round_trip(rows: list[dict[str, str]], recs: list[dict], *, with_extras: bool) -> None:
    stream = stream_from_records(recs)
    assert len(rows) == len(recs)
    for i, (row, rec) in enumerate(zip(rows, recs, strict=True)):
        assert int(row["frame"]) == rec["frame"]
        assert float(row["timestamp_s"]) == pytest.approx(rec["timestamp_s"], abs=1e-9)
        assert row["palm_status"] == rec["palm"]["status"]
        if with_extras:
            assert row["palm_source"] == (rec["palm"]["source"] or "")
            err = rec["palm"]["marker_error_px"]
            assert (row["palm_marker_error_px"] == "") == (err is None)
            if err is not None:
                assert float(row["palm_marker_error_px"]) == pytest.approx(err, abs=1e-9)
        else:
            assert row["palm_source"] == "" and row["palm_marker_error_px"] == ""
        palm = [row[c] for c in COLUMNS[5:12]]
        T = stream.T_camera_palm[i]
        if rec["palm"]["T_camera_palm"] is None:
            assert palm == [""] * 7
        else:
            np.testing.assert_allclose([float(v) for v in palm[:3]], T[:3, 3], atol=1e-4)
            q = np.array([float(v) for v in palm[3:]])
            assert q[3] >= 0
            np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), T[:3, :3], atol=1e-6)
        for d in DIGITS:
            digit = rec["digits"][d]
            assert row[f"{d}_status"] == digit["status"]
            assert float(row[f"{d}_confidence"]) == pytest.approx(digit["confidence"])
            for cols, key in (
                ((f"{d}_tip_u_px", f"{d}_tip_v_px"), "tip_px"),
                ((f"{d}_tip_x_mm", f"{d}_tip_y_mm", f"{d}_tip_z_mm"), "tip_camera_mm"),
            ):
                cells = [row[c] for c in cols]
                if digit[key] is None:
                    assert cells == [""] * len(cols)
                else:
                    np.testing.assert_allclose([float(c) for c in cells], digit[key], atol=1e-9)
            for j in JOINT_NAMES[d]:
                assert float(row[f"{d}_{j}_deg"]) == pytest.approx(digit["joints_deg"][j], abs=1e-9)
        assert stream.digit_status[i, 3] == "lost"


def test_write_csv_from_records_round_trips(tmp_path: Path, rng: np.random.Generator) -> None:
    recs = _records(rng)
    out = tmp_path / "poses.csv"
    assert write_csv(recs, out) == len(recs)
    header, rows = _read(out)
    assert tuple(header) == COLUMNS
    _check_round_trip(rows, recs, with_extras=True)
    # nulls are empty cells, and numpy reads the numbers back as NaN there
    assert rows[2]["palm_x_mm"] == "" and rows[2]["index_tip_x_mm"] == ""
    assert rows[0]["ring_tip_u_px"] == ""
    table = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert np.isnan(table["palm_quat_w"][2]) and not np.isnan(table["palm_quat_w"][0])


def test_write_csv_from_a_stream(tmp_path: Path, rng: np.random.Generator) -> None:
    recs = _records(rng)
    out = tmp_path / "poses.csv"
    assert write_csv(stream_from_records(recs), out) == len(recs)
    _check_round_trip(_read(out)[1], recs, with_extras=False)


def test_table_writer_flushes_each_row(tmp_path: Path, rng: np.random.Generator) -> None:
    recs = _records(rng, 3)
    out = tmp_path / "live.csv"
    with PoseTableWriter(out) as w:
        assert tuple(_read(out)[0]) == COLUMNS  # the header is on disk at once
        for n, rec in enumerate(recs, start=1):
            w.write(rec)
            assert len(_read(out)[1]) == n  # readable while still open
        with pytest.raises(InputError, match="not an imageglove pose-stream line"):
            w.write({"format": "something else"})
    _check_round_trip(_read(out)[1], recs, with_extras=True)


def test_empty_and_invalid(tmp_path: Path, rng: np.random.Generator) -> None:
    out = tmp_path / "empty.csv"
    assert write_csv([], out) == 0
    header, rows = _read(out)
    assert tuple(header) == COLUMNS and rows == []
    bad = _records(rng, 1)
    del bad[0]["digits"]["ring"]
    with pytest.raises(InputError, match="record 0"):
        write_csv(bad, tmp_path / "bad.csv")
    with pytest.raises(InputError, match="cannot write the CSV table"):
        write_csv(_records(rng, 1), tmp_path)  # a folder


def _stream_file(tmp_path: Path, recs: list[dict]) -> Path:
    path = tmp_path / "poses.jsonl"
    with PoseStreamWriter(path) as w:
        for r in recs:
            w.write(r)
    return path


def test_export_csv_command_registered(tmp_path: Path, rng: np.random.Generator) -> None:
    recs = _records(rng)
    poses = _stream_file(tmp_path, recs)
    out = tmp_path / "poses.csv"
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    export.register(sub)
    a = p.parse_args(["export-csv", str(poses), "--out", str(out)])
    assert a.handler(a) == 0
    _check_round_trip(_read(out)[1], recs, with_extras=True)


def test_export_csv_cli(
    tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    recs = _records(rng)
    poses = _stream_file(tmp_path, recs)
    out = tmp_path / "poses.csv"
    assert main(["export-csv", str(poses), "--out", str(out)]) == 0
    assert f"{len(recs)} rows" in capsys.readouterr().out
    _check_round_trip(_read(out)[1], recs, with_extras=True)
    assert len(read_pose_stream(poses)) == len(_read(out)[1])
    # errors: one line each, exit code 2
    assert main(["export-csv", str(tmp_path / "missing.jsonl"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "imageglove-poses", "version": 1}\n')
    assert main(["export-csv", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:1" in err and len(err.splitlines()) == 1
    assert main(["export-csv", str(poses), "--out", str(tmp_path / "no" / "x.csv")]) == 2
    assert "cannot write the CSV table" in capsys.readouterr().err
