"""Learning the cap colours from a few frames of the gloved hand (docs/calibration-colors.md).

The nominal-hue table (``color.build_lut``) fails under a light whose colour the camera's
white balance does not undo: at 3000 K behind a 5500 K white balance the red cap turns
orange and the purple one red. Calibration learns what each cap looks like through this
camera under this light, without clicks:

1. **The hand.** The palm marker (``MarkerDetector``) gives the palm's pose; the image box
   the hand model can reach around it (``pipeline.hand_workspace_palm``) is where caps can
   be. Frames without a whole marker are skipped.
2. **The light.** The marker's white paper is a white reference: its mean colour, in linear
   light, gives per-channel gains (von Kries) that undo the cast for the next step only.
3. **The caps.** In the white-balanced hand box, saturated bright pixels are labelled with
   the nearest of the profile's cap hues; connected regions of each label are candidates
   and a one-to-one assignment (Hungarian, cost = hue distance, ties to the larger region)
   gives each cap one region (eroded by a pixel to part touching caps, then grown back).
4. **The model.** In each candidate chromaticity space (``color.COLOR_SPACES``) each cap is
   a robustly fitted Gaussian of its *camera* colours (not white-balanced: the tracker sees
   the camera's), the rest of the hand box (skin, cloth, paper, scene) a k-means mixture of
   Gaussians. Frames are split in two folds; each space is trained on one, its lookup table
   tested on the other under simulated exposure and light-colour changes, and the space with
   the smallest error (missed and confused cap pixels, and background pixels taken for caps)
   wins; the model is then fitted on every frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from imageglove.camera import CameraModel
from imageglove.color import (
    COLOR_SPACES,
    ColorGaussian,
    ColorLUT,
    ColorModel,
    chromaticity,
    lut_from_model,
)
from imageglove.colorspace import (
    circular_mean_hue_deg,
    hsv_from_rgb,
    hue_distance_deg,
    linear_to_srgb,
    srgb_to_linear,
)
from imageglove.errors import InputError
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS
from imageglove.marker import MarkerDetector
from imageglove.pipeline import hand_box as pipeline_hand_box
from imageglove.pipeline import hand_workspace_palm
from imageglove.synth.render import QUIET_ZONE_RATIO

#: Least HSV saturation and value (white-balanced) of a candidate cap pixel: skin, cloth and
#: paper stay below the saturation gate.
CANDIDATE_MIN_SATURATION = 0.45
CANDIDATE_MIN_VALUE = 50.0
#: Farthest a region's white-balanced hue may be from its cap's profile hue, degrees.
MAX_HUE_ERROR_DEG = 35.0
#: Reference hues closer than this (degrees) are one label when looking for regions.
SAME_HUE_DEG = 12.0
#: Fewest pixels (after erosion) of a cap region worth learning from.
MIN_REGION_PX = 20
#: Background mixture size and the squared Mahalanobis threshold floor (chi-square with
#: 2 degrees of freedom at 99.99 %).
BACKGROUND_COMPONENTS = 8
THRESHOLD_FLOOR = 18.4
#: Two caps are too alike when the Bhattacharyya distance of their Gaussians is below this
#: (Bayes error bound 0.5·exp(-D) above 0.5 %) or more than 1 % of one's pixels are taken
#: for the other.
ALIKE_BHATTACHARYYA = 4.6
ALIKE_CONFUSION = 0.01
#: A cap whose class takes more than this fraction of the background is flagged.
MAX_BACKGROUND_FP = 0.002
#: Simulated changes each space is tested under: exposure gain, and linear-light gains of
#: red and blue (a light some 400 K warmer or cooler than during calibration).
PERTURBATIONS: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 1.0),
    (0.7, 0.7, 0.7),
    (1.3, 1.3, 1.3),
    (1.08, 1.0, 0.92),
    (0.93, 1.0, 1.07),
)
#: Weight of a background false positive against a missed cap pixel in a space's error: a
#: background pixel taken for a cap can become a wrong fingertip, a missed one only shrinks
#: the cap.
BACKGROUND_WEIGHT = 20.0


@dataclass(frozen=True)
class FrameSamples:
    """What one frame contributes: raw sRGB pixels of each cap and of the background.

    ``caps`` K arrays (N_k, 3) uint8 RGB (camera colours), empty where the cap was not
    found; ``background`` (M, 3) uint8 RGB; ``gains_rgb`` (3,) the paper's white-balance
    gains (linear light).
    """

    index: int
    caps: tuple[np.ndarray, ...]
    background: np.ndarray
    gains_rgb: np.ndarray


@dataclass(frozen=True)
class SpaceScore:
    """How well one space separates the classes on held-out frames.

    ``recall`` (K,) fraction of each cap's held-out pixels labelled as it; ``confusion``
    (K, K) fraction of cap i's pixels labelled cap j (diagonal: recall);
    ``background_fp`` (K,) fraction of background pixels labelled cap k; ``error`` the
    combined score the choice minimises (mean over the perturbations).
    """

    space: str
    recall: np.ndarray
    confusion: np.ndarray
    background_fp: np.ndarray
    error: float


@dataclass(frozen=True)
class ColorCalibration:
    """The result of ``calibrate_colors``.

    ``model`` the learned colours; ``lut`` its table; ``scores`` one ``SpaceScore`` per
    candidate space (the chosen one first); ``pixel_counts`` (K,) training pixels per cap;
    ``bhattacharyya`` (K, K) distances between the caps' Gaussians (inf on the diagonal);
    ``frames_used`` / ``frames_skipped`` indices (skipped: no whole marker);
    ``warnings`` one line each.
    """

    model: ColorModel
    lut: ColorLUT
    scores: tuple[SpaceScore, ...]
    pixel_counts: np.ndarray
    bhattacharyya: np.ndarray
    frames_used: tuple[int, ...]
    frames_skipped: tuple[int, ...]
    gains_rgb: np.ndarray
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def chosen(self) -> SpaceScore:
        return self.scores[0]


# --------------------------------------------------------------------------- light


def _to_linear(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) linear light, 0–1, of 8-bit sRGB colours (0–255)."""
    return srgb_to_linear(np.asarray(rgb, dtype=np.float64) / 255.0)


