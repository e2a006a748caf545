"""End to end: rendered gloved-hand frames in, errors in mm and degrees out."""

from __future__ import annotations

import numpy as np
import pytest

from imageglove.bench import render_sequence, track_sequence
from imageglove.camera import default_camera
from imageglove.errors import InputError
from imageglove.evaluation import score
from imageglove.glove import default_glove
from imageglove.pipeline import DigitStatus, Method, PalmStatus, Tracker, TrackerOptions
from imageglove.synth.motions import MotionName, make_motion
from imageglove.synth.render import GloveRenderer
from pose_factory import as_stream

CAMERA = default_camera()
GLOVE = default_glove()


@pytest.fixture(scope="module")
def thesis_runs() -> dict[str, dict]:
    out = {}
    for i, name in enumerate(("fist", "scissors", "open", "free")):
        seq = render_sequence(name, CAMERA, GLOVE, frames=36, seed=100 + i)
        est = track_sequence(seq, CAMERA, GLOVE, Method.THESIS)
        out[name] = score(as_stream(est), as_stream(list(seq.truth)))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fist", "scissors", "open"])
def test_thesis_method_on_the_thesis_experiments(thesis_runs: dict, name: str) -> None:
    s = thesis_runs[name]
    assert s["fingertip_error_mm_median"] < 2.5
    assert s["joint_error_deg_median"] < 4.0
    assert s["palm_rotation_error_deg_median"] < 0.5
    assert s["palm_translation_error_mm_median"] < 1.0
    assert s["tracked_fraction"] >= 0.95


@pytest.mark.slow
def test_thesis_method_cannot_see_abduction_or_the_thumb(thesis_runs: dict) -> None:
    """The thesis fixes abduction and the thumb: free motion shows what that costs."""
    free = thesis_runs["free"]
    assert free["abduction_error_deg_median"] > 3.0
    assert free["thumb_error_deg_median"] > 3.0
    assert free["fingertip_error_mm_median"] > thesis_runs["open"]["fingertip_error_mm_median"]


def test_pose_contents_and_statuses() -> None:
    seq = render_sequence("open", CAMERA, GLOVE, frames=3, seed=7)
    tracker = Tracker(CAMERA, GLOVE, options=TrackerOptions(method=Method.THESIS))
    pose = tracker.process(seq.images[0], 0.0)
    assert pose.palm_status is PalmStatus.MEASURED
    assert pose.digit("thumb").status is DigitStatus.FIXED
    assert pose.digit("thumb").confidence == 0.0
    for name in ("index", "middle", "ring", "little"):
        d = pose.digit(name)
        assert d.status is DigitStatus.SEEN and 0.0 < d.confidence <= 1.0
        # the tip in the camera frame is the palm-frame tip moved by the palm pose
        T = pose.T_camera_palm
        np.testing.assert_allclose(d.tip_camera, T[:3, :3] @ d.tip_palm + T[:3, 3])
        assert d.ik_iterations >= 0 and d.ik_residual_mm < 1.0
    assert set(pose.timings_ms) >= {"caps_ms", "marker_ms", "fingertip_ms", "ik_ms", "total_ms"}


def test_no_marker_means_palm_lost_and_no_confident_digit() -> None:
    tracker = Tracker(CAMERA, GLOVE)
    blank = np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8)
    pose = tracker.process(blank, 0.0)
    assert pose.palm_status is PalmStatus.LOST and pose.T_camera_palm is None
    assert all(d.status is DigitStatus.LOST and d.confidence == 0.0 for d in pose.digits)
    assert all(np.all(np.isnan(d.tip_camera)) for d in pose.digits)


