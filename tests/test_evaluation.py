from __future__ import annotations

import cv2
import numpy as np
import pytest

from imageglove.evaluation import format_table, rotation_error_deg, score
from pose_factory import as_stream, make_pose, make_truth


def _frame(*, truth=None, **kw):
    """A tracked pose, or with ``truth`` (the visible fractions) a ground-truth frame."""
    return make_pose(**kw) if truth is None else make_truth(**truth, **kw)


@pytest.mark.parametrize("angle_deg", [1e-3, 0.05, 1.0, 45.0, 179.0])
def test_rotation_error_is_exact_from_tiny_to_large(
    angle_deg: float, rng: np.random.Generator
) -> None:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R_a = cv2.Rodrigues(rng.normal(size=3))[0]
    R_b = R_a @ cv2.Rodrigues(axis * np.radians(angle_deg))[0]
    got = rotation_error_deg(R_a[None], R_b[None])[0]
    assert got == pytest.approx(angle_deg, rel=1e-6, abs=1e-9)


def _rec(
    i: int,
    T: np.ndarray,
    tips: np.ndarray,
    angles: np.ndarray,
    *,
    statuses=("fixed",) + ("seen",) * 4,
    truth=None,
    palm="measured",
) -> object:
    return _frame(
        frame_index=i,
        timestamp_s=i / 30,
        palm_status=palm,
        T_camera_palm=T,
        digit_statuses=list(statuses),
        confidences=[1.0] * 5,
        tips_px=np.zeros((5, 2)),
        tips_camera=tips,
        angles_rad=angles,
        truth=truth,
        timings_ms={"total_ms": 3.0 + i},
    )


def test_score_measures_known_offsets() -> None:
    T = np.eye(4)
    T[:3, 3] = [0, 0, 450]
    tips = np.tile([10.0, 20.0, 450.0], (5, 1))
    ang = np.zeros((5, 4))
    truth = [
        _rec(
            i,
            T,
            tips,
            ang,
            truth={
                "cap_visible_fraction": {
                    n: 1.0 for n in ("thumb", "index", "middle", "ring", "little")
                },
                "marker_visible_fraction": 1.0,
            },
        )
        for i in range(4)
    ]
    T_est = T.copy()
    T_est[:3, 3] += [3.0, 4.0, 0.0]  # 5 mm off
    est_tips = tips + [0.0, 0.0, 2.0]  # 2 mm off
    est_ang = ang.copy()
    est_ang[1:, 2] = np.radians(6.0)  # PIP 6 degrees off
    est = [_rec(i, T_est, est_tips, est_ang) for i in range(3)]
    est.append(_rec(3, None, np.full((5, 3), np.nan), ang, palm="lost", statuses=("lost",) * 5))
    s = score(as_stream(est), as_stream(truth))
    assert s["frames"] == 4
    assert s["fingertip_error_mm_median"] == pytest.approx(2.0)
    assert s["palm_translation_error_mm_median"] == pytest.approx(5.0)
    assert s["palm_rotation_error_deg_median"] == pytest.approx(0.0, abs=1e-9)
    # flexion errors pool MCP, PIP and DIP of four fingers: one in three is 6 degrees
    assert s["joint_error_deg_median"] == pytest.approx(0.0, abs=1e-6)
    assert s["joint_error_deg_p95"] == pytest.approx(6.0, abs=1e-3)
    assert s["tracked_fraction"] == pytest.approx(0.75)  # the lost frame counts against
    assert s["ms_per_frame_median"] == pytest.approx(4.5)
    assert "fingertip error" in format_table({"x": s})


# --------------------------------------------------------------------------- temporal metrics

NAMES = ("thumb", "index", "middle", "ring", "little")
SEEN = {"cap_visible_fraction": dict.fromkeys(NAMES, 1.0), "marker_visible_fraction": 1.0}


def _stream(
    tips: np.ndarray,
    *,
    T: np.ndarray | None = None,
    start: int = 0,
    statuses=("fixed",) + ("seen",) * 4,
    truth=None,
    palm="measured",
    t0: float = 0.0,
) -> list:
    """Records for tips (N, 5, 3): frame numbers from ``start``, timestamps from ``t0``."""
    if T is None:
        T = np.eye(4)
        T[:3, 3] = [0, 0, 450]
    return [
        _frame(
            frame_index=start + i,
            timestamp_s=t0 + i / 30,
            palm_status=palm,
            T_camera_palm=T,
            digit_statuses=list(statuses),
            confidences=[1.0] * 5,
            tips_px=np.zeros((5, 2)),
            tips_camera=tips[i],
            angles_rad=np.zeros((5, 4)),
            truth=truth,
        )
        for i in range(len(tips))
    ]


