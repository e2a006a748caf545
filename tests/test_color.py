"""Fingertip caps: the colour LUT's membership rule and the centroids on synthetic frames."""

from __future__ import annotations

import colorsys

import cv2
import numpy as np
import pytest

from imageglove.color import (
    CapDetector,
    CapObservations,
    ColorLUT,
    build_lut,
    detect_caps,
    label_image,
)
from imageglove.errors import InputError
from imageglove.glove import default_glove

CAPS_RGB = default_glove().cap_colors_rgb  # thesis colours, DIGITS order
W, H = 640, 480
#: Non-integer cap centres (u, v), px, spread like fingertips above a palm.
CENTRES = np.array(
    [[150.3, 221.7], [236.6, 111.2], [321.45, 90.8], [405.9, 112.35], [487.15, 160.6]]
)
SKIN_RGB = [
    (224, 172, 138),
    (141, 85, 36),
    (255, 219, 172),
    (198, 134, 66),
    (92, 51, 23),
    (232, 190, 172),
]
NEUTRAL_RGB = [
    (255, 255, 255),
    (205, 200, 200),
    (215, 210, 212),
    (128, 128, 128),
    (60, 60, 60),
    (30, 30, 30),
    (0, 0, 0),
]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240607)


@pytest.fixture(scope="module")
def lut() -> ColorLUT:
    return build_lut(CAPS_RGB)


def _bgr_pixels(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) RGB → a (1, N, 3) uint8 BGR image."""
    return np.ascontiguousarray(np.asarray(rgb, np.uint8)[None, :, ::-1])


def _hue_deg(rgb: tuple[int, int, int] | np.ndarray) -> float:
    return 360.0 * colorsys.rgb_to_hsv(*(float(c) / 255.0 for c in rgb))[0]


def _hue_gap(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def _clutter_bgr(rng: np.random.Generator) -> tuple[int, int, int]:
    """A random clutter colour: greyish, or of a hue at least 40° from every cap."""
    cap_hues = [_hue_deg(c) for c in CAPS_RGB]
    while True:
        c = rng.integers(0, 256, 3)
        _, s, _ = colorsys.rgb_to_hsv(*(c / 255.0))
        if s < 0.3 or min(_hue_gap(_hue_deg(c), h) for h in cap_hues) > 40.0:
            return int(c[2]), int(c[1]), int(c[0])


def _background(rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float64 BGR: clutter, a grey glove with fingers, skin, a palm marker."""
    img = np.empty((H, W, 3), np.uint8)
    img[:] = _clutter_bgr(rng)
    for _ in range(40):
        x, y = int(rng.integers(0, W)), int(rng.integers(0, H))
        w, h = (int(v) for v in rng.integers(10, 120, 2))
        cv2.rectangle(img, (x, y), (x + w, y + h), _clutter_bgr(rng), -1)
    cv2.rectangle(img, (220, 250), (420, 420), (200, 200, 205), -1)  # palm
    for u, v in CENTRES:
        cv2.line(img, (320, 300), (round(u), round(v)), (212, 210, 215), 26)  # fingers
    cv2.rectangle(img, (250, 420), (390, 480), SKIN_RGB[0][::-1], -1)  # wrist
    cv2.rectangle(img, (10, 400), (80, 470), SKIN_RGB[1][::-1], -1)  # someone else's hand
    cv2.rectangle(img, (280, 300), (360, 380), (20, 20, 20), -1)  # palm marker
    cv2.rectangle(img, (300, 320), (320, 340), (235, 235, 235), -1)
    cv2.rectangle(img, (330, 345), (345, 360), (235, 235, 235), -1)
    return cv2.GaussianBlur(img, (3, 3), 0.7).astype(np.float64)


