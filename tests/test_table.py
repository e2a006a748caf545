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
from imageglove.hand import JOINT_NAMES
from imageglove.io.posestream import PoseStreamWriter, read_poses
from imageglove.io.table import COLUMNS, PoseTableWriter, write_csv
from imageglove.pose import HandPose
from pose_factory import make_pose


def _poses(rng: np.random.Generator, n: int = 5) -> list[HandPose]:
    glove = default_glove()
    lim = glove.hand.limits_rad()
    poses = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = rng.uniform([-100, -100, 300], [100, 100, 600])
        angles = rng.uniform(lim[..., 0], lim[..., 1])
        tips_px = rng.uniform(0, 640, (5, 2))
        statuses = ["fixed", "seen", "predicted", "lost", "seen"]
        palm_status = "measured"
        source: str | None = ["detected", "partial", "tracked"][i % 3]
        if i == 2:  # the palm lost: no pose, no tips in the camera frame
            palm_status, source = "lost", None
        tips_px[3] = np.nan  # the lost digit's cap is not seen
        poses.append(
            make_pose(
                frame_index=10 + i,
                timestamp_s=0.5 + i / 30,
                palm_status=palm_status,
                T_camera_palm=T,
                digit_statuses=statuses,
                confidences=[0, 0.9, 0, 0, 0.75],
                tips_px=tips_px,
                angles_rad=angles,
                marker_error_px=0.1 * i if palm_status != "lost" else math.nan,
                palm_source=source,
                hand=glove.hand,
            )
        )
    return poses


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


def _check_round_trip(rows: list[dict[str, str]], poses: list[HandPose]) -> None:
    assert len(rows) == len(poses)
    for row, pose in zip(rows, poses, strict=True):
        assert int(row["frame"]) == pose.frame_index
        assert float(row["timestamp_s"]) == pytest.approx(pose.timestamp_s, abs=1e-6)
        assert row["palm_status"] == pose.palm.status.value
        assert row["palm_source"] == ("" if pose.palm.source is None else pose.palm.source.value)
        err = pose.palm.marker_error_px
        assert (row["palm_marker_error_px"] == "") == math.isnan(err)
        if not math.isnan(err):
            assert float(row["palm_marker_error_px"]) == pytest.approx(err, abs=1e-4)
        palm = [row[c] for c in COLUMNS[5:12]]
        T = pose.T_camera_palm
        if T is None:
            assert palm == [""] * 7
        else:
            np.testing.assert_allclose([float(v) for v in palm[:3]], T[:3, 3], atol=1e-4)
            q = np.array([float(v) for v in palm[3:]])
            assert q[3] >= 0
            np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), T[:3, :3], atol=1e-6)
        for d in pose.digits:
            n = d.name
            assert row[f"{n}_status"] == d.status.value
            assert float(row[f"{n}_confidence"]) == pytest.approx(d.confidence)
            for cols, value, decimals in (
                ((f"{n}_tip_u_px", f"{n}_tip_v_px"), d.tip_px, 3),
                ((f"{n}_tip_x_mm", f"{n}_tip_y_mm", f"{n}_tip_z_mm"), d.tip_camera, 3),
            ):
                cells = [row[c] for c in cols]
                if np.all(np.isnan(value)):
                    assert cells == [""] * len(cols)
                else:
                    np.testing.assert_allclose(
                        [float(c) for c in cells], value, atol=0.5 * 10**-decimals
                    )
            for j, a in zip(JOINT_NAMES[n], d.angles_rad, strict=True):
                assert float(row[f"{n}_{j}_deg"]) == pytest.approx(np.degrees(a), abs=5e-7)
        assert pose.digits[3].status.value == "lost"


def test_write_csv_round_trips(tmp_path: Path, rng: np.random.Generator) -> None:
    poses = _poses(rng)
    out = tmp_path / "poses.csv"
    assert write_csv(poses, out) == len(poses)
    header, rows = _read(out)
    assert tuple(header) == COLUMNS
    _check_round_trip(rows, poses)
    # NaN is an empty cell, and numpy reads the numbers back as NaN there
    assert rows[2]["palm_x_mm"] == "" and rows[2]["index_tip_x_mm"] == ""
    assert rows[0]["ring_tip_u_px"] == ""
    table = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert np.isnan(table["palm_quat_w"][2]) and not np.isnan(table["palm_quat_w"][0])


def test_table_writer_flushes_each_row(tmp_path: Path, rng: np.random.Generator) -> None:
    poses = _poses(rng, 3)
    out = tmp_path / "live.csv"
    with PoseTableWriter(out) as w:
        assert tuple(_read(out)[0]) == COLUMNS  # the header is on disk at once
        for n, pose in enumerate(poses, start=1):
            w.write(pose)
            assert len(_read(out)[1]) == n  # readable while still open
    _check_round_trip(_read(out)[1], poses)


def test_empty_and_unwritable(tmp_path: Path, rng: np.random.Generator) -> None:
    out = tmp_path / "empty.csv"
    assert write_csv([], out) == 0
    header, rows = _read(out)
    assert tuple(header) == COLUMNS and rows == []
    with pytest.raises(InputError, match="cannot write the CSV table"):
        write_csv(_poses(rng, 1), tmp_path)  # a folder


def _stream_file(tmp_path: Path, poses: list[HandPose]) -> Path:
    path = tmp_path / "poses.jsonl"
    with PoseStreamWriter(path) as w:
        for p in poses:
            w.write(p)
    return path


def test_export_csv_command_registered(tmp_path: Path, rng: np.random.Generator) -> None:
    recs = _poses(rng)
    poses = _stream_file(tmp_path, recs)
    out = tmp_path / "poses.csv"
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    export.register(sub)
    a = p.parse_args(["export-csv", str(poses), "--out", str(out)])
    assert a.handler(a) == 0
    _check_round_trip(_read(out)[1], recs)


def test_export_csv_cli(
    tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    recs = _poses(rng)
    poses = _stream_file(tmp_path, recs)
    out = tmp_path / "poses.csv"
    assert main(["export-csv", str(poses), "--out", str(out)]) == 0
    assert f"{len(recs)} rows" in capsys.readouterr().out
    _check_round_trip(_read(out)[1], recs)
    assert len(list(read_poses(poses))) == len(_read(out)[1])
    # errors: one line each, exit code 2
    assert main(["export-csv", str(tmp_path / "missing.jsonl"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "imageglove-poses", "version": 2}\n')
    assert main(["export-csv", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:1" in err and len(err.splitlines()) == 1
    assert main(["export-csv", str(poses), "--out", str(tmp_path / "no" / "x.csv")]) == 2
    assert "cannot write the CSV table" in capsys.readouterr().err
