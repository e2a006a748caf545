"""Colour-space helpers, each written once: HSV hue and its circular distance and mean, and
the sRGB transfer function.

Units: 8-bit channel values are 0–255 floats (RGB order unless a name says otherwise),
hue is degrees in ``[0, 360)``, saturation is 0–1, linear light is 0–1. OpenCV's own
``cvtColor`` HSV (hue halved to fit a byte) is used where a whole image is converted at
once; these are for colours and for the colour table, where exact hue matters.
"""

from __future__ import annotations

import math

import numpy as np


def hsv_from_rgb(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue, saturation and value of RGB colours (the hexcone model ``colorsys`` uses).

    Parameters
    ----------
    rgb : (..., 3) float or uint8, 0–255, RGB order

    Returns
    -------
    hue_deg : (...) float64, degrees in [0, 360); 0 for greys
    saturation : (...) float64, ``(max - min) / max`` in [0, 1]; 0 for black
    value : (...) float64, ``max(R, G, B)``, 0–255
    """
    c = np.asarray(rgb, dtype=np.float64)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    v = c.max(axis=-1)
    chroma = v - c.min(axis=-1)
    s = np.divide(chroma, v, out=np.zeros_like(v), where=v > 0)
    safe = np.where(chroma > 0, chroma, 1.0)
    h = np.where(
        v == r, (g - b) / safe, np.where(v == g, 2.0 + (b - r) / safe, 4.0 + (r - g) / safe)
    )
    return np.mod(60.0 * h, 360.0), s, v


def hue_distance_deg(a_deg: np.ndarray | float, b_deg: np.ndarray | float) -> np.ndarray:
    """Distance (degrees, 0…180) between hues round the colour circle (broadcast).

    Parameters
    ----------
    a_deg, b_deg : (...) float, degrees (any range: 350 and -10 are one hue)

    Returns
    -------
    (...) float64, degrees in [0, 180]
    """
    d = np.abs(np.asarray(a_deg) - np.asarray(b_deg)) % 360.0
    return np.minimum(d, 360.0 - d)


def circular_mean_hue_deg(hue_deg: np.ndarray) -> float:
    """Mean of hues on the colour circle (the direction of the mean unit vector), degrees
    in [0, 360): 350° and 10° average to 0°, not 180°.

    Parameters
    ----------
    hue_deg : (N,) float, degrees, N >= 1
    """
    hr = np.radians(hue_deg)
    mean = math.degrees(math.atan2(np.sin(hr).mean(), np.cos(hr).mean())) % 360.0
    return 0.0 if mean >= 360.0 else mean  # -1e-15 % 360 rounds to 360


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """Linear light (0–1) of sRGB-encoded values (0–1), IEC 61966-2-1's transfer function.

    Parameters
    ----------
    v : (...) float, 0–1 (8-bit values divided by 255)

    Returns
    -------
    (...) float64, linear light, 0–1
    """
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(v: np.ndarray) -> np.ndarray:
    """sRGB-encoded values (0–1) of linear light (0–1), the inverse of ``srgb_to_linear``.

    Parameters
    ----------
    v : (...) float, linear light, 0–1 (clip first: values above 1 encode above 1)

    Returns
    -------
    (...) float64, 0–1 (times 255 for 8-bit values)
    """
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1.0 / 2.4) - 0.055)
