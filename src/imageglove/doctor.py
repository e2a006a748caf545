"""Check a whole set-up, one measured thing at a time, and say what is wrong and what to do.

Each ``check_*`` function is pure: it takes what it needs (a camera model, a profile, a
frame, a marker pose, cap observations) and returns one ``Check`` with a status, a plain
sentence of what it measured, advice when something is off, and the numbers it measured.
``diagnose`` runs them all on the files and frames of one set-up and returns a
``Diagnosis``; ``imageglove doctor`` (``cli/doctor.py``) reads the files and frames and
prints it. docs/doctor.md lists every check and justifies its thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from functools import cache
from typing import Any, TypedDict

import cv2
import numpy as np

from imageglove.camera import CameraModel, camera_for_frames, default_camera
from imageglove.color import (
    HUE_TOL_DEG,
    MIN_SATURATION,
    MIN_VALUE,
    CapDetector,
    CapObservations,
    ColorModel,
    label_image,
    lut_for,
)
from imageglove.colorspace import hsv_from_rgb, hue_distance_deg
from imageglove.errors import InputError
from imageglove.geometry import apply_inverse_transform, apply_transform, ray_plane_intersection
from imageglove.glove import THESIS_CAP_COLORS, GloveProfile, MarkerSpec, default_glove
from imageglove.hand import DIGITS
from imageglove.io.sources import Frame
from imageglove.marker import (
    MarkerDetector,
    MarkerPose,
    cells_per_side,
    make_aruco_detector,
    marker_pattern,
    print_levels,
)
from imageglove.pipeline import hand_box, hand_workspace_palm

# --------------------------------------------------------------------------- thresholds
# docs/doctor.md gives the measurements behind each of these.

#: Mean luminance (BT.601 luma, 0-255) below which the frame is too dark: on the synthetic
#: glove the caps' shaded sides fall under the colour table's value gate (50) and caps are
#: lost below a mean of about 35.
DARK_FAIL_LUMA = 35.0
DARK_WARN_LUMA = 50.0
#: A pixel is clipped when any channel reaches this; crushed when its luma is at most
#: ``CRUSHED_LUMA`` (where sensor noise decides its hue).
CLIPPED_LEVEL = 250
CRUSHED_LUMA = 16
#: Fractions of the frame clipped white: a good synthetic frame clips almost nothing;
#: overexposure clips the white paper and light cloth first (warn), and by half the frame
#: the light blue and purple caps lose most of their area, and their hue, to clipping.
CLIPPED_WARN_FRACTION = 0.05
CLIPPED_FAIL_FRACTION = 0.50
#: Fractions of the frame crushed black (where noise decides the hue).
CRUSHED_WARN_FRACTION = 0.10
CRUSHED_FAIL_FRACTION = 0.40
#: Estimated sensor noise (grey levels) above which the set-up is in dim light at high gain:
#: four times the renderer's default (2) and a good webcam's in good light (2-3).
NOISE_WARN_SIGMA = 8.0
#: Hue shift (degrees) that the white paper's colour cast imposes on the profile's cap
#: colours: half the colour table's hue tolerance (15°) warns, the whole tolerance fails.
CAST_WARN_HUE_DEG = 7.5
CAST_FAIL_HUE_DEG = 15.0
#: The paper ring sampled round the marker, as multiples of the marker's side from its
#: centre (the black square ends at 0.5; ArUco needs at least one cell of white beyond it).
PAPER_RING = (0.56, 0.64)
#: Marker side, pixels per cell of the printed grid (a 4x4 marker has 6 cells a side). On
#: the synthetic open hand the palm's rotation stays within a degree down to about 5 px a
#: cell and the caps are all seen; below about 3.3 px a cell the pose's mirror solution
#: wins and caps are lost.
MARKER_WARN_PX_PER_CELL = 5.0
MARKER_FAIL_PX_PER_CELL = 3.3
#: Tilt (degrees) of the marker's normal from the line of sight above which it is
#: foreshortened to half its width and its pose is weak.
TILT_WARN_DEG = 60.0
#: Margin (fraction of the image's shorter side) the marker should keep from the border.
BORDER_MARGIN_FRACTION = 0.05
#: A cap is small when its eroded area is below this share of the area a cap of the
#: profile's radius would have at the marker's distance (eroded the same way; the synthetic
#: open hand's caps are near 1).
CAP_SMALL_RATIO = 0.3
#: ...and large when above this multiple of it (a region of the cap's colour round it).
CAP_LARGE_RATIO = 4.0
#: Hue window (degrees) searched round a missing cap's reference hue for near misses.
NEAR_MISS_HUE_DEG = 60.0
#: Near misses darker or greyer than the table's gates, but not pure noise.
NEAR_MISS_MIN_VALUE = 20
NEAR_MISS_MIN_SATURATION = 0.2
#: Handedness: palm-frame x (mm) separations below this decide nothing.
HANDEDNESS_MIN_DX_MM = 5.0
#: Angle (degrees) between the fingers' direction and the marker's top above which the
#: marker is stuck rotated on the palm.
ORIENTATION_WARN_DEG = 45.0
#: Over several frames: the share of frames with the marker / each cap below which the
#: set-up warns (and, for the marker, fails).
SEEN_WARN_FRACTION = 0.9
MARKER_SEEN_FAIL_FRACTION = 0.5
CAP_SEEN_WARN_FRACTION = 0.8
#: Frame rate (Hz) below which fast motion blurs and the filters lag; an interval longer
#: than ``DROP_RATIO`` times the median counts as a dropped frame.
FPS_WARN = 20.0
DROP_RATIO = 1.5
DROPPED_WARN_FRACTION = 0.05
#: The default hand length of ``default_glove`` and ``glove init``.
DEFAULT_HAND_LENGTH_MM = 185.0
#: Distance (mm) at which the marker spec is judged: the renderer's and the bench's.
NOMINAL_DISTANCE_MM = 450.0

# The doctor labels caps with the table the tracker builds and judges near misses against
# the same gates.
_HUE_TOL_DEG = HUE_TOL_DEG
_MIN_SATURATION = MIN_SATURATION
_MIN_VALUE = MIN_VALUE

#: Every predefined ArUco family, each a list of its dictionaries from smallest to largest
#: (the smaller ones are prefixes of the largest, so the largest detects every id).
_FAMILIES: tuple[tuple[str, ...], ...] = (
    ("DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000"),
    ("DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000"),
    ("DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000"),
    ("DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000"),
    ("DICT_ARUCO_ORIGINAL",),
    ("DICT_ARUCO_MIP_36h12",),
    ("DICT_APRILTAG_36h11",),
    ("DICT_APRILTAG_36h10",),
    ("DICT_APRILTAG_25h9",),
    ("DICT_APRILTAG_16h5",),
)


class Status(Enum):
    """How a check came out: fine, worth fixing, or stopping tracking."""

    OK = "ok"
    WARN = "warn"
    FAIL = "fail"


_RANK = {Status.OK: 0, Status.WARN: 1, Status.FAIL: 2}
_LABEL = {Status.OK: "[ OK ]", Status.WARN: "[WARN]", Status.FAIL: "[FAIL]"}


def _plain(value: Any) -> Any:
    """A measured value as plain JSON: Python numbers (floats rounded to 4 decimals, NaN
    as None), strings, booleans, lists and dicts."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return round(value, 4) if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    raise TypeError(
        f"measured values must be numbers, strings, lists or dicts, got {type(value).__name__}"
    )


class CheckRecord(TypedDict):
    """One check as the doctor's JSON writes it (``measured`` already plain JSON)."""

    name: str
    status: str
    message: str
    advice: str
    measured: dict[str, object]


