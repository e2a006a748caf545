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
    np.testing.assert_allclose(
        np.linalg.norm(hit.point_palm - hit.trajectory_point_palm), hit.gap_mm, atol=1e-9
    )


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


# ----------------------------------------------------------------- the coupled-tip surface

from imageglove.fingertip import (  # noqa: E402
    ProfileSet,
    digit_profile,
    estimate_on_surface,
    surface_hits,
    surface_hits_each,
)

FACING = np.eye(4)
FACING[:3, :3] = np.diag([1.0, -1.0, -1.0])
FACING[:3, 3] = [10.0, 20.0, 450.0]


def _ray_to(T: np.ndarray, p_palm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p_cam = T[:3, :3] @ p_palm + T[:3, 3]
    return ray_in_palm(T, p_cam / np.linalg.norm(p_cam))


@pytest.mark.parametrize("name", ["thumb", "index", "middle", "ring", "little"])
def test_surface_hits_contain_the_true_pose(name: str, rng: np.random.Generator) -> None:
    glove = default_glove()
    d = glove.hand.digit(name)
    prof = digit_profile(d, samples=200)
    found = 0
    for _ in range(40):
        th2 = rng.uniform(0.02, 0.98) * d.limits_rad[2, 1]
        abd = rng.uniform(*d.limits_rad[0])
        truth = d.coupled_angles(np.array([th2]), abd)[0]
        C, e = _ray_to(FACING, d.tip_palm(truth))
        Tb = d.T_palm_base
        hits = surface_hits(Tb[:3, :3].T @ (C - Tb[:3, 3]), Tb[:3, :3].T @ e, prof)
        for h in hits:
            # every hit is on the ray and on the surface
            p_palm = Tb[:3, :3] @ h.point_base + Tb[:3, 3]
            on_ray = np.linalg.norm(np.cross(p_palm - C, e))
            on_surface = d.tip_palm(
                d.coupled_angles(np.array([h.theta2_rad]), d.abduction_sign * h.theta0_rad)[0]
            )
            assert on_ray < 1e-6
            assert np.linalg.norm(on_surface - p_palm) < 0.3  # polyline chord vs curve
        err = [abs(h.theta2_rad - th2) + abs(d.abduction_sign * h.theta0_rad - abd) for h in hits]
        found += bool(err) and min(err) < np.radians(0.5)
    assert found >= 38  # grazing rays may miss the polyline's chords


def test_surface_hits_each_is_surface_hits_per_digit(rng: np.random.Generator) -> None:
    """The tracker's one pass over all five digits finds exactly what one call per digit
    finds, and nothing for a digit whose ray is NaN (its cap not seen)."""
    glove = default_glove()
    digits = glove.hand.digits
    pset = ProfileSet(tuple(digit_profile(d) for d in digits))
    rays_with_hits = 0
    for _ in range(20):
        c, e = [], []
        for d in digits:
            truth = d.coupled_angles(
                np.array([rng.uniform(0.0, d.limits_rad[2, 1])]), rng.uniform(*d.limits_rad[0])
            )[0]
            C, ed = _ray_to(FACING, d.tip_palm(truth))
            Tb = d.T_palm_base
            c.append(Tb[:3, :3].T @ (C - Tb[:3, 3]))
            e.append(Tb[:3, :3].T @ ed)
        c_all, e_all = np.array(c), np.array(e)
        hidden = int(rng.integers(len(digits)))
        e_all[hidden] = np.nan
        each = surface_hits_each(c_all, e_all, pset)
        for k, prof in enumerate(pset.profiles):
            if k == hidden:
                assert each[k] == []
                continue
            one = surface_hits(c[k], e[k], prof)
            assert len(one) == len(each[k])
            rays_with_hits += bool(one)
            for a, b in zip(one, each[k], strict=True):
                assert (a.theta0_rad, a.theta2_rad, a.t_mm, a.crossing) == (
                    b.theta0_rad,
                    b.theta2_rad,
                    b.t_mm,
                    b.crossing,
                )
    assert rays_with_hits >= 76  # of 80; grazing rays may miss the polyline's chords
    with pytest.raises(ValueError, match="one size"):
        ProfileSet((digit_profile(digits[0]), digit_profile(digits[1], samples=32)))


def test_estimate_on_surface_recovers_abduction_and_flexion(rng: np.random.Generator) -> None:
    d = default_glove().hand.digit("index")
    prof = digit_profile(d)
    errs = []
    for _ in range(30):
        truth = d.coupled_angles(np.array([rng.uniform(0.1, 1.5)]), rng.uniform(-0.3, 0.3))[0]
        C, e = _ray_to(FACING, d.tip_palm(truth))
        est = estimate_on_surface(d, prof, C, e, truth + rng.normal(0, 0.05, 4))
        errs.append(np.degrees(np.abs(est.angles_rad - truth)).max())
        assert est.gap_mm < 0.5 and 0.0 <= est.geometry <= 1.0  # chords can graze-miss
    assert np.median(errs) < 0.5


def test_a_ray_that_misses_reports_its_gap() -> None:
    d = default_glove().hand.digit("middle")
    truth = d.coupled_angles(np.array([0.8]), 0.0)[0]
    tip = d.tip_palm(truth)
    side = d.T_palm_base[:3, :3] @ np.array([0.0, 1.0, 0.0])  # across the finger
    C = tip + 450.0 * np.array([0.0, 0.0, 1.0]) + 8.0 * side
    e = (tip + 8.0 * side - C) / 450.0
    e /= np.linalg.norm(e)
    est = estimate_on_surface(d, digit_profile(d), C, e, truth)
    # abduction can absorb a sideways miss only within its ±20° limits; far out, a gap
    far = C + 200.0 * side
    e2 = (tip + 200.0 * side - far) / np.linalg.norm(tip + 200.0 * side - far)
    miss = estimate_on_surface(d, digit_profile(d), far, e2, truth)
    assert est.gap_mm < 1.0
    assert miss.gap_mm > 50.0 and miss.solutions == 0
