from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from imageglove.bench import render_sequence, track_sequence
from imageglove.camera import default_camera
from imageglove.errors import InputError
from imageglove.glove import default_glove
from imageglove.hand import DIGITS, JOINT_NAMES
from imageglove.io.posestream import (
    FORMAT_VERSION,
    PoseStream,
    PoseStreamWriter,
    encode_pose,
    pose_to_record,
    read_poses,
    read_truth,
)
from imageglove.pipeline import Method, TrackerOptions
from imageglove.pose import DigitStatus, HandPose, PalmStatus, TruthFrame
from pose_factory import make_pose

V1 = Path(__file__).parent / "data" / "posestream-v1"


def _pose(i: int, rng: np.random.Generator, *, lost_palm: bool = False) -> HandPose:
    T = np.eye(4)
    T[:3, 3] = rng.normal(0, 50, 3) + [0, 0, 450]
    tips_px = rng.uniform(0, 600, (5, 2))
    tips_px[2] = np.nan  # middle cap not seen
    return make_pose(
        frame_index=i,
        timestamp_s=i / 30,
        palm_status="lost" if lost_palm else "measured",
        T_camera_palm=T,
        digit_statuses=["fixed", "seen", "lost", "seen", "predicted"],
        confidences=[0, 0.9, 0, 0.8, 0.3],
        tips_px=tips_px,
        tips_camera=rng.normal(0, 50, (5, 3)),
        angles_rad=rng.uniform(-0.3, 1.5, (5, 4)),
        timings_ms={"total_ms": 2.5},
    )


def _write(path: Path, items) -> Path:
    with PoseStreamWriter(path) as w:
        for item in items:
            w.write(item)
    return path


@pytest.fixture(scope="module")
def tracked() -> dict[Method, tuple[list[HandPose], list[TruthFrame]]]:
    """Both methods tracking a fist whose frames 5-7 show no hand: seen, predicted and lost
    digits, a predicted and a lost palm."""
    camera, glove = default_camera(), default_glove()
    seq = render_sequence("fist", camera, glove, frames=10, seed=0)
    images = list(seq.images)
    for k in (5, 6, 7):
        images[k] = np.full_like(images[k], 90)
    seq = dataclasses.replace(seq, images=tuple(images))
    return {m: (track_sequence(seq, camera, glove, m), list(seq.truth)) for m in Method}


@pytest.mark.parametrize("method", list(Method))
def test_tracked_poses_round_trip_exactly(tracked, method: Method, tmp_path: Path) -> None:
    poses, _ = tracked[method]
    assert TrackerOptions(method=method).method is method
    statuses = {d.status for p in poses for d in p.digits}
    palms = {p.palm.status for p in poses}
    # the stream holds what the test is about
    assert DigitStatus.SEEN in statuses and PalmStatus.MEASURED in palms
    if method is Method.FULL:
        assert DigitStatus.PREDICTED in statuses and PalmStatus.PREDICTED in palms
    else:
        assert {DigitStatus.LOST, DigitStatus.FIXED} <= statuses and PalmStatus.LOST in palms
    path = _write(tmp_path / "p.jsonl", poses)
    back = list(read_poses(path))
    assert back == poses  # every array and float bit for bit, NaN equal to NaN
    assert all(p.method == method.value for p in back)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    for line in text.splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))


def test_a_changed_pose_is_not_equal(tracked, tmp_path: Path) -> None:
    """The round-trip test can fail: one angle off by one ulp is told apart."""
    poses, _ = tracked[Method.FULL]
    back = list(read_poses(_write(tmp_path / "p.jsonl", poses)))
    d = back[3].digits[1]
    angles = d.angles_rad.copy()
    angles[2] = np.nextafter(angles[2], np.inf)
    changed = dataclasses.replace(d, angles_rad=angles)
    digits = back[3].digits[:1] + (changed,) + back[3].digits[2:]
    assert dataclasses.replace(back[3], digits=digits) != poses[3]


def test_truth_round_trips_exactly(tracked, tmp_path: Path) -> None:
    _, truth = tracked[Method.FULL]
    path = _write(tmp_path / "truth.jsonl", truth)
    assert list(read_truth(path)) == truth
    # a truth file read as poses gives the true poses
    assert list(read_poses(path)) == [t.pose for t in truth]
    rec = json.loads(path.read_text().splitlines()[0])
    assert set(rec["truth"]) == {"cap_visible_fraction", "marker_visible_fraction"}