class DiagnosisRecord(TypedDict):
    """The doctor's JSON: overall status, exit code, verdict and every check."""

    status: str
    exit_code: int
    verdict: str
    checks: list[CheckRecord]


@dataclass(frozen=True)
class Check:
    """One finding.

    Parameters
    ----------
    name : short name of what was checked (``"marker"``, ``"lighting"``)
    status : Status
    message : what was measured, and what is wrong if anything, in a plain sentence
    advice : what to do (empty when there is nothing to do)
    measured : the numbers behind the message (plain JSON values, units in the keys)
    """

    name: str
    status: Status
    message: str
    advice: str = ""
    measured: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.status, Status):
            raise TypeError(f"Check.status must be a Status, got {self.status!r}")
        if not self.name or not self.message:
            raise ValueError("Check needs a name and a message")
        object.__setattr__(self, "measured", _plain(dict(self.measured)))

    def line(self) -> str:
        """``[WARN] name: message — advice``."""
        text = f"{_LABEL[self.status]} {self.name}: {self.message}"
        return f"{text} — {self.advice}" if self.advice else text

    def as_dict(self) -> CheckRecord:
        return {
            "name": self.name,
            "status": self.status.value,
            "message": self.message,
            "advice": self.advice,
            "measured": dict(self.measured),
        }


@dataclass(frozen=True)
class Diagnosis:
    """Every check of one set-up, in the order they ran."""

    checks: tuple[Check, ...]

    @property
    def status(self) -> Status:
        """The worst status of any check (OK when there are none)."""
        return max((c.status for c in self.checks), key=_RANK.__getitem__, default=Status.OK)

    @property
    def exit_code(self) -> int:
        """0 when nothing failed (warnings included), 1 when any check failed."""
        return 1 if self.status is Status.FAIL else 0

    def by_name(self, name: str) -> Check:
        """The first check called ``name``; KeyError if none ran."""
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.checks)

    def verdict(self) -> str:
        fails = [c.name for c in self.checks if c.status is Status.FAIL]
        warns = [c.name for c in self.checks if c.status is Status.WARN]
        if fails:
            return (
                f"not ready — {len(fails)} failed ({', '.join(fails)})"
                + (f", {len(warns)} warning{'s' if len(warns) != 1 else ''}" if warns else "")
                + "; fix the FAIL lines first, then run the doctor "
                "again"
            )
        if warns:
            return (
                f"usable, {len(warns)} warning{'s' if len(warns) != 1 else ''} "
                f"({', '.join(warns)}); fixing them makes tracking more accurate"
            )
        return "ready to track"

    def lines(self) -> list[str]:
        return [c.line() for c in self.checks] + [f"verdict: {self.verdict()}"]

    def as_dict(self) -> DiagnosisRecord:
        return {
            "status": self.status.value,
            "exit_code": self.exit_code,
            "verdict": self.verdict(),
            "checks": [c.as_dict() for c in self.checks],
        }


def _worst(*statuses: Status) -> Status:
    return max(statuses, key=_RANK.__getitem__, default=Status.OK)


def _pct(fraction: float) -> str:
    return f"{100.0 * fraction:.0f} %"


# --------------------------------------------------------------------------- files


def _looks_default(camera: CameraModel) -> bool:
    """True when the intrinsics are ``default_camera``'s for this size, exactly."""
    ref = default_camera(camera.width, camera.height)
    return not camera.has_distortion and bool(
        np.allclose(camera.camera_matrix, ref.camera_matrix, atol=1e-6)
    )


def check_camera(camera: CameraModel, *, source: str | None) -> Check:
    """The camera file: loaded (or the default assumed), and whether it looks calibrated.

    Parameters
    ----------
    camera : CameraModel
        The loaded file's model, or the default the doctor assumes.
    source : the file's path, or None when no ``--calibration`` was given
    """
    hfov = math.degrees(2.0 * math.atan2(camera.width / 2.0, camera.fx))
    measured = {
        "source": source,
        "width_px": camera.width,
        "height_px": camera.height,
        "fx_px": camera.fx,
        "fy_px": camera.fy,
        "cx_px": camera.cx,
        "cy_px": camera.cy,
        "hfov_deg": hfov,
        "has_distortion": camera.has_distortion,
    }
    if source is None:
        return Check(
            "camera",
            Status.WARN,
            f"no camera file: an uncalibrated {camera.width}x{camera.height} webcam "
            f"(focal {camera.fx:.0f} px, {hfov:.0f}° across, no distortion) is "
            "assumed, so distances can be off by 10-30 %",
            "run 'imageglove calibrate camera' and pass --calibration camera.yaml",
            measured,
        )
    if _looks_default(camera):
        return Check(
            "camera",
            Status.WARN,
            f"{source} holds the default uncalibrated camera's numbers (focal "
            f"{camera.fx:.0f} px, principal point at the centre, no distortion)",
            "run 'imageglove calibrate camera' for this webcam",
            measured,
        )
    problems = []
    if not camera.has_distortion:
        problems.append("its distortion coefficients are all zero (a real lens has some)")
    if abs(camera.fx - camera.fy) > 0.05 * camera.fx:
        problems.append(
            f"fx {camera.fx:.0f} px and fy {camera.fy:.0f} px differ by more "
            "than 5 % (webcam pixels are square)"
        )
    if not 30.0 <= hfov <= 120.0:
        problems.append(
            f"its focal length gives a {hfov:.0f}° field of view, outside a webcam's 30-120°"
        )
    off = max(
        abs(camera.cx - (camera.width - 1) / 2.0) / camera.width,
        abs(camera.cy - (camera.height - 1) / 2.0) / camera.height,
    )
    measured["principal_point_offset_fraction"] = off
    if off > 0.15:
        problems.append(f"its principal point is {_pct(off)} of the image away from the centre")
    if problems:
        return Check(
            "camera",
            Status.WARN,
            f"{source} loads ({camera.width}x{camera.height}, focal "
            f"{camera.fx:.0f} px) but may not be a good calibration: " + "; ".join(problems),
            "run 'imageglove calibrate camera' again with more board views",
            measured,
        )
    return Check(
        "camera",
        Status.OK,
        f"{source}: calibrated {camera.width}x{camera.height}, focal "
        f"{camera.fx:.0f} px ({hfov:.0f}° across), with lens distortion",
        "",
        measured,
    )


def check_resolution(
    camera: CameraModel, width_px: int, height_px: int, *, source: str | None
) -> Check:
    """Whether the camera file is for the frames' size, or applies scaled to it (the same
    aspect ratio: ``camera_for_frames``, as ``track`` decides)."""
    measured = {
        "camera_width_px": camera.width,
        "camera_height_px": camera.height,
        "frame_width_px": int(width_px),
        "frame_height_px": int(height_px),
    }
    try:
        # the same decision as track's
        _, scaling = camera_for_frames(
            camera, int(width_px), int(height_px), source=source or "the camera file"
        )
    except InputError:
        return Check(
            "resolution",
            Status.FAIL,
            f"the camera file is for {camera.width}x{camera.height} but the frames are "
            f"{width_px}x{height_px}, another aspect ratio (a cropped or padded image, "
            "which no scaling undoes); the checks below assume an uncalibrated camera",
            f"set the webcam to {camera.width}x{camera.height} or a size of the same shape, "
            f"or calibrate it at {width_px}x{height_px} ('imageglove calibrate camera') and "
            "pass that file",
            measured,
        )
    if scaling:
        return Check("resolution", Status.OK, scaling, "", measured)
    what = "the camera file" if source else "the assumed default camera"
    return Check(
        "resolution",
        Status.OK,
        f"frames are {width_px}x{height_px}, as {what} expects",
        "",
        measured,
    )


