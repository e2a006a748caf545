from __future__ import annotations

import numpy as np
import pytest

from imageglove.fingertip import (
    Trajectory,
    digit_trajectory,
    nearest_on_trajectory,
    ray_in_palm,
)
from imageglove.glove import default_glove


def brute_force(C: np.ndarray, e: np.ndarray, pts: np.ndarray) -> float:
    """Smallest ray–polyline distance: dense samples of the polyline, each one's exact
    distance to the ray (foot of the perpendicular, clamped to t >= 0)."""
    s = np.linspace(0, 1, 4001)[:, None]
    samples = np.concatenate([a + s * (b - a) for a, b in zip(pts[:-1], pts[1:], strict=True)])
    t = np.clip((samples - C) @ e, 0.0, None)
    return float(np.min(np.linalg.norm(samples - (C + t[:, None] * e), axis=1)))


@pytest.mark.parametrize("trial", range(8))
def test_nearest_point_matches_brute_force(trial: int) -> None:
    rng = np.random.default_rng(trial)
    pts = np.cumsum(rng.normal(0, 15, (6, 3)), axis=0)
    traj = Trajectory(np.linspace(0, 1, 6), pts)
    C = rng.normal(0, 50, 3) + np.array([0, 0, -500.0])
    target = pts[rng.integers(0, 6)] + rng.normal(0, 5, 3)
    e = (target - C) / np.linalg.norm(target - C)
    hit = nearest_on_trajectory(C, e, traj)
    ref = brute_force(C, e, pts)
    assert hit.gap_mm <= ref + 1e-9
    assert hit.gap_mm >= ref - 0.02  # samples every ~0.01 mm along each segment
    # Q is on the ray, R on the polyline, and |Q − R| is the reported gap
    q = hit.point_palm - C
    np.testing.assert_allclose(np.linalg.norm(np.cross(q, e)), 0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(hit.point_palm - hit.trajectory_point_palm),
                               hit.gap_mm, atol=1e-9)


def test_clamped_segment_ends_use_eq_4_14() -> None:
    traj = Trajectory(np.array([0.0, 1.0]), np.array([[0.0, 0, 0], [10.0, 0, 0]]))
    C = np.array([20.0, 0.0, -100.0])
    e = np.array([0.0, 0.0, 1.0])  # passes 10 mm beyond the segment's end
    hit = nearest_on_trajectory(C, e, traj)
    np.testing.assert_allclose(hit.trajectory_point_palm, [10, 0, 0])
    np.testing.assert_allclose(hit.point_palm, [20, 0, 0])
    assert hit.gap_mm == pytest.approx(10.0)
    assert hit.theta2_rad == pytest.approx(1.0)


def test_parallel_ray_and_segment() -> None:
    traj = Trajectory(np.array([0.0, 1.0]), np.array([[0.0, 5, 0], [0.0, 5, 10]]))
    hit = nearest_on_trajectory(np.array([0.0, 0, -50]), np.array([0.0, 0, 1]), traj)
    assert hit.gap_mm == pytest.approx(5.0)


def test_ray_through_a_coupled_tip_recovers_it(rng: np.random.Generator) -> None:
    glove = default_glove()
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # palm facing the camera, fingers up
    T[:3, 3] = [10.0, 20.0, 450.0]
    for name in ("index", "middle", "ring", "little"):
        d = glove.hand.digit(name)
        traj = digit_trajectory(d, samples=200)
        for th2 in rng.uniform(0.05, 1.7, 5):
            truth = d.tip_palm(d.coupled_angles([th2])[0])
            p_cam = T[:3, :3] @ truth + T[:3, 3]
            C, e = ray_in_palm(T, p_cam / np.linalg.norm(p_cam))
            hit = nearest_on_trajectory(C, e, traj)
            assert np.linalg.norm(hit.point_palm - truth) < 0.5
            assert abs(hit.theta2_rad - th2) < np.radians(1.0)