def test_a_hidden_cap_is_reported_lost_by_the_thesis_method() -> None:
    seq = render_sequence("open", CAMERA, GLOVE, frames=2, seed=3)
    frame = seq.images[1].copy()
    tracker = Tracker(CAMERA, GLOVE, options=TrackerOptions(method=Method.THESIS))
    tracker.process(seq.images[0], 0.0)
    # paint over the index cap with the glove's grey: the cap is no longer visible
    u, v = np.round(seq.truth[1].pose.digit("index").tip_px).astype(int)
    frame[v - 25 : v + 25, u - 25 : u + 25] = 170
    pose = tracker.process(frame, 1 / 30)
    assert pose.digit("index").status is DigitStatus.LOST
    assert pose.digit("index").confidence == 0.0
    assert pose.digit("middle").status is DigitStatus.SEEN


@pytest.mark.parametrize(
    "frame, message",
    [
        (np.zeros((480, 640), np.uint8), "shape"),
        (np.zeros((480, 640, 3), np.float32), "uint8"),
        (np.zeros((240, 320, 3), np.uint8), "does not match the camera"),
        ([[1, 2, 3]], "NumPy array"),
    ],
)
def test_garbage_frames_are_rejected(frame: object, message: str) -> None:
    with pytest.raises(InputError, match=message):
        Tracker(CAMERA, GLOVE).process(frame, 0.0)  # type: ignore[arg-type]


# ----------------------------------------------------------------------- the full method


@pytest.fixture(scope="module")
def both_methods() -> dict[str, dict[str, dict]]:
    out: dict[str, dict[str, dict]] = {"thesis": {}, "full": {}}
    for i, name in enumerate(("fist", "scissors", "open", "free")):
        seq = render_sequence(name, CAMERA, GLOVE, frames=45, seed=200 + i)
        truth = as_stream(list(seq.truth))
        for m in (Method.THESIS, Method.FULL):
            est = track_sequence(seq, CAMERA, GLOVE, m)
            out[m.value][name] = score(as_stream(est), truth)
    return out


@pytest.mark.slow
def test_full_method_is_at_least_as_accurate_as_the_thesis(both_methods: dict) -> None:
    """Regression pin (issue 3): on the thesis's four experiments the full method is no
    worse than the thesis method, pooled over the experiments."""

    def pooled(method: str, key: str) -> float:
        return float(np.mean([both_methods[method][n][key] for n in both_methods[method]]))

    assert pooled("full", "all_joints_error_deg_median") <= pooled(
        "thesis", "all_joints_error_deg_median"
    )
    assert pooled("full", "fingertip_error_mm_median") <= pooled(
        "thesis", "fingertip_error_mm_median"
    )


@pytest.mark.slow
def test_full_method_estimates_the_thumb(both_methods: dict) -> None:
    free_full, free_thesis = both_methods["full"]["free"], both_methods["thesis"]["free"]
    assert free_full["thumb_error_deg_median"] < 6.0
    assert free_full["thumb_error_deg_median"] < free_thesis["thumb_error_deg_median"]
    for name in ("fist", "scissors", "open"):
        assert both_methods["full"][name]["thumb_tip_error_mm_median"] < 15.0


def test_full_method_recovers_a_spread_hand() -> None:
    """Abduction the thesis cannot see: an open hand with the fingers spread."""
    spread = np.radians([0.0, 12.0, 3.0, -8.0, -16.0])
    motion = make_motion(
        MotionName.OPEN,
        GLOVE,
        n_frames=30,
        fps=30.0,
        distance_mm=450.0,
        rng=np.random.default_rng(9),
    )
    angles = motion.angles_rad.copy()
    angles[:, 1:, 0] = spread[1:]
    renderer = GloveRenderer(CAMERA, GLOVE, rng=np.random.default_rng(10))
    trackers = {m: Tracker(CAMERA, GLOVE, options=TrackerOptions(method=m)) for m in Method}
    errs: dict[Method, list[float]] = {m: [] for m in Method}
    for k in range(30):
        img = renderer.render(motion.T_camera_palm[k], angles[k]).image_bgr
        for m, tr in trackers.items():
            est = tr.process(img, k / 30).angles_rad()
            errs[m] += list(np.degrees(np.abs(est[1:, 0] - angles[k, 1:, 0])))
    assert np.median(errs[Method.FULL]) < 2.0
    assert np.median(errs[Method.THESIS]) > 5.0