def check_glove(glove: GloveProfile, *, source: str | None) -> Check:
    """The glove profile: loaded, or the default assumed."""
    m = glove.marker
    measured = {
        "source": source,
        "hand": glove.handedness,
        "hand_length_mm": glove.hand_length_mm,
        "marker_dictionary": m.dictionary,
        "marker_id": m.marker_id,
        "marker_size_mm": m.size_mm,
    }
    if source is None:
        return Check(
            "glove",
            Status.WARN,
            f"no glove profile: the default {glove.handedness} hand of "
            f"{glove.hand_length_mm:g} mm with marker {m.dictionary} id "
            f"{m.marker_id} ({m.size_mm:g} mm) is assumed",
            "run 'imageglove glove init --hand right|left --hand-length-mm <yours> "
            "--out glove.toml', then 'imageglove calibrate hand', and pass "
            "--glove glove.toml",
            measured,
        )
    return Check(
        "glove",
        Status.OK,
        f"{source}: {glove.handedness} hand, {glove.hand_length_mm:g} mm, marker "
        f"{m.dictionary} id {m.marker_id} ({m.size_mm:g} mm)",
        "",
        measured,
    )


def check_marker_spec(spec: MarkerSpec, glove: GloveProfile, camera: CameraModel) -> Check:
    """Whether the printed marker suits a palm and this camera at the working distance."""
    cells = cells_per_side(spec)
    side_px = camera.fx * spec.size_mm / NOMINAL_DISTANCE_MM
    paper_mm = spec.size_mm * (1.0 + 2.0 * (PAPER_RING[1] - 0.5))
    palm_w = float(glove.palm_size_mm[0])
    measured = {
        "dictionary": spec.dictionary,
        "marker_id": spec.marker_id,
        "size_mm": spec.size_mm,
        "cells_per_side": cells,
        "side_px_at_450_mm": side_px,
        "px_per_cell_at_450_mm": side_px / cells,
        "palm_width_mm": palm_w,
    }
    problems, advice = [], []
    if side_px / cells < MARKER_WARN_PX_PER_CELL:
        far = camera.fx * spec.size_mm / (MARKER_WARN_PX_PER_CELL * cells)
        problems.append(
            f"at {NOMINAL_DISTANCE_MM:.0f} mm it is only {side_px:.0f} px wide "
            f"({side_px / cells:.1f} px a cell; good pose needs "
            f"{MARKER_WARN_PX_PER_CELL:g}, i.e. within {far:.0f} mm)"
        )
        advice.append("print it larger or choose a dictionary with fewer cells (DICT_4X4_50)")
    if paper_mm > palm_w:
        problems.append(
            f"with its white border ({paper_mm:.0f} mm) it is wider than the "
            f"palm ({palm_w:.0f} mm) and will bend round it"
        )
        advice.append(f"print it smaller (at most {palm_w / (paper_mm / spec.size_mm):.0f} mm)")
    if problems:
        return Check(
            "marker spec",
            Status.WARN,
            f"{spec.dictionary} id {spec.marker_id}, {spec.size_mm:g} mm: " + "; ".join(problems),
            "; ".join(advice),
            measured,
        )
    return Check(
        "marker spec",
        Status.OK,
        f"{spec.dictionary} id {spec.marker_id}, {spec.size_mm:g} mm: "
        f"{side_px:.0f} px wide at {NOMINAL_DISTANCE_MM:.0f} mm with this camera "
        f"({side_px / cells:.1f} px a cell), fits the palm",
        "",
        measured,
    )


def learned_color_model(glove: GloveProfile) -> ColorModel | None:
    """The profile's learned cap-colour model (``calibrate colors``), or None."""
    return glove.colors


def check_cap_colors(glove: GloveProfile) -> Check:
    """Whether the cap colours were measured on this glove or are the printed defaults."""
    hexes = {
        n: "#{:02x}{:02x}{:02x}".format(*(int(v) for v in rgb))
        for n, rgb in zip(DIGITS, glove.cap_colors_rgb, strict=True)
    }
    measured: dict[str, object] = {"cap_colors": hexes}
    model = learned_color_model(glove)
    measured["learned_model"] = model is not None
    if model is not None:
        return Check(
            "cap colours",
            Status.OK,
            "the profile holds a learned colour model of the caps",
            "",
            measured,
        )
    if hexes == {n: THESIS_CAP_COLORS[n].lower() for n in DIGITS}:
        return Check(
            "cap colours",
            Status.WARN,
            "the cap colours are the kit's nominal ones, not measured on your glove "
            "under your light",
            "run 'imageglove calibrate colors' with the gloved hand in view",
            measured,
        )
    return Check(
        "cap colours",
        Status.OK,
        "the cap colours were set for this glove ("
        + ", ".join(f"{n} {h}" for n, h in hexes.items())
        + ")",
        "",
        measured,
    )


def check_hand(glove: GloveProfile) -> Check:
    """Whether the hand model was measured: its length, and whether its links are the
    anthropometric defaults for that length (``calibrate hand`` fits them)."""
    L = glove.hand_length_mm
    ref = default_glove(glove.handedness, L)
    lengths = np.stack([d.lengths_mm for d in glove.hand.digits])
    ref_lengths = np.stack([d.lengths_mm for d in ref.hand.digits])
    is_ratio = bool(np.allclose(lengths, ref_lengths, atol=0.01))
    measured = {"hand_length_mm": L, "links_are_default_ratios": is_ratio}
    if abs(L - DEFAULT_HAND_LENGTH_MM) < 1e-6:
        return Check(
            "hand",
            Status.WARN,
            f"the hand length is the default {L:g} mm"
            + (" and the links are the textbook ratios of it" if is_ratio else ""),
            "measure from the wrist crease to the tip of the middle finger, set it "
            "with 'imageglove glove init --hand-length-mm', then run "
            "'imageglove calibrate hand'",
            measured,
        )
    if is_ratio:
        return Check(
            "hand",
            Status.WARN,
            f"hand length {L:g} mm, but the link lengths are the textbook ratios "
            "of it, not fitted to this hand",
            "run 'imageglove calibrate hand' with a short recording",
            measured,
        )
    return Check("hand", Status.OK, f"hand length {L:g} mm with fitted link lengths", "", measured)


def check_frame(image_bgr: np.ndarray, *, where: str) -> Check:
    """The frame decoded; its size."""
    h, w = image_bgr.shape[:2]
    return Check(
        "frame",
        Status.OK,
        f"{where}: {w}x{h} colour image",
        "",
        {"where": where, "width_px": w, "height_px": h},
    )


def camera_unavailable(index: int | str, reason: str) -> Check:
    """The FAIL of a live camera that cannot be opened or gives no frame."""
    return Check(
        "live",
        Status.FAIL,
        f"no camera {index}: {reason}",
        "check it is plugged in and not used by another program, or try another "
        "index (--camera 1); or record a video and pass it instead",
        {"index": index},
    )


def no_frames() -> Check:
    return Check(
        "frame",
        Status.WARN,
        "no frame given: only the files were checked",
        "pass an image, a video or an image folder, or --camera 0, with the gloved "
        "hand held open in front of the camera",
    )


# --------------------------------------------------------------------------- lighting


@dataclass(frozen=True)
class Lighting:
    """Exposure statistics of one frame.

    ``mean_luma`` 0-255 (BT.601); ``clipped_fraction`` share of pixels with a channel at
    ``CLIPPED_LEVEL`` or more; ``crushed_fraction`` share with luma at most
    ``CRUSHED_LUMA``; ``noise_sigma`` grey levels, the estimated sensor noise.
    """

    mean_luma: float
    clipped_fraction: float
    crushed_fraction: float
    noise_sigma: float


