from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imageglove.glove import default_glove
from imageglove.hand import DIGITS, Coupling, s_curve_coupling

GLOVE = default_glove()


def eq_4_3(L1: float, L2: float, L3: float, th: np.ndarray) -> np.ndarray:
    """Thesis eq. 4.3 written out as printed (θ0 the DH abduction angle)."""
    t0, t1, t2, t3 = th
    reach = L3 * np.cos(t1 + t2 + t3) + L2 * np.cos(t1 + t2) + L1 * np.cos(t1)
    return np.array(
        [
            np.cos(t0) * reach,
            np.sin(t0) * reach,
            L3 * np.sin(t1 + t2 + t3) + L2 * np.sin(t1 + t2) + L1 * np.sin(t1),
        ]
    )


def dh_chain(L: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Table 4.1 multiplied out link by link (Craig's modified DH)."""

    def link(alpha: float, a: float, theta: float) -> np.ndarray:
        ca, sa, ct, st_ = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        return np.array(
            [
                [ct, -st_, 0, a],
                [st_ * ca, ct * ca, -sa, 0],
                [st_ * sa, ct * sa, ca, 0],
                [0, 0, 0, 1],
            ]
        )

    T = (
        link(0, 0, th[0])
        @ link(np.pi / 2, 0, th[1])
        @ link(0, L[0], th[2])
        @ link(0, L[1], th[3])
        @ link(0, L[2], 0.0)
    )
    return T[:3, 3]


@pytest.mark.parametrize("name", DIGITS)
def test_fk_matches_eq_4_3_and_table_4_1(name: str, rng: np.random.Generator) -> None:
    d = GLOVE.hand.digit(name)
    for _ in range(50):
        a = rng.uniform(d.limits_rad[:, 0], d.limits_rad[:, 1])
        th = a.copy()
        th[0] *= d.abduction_sign
        tip = d.joint_points_base(a)[3]
        np.testing.assert_allclose(tip, eq_4_3(*d.lengths_mm, th), atol=1e-9)
        np.testing.assert_allclose(tip, dh_chain(d.lengths_mm, th), atol=1e-9)


def test_flexion_bends_toward_the_palm_and_abduction_toward_the_thumb() -> None:
    idx = GLOVE.hand.digit("index")
    straight = idx.tip_palm(np.zeros(4))
    bent = idx.tip_palm(np.radians([0, 30, 0, 0]))
    assert bent[2] > straight[2] + 10  # palm frame z points out of the palm
    radial = idx.tip_palm(np.radians([15, 0, 0, 0]))
    thumb_x = GLOVE.hand.digit("thumb").T_palm_base[0, 3]
    assert np.sign(radial[0] - straight[0]) == np.sign(thumb_x)
    left = default_glove("left")
    li = left.hand.digit("index")
    assert np.sign(
        li.tip_palm(np.radians([15, 0, 0, 0]))[0] - li.tip_palm(np.zeros(4))[0]
    ) == np.sign(left.hand.digit("thumb").T_palm_base[0, 3])


def test_link_lengths_are_respected(rng: np.random.Generator) -> None:
    d = GLOVE.hand.digit("middle")
    p = d.joint_points_palm(rng.uniform(d.limits_rad[:, 0], d.limits_rad[:, 1]))
    np.testing.assert_allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), d.lengths_mm)


@settings(max_examples=40, deadline=None)
@given(start=st.floats(0.05, 0.95), t=st.floats(0, 1))
def test_s_curve_coupling_spans_the_range_and_is_monotonic(start: float, t: float) -> None:
    c = s_curve_coupling(np.radians(90), np.radians(100), start_slope=start)
    m = np.radians(100)
    np.testing.assert_allclose(c.flexion1(0.0), 0.0, atol=1e-12)
    np.testing.assert_allclose(c.flexion1(m), np.radians(90), atol=1e-12)
    assert c.flexion1_slope(t * m) > 0
    # slow-fast-slow: the slope peaks at mid-range
    assert c.flexion1_slope(m / 2) >= c.flexion1_slope(t * m) - 1e-12


def test_coupling_slope_is_the_derivative() -> None:
    c = Coupling(alpha=-0.4, beta=0.7, gamma=0.3, delta=0.66)
    t, h = 0.8, 1e-6
    np.testing.assert_allclose(
        c.flexion1_slope(t), (c.flexion1(t + h) - c.flexion1(t - h)) / (2 * h), rtol=1e-8
    )


def test_trajectory_follows_the_couplings() -> None:
    d = GLOVE.hand.digit("ring")
    theta2, tips = d.trajectory_palm(20)
    assert theta2[0] == d.limits_rad[2, 0] and theta2[-1] == d.limits_rad[2, 1]
    for t, p in zip(theta2, tips, strict=True):
        a = np.array([0.0, d.coupling.flexion1(t), t, d.coupling.flexion3(t)])
        np.testing.assert_allclose(p, d.tip_palm(a), atol=1e-9)


def test_clamp_respects_table_3_2() -> None:
    d = GLOVE.hand.digit("index")
    a = d.clamp(np.radians([-40, 120, -10, 95]))
    np.testing.assert_allclose(np.degrees(a), [-20, 90, 0, 80])


@pytest.mark.parametrize(
    "broken",
    ["last row", "not orthonormal", "reflection", "nan translation", "3x4"],
)
def test_digit_refuses_a_base_that_is_not_a_rigid_transform(broken: str) -> None:
    d = GLOVE.hand.digit("index")
    T = np.array(d.T_palm_base)
    if broken == "last row":
        T[3, 0] = 0.1
    elif broken == "not orthonormal":
        T[:3, :3] *= 1.01
    elif broken == "reflection":
        T[:3, 0] *= -1.0
    elif broken == "nan translation":
        T[0, 3] = np.nan
    else:
        T = T[:3]
    with pytest.raises(ValueError, match="index: T_palm_base must be a finite 4x4 rigid"):
        replace(d, T_palm_base=T)
    replace(d, T_palm_base=np.array(d.T_palm_base))  # the original passes