def _painted(frame: np.ndarray, px: list[float], half: int = 22) -> np.ndarray:
    out = frame.copy()
    u, v = (int(round(c)) for c in px)
    out[max(v - half, 0) : v + half, max(u - half, 0) : u + half] = 170  # glove grey
    return out


def test_a_hidden_cap_is_predicted_then_lost_then_reacquired() -> None:
    seq = render_sequence("open", CAMERA, GLOVE, frames=30, seed=5)
    tracker = Tracker(CAMERA, GLOVE)  # the full method is the default
    statuses, confidences = [], []
    for k, (img, ts) in enumerate(zip(seq.images, seq.timestamps_s, strict=True)):
        hidden = 5 <= k < 20  # half a second without the index cap
        frame = _painted(img, seq.truth[k].pose.digit("index").tip_px) if hidden else img
        d = tracker.process(frame, float(ts)).digit("index")
        statuses.append(d.status)
        confidences.append(d.confidence)
    assert all(s is DigitStatus.SEEN for s in statuses[:5])
    predicted = [k for k, s in enumerate(statuses) if s is DigitStatus.PREDICTED]
    lost = [k for k, s in enumerate(statuses) if s is DigitStatus.LOST]
    assert predicted and predicted[0] == 5 and lost and lost[0] > predicted[-1]
    assert all(k < 20 for k in predicted + lost)
    # never a confident pose for a cap nobody saw: below any tracked one, decaying
    c = [confidences[k] for k in predicted]
    assert max(c) <= 0.5 and all(a >= b for a, b in zip(c[:-1], c[1:], strict=True))
    assert all(confidences[k] == 0.0 for k in lost)
    assert statuses[21] is DigitStatus.SEEN  # reacquired once visible again


def test_palm_is_predicted_over_a_short_gap_then_lost() -> None:
    seq = render_sequence("open", CAMERA, GLOVE, frames=30, seed=6)
    tracker = Tracker(CAMERA, GLOVE)
    statuses = []
    for k, (img, ts) in enumerate(zip(seq.images, seq.timestamps_s, strict=True)):
        frame = img
        if k >= 10:  # the marker covered from frame 10 on
            T = seq.truth[k].pose.T_camera_palm
            c = CAMERA.project(T[:3, 3])
            frame = _painted(img, c.tolist(), half=45)
        pose = tracker.process(frame, float(ts))
        statuses.append(pose.palm_status)
        if pose.palm_status is PalmStatus.PREDICTED:
            truth_T = seq.truth[k].pose.T_camera_palm
            assert np.linalg.norm(pose.T_camera_palm[:3, 3] - truth_T[:3, 3]) < 10.0
    assert statuses[9] is PalmStatus.MEASURED
    assert statuses[10] is PalmStatus.PREDICTED
    assert statuses[-1] is PalmStatus.LOST


@pytest.mark.slow
def test_palm_source_is_reported_and_the_thesis_detects_only() -> None:
    seq = render_sequence("fist", CAMERA, GLOVE, frames=40, seed=1)
    sources: dict[Method, set] = {m: set() for m in Method}
    for m in Method:
        tracker = Tracker(CAMERA, GLOVE, options=TrackerOptions(method=m))
        for img, ts in zip(seq.images, seq.timestamps_s, strict=True):
            pose = tracker.process(img, float(ts))
            if pose.palm_status is PalmStatus.MEASURED:
                sources[m].add(pose.palm.source.value)
            else:
                assert pose.palm.source is None
    assert sources[Method.THESIS] == {"detected"}
    assert sources[Method.FULL] - {"detected"}  # a covered marker is tracked, not lost