def test_a_tracked_stream_is_not_ground_truth(tracked, tmp_path: Path) -> None:
    poses, _ = tracked[Method.THESIS]
    path = _write(tmp_path / "p.jsonl", poses[:2])
    with pytest.raises(InputError, match="no 'truth' member"):
        list(read_truth(path))


def test_pose_stream_arrays(tracked) -> None:
    poses, truth = tracked[Method.THESIS]
    s = PoseStream.from_poses(poses)
    assert len(s) == 10 and s.frames.tolist() == list(range(10))
    lost = [i for i, p in enumerate(poses) if p.T_camera_palm is None]
    assert lost and np.all(np.isnan(s.T_camera_palm[lost]))
    assert s.palm_status[lost[0]] == "lost"
    np.testing.assert_array_equal(s.angles_rad[4], poses[4].angles_rad())
    np.testing.assert_array_equal(s.tips_camera[0], poses[0].tips_camera())
    assert s.digit_status[0].tolist() == [d.status.value for d in poses[0].digits]
    assert np.all(s.cap_visible_fraction == 1.0)
    t = PoseStream.from_truth(truth)
    np.testing.assert_array_equal(t.cap_visible_fraction[2], truth[2].cap_visible_fraction)
    assert t.marker_visible_fraction[5] == truth[5].marker_visible_fraction


def test_each_line_is_self_describing_json(rng: np.random.Generator) -> None:
    pose = _pose(0, rng)
    rec = json.loads(encode_pose(pose))
    assert rec == pose_to_record(pose)
    assert rec["format"] == "imageglove-poses" and rec["version"] == FORMAT_VERSION == 2
    assert set(rec["digits"]) == set(DIGITS)
    for name in DIGITS:
        assert list(rec["digits"][name]["angles_rad"]) == list(JOINT_NAMES[name])
    assert rec["digits"]["middle"]["tip_px"] is None  # NaN throughout: one null
    assert rec["digits"]["index"]["joints_camera_mm"][0] == [None, None, None]
    assert rec["digits"]["index"]["gap_mm"] is None


def test_a_torn_last_line_is_skipped(tmp_path: Path, rng: np.random.Generator) -> None:
    path = _write(tmp_path / "p.jsonl", [_pose(i, rng) for i in range(3)])
    text = path.read_text()
    path.write_text(text + text.splitlines()[0][:57])  # a run killed mid-write
    assert len(list(read_poses(path))) == 3


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"format": "other"}\n', "not an imageglove pose-stream line"),
        ("garbage\n{}\n", "not valid JSON"),
        ("", "holds no frames"),
    ],
)
def test_bad_streams(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "p.jsonl"
    path.write_text(content)
    with pytest.raises(InputError, match=message):
        list(read_poses(path))


def test_unsupported_version(tmp_path: Path, rng: np.random.Generator) -> None:
    r = pose_to_record(_pose(0, rng))
    r["version"] = 99
    (tmp_path / "p.jsonl").write_text(json.dumps(r) + "\n")
    with pytest.raises(InputError, match="version 99 is not supported"):
        list(read_poses(tmp_path / "p.jsonl"))


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda r: r["digits"]["ring"].pop("angles_rad"), "angles_rad"),
        (lambda r: r["digits"]["ring"].update(status="tracking"), "digits.ring.status"),
        (lambda r: r["palm"].update(T_camera_palm=[[1, 2]]), "palm.T_camera_palm"),
        (lambda r: r["palm"].update(T_camera_palm=None), "null exactly when the palm is lost"),
        (lambda r: r["digits"]["thumb"].update(confidence="high"), "thumb.confidence"),
    ],
)
def test_malformed_records_name_the_line_and_field(
    tmp_path: Path, rng: np.random.Generator, change, message: str
) -> None:
    recs = [pose_to_record(_pose(i, rng)) for i in range(3)]
    change(recs[1])
    path = tmp_path / "p.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    with pytest.raises(InputError, match=message) as exc:
        list(read_poses(path))
    assert f"{path}:2" in str(exc.value)


def test_infinities_are_refused_not_written(rng: np.random.Generator) -> None:
    p = _pose(0, rng)
    d = dataclasses.replace(p.digits[0], tip_px=np.array([np.inf, 1.0]))
    with pytest.raises(ValueError, match="infinities"):
        encode_pose(dataclasses.replace(p, digits=(d, *p.digits[1:])))


