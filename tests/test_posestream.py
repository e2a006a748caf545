from __future__ import annotations

import json

import numpy as np
import pytest

from imageglove.errors import InputError
from imageglove.io.posestream import (
    PoseStreamWriter,
    pose_record,
    read_pose_stream,
)


def _record(i: int, rng: np.random.Generator, *, lost_palm: bool = False) -> dict:
    T = np.eye(4)
    T[:3, 3] = rng.normal(0, 50, 3) + [0, 0, 450]
    tips_px = rng.uniform(0, 600, (5, 2))
    tips_px[2] = np.nan  # middle cap not seen
    return pose_record(
        frame_index=i,
        timestamp_s=i / 30,
        palm_status="lost" if lost_palm else "measured",
        T_camera_palm=None if lost_palm else T,
        digit_statuses=["fixed", "seen", "lost", "seen", "predicted"],
        confidences=[0, 0.9, 0, 0.8, 0.3],
        tips_px=tips_px,
        tips_camera=rng.normal(0, 50, (5, 3)),
        angles_rad=rng.uniform(-0.3, 1.5, (5, 4)),
        timings_ms={"total_ms": 2.5},
    )


def test_write_read_round_trip(tmp_path, rng: np.random.Generator) -> None:
    recs = [_record(i, rng, lost_palm=(i == 3)) for i in range(6)]
    with PoseStreamWriter(tmp_path / "p.jsonl") as w:
        for r in recs:
            w.write(r)
    s = read_pose_stream(tmp_path / "p.jsonl")
    assert len(s) == 6 and s.frames.tolist() == list(range(6))
    assert s.palm_status[3] == "lost" and np.all(np.isnan(s.T_camera_palm[3]))
    np.testing.assert_allclose(s.T_camera_palm[0], recs[0]["palm"]["T_camera_palm"])
    assert np.all(np.isnan(s.tips_px[:, 2]))
    assert s.digit_status[0].tolist() == ["fixed", "seen", "lost", "seen", "predicted"]
    # angles survive the degrees-by-name detour to 1e-3 degrees
    for i, r in enumerate(recs):
        deg = [list(d["joints_deg"].values()) for d in r["digits"].values()]
        np.testing.assert_allclose(np.degrees(s.angles_rad[i]), deg, atol=1e-9)
    assert s.timings[0] == {"total_ms": 2.5}


def test_each_line_is_self_describing_json(tmp_path, rng: np.random.Generator) -> None:
    with PoseStreamWriter(tmp_path / "p.jsonl") as w:
        w.write(_record(0, rng))
    line = json.loads((tmp_path / "p.jsonl").read_text().splitlines()[0])
    assert line["format"] == "imageglove-poses" and line["version"] == 1
    assert set(line["digits"]["index"]["joints_deg"]) == {"mcp_abduction", "mcp", "pip", "dip"}
    assert set(line["digits"]["thumb"]["joints_deg"]) == {"cm_radial", "cm_palmar", "mp", "ip"}


def test_a_torn_last_line_is_skipped(tmp_path, rng: np.random.Generator) -> None:
    path = tmp_path / "p.jsonl"
    with PoseStreamWriter(path) as w:
        for i in range(3):
            w.write(_record(i, rng))
    text = path.read_text()
    path.write_text(text + text.splitlines()[0][:57])  # a run killed mid-write
    assert len(read_pose_stream(path)) == 3


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"format": "other"}\n', "not an imageglove pose-stream line"),
        ("garbage\n{}\n", "not valid JSON"),
        ("", "holds no frames"),
    ],
)
def test_bad_streams(tmp_path, content: str, message: str) -> None:
    path = tmp_path / "p.jsonl"
    path.write_text(content)
    with pytest.raises(InputError, match=message):
        read_pose_stream(path)


def test_unsupported_version(tmp_path, rng: np.random.Generator) -> None:
    r = _record(0, rng)
    r["version"] = 99
    (tmp_path / "p.jsonl").write_text(json.dumps(r) + "\n")
    with pytest.raises(InputError, match="version 99 is not supported"):
        read_pose_stream(tmp_path / "p.jsonl")