#: Immerkær's Laplacian-difference kernel: zero on planes and linear ramps; white noise of
#: sigma gives a response of sigma · 6 (the kernel's norm).
_NOISE_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def estimate_noise_sigma(image_bgr: np.ndarray) -> float:
    """Sensor noise (grey levels) of a frame: the median absolute response of Immerkær's
    kernel (1996), scaled to a Gaussian sigma; the median ignores the edges and texture
    that inflate the original mean. The median channel's value.

    On synthetic frames with noise sigma 0, 2 and 8 it reads 1.0 (texture and rounding),
    2.7 and 8.4.
    """
    sigmas = []
    for c in range(3):
        r = cv2.filter2D(image_bgr[..., c].astype(np.float32), -1, _NOISE_KERNEL)[1:-1, 1:-1]
        sigmas.append(1.4826 * float(np.median(np.abs(r))) / 6.0)
    return float(np.median(sigmas))


def measure_lighting(image_bgr: np.ndarray) -> Lighting:
    gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    return Lighting(
        mean_luma=float(gray.mean()),
        clipped_fraction=float(np.mean(image_bgr.max(axis=2) >= CLIPPED_LEVEL)),
        crushed_fraction=float(np.mean(gray <= CRUSHED_LUMA)),
        noise_sigma=estimate_noise_sigma(image_bgr),
    )


def check_lighting(lighting: Lighting) -> Check:
    """Exposure: the mean brightness and how much of the frame is clipped or crushed."""
    L = lighting
    measured = {
        "mean_luma": L.mean_luma,
        "clipped_fraction": L.clipped_fraction,
        "crushed_fraction": L.crushed_fraction,
    }
    findings: list[tuple[Status, str, str]] = []
    if L.mean_luma < DARK_WARN_LUMA:
        findings.append(
            (
                Status.FAIL if L.mean_luma < DARK_FAIL_LUMA else Status.WARN,
                f"the image is dark (mean brightness {L.mean_luma:.0f} of 255)",
                "add light on the hand (a desk lamp beside the camera) or raise the "
                "camera's exposure",
            )
        )
    if L.clipped_fraction >= CLIPPED_WARN_FRACTION:
        findings.append(
            (
                Status.FAIL if L.clipped_fraction >= CLIPPED_FAIL_FRACTION else Status.WARN,
                f"{_pct(L.clipped_fraction)} of the image is clipped white",
                "turn the light away from the camera, lower the exposure or move "
                "out of direct sunlight",
            )
        )
    if L.crushed_fraction >= CRUSHED_WARN_FRACTION:
        findings.append(
            (
                Status.FAIL if L.crushed_fraction >= CRUSHED_FAIL_FRACTION else Status.WARN,
                f"{_pct(L.crushed_fraction)} of the image is crushed black",
                ""
                if L.mean_luma < DARK_WARN_LUMA
                else "light the hand and the background more evenly",
            )
        )
    if not findings:
        return Check(
            "lighting",
            Status.OK,
            f"mean brightness {L.mean_luma:.0f} of 255, "
            f"{_pct(L.clipped_fraction)} clipped white, "
            f"{_pct(L.crushed_fraction)} crushed black",
            "",
            measured,
        )
    findings.sort(key=lambda f: -_RANK[f[0]])
    advice = []
    for f in findings:
        if f[2] and f[2] not in advice:
            advice.append(f[2])
    return Check(
        "lighting",
        _worst(*(f[0] for f in findings)),
        "; ".join(f[1] for f in findings),
        "; ".join(advice),
        measured,
    )


def check_noise(lighting: Lighting) -> Check:
    s = lighting.noise_sigma
    measured = {"noise_sigma": s}
    if s >= NOISE_WARN_SIGMA:
        return Check(
            "noise",
            Status.WARN,
            f"the image is grainy (noise about {s:.1f} grey levels): the camera is "
            "boosting its gain in dim light, and the pose will jitter",
            "add light so the camera lowers its gain",
            measured,
        )
    return Check("noise", Status.OK, f"sensor noise about {s:.1f} grey levels", "", measured)


def paper_color_bgr(
    image_bgr: np.ndarray, pose: MarkerPose, spec: MarkerSpec, camera: CameraModel
) -> np.ndarray | None:
    """Median BGR of the white paper round the marker (``PAPER_RING``); None when too
    little of it is in view or all three channels are clipped.

    Returns
    -------
    (3,) float64, BGR 0-255, or None
    """
    s = spec.size_mm
    g = np.linspace(-PAPER_RING[1], PAPER_RING[1], 33) * s
    xx, yy = np.meshgrid(g, g)
    ring = np.maximum(np.abs(xx), np.abs(yy)) >= PAPER_RING[0] * s
    p_palm = np.column_stack([xx[ring], yy[ring], np.zeros(int(ring.sum()))])
    p_cam = apply_transform(pose.T_camera_palm, p_palm)
    if np.any(p_cam[:, 2] <= 0):
        return None
    uv = np.rint(camera.project(p_cam)).astype(int)
    h, w = image_bgr.shape[:2]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    samples = image_bgr[uv[inside, 1], uv[inside, 0]].astype(np.float64)
    if len(samples) < 0.25 * len(p_palm):
        return None
    paper = np.median(samples, axis=0)
    # A channel clipped on the paper reads low, so the cast is then a lower bound; with all
    # three clipped there is no colour left to read.
    return None if paper.min() >= CLIPPED_LEVEL else paper


def check_color_cast(paper_bgr: np.ndarray | None, glove: GloveProfile) -> Check:
    """The colour of the light, read off the marker's white paper, and how far it moves
    the caps' hues (each cap's reference colour times the paper's channel gains)."""
    if paper_bgr is None:
        return Check(
            "colour cast",
            Status.WARN,
            "cannot read the light's colour: the marker's white paper is not in "
            "view or is clipped white",
            "show the whole marker and its white border; lower the exposure if the "
            "paper is pure white",
        )
    rgb = np.asarray(paper_bgr, dtype=np.float64)[::-1]
    gains = rgb / max(float(rgb.mean()), 1e-6)
    ratio = rgb / max(float(rgb.max()), 1e-6)
    ref = glove.cap_colors_rgb.astype(np.float64)
    shifted = np.minimum(ref * gains, 255.0)
    shifts = hue_distance_deg(hsv_from_rgb(shifted)[0], hsv_from_rgb(ref)[0])
    worst = int(np.argmax(shifts))
    measured = {
        "paper_rgb": rgb,
        "paper_ratio_rgb": ratio,
        "cap_hue_shift_deg": dict(zip(DIGITS, shifts, strict=True)),
    }
    tint = _tint_name(gains)
    clipped = bool(np.any(rgb >= CLIPPED_LEVEL))
    measured["paper_clipped"] = clipped
    ratio_text = "R:G:B {:.2f}:{:.2f}:{:.2f}".format(*ratio)
    if clipped:
        ratio_text += ", a channel clipped, so at least this"
    if shifts[worst] < CAST_WARN_HUE_DEG:
        return Check(
            "colour cast",
            Status.OK,
            f"the marker's white paper reads neutral ({ratio_text}); cap hues move "
            f"at most {shifts[worst]:.0f}°",
            "",
            measured,
        )
    status = Status.FAIL if shifts[worst] >= CAST_FAIL_HUE_DEG else Status.WARN
    calibrated = learned_color_model(glove) is not None
    return Check(
        "colour cast",
        Status.WARN if calibrated else status,
        f"the marker's white paper looks {tint} ({ratio_text}): that light moves "
        f"the {DIGITS[worst]} cap's hue by {shifts[worst]:.0f}° (the colour table "
        f"allows {_HUE_TOL_DEG:g}°)",
        "set the webcam's white balance for this light (or lock it on a white "
        "sheet), or use daylight-white lamps; then run 'imageglove calibrate colors' "
        "under the same light",
        measured,
    )