def _draw_disc(img: np.ndarray, centre: np.ndarray, radius: float, rgb: np.ndarray) -> None:
    """Blend an anti-aliased disc (cv2.circle, 8 fractional bits) into float BGR ``img``."""
    mask = np.zeros(img.shape[:2], np.uint8)
    shift = 8
    cv2.circle(
        mask,
        (round(centre[0] * 2**shift), round(centre[1] * 2**shift)),
        round(radius * 2**shift),
        255,
        -1,
        cv2.LINE_AA,
        shift,
    )
    alpha = (mask / 255.0)[..., None]
    img *= 1.0 - alpha
    img += alpha * np.asarray(rgb, np.float64)[::-1]


def _finish(
    img: np.ndarray, rng: np.random.Generator, *, gain: float = 1.0, noise: float = 3.0
) -> np.ndarray:
    """Scale the brightness, add sensor noise and quantise to a uint8 BGR frame."""
    out = img * gain + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _glove_frame(
    rng: np.random.Generator,
    *,
    radius: float = 10.0,
    gain: float = 1.0,
    caps: tuple[int, ...] = (0, 1, 2, 3, 4),
) -> np.ndarray:
    img = _background(rng)
    for k in caps:
        _draw_disc(img, CENTRES[k], radius, CAPS_RGB[k])
    return _finish(img, rng, gain=gain)


# --------------------------------------------------------------------------- the LUT


def test_each_reference_colour_is_its_own_class_at_any_brightness(lut: ColorLUT) -> None:
    gains = np.linspace(0.6, 1.3, 8)
    scaled = np.clip(np.rint(CAPS_RGB[None] * gains[:, None, None]), 0, 255)
    labels = label_image(_bgr_pixels(scaled.reshape(-1, 3)), lut).reshape(len(gains), 5)
    np.testing.assert_array_equal(labels, np.tile(np.arange(1, 6), (len(gains), 1)))


@pytest.mark.parametrize("rgb", SKIN_RGB + NEUTRAL_RGB)
def test_skin_glove_grey_and_black_are_background(lut: ColorLUT, rgb: tuple) -> None:
    gains = np.linspace(0.6, 1.3, 8)
    scaled = np.clip(np.rint(np.outer(gains, rgb)), 0, 255)
    np.testing.assert_array_equal(label_image(_bgr_pixels(scaled), lut), 0)


def test_lut_follows_the_documented_rule(lut: ColorLUT, rng: np.random.Generator) -> None:
    # Oracle: colorsys HSV of each colour's 5-bit cell centre, gates at the defaults;
    # colours below the top cell (248), where no channel can be clipped.
    rgb = rng.integers(0, 248, (3000, 3))
    centre = (rgb >> 3) * 8 + 3.5
    cap_hues = [_hue_deg(c) for c in CAPS_RGB]
    expected = []
    for c in centre:
        h, s, v = colorsys.rgb_to_hsv(*(c / 255.0))
        gaps = [_hue_gap(360.0 * h, ch) for ch in cap_hues]
        k = int(np.argmin(gaps))
        expected.append(k + 1 if v * 255 >= 50 and s >= 0.45 and gaps[k] <= 15.0 else 0)
    labels = label_image(_bgr_pixels(rgb), lut)[0]
    np.testing.assert_array_equal(labels, expected)
    assert np.all(np.bincount(labels, minlength=6) > 0)  # every class and background occur


def test_overexposed_caps_keep_their_class(lut: ColorLUT) -> None:
    # Clipping shifts hue: light blue ×1.5 is (94, 255, 255), cyan, 18° from its reference.
    gains = np.linspace(1.0, 1.5, 11)
    clipped = np.minimum(np.rint(CAPS_RGB[None] * gains[:, None, None]), 255)
    assert _hue_gap(_hue_deg(clipped[-1, 4]), _hue_deg(CAPS_RGB[4])) > 15.0
    labels = label_image(_bgr_pixels(clipped.reshape(-1, 3)), lut).reshape(len(gains), 5)
    np.testing.assert_array_equal(labels, np.tile(np.arange(1, 6), (len(gains), 1)))
    # The same hue with no channel near clipping is beyond the tolerance: background.
    assert label_image(_bgr_pixels(np.rint(clipped[-1:, 4] * 0.8)), lut)[0, 0] == 0


