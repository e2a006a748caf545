"""Fingertip caps: a colour lookup table, per-class masks and region centroids (thesis §4.1).

An RGB lookup table (LUT) labels every pixel with a colour class: 0 is background, ``k + 1``
is cap ``k`` (``DIGITS`` order). Per-class erosion removes noise; the largest remaining
region of each class is that cap and its centroid (thesis eq. 4.1, the mean of the region's
pixel coordinates) is the fingertip's image position.

Membership rule (``build_lut``). Each LUT cell is judged by the colour at its centre, in
HSV terms: value ``V = max(R, G, B)``, saturation ``S = (max - min) / max`` and hue ``H``
(degrees). ``S`` and ``H`` do not change when all three channels are scaled by one factor,
so the rule holds from shadow to highlight:

1. ``V < min_value``: background (dark shadows, the black marker, where noise makes hue
   meaningless);
2. ``S < min_saturation``: background (white and grey glove cloth, pale skin, neutral
   clutter);
3. otherwise the class whose reference hue is nearest, if that hue distance is at most
   ``hue_tol_deg``; else background (skin, orange and brown lie between the red and yellow
   caps' hues). Where the brightest channel is in the table's top cell it may be clipped,
   and clipping shifts hue (an overexposed light blue drifts toward cyan), so there a
   class's hue is also any hue ``min(255, g * reference)`` takes for ``1 <= g <= 1.5``.

Speed: detection runs on a frame resized by ``scale`` with ``INTER_AREA``; the LUT is
indexed with one ``cv2.LUT`` and one gather; all classes are eroded together and labelled
in one connected-components pass; each cap's centroid is then refined at full resolution
inside its small bounding box. Its time per frame is in docs/benchmark.md (``caps_ms``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np

from imageglove.colorspace import hsv_from_rgb, hue_distance_deg
from imageglove.errors import InputError

if TYPE_CHECKING:
    from imageglove.glove import GloveProfile

#: Axis ratio (minor / major of the region's second-moment ellipse) at and above which a
#: region counts as round: a round cap seen 60° off its axis.
_ROUND_AXIS_RATIO = 0.5

#: The brightest overexposure, relative to its reference colour, at which a clipped cap
#: keeps its class (membership rule, step 3).
_MAX_OVEREXPOSURE = 1.5

#: Regions wider or taller than this (full-resolution pixels) keep the resized frame's
#: centroid: relabelling their box at full resolution would cost more than the rest of
#: the frame, and a cap that large is under 10 cm from a 640×480 webcam.
_REFINE_MAX_SIDE_PX = 128


@dataclass(frozen=True)
class ColorLUT:
    """A colour-class lookup table.

    Parameters
    ----------
    table : (2**bits, 2**bits, 2**bits) uint8
        Indexed ``[b >> (8 - bits), g >> (8 - bits), r >> (8 - bits)]``: 0 is background,
        ``k + 1`` is class ``k``.
    bits : int
        Bits kept per channel, 1–8.
    """

    table: np.ndarray
    bits: int

    def __post_init__(self) -> None:
        if not (isinstance(self.bits, (int, np.integer)) and 1 <= int(self.bits) <= 8):
            raise InputError(f"LUT bits must be an integer from 1 to 8, got {self.bits!r}")
        n = 1 << int(self.bits)
        t = np.array(self.table)  # a private copy: the caller's array stays writable
        if t.shape != (n, n, n) or t.dtype != np.uint8:
            raise InputError(
                f"LUT table for {self.bits} bits must be ({n}, {n}, {n}) uint8, "
                f"got {t.shape} {t.dtype}"
            )
        t.setflags(write=False)
        object.__setattr__(self, "table", t)
        object.__setattr__(self, "bits", int(self.bits))

    @property
    def num_classes(self) -> int:
        """The number of cap classes: the largest label in the table."""
        return int(self.table.max())


@dataclass(frozen=True)
class CapObservations:
    """Where each cap was seen in one frame.

    Parameters
    ----------
    pixels : (K, 2) float64, pixels
        Centroid ``(u, v)`` of each cap at full resolution (integer coordinates are pixel
        centres); NaN where the cap was not seen.
    pixel_counts : (K,) int64, full-resolution pixels
        Area of the cap's region after erosion on the resized frame, times ``(1/scale)²``;
        0 where nothing of the class remained.
    confidence : (K,) float64, in [0, 1]
        ``min(1, area / confident_pixels) · min(1, axis_ratio / 0.5)``, with
        ``axis_ratio`` the minor over the major axis of the region's second-moment
        ellipse: grows with the area and drops for slivers that no round cap makes
        (a cable, an edge of a coloured object); 0 where not seen.
    seen : (K,) bool
        False where the cap is hidden or its region is smaller than ``min_pixels``.
    """

    pixels: np.ndarray
    pixel_counts: np.ndarray
    confidence: np.ndarray
    seen: np.ndarray

    def __post_init__(self) -> None:
        p = np.array(self.pixels, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"CapObservations.pixels must be (K, 2), got shape {p.shape}")
        fields = {
            "pixels": p,
            "pixel_counts": np.array(self.pixel_counts, dtype=np.int64),
            "confidence": np.array(self.confidence, dtype=np.float64),
            "seen": np.array(self.seen, dtype=bool),
        }
        for name, a in fields.items():
            if a.shape[:1] != p.shape[:1] or a.ndim != (2 if name == "pixels" else 1):
                raise InputError(
                    f"CapObservations.{name} must have one row per cap "
                    f"({p.shape[0]}), got shape {a.shape}"
                )
            a.setflags(write=False)
            object.__setattr__(self, name, a)


def _check_frame(frame_bgr: np.ndarray) -> None:
    if (
        not isinstance(frame_bgr, np.ndarray)
        or frame_bgr.ndim != 3
        or frame_bgr.shape[2] != 3
        or frame_bgr.dtype != np.uint8
        or frame_bgr.shape[0] == 0
        or frame_bgr.shape[1] == 0
    ):
        got = (
            f"{type(frame_bgr).__name__}"
            if not isinstance(frame_bgr, np.ndarray)
            else f"shape {frame_bgr.shape} {frame_bgr.dtype}"
        )
        raise InputError(f"a frame must be an (H, W, 3) uint8 BGR image, got {got}")


def _axis_ratio(mask: np.ndarray) -> float:
    """Minor over major axis of a binary region's second-moment ellipse, in [0, 1]."""
    m = cv2.moments(mask, binaryImage=True)
    a, b, c = m["mu20"], m["mu11"], m["mu02"]
    root = math.hypot(a - c, 2.0 * b)
    return math.sqrt(max(a + c - root, 0.0) / (a + c + root)) if a + c > 0 else 1.0