def _circle(k: np.ndarray, *, radius: float = 60.0, step_rad: float = 0.278) -> np.ndarray:
    """(N, 5, 3) tips on a circle facing the camera, 16.7 mm a frame (0.5 m/s at 30 fps)."""
    phase = np.asarray(k, dtype=np.float64) * step_rad
    centre = np.array(
        [[0, -40.0, 450], [20, -60, 450], [0, -70, 450], [-20, -65, 450], [-40, -50, 450]]
    )
    offset = radius * np.stack([np.cos(phase), np.sin(phase), np.zeros_like(phase)], axis=1)
    return centre[None] + offset[:, None, :]


def _score(est_tips, true_tips, **kw) -> dict:
    return score(
        as_stream(_stream(est_tips, **kw)),
        as_stream(_stream(true_tips, truth=SEEN)),
    )


@pytest.mark.parametrize("amplitude_mm", [0.05, 0.2, 1.0])
def test_jitter_of_alternating_noise_is_its_amplitude(amplitude_mm: float) -> None:
    truth = np.tile(_circle(np.zeros(1)), (60, 1, 1))
    est = truth.copy()
    est[:, :, 0] += amplitude_mm * (-1.0) ** np.arange(60)[:, None]
    s = _score(est, truth)
    assert s["jitter_mm_std"] == pytest.approx(amplitude_mm, rel=1e-3)
    assert np.isnan(s["lag_frames"])  # a still hand has no lag


def test_jitter_of_gaussian_noise_sums_the_axes(rng: np.random.Generator) -> None:
    truth = np.tile(_circle(np.zeros(1)), (600, 1, 1))
    est = truth + rng.normal(0.0, 0.1, truth.shape)
    assert _score(est, truth)["jitter_mm_std"] == pytest.approx(0.1 * np.sqrt(3), rel=0.05)


def test_jitter_ignores_frames_not_tracked_and_moving_hands() -> None:
    truth = np.tile(_circle(np.zeros(1)), (40, 1, 1))
    est = truth.copy()
    est[::2, :, 1] += 0.3  # a 0.15 mm std square wave
    est[:10, 1:, 0] += 5.0  # a 5 mm jump while the digits are reported lost
    lost = ("fixed",) + ("lost",) * 4
    recs = _stream(est[:10], statuses=lost) + _stream(est[10:], start=10, t0=10 / 30)
    s = score(as_stream(recs), as_stream(_stream(truth, truth=SEEN)))
    assert s["jitter_mm_std"] == pytest.approx(0.15, rel=1e-3)
    moving = _circle(np.arange(40))
    assert np.isnan(_score(moving, moving)["jitter_mm_std"])


@pytest.mark.parametrize("delay", [2.3, 0.5, 0.0, -1.5])
def test_lag_of_a_delayed_copy_is_the_delay(delay: float) -> None:
    k = np.arange(60)
    s = _score(_circle(k - delay), _circle(k))
    assert s["lag_frames"] == pytest.approx(delay, abs=0.02)
    assert s["jitter_mm_std"] != s["jitter_mm_std"]  # NaN: nothing stands still


def test_lag_survives_noise_gaps_and_offsets(rng: np.random.Generator) -> None:
    k = np.arange(90)
    est = _circle(k - 1.7) + rng.normal(0.0, 0.5, (90, 5, 3)) + [1.0, -2.0, 3.0]
    middle_lost = ("fixed", "seen", "lost", "seen", "seen")
    recs = (
        _stream(est[:20])
        + _stream(est[20:30], start=20, t0=20 / 30, statuses=middle_lost)
        + _stream(est[30:], start=30, t0=30 / 30)
    )
    s = score(as_stream(recs), as_stream(_stream(_circle(k), truth=SEEN)))
    assert s["lag_frames"] == pytest.approx(1.7, abs=0.1)