def _tint_name(gains_rgb: np.ndarray) -> str:
    r, g, b = (float(v) for v in gains_rgb)
    warm = r - b
    green = g - 0.5 * (r + b)
    if abs(warm) >= abs(green):
        return "orange (warm light)" if warm > 0 else "blue (cool light)"
    return "green" if green > 0 else "magenta"


# --------------------------------------------------------------------------- marker


@dataclass(frozen=True)
class SeenMarker:
    """A marker ArUco decoded: its dictionary (the smallest predefined one that holds the
    id), its id, and its corners (4, 2) pixels."""

    dictionary: str
    marker_id: int
    corners_px: np.ndarray

    @property
    def side_px(self) -> float:
        return _side_px(self.corners_px)


def _side_px(corners_px: np.ndarray) -> float:
    c = np.asarray(corners_px, dtype=np.float64)
    return float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))


@cache
def _family_detector(largest: str) -> cv2.aruco.ArucoDetector:
    return make_aruco_detector(MarkerSpec(largest, 0, 40.0))


@cache
def _dictionary_size(name: str) -> int:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    return int(d.bytesList.shape[0])


def _family_of(dictionary: str) -> tuple[str, ...]:
    for fam in _FAMILIES:
        if dictionary in fam:
            return fam
    return (dictionary,)


def _detect_family(gray: np.ndarray, family: tuple[str, ...]) -> list[SeenMarker]:
    corners, ids, _ = _family_detector(family[-1]).detectMarkers(gray)
    if ids is None:
        return []
    found = []
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        name = next(d for d in family if int(i) < _dictionary_size(d))
        found.append(SeenMarker(name, int(i), np.asarray(c, np.float64).reshape(4, 2)))
    return found


def scan_markers(gray: np.ndarray, spec: MarkerSpec) -> tuple[SeenMarker, ...]:
    """Every ArUco marker in view: first in the profile's family (e.g. every DICT_4X4
    id), and only if none is there, in the other predefined families, largest first."""
    own = _family_of(spec.dictionary)
    found = _detect_family(gray, own)
    if not found:
        for fam in _FAMILIES:
            if fam != own:
                found = _detect_family(gray, fam)
                if found:
                    break
    return tuple(sorted(found, key=lambda m: -m.side_px))


def marker_distance_mm(pose: MarkerPose) -> float:
    return float(np.linalg.norm(pose.t_camera_palm_mm))


def marker_tilt_deg(pose: MarkerPose) -> float:
    """Angle between the marker's normal and the line of sight to it, degrees."""
    t = pose.t_camera_palm_mm
    cos = float(np.dot(pose.R_camera_palm[:, 2], -t / np.linalg.norm(t)))
    return math.degrees(math.acos(min(1.0, abs(cos))))


def check_marker(
    pose: MarkerPose | None,
    seen: Sequence[SeenMarker],
    spec: MarkerSpec,
    camera: CameraModel,
    *,
    gray: np.ndarray | None = None,
) -> Check:
    """Found? Which dictionary and id; its size in pixels, its distance and tilt.

    Parameters
    ----------
    pose : the tracker's marker detector's answer on this frame (None: not found)
    seen : every marker ArUco decodes in the frame (``scan_markers``)
    spec : the profile's marker
    camera : CameraModel
    gray : (H, W) uint8, optional
        The frame, for the print's contrast.
    """
    want = f"{spec.dictionary} id {spec.marker_id}"
    cells = cells_per_side(spec)
    if pose is None:
        match = [
            m
            for m in seen
            if m.dictionary in _family_of(spec.dictionary) and m.marker_id == spec.marker_id
        ]
        measured: dict[str, object] = {
            "found": False,
            "seen": [
                {"dictionary": m.dictionary, "marker_id": m.marker_id, "side_px": m.side_px}
                for m in seen
            ],
        }
        if match:
            return Check(
                "marker",
                Status.FAIL,
                f"{want} is decoded ({match[0].side_px:.0f} px wide) but its pose "
                "does not fit the printed pattern: part of it is covered, bent or "
                "blurred",
                "hold the palm flat and still, with no finger over the marker",
                measured,
            )
        if seen:
            other = seen[0]
            expects = f"id {spec.marker_id}" if other.dictionary == spec.dictionary else want
            fix = (
                f"set id = {other.marker_id}"
                if other.dictionary == spec.dictionary
                else f'set dictionary = "{other.dictionary}" and id = {other.marker_id}'
            )
            return Check(
                "marker",
                Status.FAIL,
                f"the camera sees {other.dictionary} id {other.marker_id} but your "
                f"profile expects {expects}",
                f"print the profile's marker ('imageglove kit'), or {fix} under "
                "[marker] in the glove profile",
                measured,
            )
        return Check(
            "marker",
            Status.FAIL,
            f"{want} not found in the frame",
            "hold the palm toward the camera with the whole marker and its white "
            "border in the image, uncovered, flat and evenly lit; check the printed "
            "marker is the profile's ('imageglove kit')",
            measured,
        )
    side = _side_px(pose.corners_px)
    dist = marker_distance_mm(pose)
    tilt = marker_tilt_deg(pose)
    measured = {
        "found": True,
        "dictionary": spec.dictionary,
        "marker_id": spec.marker_id,
        "side_px": side,
        "px_per_cell": side / cells,
        "distance_mm": dist,
        "tilt_deg": tilt,
        "reprojection_error_px": pose.reprojection_error_px,
        "source": pose.source.value,
    }
    if gray is not None:
        levels = print_levels(gray, marker_pattern(spec), pose.T_camera_palm, camera)
        if levels is not None:
            measured["contrast"] = levels.contrast
    head = f"{want} found, {side:.0f} px wide, about {10 * round(dist / 10):.0f} mm away"
    problems: list[tuple[Status, str, str]] = []
    per_cell = side / cells
    if per_cell < MARKER_WARN_PX_PER_CELL:
        good_mm = dist * per_cell / MARKER_WARN_PX_PER_CELL
        bigger_mm = spec.size_mm * MARKER_WARN_PX_PER_CELL / per_cell
        problems.append(
            (
                Status.FAIL if per_cell < MARKER_FAIL_PX_PER_CELL else Status.WARN,
                f"that is small ({per_cell:.1f} px a cell; the pose is reliable "
                f"from {MARKER_WARN_PX_PER_CELL:g})",
                f"move closer (within about {10 * math.floor(good_mm / 10):.0f} mm) "
                f"or print the marker larger ({math.ceil(bigger_mm):.0f} mm)",
            )
        )
    if tilt > TILT_WARN_DEG:
        problems.append(
            (Status.WARN, f"tilted {tilt:.0f}° from the camera", "turn the palm toward the camera")
        )
    if not problems:
        return Check("marker", Status.OK, f"{head}, tilted {tilt:.0f}°", "", measured)
    return Check(
        "marker",
        _worst(*(p[0] for p in problems)),
        f"{head}: " + "; ".join(p[1] for p in problems),
        "; ".join(p[2] for p in problems),
        measured,
    )