def _classify(
    rgb: np.ndarray,
    ref_hue: np.ndarray,
    overexposed_hue: np.ndarray,
    clip_value: float,
    *,
    hue_tol_deg: float,
    min_saturation: float,
    min_value: float,
) -> np.ndarray:
    """The membership rule (module docstring) for (..., 3) RGB colours → (...) uint8.

    ``ref_hue`` is (K,) degrees; ``overexposed_hue`` (K, G) degrees, the references' hues
    when overexposed, apply where ``max(R, G, B) >= clip_value``.
    """
    h, s, v = hsv_from_rgb(rgb)
    d = hue_distance_deg(h[..., None], ref_hue)
    clipped = v >= clip_value
    d[clipped] = np.minimum(
        d[clipped], hue_distance_deg(h[clipped][:, None, None], overexposed_hue).min(axis=-1)
    )
    nearest = d.argmin(axis=-1)
    ok = (
        (v >= min_value)
        & (s >= min_saturation)
        & (np.take_along_axis(d, nearest[..., None], axis=-1)[..., 0] <= hue_tol_deg)
    )
    return np.where(ok, nearest + 1, 0).astype(np.uint8)


#: ``build_lut``'s default gates (membership rule above); ``doctor`` judges near misses
#: against the same numbers.
HUE_TOL_DEG = 15.0
MIN_SATURATION = 0.45
MIN_VALUE = 50.0