def _to_srgb(linear: np.ndarray) -> np.ndarray:
    """(..., 3) 8-bit sRGB values (0–255 floats) of linear light, clipped to 0–1 first."""
    return linear_to_srgb(np.clip(linear, 0.0, 1.0)) * 255.0


def apply_gains(rgb: np.ndarray, gains_rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 sRGB colours with per-channel linear-light gains applied (clipped)."""
    return np.rint(_to_srgb(_to_linear(rgb) * np.asarray(gains_rgb))).astype(np.uint8)


def paper_gains(
    frame_rgb: np.ndarray, T_camera_palm: np.ndarray, glove: GloveProfile, camera: CameraModel
) -> np.ndarray | None:
    """White-balance gains (3,) from the marker's paper quiet zone, linear light, green
    kept; None when the paper is not bright enough or is clipped."""
    s = glove.marker.size_mm
    inner, outer = 0.5 * s * 1.12, 0.5 * s * (1.0 + 2.0 * QUIET_ZONE_RATIO) * 0.9
    g = np.linspace(-outer, outer, 25)
    x, y = np.meshgrid(g, g)
    ring = (np.maximum(np.abs(x), np.abs(y)) >= inner).ravel()
    p = np.column_stack([x.ravel()[ring], y.ravel()[ring], np.zeros(int(ring.sum()))])
    p_cam = p @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3]
    uv = np.rint(camera.project(p_cam)).astype(int)
    H, W = frame_rgb.shape[:2]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    if inside.sum() < 10:
        return None
    px = frame_rgb[uv[inside, 1], uv[inside, 0]].astype(np.float64)
    bright = px.max(axis=1)
    unclipped = bright < 250
    if unclipped.sum() < 8:
        return None
    # fingers crossing the paper are darker than it and coloured: keep its brightest,
    # least saturated quarter
    sat = (bright - px.min(axis=1)) / np.maximum(bright, 1.0)
    keep = unclipped & (bright >= np.quantile(bright[unclipped], 0.75))
    keep &= sat <= np.quantile(sat[keep], 0.5) + 1e-9
    if keep.sum() < 4 or np.median(bright[keep]) < 60:
        return None
    white = _to_linear(np.median(px[keep], axis=0))
    return np.asarray(white[1] / np.maximum(white, 1e-4))


# --------------------------------------------------------------------------- caps


def hand_box(
    T_camera_palm: np.ndarray, glove: GloveProfile, camera: CameraModel
) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) pixels the hand can occupy, clipped to the frame (the tracker's
    search box, ``pipeline.hand_box``); None when the hand is behind the camera or out of
    view."""
    box = pipeline_hand_box(T_camera_palm, hand_workspace_palm(glove), camera)
    if box is None or box[2] - box[0] < 8 or box[3] - box[1] < 8:
        return None
    return box


def find_caps(
    box_rgb: np.ndarray, gains_rgb: np.ndarray, reference_rgb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each cap's region in a (white-balanced with ``gains_rgb``) image of the hand.

    Returns
    -------
    caps : (K, H, W) bool
        Each cap's chosen region; all False where none was found.
    candidates : (H, W) bool
        Every saturated, bright pixel (dilated by two pixels): not background samples.
    """
    balanced = apply_gains(box_rgb, gains_rgb)
    h, s, v = hsv_from_rgb(balanced)
    ref_h = hsv_from_rgb(np.asarray(reference_rgb, dtype=np.float64))[0]
    d = hue_distance_deg(h[..., None], ref_h)
    # caps of (nearly) one hue share a label: noise would split their pixels between
    # them; the assignment below tells them apart as separate regions
    group = np.arange(len(ref_h))
    for i in range(len(ref_h)):
        for j in range(i):
            if hue_distance_deg(ref_h[i], ref_h[j]) < SAME_HUE_DEG:
                group[group == group[i]] = group[j]
    nearest = group[d.argmin(axis=-1)]
    candidate = (s >= CANDIDATE_MIN_SATURATION) & (v >= CANDIDATE_MIN_VALUE)
    labels = np.where(candidate & (d.min(axis=-1) <= MAX_HUE_ERROR_DEG), nearest + 1, 0)
    kernel = np.ones((3, 3), np.uint8)
    regions: list[tuple[np.ndarray, float, int]] = []  # mask, mean hue, area
    for k in np.unique(labels[labels > 0]):
        mask = cv2.erode((labels == k).astype(np.uint8), kernel)
        n, cc, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        for i in range(1, n):
            area = int(stats[i, cv2.CC_STAT_AREA])
            if area < MIN_REGION_PX:
                continue
            m = cc == i
            regions.append((m, circular_mean_hue_deg(h[m]), area))
    K = len(reference_rgb)
    caps = np.zeros((K,) + box_rgb.shape[:2], dtype=bool)
    if regions:
        hue_err = hue_distance_deg(np.array([r[1] for r in regions])[:, None], ref_h[None, :])
        areas = np.array([r[2] for r in regions], dtype=np.float64)
        # hue decides; between regions of one hue (two caps alike) the larger wins
        cost = hue_err / MAX_HUE_ERROR_DEG - 0.5 * (areas / areas.max())[:, None]
        cost = np.where(hue_err <= MAX_HUE_ERROR_DEG, cost, 1e6)
        rows, cols = linear_sum_assignment(cost)
        # the erosion separated touching caps; the rim it took (edge pixels, blended with
        # what is behind the cap yet still of its hue) is the cap's too, as it is for the
        # tracker's count of the cap's pixels
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] < 1e5:
                grown = cv2.dilate(regions[r][0].astype(np.uint8), kernel)
                caps[c] = (grown > 0) & (labels > 0)
    near_caps = cv2.dilate((labels > 0).astype(np.uint8), kernel, iterations=2) > 0
    return caps, near_caps


def frame_samples(
    frame_bgr: np.ndarray,
    index: int,
    T_camera_palm: np.ndarray,
    glove: GloveProfile,
    camera: CameraModel,
    gains: np.ndarray,
) -> FrameSamples | None:
    """The cap and background pixels of one frame with a palm pose, white-balanced with
    ``gains`` (``paper_gains``) to find the caps; None when the hand box is out of view."""
    rgb = frame_bgr[..., ::-1]
    box = hand_box(T_camera_palm, glove, camera)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    crop = np.ascontiguousarray(rgb[y0:y1, x0:x1])
    caps, near = find_caps(crop, gains, glove.cap_colors_rgb)
    background = crop[~near]
    return FrameSamples(index, tuple(crop[m] for m in caps), background, gains)


# --------------------------------------------------------------------------- model


def _quantised(rgb: np.ndarray, bits: int) -> np.ndarray:
    """Colours moved to their LUT cell's centre: the colours the table is judged at."""
    step = 256.0 / (1 << bits)
    return (np.floor(np.asarray(rgb, dtype=np.float64) / step) + 0.5) * step - 0.5


def _cov_floor(space: str) -> float:
    """Least variance per axis: about one grey level's chromaticity change, so a cap of
    one flat colour still spans its LUT cell."""
    mid = np.array([[128.0, 128.0, 128.0], [132.0, 128.0, 124.0]])
    x = chromaticity(mid, space)
    return float(np.sum((x[1] - x[0]) ** 2)) / 4.0


def _fit_gaussian(
    x: np.ndarray, floor: float, *, iterations: int = 3
) -> tuple[ColorGaussian, np.ndarray]:
    """A Gaussian fitted with outliers (squared distance above chi-square 99 %) trimmed;
    returns it and every point's squared distance."""
    keep = np.ones(len(x), dtype=bool)
    g = ColorGaussian(x.mean(axis=0), np.cov(x.T) + floor * np.eye(2))
    for _ in range(iterations):
        d2 = g.mahalanobis2(x)
        keep = d2 <= 9.21
        if keep.sum() < 3:
            break
        g = ColorGaussian(x[keep].mean(axis=0), np.cov(x[keep].T) + floor * np.eye(2))
    return g, g.mahalanobis2(x)


def fit_model(
    caps_rgb: list[np.ndarray],
    background_rgb: np.ndarray,
    space: str,
    *,
    rng: np.random.Generator,
    bits: int = 5,
    min_value: float = CANDIDATE_MIN_VALUE,
) -> ColorModel:
    """A ``ColorModel`` in ``space`` from cap pixels (K arrays (N_k, 3) uint8 RGB, each
    non-empty) and background pixels ((M, 3) uint8 RGB)."""
    floor = _cov_floor(space)
    caps, thresholds = [], []
    for px in caps_rgb:
        x = chromaticity(_quantised(px, bits), space)
        g, d2 = _fit_gaussian(x, floor)
        caps.append(g)
        thresholds.append(max(THRESHOLD_FLOOR, float(np.quantile(d2, 0.995))))
    bg = background_rgb[background_rgb.max(axis=1) >= min_value]
    if len(bg) > 40000:
        bg = bg[rng.choice(len(bg), 40000, replace=False)]
    background: list[ColorGaussian] = []
    if len(bg) >= 10 * BACKGROUND_COMPONENTS:
        xb = chromaticity(_quantised(bg, bits), space).astype(np.float32)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-6)
        cv2.setRNGSeed(int(rng.integers(2**31)))
        _, lab, _ = cv2.kmeans(xb, BACKGROUND_COMPONENTS, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
        xb64 = xb.astype(np.float64)
        for j in range(BACKGROUND_COMPONENTS):
            pts = xb64[lab.ravel() == j]
            if len(pts) >= 10:
                background.append(
                    ColorGaussian(pts.mean(axis=0), np.cov(pts.T) + floor * np.eye(2))
                )
    if not background:  # no background seen: a neutral grey that admits nothing coloured
        background.append(ColorGaussian(chromaticity(np.full(3, 128.0), space), floor * np.eye(2)))
    return ColorModel(
        space, tuple(caps), np.array(thresholds), tuple(background), min_value=min_value
    )


def _label(lut: ColorLUT, rgb: np.ndarray) -> np.ndarray:
    q = np.asarray(rgb, dtype=np.uint8) >> (8 - lut.bits)
    return lut.table[q[:, 2], q[:, 1], q[:, 0]]


def score_lut(
    lut: ColorLUT, caps_rgb: list[np.ndarray], background_rgb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Confusion (K, K) of held-out cap pixels and background false positives (K,)."""
    K = len(caps_rgb)
    confusion = np.zeros((K, K))
    for i, px in enumerate(caps_rgb):
        if len(px):
            lab = _label(lut, px)
            confusion[i] = np.bincount(lab, minlength=K + 1)[1 : K + 1] / len(px)
    bg_fp = np.zeros(K)
    if len(background_rgb):
        bg_fp = np.bincount(_label(lut, background_rgb), minlength=K + 1)[1 : K + 1] / len(
            background_rgb
        )
    return confusion, bg_fp


def bhattacharyya(a: ColorGaussian, b: ColorGaussian) -> float:
    """Bhattacharyya distance between two Gaussians."""
    cov = 0.5 * (a.covariance + b.covariance)
    d = a.mean - b.mean
    term = 0.125 * float(d @ np.linalg.solve(cov, d))
    return term + 0.5 * math.log(
        np.linalg.det(cov) / math.sqrt(np.linalg.det(a.covariance) * np.linalg.det(b.covariance))
    )


def _pool(samples: list[FrameSamples]) -> tuple[list[np.ndarray], np.ndarray]:
    K = len(samples[0].caps)
    caps = [np.concatenate([s.caps[k] for s in samples]) for k in range(K)]
    return caps, np.concatenate([s.background for s in samples])


def _score_space(
    space: str, folds: list[list[FrameSamples]], rng: np.random.Generator, subsample: int
) -> SpaceScore:
    K = len(folds[0][0].caps)
    confusions, fps, errors = [], [], []
    for f in range(len(folds)):
        train_caps, train_bg = _pool(
            [s for g, fold in enumerate(folds) if g != f for s in fold]
            if len(folds) > 1
            else folds[0]
        )
        test_caps, test_bg = _pool(folds[f])
        if any(len(c) == 0 for c in train_caps):
            continue
        lut = lut_from_model(fit_model(train_caps, train_bg, space, rng=rng))
        if len(test_bg) > subsample:
            test_bg = test_bg[rng.choice(len(test_bg), subsample, replace=False)]
        for gains in PERTURBATIONS:
            g = np.asarray(gains)
            conf, fp = score_lut(
                lut, [apply_gains(c, g) for c in test_caps], apply_gains(test_bg, g)
            )
            confusions.append(conf)
            fps.append(fp)
            seen = np.array([len(c) > 0 for c in test_caps])
            missed = 1.0 - np.diag(conf)[seen].mean()
            confused = (conf.sum(axis=1) - np.diag(conf))[seen].mean()
            errors.append(missed + confused + BACKGROUND_WEIGHT * fp.sum())
    if not errors:
        return SpaceScore(space, np.zeros(K), np.zeros((K, K)), np.zeros(K), math.inf)
    conf = np.mean(confusions, axis=0)
    return SpaceScore(
        space, np.diag(conf).copy(), conf, np.mean(fps, axis=0), float(np.mean(errors))
    )


def calibrate_colors(
    frames: Iterable[np.ndarray],
    camera: CameraModel,
    glove: GloveProfile,
    *,
    max_frames: int = 10,
    spaces: tuple[str, ...] = COLOR_SPACES,
    rng: np.random.Generator | None = None,
) -> ColorCalibration:
    """Learn the cap colours from frames of the gloved hand (module docstring).

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 BGR, the camera's size
        Read until ``max_frames`` frames with a palm marker have been used.
    camera, glove : the camera model and the profile whose caps are learned
    max_frames : int, >= 1
    spaces : candidate spaces, a subset of ``color.COLOR_SPACES``
    rng : draws the pixel subsamples and k-means seeds (default: seeded, reproducible)

    Raises
    ------
    InputError
        A frame of the wrong size or type; no frame shows the palm marker; some cap is not
        found in any frame with the marker.
    """
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise InputError(f"max_frames must be a whole number >= 1, got {max_frames!r}")
    bad = [s for s in spaces if s not in COLOR_SPACES]
    if bad or not spaces:
        raise InputError(
            f"unknown colour space(s) {', '.join(bad) or '(none given)'}; "
            f"choose from {', '.join(COLOR_SPACES)}"
        )
    rng = rng if rng is not None else np.random.default_rng(0)
    # tracking a partly covered marker keeps frames where a finger crosses it; each
    # partial pose is checked against the printed pattern, so unrelated images are safe
    detector = MarkerDetector(glove.marker, camera)
    posed: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]] = []
    skipped: list[int] = []
    seen_any = 0
    for index, frame in enumerate(frames):
        seen_any += 1
        if (
            not isinstance(frame, np.ndarray)
            or frame.dtype != np.uint8
            or frame.shape != (camera.height, camera.width, 3)
        ):
            got = (
                f"shape {frame.shape} {frame.dtype}"
                if isinstance(frame, np.ndarray)
                else type(frame).__name__
            )
            raise InputError(
                f"frame {index}: expected a {camera.width}x{camera.height} BGR "
                f"image (the camera file's size), got {got}"
            )
        pose = detector.detect(frame)
        if pose is None or hand_box(pose.T_camera_palm, glove, camera) is None:
            skipped.append(index)
            continue
        T = pose.T_camera_palm
        posed.append((index, frame, T, paper_gains(frame[..., ::-1], T, glove, camera)))
        if len(posed) >= max_frames:
            break
    if seen_any == 0:
        raise InputError("no frames to calibrate from")
    read = [g for *_, g in posed if g is not None]
    if posed and not read:
        raise InputError(
            f"the marker's white paper could not be read in any of "
            f"{len(posed)} frame(s) with the marker (too dark, clipped or "
            "covered); light the hand evenly and keep the paper in view"
        )
    # where a finger covers the paper, the light is the other frames'
    fallback = np.median(read, axis=0) if read else np.ones(3)
    samples = [
        s
        for index, frame, T, g in posed
        if (s := frame_samples(frame, index, T, glove, camera, fallback if g is None else g))
        is not None
    ]
    if not samples:
        raise InputError(
            f"the palm marker ({glove.marker.dictionary} id "
            f"{glove.marker.marker_id}) was not found in any of {seen_any} "
            "frame(s); film the open hand, palm and marker toward the camera"
        )
    counts = np.array([sum(len(s.caps[k]) for s in samples) for k in range(len(DIGITS))])
    missing = [DIGITS[k] for k in np.flatnonzero(counts == 0)]
    if missing:
        raise InputError(
            f"the {', '.join(missing)} cap(s) were not found in any of "
            f"{len(samples)} frame(s) with the marker; show the open hand with "
            "every cap in view, or check the [caps] colours of the profile"
        )
    folds = [samples[0::2], samples[1::2]] if len(samples) >= 2 else [samples]
    scores = sorted((_score_space(sp, folds, rng, 20000) for sp in spaces), key=lambda sc: sc.error)
    caps_rgb, bg_rgb = _pool(samples)
    model = fit_model(caps_rgb, bg_rgb, scores[0].space, rng=rng)
    lut = lut_from_model(model)
    K = len(DIGITS)
    bd = np.full((K, K), math.inf)
    for i in range(K):
        for j in range(K):
            if i != j:
                bd[i, j] = bhattacharyya(model.caps[i], model.caps[j])
    return ColorCalibration(
        model=model,
        lut=lut,
        scores=tuple(scores),
        pixel_counts=counts,
        bhattacharyya=bd,
        frames_used=tuple(s.index for s in samples),
        frames_skipped=tuple(skipped),
        gains_rgb=np.median([s.gains_rgb for s in samples], axis=0),
        warnings=tuple(_warnings(scores[0], bd, counts)),
    )


def _warnings(chosen: SpaceScore, bd: np.ndarray, counts: np.ndarray) -> list[str]:
    out = []
    K = len(DIGITS)
    for i in range(K):
        for j in range(i + 1, K):
            conf = max(chosen.confusion[i, j], chosen.confusion[j, i])
            if bd[i, j] < ALIKE_BHATTACHARYYA or conf > ALIKE_CONFUSION:
                out.append(
                    f"the {DIGITS[i]} and {DIGITS[j]} caps are too alike in colour "
                    f"(Bhattacharyya distance {bd[i, j]:.2f}, {100 * conf:.1f} % of "
                    f"pixels confused); the tracker may swap them: use caps of more "
                    f"different colours"
                )
    for k in range(K):
        if chosen.background_fp[k] > MAX_BACKGROUND_FP:
            out.append(
                f"{100 * chosen.background_fp[k]:.2f} % of the background around the "
                f"hand looks like the {DIGITS[k]} cap; remove objects of that colour "
                "from view or use a cap of another colour"
            )
        if chosen.recall[k] < 0.5:
            out.append(
                f"only {100 * chosen.recall[k]:.0f} % of the {DIGITS[k]} cap's "
                f"pixels were recognised on held-out frames ({counts[k]} pixels "
                "learned); calibrate with more frames or more even light"
            )
    return out


def with_colors(glove: GloveProfile, model: ColorModel) -> GloveProfile:
    """The profile with its learned colour model replaced."""
    return replace(glove, colors=model)