def check_framing(pose: MarkerPose, glove: GloveProfile, camera: CameraModel) -> Check:
    """Whether the marker keeps clear of the image border and the open hand's fingertips
    fall inside the image at this palm pose."""
    w, h = camera.width, camera.height
    margin = BORDER_MARGIN_FRACTION * min(w, h)
    c = pose.corners_px
    gaps = {
        "left": float(c[:, 0].min()),
        "right": float(w - 1 - c[:, 0].max()),
        "top": float(c[:, 1].min()),
        "bottom": float(h - 1 - c[:, 1].max()),
    }
    tips_palm = glove.hand.tips_palm(np.zeros((5, 4)))
    p = apply_transform(pose.T_camera_palm, tips_palm)
    outside: list[str] = []
    sides: list[str] = []
    if np.all(p[:, 2] > 0):
        uv = camera.project(p)
        for name, (u, v) in zip(DIGITS, uv, strict=True):
            where = [
                s
                for s, bad in (
                    ("left", u < 0),
                    ("right", u > w - 1),
                    ("top", v < 0),
                    ("bottom", v > h - 1),
                )
                if bad
            ]
            if where:
                outside.append(name)
                sides += [s for s in where if s not in sides]
    measured = {"marker_border_gap_px": gaps, "open_tips_outside": outside}
    near = [s for s, g in gaps.items() if g < margin]
    problems, advice = [], []
    if near:
        problems.append(f"the marker is {min(gaps.values()):.0f} px from the {near[0]} edge")
        advice.append("centre the palm in the image")
    if outside:
        problems.append(
            f"with the fingers straight the {', '.join(outside)} "
            f"fingertip{'s' if len(outside) > 1 else ''} would leave the image "
            f"at the {'/'.join(sides)}"
        )
        advice.append("move the hand toward the centre or further from the camera")
    if problems:
        return Check("framing", Status.WARN, "; ".join(problems), "; ".join(advice), measured)
    return Check(
        "framing",
        Status.OK,
        f"the marker is at least {min(gaps.values()):.0f} px from the border and an "
        "open hand fits in the image",
        "",
        measured,
    )


# --------------------------------------------------------------------------- caps


def cap_detector(glove: GloveProfile) -> CapDetector:
    """The cap detector the tracker builds for this profile (``color.lut_for``: the learned
    colours when the profile has them, else the nominal colours' hue rule)."""
    return CapDetector(lut_for(glove))


def hand_roi(
    pose: MarkerPose, glove: GloveProfile, camera: CameraModel
) -> tuple[int, int, int, int] | None:
    """The image box (x0, y0, x1, y1), pixels, clipped to the image, that the hand can
    occupy at this palm pose (the tracker's cap search region, ``pipeline.hand_box``);
    None when part of the hand could be behind the camera or the box is out of view."""
    box = hand_box(pose.T_camera_palm, hand_workspace_palm(glove), camera)
    if box is None or box[2] - box[0] < 2 or box[3] - box[1] < 2:
        return None
    return box


def expected_cap_px(
    glove: GloveProfile, detector: CapDetector, distance_mm: float, camera: CameraModel
) -> np.ndarray:
    """(5,) pixels: the eroded area of each cap seen whole at ``distance_mm``: a disc of
    the cap's radius, shrunk by what the detector's erosion takes (``erode_px`` pixels of
    the resized frame)."""
    r = np.array([d.cap_radius_mm for d in glove.hand.digits]) * camera.fx / distance_mm
    eroded = np.maximum(r - detector.erode_px / detector.scale, 0.0)
    return np.pi * eroded**2