def build_lut(
    reference_rgb: np.ndarray,
    *,
    bits: int = 5,
    hue_tol_deg: float = HUE_TOL_DEG,
    min_saturation: float = MIN_SATURATION,
    min_value: float = MIN_VALUE,
) -> ColorLUT:
    """A lookup table that labels each cap's colour, robust to brightness.

    Parameters
    ----------
    reference_rgb : (K, 3) uint8, sRGB
        One reference colour per cap, in ``DIGITS`` order (``GloveProfile.cap_colors_rgb``).
    bits : int
        Bits kept per channel; 5 gives a 32 KiB table.
    hue_tol_deg : float, degrees
        Largest hue distance from a reference colour that still belongs to its class.
    min_saturation : float, in [0, 1]
        Least HSV saturation ``(max - min) / max`` of a cap pixel.
    min_value : float, 0–255
        Least ``max(R, G, B)`` of a cap pixel.

    Returns
    -------
    ColorLUT
        Cells labelled by the rule in the module docstring, judged at each cell's centre.

    Raises
    ------
    InputError
        Bad shapes or parameters, a reference colour too grey or too dark to pass the
        gates, or two reference hues within ``2 * hue_tol_deg`` of each other (their
        classes would overlap).
    """
    ref = np.asarray(reference_rgb)
    if ref.ndim != 2 or ref.shape[1] != 3 or not 1 <= ref.shape[0] <= 255:
        raise InputError(
            f"reference colours must be (K, 3) RGB with 1 <= K <= 255, got shape {ref.shape}"
        )
    if not (np.issubdtype(ref.dtype, np.integer) and ref.min() >= 0 and ref.max() <= 255):
        raise InputError(f"reference colours must be 0-255 integers, got {ref.dtype}")
    if not (isinstance(bits, (int, np.integer)) and 1 <= bits <= 8):
        raise InputError(f"bits must be an integer from 1 to 8, got {bits!r}")
    if not 0.0 < hue_tol_deg <= 180.0:
        raise InputError(f"hue_tol_deg must be in (0, 180] degrees, got {hue_tol_deg}")
    if not 0.0 < min_saturation <= 1.0:
        raise InputError(f"min_saturation must be in (0, 1], got {min_saturation}")
    if not 0.0 <= min_value <= 255.0:
        raise InputError(f"min_value must be in [0, 255], got {min_value}")
    ref_hue, ref_sat, ref_val = hsv_from_rgb(ref)

    def reject(k: int, why: str) -> InputError:
        return InputError(
            f"reference colour {k} (RGB {tuple(int(c) for c in ref[k])}: saturation "
            f"{ref_sat[k]:.2f}, value {ref_val[k]:.0f}) {why}; a cap colour needs saturation "
            f">= {min_saturation} and value >= {min_value} (choose a more vivid colour or "
            f"lower the gate)"
        )

    dull = np.flatnonzero((ref_sat < min_saturation) | (ref_val < min_value))
    if dull.size:
        raise reject(int(dull[0]), "is too grey or too dark for a cap")
    gap = hue_distance_deg(ref_hue[:, None], ref_hue[None, :]) + np.diag(np.full(len(ref), 360.0))
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    if gap[i, j] <= 2.0 * hue_tol_deg:
        raise InputError(
            f"reference colours {i} and {j} are {gap[i, j]:.0f}° apart in hue; each cap's "
            f"class reaches {hue_tol_deg}° either side of its hue, so caps need hues more "
            f"than {2.0 * hue_tol_deg}° apart (lower hue_tol_deg or choose other colours)"
        )
    n = 1 << int(bits)
    centre = (np.arange(n) + 0.5) * (256.0 / n) - 0.5  # mean of the 8-bit values a cell holds
    gains = np.linspace(1.0, _MAX_OVEREXPOSURE, 51)
    overexposed_hue = hsv_from_rgb(np.minimum(ref[:, None, :] * gains[:, None], 255.0))[0]
    g, r = np.meshgrid(centre, centre, indexing="ij")
    table = np.empty((n, n, n), np.uint8)
    for plane, b in enumerate(centre):  # one blue plane at a time keeps 8 bits in memory
        table[plane] = _classify(
            np.stack([r, g, np.full_like(r, b)], axis=-1),
            ref_hue,
            overexposed_hue,
            centre[-1],
            hue_tol_deg=hue_tol_deg,
            min_saturation=min_saturation,
            min_value=min_value,
        )
    shift = 8 - int(bits)
    got = table[ref[:, 2] >> shift, ref[:, 1] >> shift, ref[:, 0] >> shift]
    bad = np.flatnonzero(got != np.arange(1, len(ref) + 1))
    if bad.size:
        raise reject(
            int(bad[0]), f"is so near the gates that its {bits}-bit table cell is background"
        )
    return ColorLUT(table, int(bits))


