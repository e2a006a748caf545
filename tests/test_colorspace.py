"""``colorspace``: HSV against ``colorsys`` (the standard library's oracle), hue distance and
circular mean by known values, and the sRGB transfer function against its standard's values."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from imageglove.colorspace import (
    circular_mean_hue_deg,
    hsv_from_rgb,
    hue_distance_deg,
    linear_to_srgb,
    srgb_to_linear,
)


def test_hsv_matches_colorsys(rng: np.random.Generator) -> None:
    rgb = np.concatenate(
        [
            rng.integers(0, 256, (3000, 3)),
            [[0, 0, 0], [255, 255, 255], [128, 128, 128], [255, 0, 0], [0, 255, 0], [0, 0, 255]],
            [[255, 0, 1], [255, 1, 0], [10, 10, 11]],  # hues just either side of 0°
        ]
    )
    h, s, v = hsv_from_rgb(rgb)
    want = np.array([colorsys.rgb_to_hsv(*(c / 255.0)) for c in rgb.astype(np.float64)])
    assert np.all((h >= 0.0) & (h < 360.0))
    np.testing.assert_allclose(
        hue_distance_deg(h, 360.0 * want[:, 0]), 0.0, atol=1e-9
    )  # colorsys gives 1.0 for some reds
    np.testing.assert_allclose(s, want[:, 1], atol=1e-12)
    np.testing.assert_allclose(v, 255.0 * want[:, 2], atol=1e-9)
    h1, s1, v1 = hsv_from_rgb(np.array([0.0, 0.0, 255.0]))
    assert (float(h1), float(s1), float(v1)) == (240.0, 1.0, 255.0)
    assert hsv_from_rgb(rng.integers(0, 256, (2, 4, 3)))[0].shape == (2, 4)


@pytest.mark.parametrize(
    ("a", "b", "want"),
    [
        (10.0, 350.0, 20.0),
        (0.0, 180.0, 180.0),
        (-10.0, 350.0, 0.0),
        (90.0, 45.0, 45.0),
        (720.0, 1.0, 1.0),
    ],
)
def test_hue_distance_known_values(a: float, b: float, want: float) -> None:
    assert float(hue_distance_deg(a, b)) == pytest.approx(want, abs=1e-12)
    assert float(hue_distance_deg(b, a)) == pytest.approx(want, abs=1e-12)


def test_hue_distance_broadcasts() -> None:
    d = hue_distance_deg(np.array([0.0, 90.0])[:, None], np.array([0.0, 180.0, 270.0]))
    np.testing.assert_allclose(d, [[0.0, 180.0, 90.0], [90.0, 90.0, 180.0]])


def test_circular_mean_hue() -> None:
    m = circular_mean_hue_deg(np.array([350.0, 10.0]))  # 0°, not the arithmetic 180°
    assert 0.0 <= m < 360.0 and float(hue_distance_deg(m, 0.0)) < 1e-9
    assert circular_mean_hue_deg(np.array([80.0, 100.0])) == pytest.approx(90.0)
    assert circular_mean_hue_deg(np.array([300.0])) == pytest.approx(300.0)
    assert 0.0 <= circular_mean_hue_deg(np.array([200.0, 260.0])) < 360.0


def test_srgb_transfer_known_values_and_round_trip() -> None:
    # IEC 61966-2-1: the linear segment below 0.04045, 0.5 encodes about 0.214 linear
    np.testing.assert_allclose(
        srgb_to_linear(np.array([0.0, 0.04045, 0.5, 1.0])),
        [0.0, 0.04045 / 12.92, 0.21404114, 1.0],
        atol=1e-8,
    )
    v = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(v)), v, atol=1e-12)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(v)), v, atol=1e-12)
    assert np.all(np.diff(srgb_to_linear(v)) > 0)  # monotone: no kink at the seam