def test_thesis_classes_keep_their_hues_apart(lut: ColorLUT) -> None:
    # Every cell of class k below the top cell lies within the tolerance of cap k's hue and
    # of no other cap's.
    n = 1 << lut.bits
    b, g, r = np.meshgrid(*((np.arange(n) + 0.5) * (256 / n) - 0.5,) * 3, indexing="ij")
    unclipped = np.maximum(np.maximum(b, g), r) < 248
    cap_hues = np.array([_hue_deg(c) for c in CAPS_RGB])
    for k in range(5):
        cell = (lut.table == k + 1) & unclipped
        cells = np.column_stack([r[cell], g[cell], b[cell]])
        gaps = np.array([[_hue_gap(_hue_deg(c), h) for h in cap_hues] for c in cells[::7]])
        assert gaps[:, k].max() <= 15.0
        assert np.delete(gaps, k, axis=1).min() > 15.0


@pytest.mark.parametrize("bits", [4, 6])
def test_other_table_sizes_label_the_same_colours(bits: int) -> None:
    lut = build_lut(CAPS_RGB, bits=bits)
    assert lut.table.shape == (1 << bits,) * 3
    colours = np.vstack([CAPS_RGB, SKIN_RGB, NEUTRAL_RGB])
    np.testing.assert_array_equal(
        label_image(_bgr_pixels(colours), lut)[0],
        [1, 2, 3, 4, 5] + [0] * (len(SKIN_RGB) + len(NEUTRAL_RGB)),
    )


def test_lut_table_is_read_only(lut: ColorLUT) -> None:
    with pytest.raises(ValueError, match="read-only"):
        lut.table[0, 0, 0] = 1


@pytest.mark.parametrize(
    ("refs", "kwargs", "match"),
    [
        ([[128, 128, 128], [216, 38, 42]], {}, "colour 0 .* too grey or too dark"),
        ([[31, 160, 69], [20, 5, 5]], {}, "colour 1 .* too grey or too dark"),
        # Saturation 0.454 passes the gate, its cell centre (203.5, 115.5, 115.5) 0.432 does not.
        ([[207, 113, 113], [31, 160, 69]], {}, "colour 0 .* table cell is background"),
        ([[216, 38, 42], [216, 60, 38]], {}, "0 and 1 are 9° apart"),  # two reds
        (CAPS_RGB, {"hue_tol_deg": 28.0}, "1 and 3 are 54° apart"),  # red and yellow
        ([[216, 38, 42]], {"min_saturation": 0.9}, "saturation 0.82"),
        (np.zeros((5, 4), np.uint8), {}, r"\(K, 3\)"),
        (np.full((2, 3), 0.5), {}, "0-255 integers"),
        (CAPS_RGB, {"bits": 9}, "bits"),
        (CAPS_RGB, {"hue_tol_deg": 0.0}, "hue_tol_deg"),
        (CAPS_RGB, {"min_saturation": 0.0}, "min_saturation"),
        (CAPS_RGB, {"min_value": 300.0}, "min_value"),
    ],
)
def test_build_lut_rejects_bad_references_and_options(
    refs: object, kwargs: dict, match: str
) -> None:
    with pytest.raises(InputError, match=match):
        build_lut(np.asarray(refs), **kwargs)


@pytest.mark.parametrize(
    ("table", "bits"),
    [
        (np.zeros((32, 32, 32), np.uint8), 4),
        (np.zeros((16, 16, 16), np.int32), 4),
        (np.zeros((2, 2, 2), np.uint8), 0),
    ],
)
def test_color_lut_validates_its_table(table: np.ndarray, bits: int) -> None:
    with pytest.raises(InputError, match="bits"):
        ColorLUT(table, bits)


# --------------------------------------------------------------------------- centroids


