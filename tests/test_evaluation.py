from __future__ import annotations

import cv2
import numpy as np
import pytest

from imageglove.evaluation import format_table, rotation_error_deg, score
from imageglove.io.posestream import pose_record, stream_from_records


@pytest.mark.parametrize("angle_deg", [1e-3, 0.05, 1.0, 45.0, 179.0])
def test_rotation_error_is_exact_from_tiny_to_large(angle_deg: float,
                                                    rng: np.random.Generator) -> None:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R_a = cv2.Rodrigues(rng.normal(size=3))[0]
    R_b = R_a @ cv2.Rodrigues(axis * np.radians(angle_deg))[0]
    got = rotation_error_deg(R_a[None], R_b[None])[0]
    assert got == pytest.approx(angle_deg, rel=1e-6, abs=1e-9)


def _rec(i: int, T: np.ndarray, tips: np.ndarray, angles: np.ndarray, *,
         statuses=("fixed",) + ("tracked",) * 4, truth=None, palm="measured") -> dict:
    return pose_record(frame_index=i, timestamp_s=i / 30, palm_status=palm,
                       T_camera_palm=T, digit_statuses=list(statuses), confidences=[1.0] * 5,
                       tips_px=np.zeros((5, 2)), tips_camera=tips, angles_rad=angles,
                       truth=truth, timings_ms={"total_ms": 3.0 + i})


def test_score_measures_known_offsets() -> None:
    T = np.eye(4)
    T[:3, 3] = [0, 0, 450]
    tips = np.tile([10.0, 20.0, 450.0], (5, 1))
    ang = np.zeros((5, 4))
    truth = [_rec(i, T, tips, ang, truth={"cap_visible_fraction": {n: 1.0 for n in (
        "thumb", "index", "middle", "ring", "little")}, "marker_visible_fraction": 1.0})
        for i in range(4)]
    T_est = T.copy()
    T_est[:3, 3] += [3.0, 4.0, 0.0]  # 5 mm off
    est_tips = tips + [0.0, 0.0, 2.0]  # 2 mm off
    est_ang = ang.copy()
    est_ang[1:, 2] = np.radians(6.0)  # PIP 6 degrees off
    est = [_rec(i, T_est, est_tips, est_ang) for i in range(3)]
    est.append(_rec(3, None, np.full((5, 3), np.nan), ang, palm="lost",
                    statuses=("lost",) * 5))
    s = score(stream_from_records(est), stream_from_records(truth))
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