# --------------------------------------------------------------------------- version 1


def _v1_lines(name: str) -> list[dict]:
    return [json.loads(line) for line in (V1 / name).read_text().splitlines()]


@pytest.mark.parametrize("name", ["poses-full.jsonl", "poses-thesis.jsonl"])
def test_version_1_files_of_main_f392012_read(name: str) -> None:
    """Files written by the old writer (tests/data/posestream-v1/README.md): statuses,
    angles, tips and the palm as they were, ``tracked`` read as ``seen``."""
    recs = _v1_lines(name)
    assert {r["version"] for r in recs} == {1}
    poses = list(read_poses(V1 / name))
    assert len(poses) == len(recs) == 12
    seen_any = False
    for rec, pose in zip(recs, poses, strict=True):
        assert pose.frame_index == rec["frame"] and pose.timestamp_s == rec["timestamp_s"]
        assert pose.method == "unknown"
        assert pose.palm.status.value == rec["palm"]["status"]
        if rec["palm"]["T_camera_palm"] is None:
            assert pose.T_camera_palm is None
        else:
            np.testing.assert_array_equal(pose.T_camera_palm, rec["palm"]["T_camera_palm"])
        assert pose.timings_ms == rec["timings_ms"]
        for d in pose.digits:
            r = rec["digits"][d.name]
            status = {"tracked": "seen"}.get(r["status"], r["status"])
            assert d.status.value == status
            seen_any |= r["status"] == "tracked"
            assert d.confidence == r["confidence"]
            deg = [r["joints_deg"][j] for j in JOINT_NAMES[d.name]]
            np.testing.assert_allclose(np.degrees(d.angles_rad), deg, rtol=0, atol=1e-12)
            if r["tip_camera_mm"] is None:
                assert np.all(np.isnan(d.joints_camera))
            else:
                np.testing.assert_array_equal(d.tip_camera, r["tip_camera_mm"])
                assert np.all(np.isnan(d.joints_camera[:3]))  # version 1 has no joints
                T = pose.T_camera_palm
                np.testing.assert_allclose(
                    d.tip_palm @ T[:3, :3].T + T[:3, 3], d.tip_camera, atol=1e-9
                )
            if r["tip_px"] is None:
                assert np.all(np.isnan(d.tip_px))
            else:
                np.testing.assert_array_equal(d.tip_px, r["tip_px"])
    assert seen_any
    statuses = {d.status for p in poses for d in p.digits}
    assert DigitStatus.PREDICTED in statuses or DigitStatus.LOST in statuses


def test_version_1_joints_from_the_hand_model() -> None:
    """Given the hand model the file was tracked with, a version-1 file's joints are the
    model's at its angles: the tips then agree with the file's to its rounding."""
    hand = default_glove().hand
    poses = list(read_poses(V1 / "poses-full.jsonl", hand=hand))
    plain = list(read_poses(V1 / "poses-full.jsonl"))
    for p, q in zip(poses, plain, strict=True):
        np.testing.assert_array_equal(p.joints_palm(), hand.joint_points_palm(p.angles_rad()))
        assert np.all(np.isfinite(p.joints_camera()))
        np.testing.assert_allclose(p.tips_camera(), q.tips_camera(), atol=0.01)


def test_version_1_truth_reads() -> None:
    recs = _v1_lines("truth.jsonl")
    truth = list(read_truth(V1 / "truth.jsonl"))
    assert len(truth) == 12
    for rec, t in zip(recs, truth, strict=True):
        caps = rec["truth"]["cap_visible_fraction"]
        assert t.cap_visible_fraction.tolist() == [caps[n] for n in DIGITS]
        assert t.marker_visible_fraction == rec["truth"]["marker_visible_fraction"]
        assert all(d.status is DigitStatus.SEEN for d in t.pose.digits)
    assert math.isfinite(float(PoseStream.from_truth(truth).tips_camera.sum()))


def test_version_1_scores_against_version_1_truth() -> None:
    from imageglove.evaluation import score

    s = score(
        PoseStream.from_poses(read_poses(V1 / "poses-thesis.jsonl")),
        PoseStream.from_truth(read_truth(V1 / "truth.jsonl")),
    )
    assert s["frames"] == 12
    assert 0 < s["fingertip_error_mm_median"] < 20