@pytest.mark.parametrize("gain", [0.6, 0.8, 1.0, 1.15, 1.3])
def test_centroids_within_a_third_of_a_pixel(
    lut: ColorLUT, rng: np.random.Generator, gain: float
) -> None:
    small, large = (detect_caps(_glove_frame(rng, radius=r, gain=gain), lut) for r in (7.0, 11.5))
    for obs in (small, large):
        assert obs.seen.all()
        np.testing.assert_allclose(obs.pixels, CENTRES, atol=0.3)
    assert np.all(small.pixel_counts < large.pixel_counts)
    assert np.all(small.confidence < large.confidence)


@pytest.mark.parametrize("scale", [1.0, 0.5, 0.4, 0.25])
@pytest.mark.parametrize("refine", [False, True])
def test_downscaled_centroid_maps_to_full_resolution(
    lut: ColorLUT, rng: np.random.Generator, scale: float, refine: bool
) -> None:
    # Mapping resized pixel j to full-resolution j / scale (no half-pixel terms) would be
    # off by (1/scale - 1)/2 px in u and v: 0.5 px at scale 0.5, 1.5 px at 0.25.
    # Unrefined, the resized pixels' quantisation shows: up to about 0.25 / scale px, and
    # 0.1 / scale px in the mean of eight discs.
    errors = []
    for centre in rng.uniform(100.0, 380.0, (8, 2)):
        img = np.full((H, W, 3), 200.0)
        _draw_disc(img, centre, 20.0, CAPS_RGB[2])
        obs = detect_caps(_finish(img, rng, noise=1.0), lut, scale=scale, refine=refine)
        errors.append(obs.pixels[2] - centre)
        # Full-resolution units whatever the scale: the disc less what erosion took.
        assert np.pi * (20.0 - 1.5 / scale) ** 2 < obs.pixel_counts[2] < np.pi * 20.0**2
    errors = np.array(errors)
    np.testing.assert_allclose(errors, 0.0, atol=0.3 if refine else 0.3 / scale)
    np.testing.assert_allclose(errors.mean(axis=0), 0.0, atol=0.1 if refine else 0.1 / scale)


def test_cap_larger_than_the_refinement_box_keeps_the_resized_centroid(
    lut: ColorLUT, rng: np.random.Generator
) -> None:
    centre = np.array([320.4, 240.7])
    img = np.full((H, W, 3), 200.0)
    _draw_disc(img, centre, 70.0, CAPS_RGB[1])
    frame = _finish(img, rng)
    refined = detect_caps(frame, lut)
    np.testing.assert_allclose(refined.pixels[1], centre, atol=0.3)
    np.testing.assert_array_equal(refined.pixels, detect_caps(frame, lut, refine=False).pixels)


def test_hidden_cap_is_not_seen(lut: ColorLUT, rng: np.random.Generator) -> None:
    obs = detect_caps(_glove_frame(rng, caps=(0, 1, 2, 3)), lut)
    np.testing.assert_array_equal(obs.seen, [True, True, True, True, False])
    assert np.isnan(obs.pixels[4]).all() and not np.isnan(obs.pixels[:4]).any()
    assert obs.pixel_counts[4] == 0 and obs.confidence[4] == 0.0


def test_blob_below_min_pixels_is_not_seen(lut: ColorLUT, rng: np.random.Generator) -> None:
    img = np.full((H, W, 3), 200.0)
    _draw_disc(img, np.array([300.3, 200.6]), 3.5, CAPS_RGB[3])
    frame = _finish(img, rng)
    obs = detect_caps(frame, lut, min_pixels=24)
    assert 0 < obs.pixel_counts[3] < 24
    assert not obs.seen[3] and np.isnan(obs.pixels[3]).all() and obs.confidence[3] == 0.0
    assert detect_caps(frame, lut, min_pixels=int(obs.pixel_counts[3])).seen[3]