class CapDetector:
    """Finds every cap in a frame; holds the LUT and the options, reusable across frames.

    Parameters
    ----------
    lut : ColorLUT
    scale : float, in (0, 1]
        Detection runs on the frame resized by this factor (``INTER_AREA``).
    erode_px : int, pixels of the resized frame
        Radius of the square structuring element; at least 1 (erosion also separates caps
        of different colours that touch, so one connected-components pass labels them all).
    min_pixels : int, full-resolution pixels
        Least area after erosion for a cap to count as seen.
    confident_pixels : int, full-resolution pixels
        Area at and above which the size term of the confidence is 1.
    refine : bool
        Measure each cap's centroid at full resolution inside its bounding box (the
        resized frame's centroid is several times coarser on synthetic caps).
    """

    def __init__(
        self,
        lut: ColorLUT,
        *,
        scale: float = 0.5,
        erode_px: int = 1,
        min_pixels: int = 24,
        confident_pixels: int = 200,
        refine: bool = True,
    ) -> None:
        if not isinstance(lut, ColorLUT):
            raise InputError(f"lut must be a ColorLUT (see build_lut), got {type(lut).__name__}")
        if not 0.0 < scale <= 1.0:
            raise InputError(f"scale must be in (0, 1], got {scale}")
        if not (isinstance(erode_px, (int, np.integer)) and erode_px >= 1):
            raise InputError(f"erode_px must be an integer >= 1, got {erode_px!r}")
        if not (isinstance(min_pixels, (int, np.integer)) and min_pixels >= 1):
            raise InputError(f"min_pixels must be an integer >= 1, got {min_pixels!r}")
        if not confident_pixels >= min_pixels:
            raise InputError(
                f"confident_pixels ({confident_pixels}) must be at least min_pixels ({min_pixels})"
            )
        self.lut = lut
        self.scale = float(scale)
        self.erode_px = int(erode_px)
        self.min_pixels = int(min_pixels)
        self.confident_pixels = int(confident_pixels)
        self.refine = bool(refine)
        self.num_classes = lut.num_classes
        self._flat = lut.table.reshape(-1)
        bits = lut.bits
        q = np.arange(256, dtype=np.uint16 if 3 * bits <= 16 else np.int32) >> (8 - bits)
        # One cv2.LUT turns (b, g, r) into three disjoint bit fields of the flat index.
        self._index_lut = np.stack([q << (2 * bits), q << bits, q], axis=-1)[None]
        self._kernel = np.ones((2 * self.erode_px + 1,) * 2, np.uint8)

    def _label(self, image_bgr: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class labels of an (H, W, 3) uint8 BGR image (not validated)."""
        f: np.ndarray = cv2.LUT(image_bgr, self._index_lut)
        return self._flat.take(f[..., 0] | f[..., 1] | f[..., 2])

    def _erode(self, labels: np.ndarray) -> np.ndarray:
        """Per-class erosion: a pixel keeps its label where its whole neighbourhood has it."""
        lo = cv2.erode(labels, self._kernel)
        hi = cv2.dilate(labels, self._kernel)
        return cv2.bitwise_and(lo, cv2.compare(lo, hi, cv2.CMP_EQ))

    def _refine(
        self, frame_bgr: np.ndarray, k: int, box: tuple[int, int, int, int]
    ) -> tuple[float, float] | None:
        """Centroid of class ``k``'s largest full-resolution region inside ``box``.

        Not eroded: the resized frame's erosion already chose the region, and taking the
        largest component drops detached speckle. None if no pixel of ``box`` has class
        ``k`` (a region made of mixed colours whose average has it).
        """
        x0, y0, x1, y1 = box
        mask = (self._label(frame_bgr[y0:y1, x0:x1]) == k + 1).astype(np.uint8)
        n, _, stats, cents = cv2.connectedComponentsWithStats(
            mask, connectivity=8, ltype=cv2.CV_16U
        )
        if n < 2:
            return None
        i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        return float(cents[i, 0]) + x0, float(cents[i, 1]) + y0

    def detect(
        self,
        frame_bgr: np.ndarray,
        *,
        roi: tuple[int, int, int, int] | None = None,
        expected_px: np.ndarray | None = None,
        gate_px: float | np.ndarray = np.inf,
    ) -> CapObservations:
        """Every cap's centroid in one frame.

        Parameters
        ----------
        frame_bgr : (H, W, 3) uint8, BGR
        roi : (x0, y0, x1, y1) pixels, optional
            Search only ``frame_bgr[y0:y1, x0:x1]`` (e.g. around the hand, so that a
            cap-coloured object elsewhere cannot win, and less is labelled); the
            centroids are still in full-frame pixels. Clipped to the frame.
        expected_px : (K, 2) float, pixels, optional
            Where each cap is expected (e.g. predicted from the last frame). A cap with a
            finite expectation takes the region whose centroid is nearest it, and counts
            as not seen when none is within ``gate_px``; a NaN row (or no expectation)
            takes the largest region, as the thesis does.
        gate_px : float or (K,) float, pixels
            How far from its expectation a cap's region may be (per cap or for all).

        Returns
        -------
        CapObservations
            One row per class of the LUT, in class order.

        Raises
        ------
        InputError
            ``frame_bgr`` is not an (H, W, 3) uint8 image.
        """
        _check_frame(frame_bgr)
        if roi is not None:
            H, W = frame_bgr.shape[:2]
            x0, y0 = max(0, int(roi[0])), max(0, int(roi[1]))
            x1, y1 = min(W, int(roi[2])), min(H, int(roi[3]))
            if x1 - x0 < 2 or y1 - y0 < 2:
                K = self.num_classes
                return CapObservations(
                    np.full((K, 2), np.nan), np.zeros(K, np.int64), np.zeros(K), np.zeros(K, bool)
                )
            x0, x1 = self._whole_blocks(x0, x1, W)
            y0, y1 = self._whole_blocks(y0, y1, H)
            shifted = None if expected_px is None else np.asarray(expected_px) - (x0, y0)
            obs = self._detect(frame_bgr[y0:y1, x0:x1], shifted, gate_px)
            return CapObservations(
                obs.pixels + (x0, y0), obs.pixel_counts, obs.confidence, obs.seen
            )
        return self._detect(frame_bgr, expected_px, gate_px)

    def _whole_blocks(self, lo: int, hi: int, size: int) -> tuple[int, int]:
        """``[lo, hi)`` grown (or, at the frame's edge, shifted or cut) to a whole number of
        the resize's blocks when ``1 / scale`` is a whole number: ``INTER_AREA`` by an exact
        integer factor is OpenCV's fast path; one pixel more or less falls back to its
        general area resampling, an order of magnitude slower."""
        n = round(1.0 / self.scale)
        if n < 2 or abs(n * self.scale - 1.0) > 1e-9 or (hi - lo) % n == 0:
            return lo, hi
        grown = lo + -(-(hi - lo) // n) * n
        if grown <= size:
            return lo, grown
        if grown - lo <= size:  # at the frame's far edge: shift the box back
            return size - (grown - lo), size
        return lo, lo + (hi - lo) // n * n

    def _detect(
        self, frame_bgr: np.ndarray, expected_px: np.ndarray | None, gate_px: float | np.ndarray
    ) -> CapObservations:
        H, W = frame_bgr.shape[:2]
        gates = np.broadcast_to(np.asarray(gate_px, dtype=np.float64), (self.num_classes,))
        w, h = max(1, round(W * self.scale)), max(1, round(H * self.scale))
        small = (
            frame_bgr
            if (w, h) == (W, H)
            else cv2.resize(frame_bgr, (w, h), interpolation=cv2.INTER_AREA)
        )
        kx, ky = W / w, H / h  # full-resolution pixels per resized pixel
        eroded = self._erode(self._label(small))
        # Distinct 8-connected components never share a 2×2 block, which bounds their count.
        ltype = cv2.CV_16U if ((w + 1) // 2) * ((h + 1) // 2) < 65535 else cv2.CV_32S
        n, cc, stats, cents = cv2.connectedComponentsWithStats(eroded, connectivity=8, ltype=ltype)
        fg = eroded > 0
        cls = np.zeros(n, np.uint8)  # erosion left every component a single class
        cls[cc[fg]] = eroded[fg]  # type: ignore[index]  # OpenCV's stubs: labels int|float
        K = self.num_classes
        pixels = np.full((K, 2), np.nan)
        counts = np.zeros(K, np.int64)
        conf = np.zeros(K)
        # The refinement box grows the eroded region back by what erosion took, plus the
        # anti-aliased rim.
        pad = math.ceil((self.erode_px + 1) * max(kx, ky)) + 1
        for k in range(K):
            comps = np.flatnonzero(cls == k + 1)
            if comps.size == 0:
                continue
            if expected_px is not None and np.all(np.isfinite(expected_px[k])):
                big = comps[stats[comps, cv2.CC_STAT_AREA] * kx * ky >= self.min_pixels]
                if big.size == 0:
                    continue
                full = (cents[big] + 0.5) * (kx, ky) - 0.5
                dist = np.linalg.norm(full - expected_px[k], axis=1)
                j = int(np.argmin(dist))
                if dist[j] > gates[k]:
                    continue
                i = int(big[j])
            else:
                i = int(comps[np.argmax(stats[comps, cv2.CC_STAT_AREA])])
            left, top, bw, bh, area = (int(x) for x in stats[i])
            counts[k] = round(area * kx * ky)
            if counts[k] < self.min_pixels:
                continue
            # Resized pixel j covers full-resolution centres around (j + 0.5)·k − 0.5.
            pixels[k] = (cents[i] + 0.5) * (kx, ky) - 0.5
            if self.refine and max(bw * kx, bh * ky) <= _REFINE_MAX_SIDE_PX:
                box = (
                    max(0, math.floor(left * kx) - pad),
                    max(0, math.floor(top * ky) - pad),
                    min(W, math.ceil((left + bw) * kx) + pad),
                    min(H, math.ceil((top + bh) * ky) + pad),
                )
                refined = self._refine(frame_bgr, k, box)
                if refined is not None:
                    pixels[k] = refined
            region = (cc[top : top + bh, left : left + bw] == i).astype(np.uint8)
            conf[k] = min(1.0, counts[k] / self.confident_pixels) * min(
                1.0, _axis_ratio(region) / _ROUND_AXIS_RATIO
            )
        return CapObservations(pixels, counts, conf, ~np.isnan(pixels[:, 0]))

    __call__ = detect


def label_image(frame_bgr: np.ndarray, lut: ColorLUT) -> np.ndarray:
    """Class label of every pixel.

    Parameters
    ----------
    frame_bgr : (H, W, 3) uint8, BGR
    lut : ColorLUT

    Returns
    -------
    (H, W) uint8
        0 background, ``k + 1`` cap ``k``.

    Raises
    ------
    InputError
        ``frame_bgr`` is not an (H, W, 3) uint8 image.
    """
    _check_frame(frame_bgr)
    return CapDetector(lut)._label(frame_bgr)


def detect_caps(
    frame_bgr: np.ndarray,
    lut: ColorLUT,
    *,
    scale: float = 0.5,
    erode_px: int = 1,
    min_pixels: int = 24,
    confident_pixels: int = 200,
    refine: bool = True,
) -> CapObservations:
    """Every cap's image position in one frame (thesis §4.1, eq. 4.1).

    A one-call form of ``CapDetector(lut, ...).detect(frame_bgr)``; the parameters are
    ``CapDetector``'s. Build the detector once when processing a stream.
    """
    return CapDetector(
        lut,
        scale=scale,
        erode_px=erode_px,
        min_pixels=min_pixels,
        confident_pixels=confident_pixels,
        refine=refine,
    ).detect(frame_bgr)


# --------------------------------------------------------------------------- learned colours

#: The chromaticity spaces a learned colour model may classify in (``chromaticity``):
#: ``rg`` normalised ``(R, G) / (R + G + B)``; ``hs`` HSV saturation and hue as the point
#: ``(S cos H, S sin H)``; ``ab`` CIE L*a*b* a* and b* (sRGB, D65); ``crcb`` YCrCb Cr and Cb
#: (BT.601, OpenCV's). ``rg`` and ``hs`` do not change when all three channels are scaled by
#: one factor; ``ab`` and ``crcb`` do.
ColorSpace = Literal["rg", "hs", "ab", "crcb"]
COLOR_SPACES: tuple[str, ...] = ("rg", "hs", "ab", "crcb")


def chromaticity(rgb: np.ndarray, space: str) -> np.ndarray:
    """Two chromaticity coordinates of (..., 3) sRGB colours (0–255) in ``space``.

    Returns
    -------
    (..., 2) float64
        ``rg``: in [0, 1]; ``hs``: in [-1, 1]; ``ab``: CIE a*, b*; ``crcb``: 0–255.

    Raises
    ------
    InputError
        ``space`` is not one of ``COLOR_SPACES``.
    """
    c = np.asarray(rgb, dtype=np.float64)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    if space == "rg":
        total = np.maximum(r + g + b, 1e-6)
        return np.stack([r / total, g / total], axis=-1)
    if space == "hs":
        h, s, _ = hsv_from_rgb(c)
        rad = np.radians(h)
        return np.stack([s * np.cos(rad), s * np.sin(rad)], axis=-1)
    if space == "ab":
        flat = np.ascontiguousarray(c.reshape(-1, 1, 3) / 255.0, dtype=np.float32)
        lab = cv2.cvtColor(flat, cv2.COLOR_RGB2Lab).astype(np.float64)
        return lab[:, 0, 1:].reshape(*c.shape[:-1], 2)
    if space == "crcb":
        y = 0.299 * r + 0.587 * g + 0.114 * b
        return np.stack([(r - y) * 0.713 + 128.0, (b - y) * 0.564 + 128.0], axis=-1)
    raise InputError(f"unknown colour space {space!r}; choose from {', '.join(COLOR_SPACES)}")


@dataclass(frozen=True)
class ColorGaussian:
    """A normal distribution of chromaticities.

    Parameters
    ----------
    mean : (2,) float64, the space's units
    covariance : (2, 2) float64, symmetric positive definite
    """

    mean: np.ndarray
    covariance: np.ndarray

    def __post_init__(self) -> None:
        m = np.array(self.mean, dtype=np.float64)
        c = np.array(self.covariance, dtype=np.float64)
        if m.shape != (2,) or not np.all(np.isfinite(m)):
            raise InputError(f"mean must be two finite numbers, got shape {m.shape}")
        if c.shape != (2, 2) or not np.all(np.isfinite(c)):
            raise InputError(
                f"covariance must be a 2x2 matrix of finite numbers, got shape {c.shape}"
            )
        if abs(c[0, 1] - c[1, 0]) > 1e-9 * max(1.0, float(np.abs(c).max())):
            raise InputError(f"covariance must be symmetric, got {c.tolist()}")
        c[1, 0] = c[0, 1]
        if not (c[0, 0] > 0.0 and np.linalg.det(c) > 0.0):
            raise InputError(f"covariance must be positive definite, got {c.tolist()}")
        for name, a in (("mean", m), ("covariance", c)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def mahalanobis2(self, x: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance of (..., 2) points to the mean, (...)."""
        d = np.asarray(x, dtype=np.float64) - self.mean
        inv = np.linalg.inv(self.covariance)
        return np.einsum("...i,ij,...j->...", d, inv, d)

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Log of the normal density at (..., 2) points, (...)."""
        return (
            -0.5 * self.mahalanobis2(x)
            - 0.5 * math.log(np.linalg.det(self.covariance))
            - math.log(2.0 * math.pi)
        )


@dataclass(frozen=True)
class ColorModel:
    """Learned cap colours (``imageglove calibrate colors``, docs/calibration-colors.md).

    Parameters
    ----------
    space : one of ``COLOR_SPACES``
    caps : K ``ColorGaussian``, ``DIGITS`` order
    thresholds : (K,) float64, squared Mahalanobis distance
        The farthest a colour may be from its cap's mean and still belong to it.
    background : ``ColorGaussian``, at least one
        What is not a cap (skin, glove cloth, paper, the scene), as a mixture.
    min_value : float, 0–255
        Least ``max(R, G, B)`` of a cap pixel: darker pixels' chromaticity is noise.

    Membership (``classify_colors``): a colour is cap ``k`` when its value is at least
    ``min_value``, it is within cap ``k``'s threshold, cap ``k`` has the highest density of
    the caps that admit it, and that density beats every background component's.
    """

    space: str
    caps: tuple[ColorGaussian, ...]
    thresholds: np.ndarray
    background: tuple[ColorGaussian, ...]
    min_value: float = 40.0

    def __post_init__(self) -> None:
        if self.space not in COLOR_SPACES:
            raise InputError(
                f"unknown colour space {self.space!r}; choose from {', '.join(COLOR_SPACES)}"
            )
        if not 1 <= len(self.caps) <= 255:
            raise InputError(f"a colour model needs 1 to 255 cap classes, got {len(self.caps)}")
        if len(self.background) < 1:
            raise InputError("a colour model needs at least one background component")
        t = np.array(self.thresholds, dtype=np.float64)
        if t.shape != (len(self.caps),) or not np.all(np.isfinite(t)) or np.any(t <= 0):
            raise InputError(
                f"thresholds must be {len(self.caps)} positive numbers, got {t.tolist()}"
            )
        t.setflags(write=False)
        object.__setattr__(self, "thresholds", t)
        object.__setattr__(self, "caps", tuple(self.caps))
        object.__setattr__(self, "background", tuple(self.background))
        if not 0.0 <= float(self.min_value) <= 255.0:
            raise InputError(f"min_value must be in [0, 255], got {self.min_value}")
        object.__setattr__(self, "min_value", float(self.min_value))


def classify_colors(rgb: np.ndarray, model: ColorModel) -> np.ndarray:
    """The learned membership rule (``ColorModel``) for (..., 3) sRGB colours → (...) uint8:
    0 background, ``k + 1`` cap ``k``."""
    c = np.asarray(rgb, dtype=np.float64)
    x = chromaticity(c, model.space)
    cap_ll = np.stack([g.log_density(x) for g in model.caps], axis=-1)
    d2 = np.stack([g.mahalanobis2(x) for g in model.caps], axis=-1)
    cap_ll = np.where(d2 <= model.thresholds, cap_ll, -np.inf)
    best = cap_ll.argmax(axis=-1)
    best_ll = np.take_along_axis(cap_ll, best[..., None], axis=-1)[..., 0]
    bg_ll = np.max(np.stack([g.log_density(x) for g in model.background], axis=-1), axis=-1)
    ok = (c.max(axis=-1) >= model.min_value) & np.isfinite(best_ll) & (best_ll > bg_ll)
    return np.where(ok, best + 1, 0).astype(np.uint8)


def lut_from_model(model: ColorModel, *, bits: int = 5) -> ColorLUT:
    """A lookup table of a learned colour model, judged at each cell's centre.

    Raises
    ------
    InputError
        ``bits`` outside 1–8.
    """
    if not (isinstance(bits, (int, np.integer)) and 1 <= bits <= 8):
        raise InputError(f"bits must be an integer from 1 to 8, got {bits!r}")
    n = 1 << int(bits)
    centre = (np.arange(n) + 0.5) * (256.0 / n) - 0.5
    b, g, r = np.meshgrid(centre, centre, centre, indexing="ij")
    table = classify_colors(np.stack([r, g, b], axis=-1), model)
    return ColorLUT(table, int(bits))


def lut_for(glove: GloveProfile) -> ColorLUT:
    """The LUT a tracker uses for this glove: its learned colours (``glove.colors``) when
    calibrated, else the nominal cap colours' hue rule (``build_lut``)."""
    if glove.colors is not None:
        return lut_from_model(glove.colors)
    return build_lut(glove.cap_colors_rgb)
