"""End to end: rendered gloved-hand frames in, errors in mm and degrees out."""

from __future__ import annotations

import numpy as np
import pytest

from imageglove.bench import render_sequence, track_sequence
from imageglove.camera import default_camera
from imageglove.errors import InputError
from imageglove.evaluation import score
from imageglove.glove import default_glove
from imageglove.io.posestream import stream_from_records
from imageglove.pipeline import DigitStatus, Method, PalmStatus, Tracker

CAMERA = default_camera()
GLOVE = default_glove()


@pytest.fixture(scope="module")
def thesis_runs() -> dict[str, dict]:
    out = {}
    for i, name in enumerate(("fist", "scissors", "open", "free")):
        seq = render_sequence(name, CAMERA, GLOVE, frames=36, seed=100 + i)
        est = track_sequence(seq, CAMERA, GLOVE, Method.THESIS)
        out[name] = score(stream_from_records(est), stream_from_records(list(seq.truth)))
    return out


@pytest.mark.parametrize("name", ["fist", "scissors", "open"])
def test_thesis_method_on_the_thesis_experiments(thesis_runs: dict, name: str) -> None:
    s = thesis_runs[name]
    assert s["fingertip_error_mm_median"] < 2.5
    assert s["joint_error_deg_median"] < 4.0
    assert s["palm_rotation_error_deg_median"] < 0.5
    assert s["palm_translation_error_mm_median"] < 1.0
    assert s["tracked_fraction"] >= 0.95


def test_thesis_method_cannot_see_abduction_or_the_thumb(thesis_runs: dict) -> None:
    """The thesis fixes abduction and the thumb: free motion shows what that costs."""
    free = thesis_runs["free"]
    assert free["abduction_error_deg_median"] > 3.0
    assert free["thumb_error_deg_median"] > 3.0
    assert free["fingertip_error_mm_median"] > thesis_runs["open"]["fingertip_error_mm_median"]


def test_pose_contents_and_statuses() -> None:
    seq = render_sequence("open", CAMERA, GLOVE, frames=3, seed=7)
    tracker = Tracker(CAMERA, GLOVE)
    pose = tracker.process(seq.images[0], 0.0)
    assert pose.palm_status is PalmStatus.MEASURED
    assert pose.digit("thumb").status is DigitStatus.FIXED
    assert pose.digit("thumb").confidence == 0.0
    for name in ("index", "middle", "ring", "little"):
        d = pose.digit(name)
        assert d.status is DigitStatus.TRACKED and 0.0 < d.confidence <= 1.0
        # the tip in the camera frame is the palm-frame tip moved by the palm pose
        T = pose.T_camera_palm
        np.testing.assert_allclose(d.tip_camera, T[:3, :3] @ d.tip_palm + T[:3, 3])
        assert d.ik_iterations >= 0 and d.ik_residual_mm < 1.0
    assert set(pose.timings_ms) >= {"caps_ms", "marker_ms", "fingertip_ms", "ik_ms",
                                    "total_ms"}


def test_no_marker_means_palm_lost_and_no_confident_digit() -> None:
    tracker = Tracker(CAMERA, GLOVE)
    blank = np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8)
    pose = tracker.process(blank, 0.0)
    assert pose.palm_status is PalmStatus.LOST and pose.T_camera_palm is None
    assert all(d.status is DigitStatus.LOST and d.confidence == 0.0 for d in pose.digits)
    assert all(np.all(np.isnan(d.tip_camera)) for d in pose.digits)


def test_a_hidden_cap_is_reported_lost() -> None:
    seq = render_sequence("open", CAMERA, GLOVE, frames=2, seed=3)
    frame = seq.images[1].copy()
    tracker = Tracker(CAMERA, GLOVE)
    tracker.process(seq.images[0], 0.0)
    # paint over the index cap with the glove's grey: the cap is no longer visible
    u, v = np.round(seq.truth[1]["digits"]["index"]["tip_px"]).astype(int)
    frame[v - 25:v + 25, u - 25:u + 25] = 170
    pose = tracker.process(frame, 1 / 30)
    assert pose.digit("index").status is DigitStatus.LOST
    assert pose.digit("index").confidence == 0.0
    assert pose.digit("middle").status is DigitStatus.TRACKED


@pytest.mark.parametrize("frame, message", [
    (np.zeros((480, 640), np.uint8), "shape"),
    (np.zeros((480, 640, 3), np.float32), "uint8"),
    (np.zeros((240, 320, 3), np.uint8), "does not match the camera"),
    ([[1, 2, 3]], "NumPy array"),
])
def test_garbage_frames_are_rejected(frame: object, message: str) -> None:
    with pytest.raises(InputError, match=message):
        Tracker(CAMERA, GLOVE).process(frame, 0.0)  # type: ignore[arg-type]