def test_stray_blob_of_the_same_colour_does_not_move_the_centroid(
    lut: ColorLUT, rng: np.random.Generator
) -> None:
    img = _background(rng)
    for k in range(5):
        _draw_disc(img, CENTRES[k], 10.0, CAPS_RGB[k])
    with_stray = img.copy()
    _draw_disc(with_stray, np.array([560.0, 420.0]), 6.0, CAPS_RGB[1])  # a red thing
    noise = rng.normal(0.0, 3.0, img.shape)
    clean, strayed = (
        np.clip(np.rint(x + noise), 0, 255).astype(np.uint8) for x in (img, with_stray)
    )
    assert (label_image(strayed, lut) == 2).sum() > (label_image(clean, lut) == 2).sum() + 60
    obs = detect_caps(strayed, lut)
    np.testing.assert_allclose(obs.pixels, detect_caps(clean, lut).pixels, atol=1e-9)
    np.testing.assert_allclose(obs.pixels[1], CENTRES[1], atol=0.3)


def test_speckle_beside_a_cap_does_not_move_its_centroid(
    lut: ColorLUT, rng: np.random.Generator
) -> None:
    # The speckle lies inside the cap's full-resolution refinement box, above the cap.
    centre = np.array([300.4, 200.3])
    img = np.full((H, W, 3), 200.0)
    _draw_disc(img, centre, 10.0, CAPS_RGB[1])
    img[186:188, 288:290] = CAPS_RGB[1][::-1]
    frame = _finish(img, rng)
    assert label_image(frame, lut)[186:188, 288:290].all()
    np.testing.assert_allclose(detect_caps(frame, lut).pixels[1], centre, atol=0.3)


def test_touching_caps_of_different_colours_are_measured_apart(
    lut: ColorLUT, rng: np.random.Generator
) -> None:
    img = np.full((H, W, 3), 200.0)
    a, b = np.array([300.2, 200.7]), np.array([319.6, 203.1])  # 19.5 px apart, radius 10
    _draw_disc(img, a, 10.0, CAPS_RGB[1])
    _draw_disc(img, b, 10.0, CAPS_RGB[2])
    obs = detect_caps(_finish(img, rng), lut)
    # The purple disc is drawn over the red one, so red's visible region is a bitten disc.
    np.testing.assert_allclose(obs.pixels[2], b, atol=0.3)
    np.testing.assert_allclose(obs.pixels[1], a, atol=0.6)
    assert obs.seen[1:3].all() and not obs.seen[[0, 3, 4]].any()


def test_isolated_cap_coloured_pixels_are_eroded_away(
    lut: ColorLUT, rng: np.random.Generator
) -> None:
    frame = _finish(_background(rng), rng)
    ys, xs = rng.integers(0, H, 4000), rng.integers(0, W, 4000)
    frame[ys, xs] = CAPS_RGB[rng.integers(0, 5, 4000), ::-1]
    assert np.all(np.bincount(label_image(frame, lut).ravel(), minlength=6)[1:] > 500)
    obs = detect_caps(frame, lut)
    assert not obs.seen.any()


def test_thin_sliver_is_seen_with_low_confidence(lut: ColorLUT, rng: np.random.Generator) -> None:
    img = np.full((H, W, 3), 200.0)
    _draw_disc(img, np.array([200.0, 200.0]), 12.0, CAPS_RGB[0])
    cv2.line(img, (300, 100), (400, 200), CAPS_RGB[4][::-1].tolist(), 12, cv2.LINE_AA)
    obs = detect_caps(_finish(img, rng), lut)
    assert obs.seen[[0, 4]].all()
    assert obs.confidence[0] > 0.9 and obs.confidence[4] < 0.5


def test_texture_whose_average_is_cap_coloured_keeps_the_resized_centroid(lut: ColorLUT) -> None:
    # A checkerboard of two background colours that 2×2 averaging turns light blue: the
    # full-resolution refinement finds no light-blue pixel and keeps the resized centroid.
    a, b = np.array([0, 200, 160]), np.array([126, 164, 255])
    frame = np.full((H, W, 3), 200, np.uint8)
    yy, xx = np.mgrid[100:132, 200:232]
    frame[yy, xx] = np.where(((xx + yy) % 2 == 0)[..., None], a[::-1], b[::-1])
    assert not (label_image(frame, lut) == 5).any()
    obs = detect_caps(frame, lut)
    np.testing.assert_allclose(obs.pixels[4], [215.5, 115.5], atol=1e-9)
    np.testing.assert_array_equal(obs.seen, [False, False, False, False, True])


