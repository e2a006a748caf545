"""The estimators behind ``--method``: the registry, the protocol, and the pinned streams."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imageglove import estimators
from imageglove.bench import render_sequence
from imageglove.camera import CameraModel, default_camera
from imageglove.cli import main
from imageglove.cli.common import method_choices
from imageglove.estimators import (
    DigitEstimate,
    Estimate,
    Method,
    Observations,
    Previous,
    TrackingPolicy,
)
from imageglove.glove import GloveProfile, default_glove
from imageglove.io.posestream import read_poses
from imageglove.pipeline import DigitStatus, PalmStatus, Tracker, TrackerOptions
from pose_regression import GOLDEN, track_clips

CAMERA = default_camera()
GLOVE = default_glove()


def test_every_shipped_method_has_an_estimator_and_the_default_is_listed_last() -> None:
    assert set(estimators.ESTIMATORS) == {m.value for m in Method}
    assert method_choices() == ["thesis", "full"]
    assert TrackerOptions().method is Method.FULL


def test_policies_are_the_published_thesis_and_the_full_method() -> None:
    assert estimators.ThesisEstimator.policy == TrackingPolicy()  # nothing over time
    assert estimators.FullEstimator.policy == TrackingPolicy(
        partial_marker=True, palm_filter=True, angle_filter=True, predict_digits=True
    )
    for m in Method:
        tracker = Tracker(CAMERA, GLOVE, options=TrackerOptions(method=m))
        assert tracker.marker_detector.track_partial is (m is Method.FULL)


def test_an_unknown_method_names_the_known_ones() -> None:
    with pytest.raises(ValueError, match="no estimator named 'nope'; choose from thesis, full"):
        Tracker(CAMERA, GLOVE, options=TrackerOptions(method="nope"))  # type: ignore[arg-type]


class StraightFingers:
    """A toy method: every seen digit straight (all angles 0) with its cap's confidence;
    unseen digits predicted for a while (the tracker's gap policy), nothing filtered."""

    policy = TrackingPolicy(predict_digits=True)

    def __init__(self, camera: CameraModel, glove: GloveProfile, options: TrackerOptions) -> None:
        self.resets = 0
        self.previous: list[Previous] = []

    def reset(self) -> None:
        self.resets += 1

    def estimate(self, observations: Observations, previous: Previous) -> Estimate:
        self.previous.append(
            Previous(
                previous.angles_rad.copy(), previous.before_rad.copy(), previous.tracked.copy()
            )
        )
        caps = observations.caps
        digits = tuple(
            DigitEstimate(DigitStatus.SEEN, float(c), np.zeros(4)) if seen else None
            for seen, c in zip(caps.seen, caps.confidence, strict=True)
        )
        return Estimate(digits, 0.0, 0.0)


def test_a_new_method_is_one_class_and_one_registry_line(monkeypatch: pytest.MonkeyPatch) -> None:
    """docs/architecture.md, "Adding an estimator": the registry line is all the tracker and
    the command line need."""
    monkeypatch.setitem(estimators.ESTIMATORS, "straight", StraightFingers)
    assert method_choices() == ["thesis", "straight", "full"]
    tracker = Tracker(CAMERA, GLOVE, options=TrackerOptions(method="straight"))
    toy = tracker.estimator
    assert isinstance(toy, StraightFingers) and toy.resets == 1
    assert tracker.marker_detector.track_partial is False  # the policy's, not the default's

    seq = render_sequence("open", CAMERA, GLOVE, frames=2, seed=3)
    first = tracker.process(seq.images[0], 0.0)
    assert first.method == "straight"
    assert first.palm_status is PalmStatus.MEASURED
    straight_tips = GLOVE.hand.tips_palm(np.zeros((5, 4)))
    for i, d in enumerate(first.digits):
        assert d.status is DigitStatus.SEEN and d.confidence > 0.0
        np.testing.assert_array_equal(d.angles_rad, np.zeros(4))
        np.testing.assert_allclose(d.tip_palm, straight_tips[i], atol=1e-9)

    # the index cap painted over: the tracker, not the toy, predicts it
    frame = seq.images[1].copy()
    u, v = np.round(first.digit("index").tip_px).astype(int)
    frame[v - 25 : v + 25, u - 25 : u + 25] = 170
    second = tracker.process(frame, 1 / 30)
    index = second.digit("index")
    assert index.status is DigitStatus.PREDICTED and 0.0 < index.confidence <= 0.5
    assert second.digit("middle").status is DigitStatus.SEEN
    # what the toy was given: the open-hand start, then the straight hand it reported
    assert not toy.previous[0].tracked.any()
    assert toy.previous[1].tracked.all()
    np.testing.assert_array_equal(toy.previous[1].angles_rad, np.zeros((5, 4)))

    tracker.reset()
    assert toy.resets == 2


def test_track_runs_a_registered_method_by_name(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``imageglove track --method NAME`` needs only the registry line: no ``Method``
    member, no change to the command."""
    monkeypatch.setitem(estimators.ESTIMATORS, "straight", StraightFingers)
    assert (
        main(["render", "open", "--out", str(tmp_path / "r"), "--frames", "3", "--no-video"]) == 0
    )
    out = tmp_path / "poses.jsonl"
    assert (
        main(["track", str(tmp_path / "r" / "frames"), "--method", "straight", "--out", str(out)])
        == 0
    )
    poses = list(read_poses(out))
    assert len(poses) == 3 and {p.method for p in poses} == {"straight"}
    np.testing.assert_array_equal(poses[0].angles_rad()[1:], np.zeros((4, 4)))


def test_pose_streams_are_the_ones_pinned_before_the_split() -> None:
    """Both methods on three short bench clips give the poses the tracker gave before the
    methods were split into estimators (tests/pose_regression.py): every status and
    source equal, every number within 1e-6 (mm, radians, pixels)."""
    pinned = np.load(GOLDEN)
    now = track_clips()
    assert sorted(now) == sorted(pinned.files)
    for key in sorted(now):
        if now[key].dtype.kind == "f":
            np.testing.assert_allclose(now[key], pinned[key], rtol=0, atol=1e-6, err_msg=key)
        else:
            np.testing.assert_array_equal(now[key], pinned[key], err_msg=key)