def test_sequences_of_a_pooled_stream_are_scored_apart() -> None:
    """Two recordings one after another (frames continue, time restarts): a still hand at
    two places is two still stretches, not one jump; the second's lag is its own."""
    from imageglove.evaluation import segments

    still = np.tile(_circle(np.zeros(1)), (30, 1, 1))
    moved = still + [40.0, 0.0, 0.0]
    truth = _stream(still, truth=SEEN) + _stream(moved, start=30, truth=SEEN)
    est = _stream(still + [[0.1, 0, 0]] * (-1) ** np.arange(30)[:, None, None]) + _stream(
        moved, start=30
    )
    s = score(as_stream(est), as_stream(truth))
    assert s["jitter_mm_std"] == pytest.approx(0.05, rel=1e-3)  # (0.1 + 0) / 2
    assert [
        (g.start, g.stop) for g in segments(np.arange(60), np.r_[np.arange(30), np.arange(30)] / 30)
    ] == [(0, 30), (30, 60)]
    assert segments(np.array([3, 4, 6]), np.array([0.1, 0.2, 0.3])) == [slice(0, 2), slice(2, 3)]


def test_palm_availability_where_the_marker_is_partly_covered() -> None:
    """Of four partly covered frames: one within 5 mm and 3°, one 6 mm off, one 4° off, one
    lost; fully visible and mostly hidden frames do not count."""
    true_T = np.eye(4)
    true_T[:3, 3] = [0, 0, 450]
    tips = np.tile(_circle(np.zeros(1)), (6, 1, 1))
    visible = [0.7, 0.7, 0.7, 0.7, 1.0, 0.3]
    truth = []
    for i, v in enumerate(visible):
        truth += _stream(
            tips[i : i + 1],
            T=true_T,
            start=i,
            truth={"cap_visible_fraction": dict.fromkeys(NAMES, 1.0), "marker_visible_fraction": v},
        )
    offsets = [np.eye(4) for _ in range(6)]
    offsets[0][:3, 3] = [3.0, 3.9, 0.0]  # 4.92 mm: available
    offsets[1][:3, 3] = [6.0, 0.0, 0.0]
    offsets[2][:3, :3] = cv2.Rodrigues(np.radians([4.0, 0, 0]))[0]
    offsets[4][:3, 3] = [50.0, 0, 0]  # fully visible: not counted
    est = []
    for i in range(6):
        palm = "lost" if i == 3 else ("predicted" if i == 0 else "measured")
        est += _stream(
            tips[i : i + 1], T=None if i == 3 else true_T @ offsets[i], start=i, palm=palm
        )
    s = score(as_stream(est), as_stream(truth))
    assert s["partly_covered_frames"] == 4
    assert s["palm_available_fraction_partly_covered"] == pytest.approx(0.25)
    assert s["palm_translation_error_mm_partly_covered_median"] == pytest.approx(
        np.hypot(3.0, 3.9), abs=1e-6
    )  # of 4.92, 6 and 0 mm
    assert s["palm_rotation_error_deg_partly_covered_p95"] == pytest.approx(3.6, abs=1e-3)
    # the measured-palm errors keep their definition: predicted frames are left out
    # (measured: 6, 0, 50 and 0 mm)
    assert s["palm_translation_error_mm_median"] == pytest.approx(3.0)


def test_conditions_table_lists_every_condition_and_method() -> None:
    from imageglove.evaluation import format_conditions_table

    rows = {
        "baseline": {
            "thesis": {"fingertip_error_mm_median": 1.234, "lag_frames": None},
            "full": {"fingertip_error_mm_median": 0.5},
        },
        "mocap:x": {"thesis": {}},
    }
    text = format_conditions_table(rows)
    lines = text.splitlines()
    assert len(lines) == 2 + 3
    assert lines[2].startswith("baseline") and "1.23" in lines[2] and "full" in lines[3]
    assert lines[4].startswith("mocap:x") and lines[4].split()[-1] == "-"


def test_json_ready_makes_strict_json() -> None:
    import json

    from imageglove.evaluation import json_ready

    out = json_ready({"a": float("nan"), "b": [np.float64(1.5), np.inf], "c": {"d": np.int64(3)}})
    assert out == {"a": None, "b": [1.5, None], "c": {"d": 3}}
    json.dumps(out, allow_nan=False)