def test_detector_and_one_call_form_agree(lut: ColorLUT, rng: np.random.Generator) -> None:
    frame = _glove_frame(rng)
    detector = CapDetector(lut, scale=0.4, min_pixels=30)
    a, b = detector(frame), detect_caps(frame, lut, scale=0.4, min_pixels=30)
    for name in ("pixels", "pixel_counts", "confidence", "seen"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    # A cropped view (rows not contiguous) gives what its copy gives.
    np.testing.assert_array_equal(
        detector(frame[20:, 30:]).pixels, detector(frame[20:, 30:].copy()).pixels
    )


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((48, 64), np.uint8),
        np.zeros((48, 64, 4), np.uint8),
        np.zeros((48, 64, 3), np.float32),
        np.zeros((0, 64, 3), np.uint8),
        [[[0, 0, 0]]],
    ],
)
@pytest.mark.parametrize("function", [detect_caps, label_image])
def test_bad_frames_raise_input_error(lut: ColorLUT, frame: object, function) -> None:
    with pytest.raises(InputError, match=r"\(H, W, 3\) uint8 BGR image, got "):
        function(frame, lut)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scale": 0.0}, "scale"),
        ({"scale": 1.5}, "scale"),
        ({"erode_px": 0}, "erode_px"),
        ({"min_pixels": 0}, "min_pixels"),
        ({"min_pixels": 50, "confident_pixels": 40}, "confident_pixels"),
    ],
)
def test_detector_rejects_bad_options(lut: ColorLUT, kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        CapDetector(lut, **kwargs)


def test_detector_needs_a_color_lut() -> None:
    with pytest.raises(InputError, match="ColorLUT"):
        CapDetector(np.zeros((32, 32, 32), np.uint8))  # type: ignore[arg-type]


def test_observations_need_one_row_per_cap() -> None:
    with pytest.raises(InputError, match="seen"):
        CapObservations(np.zeros((5, 2)), np.zeros(5), np.zeros(5), np.zeros(4, bool))
    with pytest.raises(InputError, match="pixels"):
        CapObservations(np.zeros((5, 3)), np.zeros(5), np.zeros(5), np.zeros(5, bool))


@pytest.mark.parametrize(
    "roi",
    [
        (101, 57, 402, 360),
        (100, 56, 402, 360),
        (0, 0, 639, 479),
        (333, 201, 640, 480),
        (1, 1, 640, 480),
    ],
)
def test_search_box_is_whole_resize_blocks_and_finds_what_the_whole_frame_does(
    lut: ColorLUT, rng: np.random.Generator, roi: tuple[int, int, int, int]
) -> None:
    # INTER_AREA by an exact factor is OpenCV's fast path; the box is grown (or shifted at
    # the frame's edge) to whole blocks, never losing a pixel of the asked-for box.
    detector = CapDetector(lut, scale=0.5)
    for lo, hi, size in ((roi[0], roi[2], W), (roi[1], roi[3], H)):
        a, b = detector._whole_blocks(lo, hi, size)
        assert (b - a) % 2 == 0 and 0 <= a <= lo and hi <= b <= size
        assert (b - a) - (hi - lo) <= 1
    img = np.full((H, W, 3), 200.0)
    centre = np.array([(roi[0] + roi[2]) / 2, (roi[1] + roi[3]) / 2])
    _draw_disc(img, centre, 14.0, CAPS_RGB[1])
    frame = _finish(img, rng, noise=1.0)
    whole = detector.detect(frame)
    boxed = detector.detect(frame, roi=roi)
    assert boxed.seen[1] and whole.seen[1]
    np.testing.assert_allclose(boxed.pixels[1], whole.pixels[1], atol=0.3)
    np.testing.assert_allclose(boxed.pixels[1], centre, atol=0.3)