def _near_miss(
    image_bgr: np.ndarray, labels: np.ndarray, ref_rgb: np.ndarray, min_pixels: int
) -> tuple[str, float] | None:
    """Why a cap of colour ``ref_rgb`` may be missing: the largest region of nearby hue
    that the colour table rejects, as ("dark" | "grey" | "hue", hue offset in degrees);
    None when there is no such region of ``min_pixels``."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV_FULL)
    hue = hsv[..., 0].astype(np.float64) * (360.0 / 256.0)
    sat = hsv[..., 1].astype(np.float64) / 255.0
    val = hsv[..., 2].astype(np.float64)
    gap = hue_distance_deg(hue, hsv_from_rgb(ref_rgb[None])[0][:1])
    free = labels == 0
    kinds = {
        "dark": free
        & (gap <= _HUE_TOL_DEG)
        & (val >= NEAR_MISS_MIN_VALUE)
        & (val < _MIN_VALUE)
        & (sat >= NEAR_MISS_MIN_SATURATION),
        "grey": free
        & (gap <= _HUE_TOL_DEG)
        & (val >= _MIN_VALUE)
        & (sat >= NEAR_MISS_MIN_SATURATION)
        & (sat < _MIN_SATURATION),
        "hue": free
        & (gap > _HUE_TOL_DEG)
        & (gap <= NEAR_MISS_HUE_DEG)
        & (val >= _MIN_VALUE)
        & (sat >= _MIN_SATURATION),
    }
    kernel = np.ones((3, 3), np.uint8)
    best: tuple[int, str, float] | None = None
    for kind, mask in kinds.items():
        m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
        n, cc, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        if n < 2:
            continue
        i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = int(stats[i, cv2.CC_STAT_AREA])
        if area >= min_pixels and (best is None or area > best[0]):
            best = (area, kind, float(np.median(gap[cc == i])))
    return None if best is None else (best[1], best[2])


def check_caps(
    image_bgr: np.ndarray,
    glove: GloveProfile,
    camera: CameraModel,
    detector: CapDetector,
    obs: CapObservations,
    *,
    roi: tuple[int, int, int, int] | None,
    distance_mm: float | None,
) -> Check:
    """Which of the five caps are seen (the tracker's detector, inside the hand's region
    when the palm's pose is known), their sizes, and why the others may be missing."""
    counts = {n: int(c) for n, c in zip(DIGITS, obs.pixel_counts, strict=True)}
    seen = [n for n, s in zip(DIGITS, obs.seen, strict=True) if s]
    missing = [n for n in DIGITS if n not in seen]
    measured: dict[str, object] = {
        "seen": seen,
        "missing": missing,
        "area_px": counts,
        "searched": "hand region" if roi else "whole frame",
    }
    small: list[str] = []
    large: list[str] = []
    if distance_mm is not None:
        expected = expected_cap_px(glove, detector, distance_mm, camera)
        measured["expected_area_px"] = dict(zip(DIGITS, expected, strict=True))
        small = [
            n
            for i, n in enumerate(DIGITS)
            if obs.seen[i] and counts[n] < CAP_SMALL_RATIO * expected[i]
        ]
        large = [
            n
            for i, n in enumerate(DIGITS)
            if obs.seen[i] and counts[n] > CAP_LARGE_RATIO * expected[i]
        ]
    tiny = [n for i, n in enumerate(DIGITS) if obs.seen[i] and counts[n] < 2 * detector.min_pixels]
    advice: list[str] = []
    reasons: dict[str, str] = {}
    if missing:
        x0, y0, x1, y1 = roi or (0, 0, camera.width, camera.height)
        crop = np.ascontiguousarray(image_bgr[y0:y1, x0:x1])
        labels = label_image(crop, detector.lut)
        for i, n in enumerate(DIGITS):
            if n not in missing:
                continue
            if obs.pixel_counts[i] > 0:
                reasons[n] = (
                    f"only {int(obs.pixel_counts[i])} px, under the detector's "
                    f"{detector.min_pixels}"
                )
                continue
            found = _near_miss(crop, labels, glove.cap_colors_rgb[i], detector.min_pixels)
            if found is None:
                reasons[n] = "not in view"
            elif found[0] == "dark":
                reasons[n] = "too dark"
            elif found[0] == "grey":
                reasons[n] = "washed out"
            else:
                reasons[n] = f"colour {found[1]:.0f}° of hue off the profile's"
        measured["missing_reason"] = reasons
        if any(r.startswith("only") for r in reasons.values()):
            advice.append("move the hand closer to the camera")
        if any(r == "not in view" for r in reasons.values()):
            advice.append("keep every fingertip in the image and uncovered, fingers spread")
        if any(r in ("too dark", "washed out") for r in reasons.values()):
            advice.append("fix the lighting (see the lighting line)")
        if any(r.startswith("colour") for r in reasons.values()):
            advice.append("run 'imageglove calibrate colors' so the profile has your caps' colours")
        elif any(r == "not in view" for r in reasons.values()):
            advice.append(
                "if they are in view, their colours do not match the profile: run "
                "'imageglove calibrate colors'"
            )
    if small:
        advice.append(
            f"the {', '.join(small)} cap{'s look' if len(small) > 1 else ' looks'} "
            "much smaller than expected: partly hidden, or only part of it matches "
            "the profile's colour ('imageglove calibrate colors')"
        )
    if large:
        advice.append(
            f"the {', '.join(large)} region{'s are' if len(large) > 1 else ' is'} "
            "far larger than a cap: something else of that colour is near the "
            "hand, or the light's colour makes the background match "
            "(see the colour cast line)"
        )
    if tiny:
        advice.append(
            f"the {', '.join(tiny)} cap{'s are' if len(tiny) > 1 else ' is'} "
            f"near the detector's minimum of {detector.min_pixels} px: move closer"
        )
    sizes = ", ".join(f"{n} {counts[n]} px" for n in seen)
    if not missing:
        msg = f"all five caps seen ({sizes})"
    elif not seen:
        msg = "no cap seen (" + ", ".join(f"{n}: {reasons[n]}" for n in missing) + ")"
    else:
        msg = f"{len(seen)} of 5 caps seen ({sizes}); missing " + ", ".join(
            f"{n} ({reasons[n]})" for n in missing
        )
    if len(missing) >= 3:
        status = Status.FAIL
    elif missing or small or large or tiny:
        status = Status.WARN
    else:
        status = Status.OK
    return Check("caps", status, msg, "; ".join(advice), measured)


def check_clutter(
    image_bgr: np.ndarray, detector: CapDetector, roi: tuple[int, int, int, int]
) -> Check:
    """Cap-coloured regions outside the hand's region: harmless while the palm is tracked
    (caps are searched near the hand), but when the marker is lost the tracker searches
    the whole frame and the largest region of a cap's colour wins."""
    x0, y0, x1, y1 = roi
    masked = image_bgr.copy()
    masked[y0:y1, x0:x1] = 128
    obs = detector.detect(masked)
    found = {
        n: (
            int(obs.pixel_counts[i]),
            round(float(obs.pixels[i, 0])),
            round(float(obs.pixels[i, 1])),
        )
        for i, n in enumerate(DIGITS)
        if obs.seen[i]
    }
    measured = {
        "hand_region_px": list(roi),
        "regions": {n: {"area_px": a, "at_px": [u, v]} for n, (a, u, v) in found.items()},
    }
    if not found:
        return Check("clutter", Status.OK, "nothing cap-coloured outside the hand", "", measured)
    text = ", ".join(f"{n}-coloured ({a} px at {u}, {v})" for n, (a, u, v) in found.items())
    return Check(
        "clutter",
        Status.WARN,
        f"outside the hand there is something {text}; when the marker is lost the "
        "tracker may take it for a cap",
        "remove or cover coloured objects behind the hand, or use a plain background",
        measured,
    )


def _palm_plane_points(pose: MarkerPose, pixels: np.ndarray, camera: CameraModel) -> np.ndarray:
    """(K, 3) mm, palm frame: where each pixel's ray meets the palm's plane (NaN rows for
    NaN pixels or rays parallel to it)."""
    out = np.full((len(pixels), 3), np.nan)
    ok = np.all(np.isfinite(pixels), axis=1)
    if not ok.any():
        return out
    rays = np.atleast_2d(camera.pixel_to_ray(pixels[ok]))
    p_cam = ray_plane_intersection(
        np.zeros(3), rays, pose.t_camera_palm_mm, pose.R_camera_palm[:, 2]
    )
    out[ok] = apply_inverse_transform(pose.T_camera_palm, p_cam)
    return out


def check_handedness(
    pose: MarkerPose, obs: CapObservations, glove: GloveProfile, camera: CameraModel
) -> Check:
    """Whether the caps sit round the marker as the profile's hand has them.

    Each seen cap's ray is met with the palm's plane; in the palm frame the digits of an
    open hand are ordered across the palm (x) thumb to little finger, one way for a right
    hand and the other for a left. Every pair of seen digits whose x differ by more than
    ``HANDEDNESS_MIN_DX_MM`` in both the image and the profile votes. The fingers should
    also point up the marker (+y).
    """
    p = _palm_plane_points(pose, obs.pixels, camera)
    expected = glove.hand.tips_palm(np.zeros((5, 4)))
    agree = disagree = 0
    for i in range(5):
        for j in range(i + 1, 5):
            if not (np.isfinite(p[i, 0]) and np.isfinite(p[j, 0])):
                continue
            dx, ex = p[i, 0] - p[j, 0], expected[i, 0] - expected[j, 0]
            if abs(dx) < HANDEDNESS_MIN_DX_MM or abs(ex) < HANDEDNESS_MIN_DX_MM:
                continue
            if (dx > 0) == (ex > 0):
                agree += 1
            else:
                disagree += 1
    fingers = p[1:][np.isfinite(p[1:, 0])]
    direction = (
        math.degrees(math.atan2(float(fingers[:, 0].mean()), float(fingers[:, 1].mean())))
        if len(fingers) >= 2
        else None
    )
    measured = {
        "pairs_agree": agree,
        "pairs_disagree": disagree,
        "finger_direction_deg": direction,
        "profile_hand": glove.handedness,
        "tips_palm_xy_mm": [None if not np.isfinite(q[0]) else [q[0], q[1]] for q in p],
    }
    other = "left" if glove.handedness == "right" else "right"
    votes = agree + disagree
    if direction is not None and abs(direction) > ORIENTATION_WARN_DEG:
        side = "right" if direction > 0 else "left"
        return Check(
            "handedness",
            Status.WARN,
            f"the fingers point {abs(direction):.0f}° to the {side} of the "
            "marker's top: the marker is stuck on the palm turned",
            "stick the marker so that its top edge (as printed) points to the fingers",
            measured,
        )
    if votes < 2:
        return Check(
            "handedness",
            Status.WARN,
            "too few caps seen apart across the palm to tell left from right",
            "spread the fingers, thumb out, with the caps in view",
            measured,
        )
    if disagree > agree:
        strong = disagree >= 3 and agree <= 0.25 * votes
        return Check(
            "handedness",
            Status.FAIL if strong else Status.WARN,
            f"the profile is for a {glove.handedness} hand but this looks like a "
            f"{other} hand ({disagree} of {votes} cap pairs are ordered the "
            f"{other} hand's way)",
            f"use a profile for the {other} hand ('imageglove glove init --hand "
            f"{other}'), or check the caps are on the right fingers",
            measured,
        )
    if agree <= 0.75 * votes:
        return Check(
            "handedness",
            Status.WARN,
            f"the caps' order across the palm is mixed ({agree} of {votes} pairs "
            f"as a {glove.handedness} hand)",
            "spread the fingers; check each cap is on its own finger",
            measured,
        )
    return Check(
        "handedness",
        Status.OK,
        f"the caps are ordered as on a {glove.handedness} hand ({agree} of {votes} pairs)",
        "",
        measured,
    )


# --------------------------------------------------------------------------- sequences


@dataclass(frozen=True)
class FrameRecord:
    """What the tracker's detectors saw in one frame of a sequence."""

    index: int
    timestamp_s: float
    marker_found: bool
    caps_seen: np.ndarray  # (5,) bool


def check_sequence(records: Sequence[FrameRecord]) -> Check:
    """Over several frames: the share with the marker and with each cap."""
    n = len(records)
    marker = float(np.mean([r.marker_found for r in records]))
    caps = np.mean([r.caps_seen for r in records], axis=0)
    measured = {
        "frames": n,
        "marker_fraction": marker,
        "cap_fraction": dict(zip(DIGITS, caps, strict=True)),
    }
    rare = [
        f"{d} {_pct(c)}" for d, c in zip(DIGITS, caps, strict=True) if c < CAP_SEEN_WARN_FRACTION
    ]
    text = f"{n} frames: marker in {_pct(marker)}; caps " + ", ".join(
        f"{d} {_pct(c)}" for d, c in zip(DIGITS, caps, strict=True)
    )
    if marker < MARKER_SEEN_FAIL_FRACTION:
        return Check(
            "frames",
            Status.FAIL,
            text,
            "keep the palm and its marker facing the camera throughout",
            measured,
        )
    if marker < SEEN_WARN_FRACTION or rare:
        advice = []
        if marker < SEEN_WARN_FRACTION:
            advice.append(
                "the marker is missed often: keep the palm toward the camera and "
                "the marker uncovered"
            )
        if rare:
            advice.append(
                f"rarely seen caps ({', '.join(rare)}): keep those fingertips in "
                "view; see the caps line"
            )
        return Check("frames", Status.WARN, text, "; ".join(advice), measured)
    return Check("frames", Status.OK, text, "", measured)


def check_frame_rate(timestamps_s: Sequence[float]) -> Check:
    """Frame rate and dropped frames from measured timestamps (a video's or a live
    camera's; at least three)."""
    dt = np.diff(np.asarray(timestamps_s, dtype=np.float64))
    dt = dt[dt > 0]
    if len(dt) < 2:
        return Check(
            "frame rate",
            Status.WARN,
            "too few timestamps to measure the rate",
            "record at least a second of video",
            {"intervals": len(dt)},
        )
    med = float(np.median(dt))
    fps = 1.0 / med
    dropped = float(np.mean(dt > DROP_RATIO * med))
    measured = {"fps": fps, "median_interval_s": med, "dropped_fraction": dropped}
    problems, advice = [], []
    if fps < FPS_WARN:
        problems.append(f"{fps:.1f} frames per second is slow: fast moves blur and skip")
        advice.append("lower the resolution or add light (webcams slow down in dim light)")
    if dropped > DROPPED_WARN_FRACTION:
        problems.append(f"{_pct(dropped)} of the intervals are gaps (dropped frames)")
        advice.append("close other programs using the camera or the CPU")
    if problems:
        return Check("frame rate", Status.WARN, "; ".join(problems), "; ".join(advice), measured)
    return Check("frame rate", Status.OK, f"{fps:.1f} frames per second, no gaps", "", measured)


# --------------------------------------------------------------------------- all together


def _frame_checks(
    image: np.ndarray,
    where: str,
    camera: CameraModel,
    glove: GloveProfile,
    detector: CapDetector,
    pose: MarkerPose | None,
) -> list[Check]:
    """Every check of one frame: lighting, marker, framing, caps, clutter, handedness."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    lighting = measure_lighting(image)
    checks = [check_frame(image, where=where), check_lighting(lighting), check_noise(lighting)]
    seen = scan_markers(gray, glove.marker) if pose is None else ()
    marker = check_marker(pose, seen, glove.marker, camera, gray=gray)
    if pose is None:
        checks += [
            marker,
            check_caps(
                image, glove, camera, detector, detector.detect(image), roi=None, distance_mm=None
            ),
        ]
        return checks
    checks.append(check_color_cast(paper_color_bgr(image, pose, glove.marker, camera), glove))
    checks += [marker, check_framing(pose, glove, camera)]
    roi = hand_roi(pose, glove, camera)
    obs = detector.detect(image, roi=roi)
    checks.append(
        check_caps(
            image, glove, camera, detector, obs, roi=roi, distance_mm=marker_distance_mm(pose)
        )
    )
    if roi is not None:
        checks.append(check_clutter(image, detector, roi))
    checks.append(check_handedness(pose, obs, glove, camera))
    return checks


def diagnose(
    frames: Sequence[Frame],
    *,
    camera: CameraModel | None,
    glove: GloveProfile | None,
    camera_source: str | None = None,
    glove_source: str | None = None,
    where: str = "frame",
    timestamps_measured: bool = False,
    source_checks: Sequence[Check] = (),
) -> Diagnosis:
    """Check a whole set-up.

    Parameters
    ----------
    frames : the frames to look at (none: the files only)
    camera : the loaded camera file, or None for the default uncalibrated camera at the
        frames' size
    glove : the loaded profile, or None for ``default_glove()``
    camera_source, glove_source : the files' paths, for the messages (None: not given)
    where : what the frames are, for the messages (a file name, "camera 0")
    timestamps_measured : whether the frames' timestamps were measured (a video or a live
        camera) rather than made up from a nominal rate (an image folder)
    source_checks : findings of reading the source (e.g. ``camera_unavailable``), listed
        before the frame checks

    Returns
    -------
    Diagnosis
        Files first (camera, glove, marker spec, cap colours, hand), then the source's
        findings, then, on the frame with the most seen (the only one for an image): frame,
        resolution, lighting, noise, colour cast, marker, framing, caps, clutter,
        handedness; then over all frames (more than one): frames, frame rate.
    """
    if frames:
        h, w = frames[0].image_bgr.shape[:2]
    else:
        w, h = (camera.width, camera.height) if camera is not None else (640, 480)
    given_camera = camera is not None
    cam = camera if camera is not None else default_camera(w, h)
    prof = glove if glove is not None else default_glove()
    checks = [
        check_camera(cam, source=camera_source if given_camera else None),
        check_glove(prof, source=glove_source if glove is not None else None),
        check_marker_spec(prof.marker, prof, cam),
        check_cap_colors(prof),
        check_hand(prof),
    ]
    checks += list(source_checks)
    if not frames:
        if not source_checks:
            checks.append(no_frames())
        return Diagnosis(tuple(checks))
    resolution = check_resolution(cam, w, h, source=camera_source if given_camera else None)
    cam = (
        camera_for_frames(cam, w, h)[0] if resolution.status is Status.OK else default_camera(w, h)
    )
    detector = cap_detector(prof)
    tracker_marker = MarkerDetector(prof.marker, cam)
    records: list[FrameRecord] = []
    best: tuple[tuple[int, int], int, MarkerPose | None] | None = None
    for k, f in enumerate(frames):
        if f.image_bgr.shape[:2] != (h, w):
            checks.append(
                Check(
                    "frames",
                    Status.FAIL,
                    f"frame {f.index} is {f.image_bgr.shape[1]}x"
                    f"{f.image_bgr.shape[0]}, the first was {w}x{h}",
                    "record at one resolution",
                )
            )
            frames = frames[:k]
            break
        pose = tracker_marker.detect(f.image_bgr)
        roi = hand_roi(pose, prof, cam) if pose is not None else None
        obs = detector.detect(f.image_bgr, roi=roi)
        records.append(FrameRecord(f.index, f.timestamp_s, pose is not None, obs.seen))
        score = (int(pose is not None), int(obs.seen.sum()))
        if best is None or score > best[0]:
            best = (score, k, pose)
    assert best is not None
    _, k, _ = best
    chosen = frames[k]
    # The detailed checks see the frame as a fresh detector would: no history helps it.
    pose = MarkerDetector(prof.marker, cam).detect(chosen.image_bgr)
    label = where if len(frames) == 1 else f"{where} frame {chosen.index} of {len(frames)}"
    frame_checks = _frame_checks(chosen.image_bgr, label, cam, prof, detector, pose)
    checks += frame_checks[:1] + [resolution] + frame_checks[1:]
    if len(records) > 1:
        checks.append(check_sequence(records))
        if timestamps_measured and len(records) >= 3:
            checks.append(check_frame_rate([r.timestamp_s for r in records]))
    return Diagnosis(tuple(checks))
