"""The glove profile: everything the tracker must know about one user's glove and hand.

A versioned TOML file (docs/formats.md): the hand's side, the palm marker, each cap's
reference colour and each digit's kinematics in the palm (marker) frame. ``default_glove``
builds one from a hand length with anthropometric ratios; ``load_glove`` validates a file
and says exactly which field is wrong.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from imageglove.color import COLOR_SPACES, ColorGaussian, ColorModel
from imageglove.errors import InputError
from imageglove.geometry import frame_from_axes
from imageglove.hand import (
    DIGITS,
    THESIS_LIMITS_DEG,
    Coupling,
    DigitModel,
    Handedness,
    HandModel,
    handedness_sign,
    s_curve_coupling,
)
from imageglove.marker.params import (
    DEFAULT_MARKER_PARAMS,
    MarkerParams,
    params_from_table,
    params_to_table,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

FORMAT_NAME = "imageglove-glove"
FORMAT_VERSION = 1

#: The thesis's cap colours (fig. 4.2), as sRGB hex: thumb green, index red, middle purple,
#: ring yellow, little light blue.
THESIS_CAP_COLORS: dict[str, str] = {
    "thumb": "#1fa045",
    "index": "#d8262a",
    "middle": "#7b3fb5",
    "ring": "#ecd21e",
    "little": "#3fb6ea",
}

#: Segment lengths as fractions of hand length (Buchholz, Armstrong & Goldstein 1992,
#: Ergonomics 35:261). Chain links L1, L2, L3: fingers proximal/middle/distal phalanx,
#: thumb metacarpal/proximal/distal.
SEGMENT_RATIOS: dict[str, tuple[float, float, float]] = {
    "thumb": (0.251, 0.196, 0.158),
    "index": (0.265, 0.143, 0.097),
    "middle": (0.277, 0.170, 0.108),
    "ring": (0.259, 0.165, 0.107),
    "little": (0.206, 0.117, 0.093),
}

#: Where the digits' first joints sit, as fractions of hand length: x toward the thumb from
#: the palm's midline, y distal from the wrist crease, z palmar (negative: inside the hand).
#: The MCP arc follows the metacarpal ratios of Buchholz et al. (index 0.374, middle 0.373,
#: ring 0.336, little 0.295 of hand length from the carpus); joint centres sit ~6.5 % of hand
#: length below the palm's skin.
BASE_RATIOS: dict[str, tuple[float, float, float]] = {
    "thumb": (0.125, 0.085, -0.075),
    "index": (0.150, 0.365, -0.065),
    "middle": (0.050, 0.375, -0.065),
    "ring": (-0.052, 0.352, -0.065),
    "little": (-0.148, 0.312, -0.065),
}

#: Resting splay of each finger in the palm's plane, degrees toward the thumb.
SPLAY_DEG: dict[str, float] = {"index": 6.0, "middle": 0.0, "ring": -6.0, "little": -12.0}

#: The marker's centre, as a fraction of hand length distal of the wrist crease, on the
#: palm's midline: low on the palm, where a closing hand covers it least (thesis fig. 4.3).
MARKER_CENTER_RATIO = 0.135

#: Skin radii as fractions of hand length (display and rendering).
RADIUS_RATIOS: dict[str, float] = {
    "thumb": 0.052,
    "index": 0.044,
    "middle": 0.045,
    "ring": 0.042,
    "little": 0.037,
}


@dataclass(frozen=True)
class MarkerSpec:
    """The printed palm marker: an OpenCV predefined dictionary, an id, a side length."""

    dictionary: str = "DICT_4X4_50"
    marker_id: int = 0
    size_mm: float = 40.0

    def __post_init__(self) -> None:
        import cv2

        if not hasattr(cv2.aruco, self.dictionary) or not self.dictionary.startswith("DICT_"):
            raise InputError(
                f"unknown marker dictionary {self.dictionary!r}; use an OpenCV predefined "
                "name such as DICT_4X4_50, DICT_6X6_250 or DICT_APRILTAG_36h11"
            )
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        n = d.bytesList.shape[0]
        if not (0 <= int(self.marker_id) < n):
            raise InputError(
                f"marker id {self.marker_id} is not in {self.dictionary} (ids 0..{n - 1})"
            )
        if not (math.isfinite(self.size_mm) and 5.0 <= self.size_mm <= 500.0):
            raise InputError(f"marker size_mm must be between 5 and 500 mm, got {self.size_mm}")

    def object_points(self) -> np.ndarray:
        """(4, 3) mm, palm frame, ArUco corner order (docs/conventions.md)."""
        h = self.size_mm / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class GloveProfile:
    """One user's glove and hand.

    ``cap_colors_rgb`` is (5, 3) uint8 sRGB in ``DIGITS`` order; ``palm_size_mm`` is the
    palm's (width, length) for display and rendering; ``hand_length_mm`` is the wrist
    crease to the middle fingertip. ``colors`` is the cap colour model learned from the
    user's camera (``imageglove calibrate colors``); None tracks by ``cap_colors_rgb``'s
    hues alone (``color.build_lut``). ``marker_params`` tunes the palm-marker detector
    (the profile's optional ``[marker.params]`` table; the defaults without one).
    """

    hand: HandModel
    marker: MarkerSpec
    cap_colors_rgb: np.ndarray
    hand_length_mm: float
    palm_size_mm: tuple[float, float]
    wrist_palm_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    colors: ColorModel | None = None
    marker_params: MarkerParams = DEFAULT_MARKER_PARAMS

    def __post_init__(self) -> None:
        if not isinstance(self.marker_params, MarkerParams):
            raise InputError(
                f"marker_params must be a MarkerParams, got {type(self.marker_params).__name__}"
            )
        c = np.asarray(self.cap_colors_rgb)
        if c.shape != (5, 3):
            raise InputError(f"cap colours must be five RGB triples, got shape {c.shape}")
        c = c.astype(np.uint8)
        c.setflags(write=False)
        object.__setattr__(self, "cap_colors_rgb", c)
        w = np.asarray(self.wrist_palm_mm, dtype=np.float64).reshape(3)
        w.setflags(write=False)
        object.__setattr__(self, "wrist_palm_mm", w)
        if self.colors is not None:
            if not isinstance(self.colors, ColorModel):
                raise InputError(
                    f"colors must be a ColorModel or None, got {type(self.colors).__name__}"
                )
            if len(self.colors.caps) != 5:
                raise InputError(
                    f"the colour model must have five cap classes (DIGITS "
                    f"order), got {len(self.colors.caps)}"
                )

    @property
    def handedness(self) -> Handedness:
        return self.hand.handedness

    @property
    def cap_colors_bgr(self) -> np.ndarray:
        return self.cap_colors_rgb[:, ::-1].copy()


def _frame(x_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation whose columns are x, y = z × x, z, with z the part of ``z_hint`` ⟂ x."""
    return frame_from_axes(x_axis, z_hint)


#: Thumb IP flexion per MP flexion: mean functional postures MP 21°, IP 18° (Hume,
#: Gellman, McKellop & Brumfield 1990, J. Hand Surg. Am. 15(2):240-243).
THUMB_IP_PER_MP = 18.0 / 21.0


def default_coupling(name: str) -> Coupling:
    """Literature-based default couplings (docs/glove-profile.md says where they come from).

    Fingers: DIP = 2/3 · PIP (Rijpkema & Girard 1991); MCP from PIP an S-curve reaching full
    MCP flexion (90°) at full PIP flexion (100°), slope 0.5 at the start. Thumb: IP =
    (18/21)·MP, the ratio of the mean functional flexion of the two joints over 11 daily
    activities (Hume et al. 1990), and CM palmar following MP on a half-range S-curve (an
    assumption: Li & Tang 2007 report the two linearly coupled, with no coefficient).
    """
    lim = np.radians(THESIS_LIMITS_DEG[name])
    if name == "thumb":
        return s_curve_coupling(lim[1, 1] * 0.5, lim[2, 1], start_slope=0.5, delta=THUMB_IP_PER_MP)
    return s_curve_coupling(lim[1, 1], lim[2, 1], start_slope=0.5, delta=2.0 / 3.0)


def default_glove(
    handedness: Handedness = "right",
    hand_length_mm: float = 185.0,
    *,
    marker: MarkerSpec | None = None,
) -> GloveProfile:
    """A profile from one measurement (wrist crease to middle fingertip) and ratios.

    Raises
    ------
    InputError
        ``hand_length_mm`` outside 100–300 mm or an unknown side.
    """
    if handedness not in ("right", "left"):
        raise InputError(f"hand must be 'right' or 'left', got {handedness!r}")
    H = float(hand_length_mm)
    if not (math.isfinite(H) and 100.0 <= H <= 300.0):
        raise InputError(f"hand length must be between 100 and 300 mm, got {hand_length_mm}")
    radial = 1.0 if handedness == "right" else -1.0  # palm-frame x of the thumb side
    sign = handedness_sign(handedness)
    marker_y = MARKER_CENTER_RATIO * H
    digits = []
    for name in DIGITS:
        bx, by, bz = BASE_RATIOS[name]
        origin = np.array([radial * bx * H, by * H - marker_y, bz * H])
        if name == "thumb":
            # The first metacarpal points distally and radially, slightly palmar; its MP
            # and IP flex across the palm, toward the little finger and the palm's front.
            x_axis = np.array([radial * 0.62, 0.70, 0.35])
            R = _frame(x_axis, np.array([-radial * 0.75, 0.0, 0.66]))
        else:
            s = math.radians(SPLAY_DEG[name])
            R = _frame(
                np.array([radial * math.sin(s), math.cos(s), 0.0]), np.array([0.0, 0.0, 1.0])
            )
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = origin
        radius = RADIUS_RATIOS[name] * H
        digits.append(
            DigitModel(
                name=name,
                T_palm_base=T,
                lengths_mm=np.array(SEGMENT_RATIOS[name]) * H,
                limits_rad=np.radians(np.array(THESIS_LIMITS_DEG[name])),
                coupling=default_coupling(name),
                abduction_sign=sign,
                radius_mm=radius,
                cap_radius_mm=radius * 1.18,
            )
        )
    colors = np.array([_hex_to_rgb(THESIS_CAP_COLORS[n]) for n in DIGITS], dtype=np.uint8)
    return GloveProfile(
        hand=HandModel(handedness, tuple(digits)),
        marker=marker or MarkerSpec(),
        cap_colors_rgb=colors,
        hand_length_mm=H,
        palm_size_mm=(0.45 * H, 0.40 * H),
        wrist_palm_mm=np.array([0.0, -marker_y, -0.06 * H]),
    )


# --------------------------------------------------------------------------- TOML files


def _hex_to_rgb(text: str) -> tuple[int, int, int]:
    t = text.strip().lstrip("#")
    if len(t) != 6 or not all(c in "0123456789abcdefABCDEF" for c in t):  # int() takes "-1"
        raise ValueError(text)
    return int(t[0:2], 16), int(t[2:4], 16), int(t[4:6], 16)


def _rgb_to_hex(rgb: np.ndarray) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(v) for v in rgb))


def _fmt(x: float) -> str:
    return repr(round(float(x), 6))


def _vec(v: np.ndarray) -> str:
    return "[" + ", ".join(_fmt(x) for x in v) + "]"


def glove_to_toml(glove: GloveProfile) -> str:
    """The profile as commented TOML text (docs/formats.md)."""
    lines = [
        "# imageglove glove profile. Angles in degrees, lengths in mm, positions and axes in",
        "# the palm-marker frame (x right of the printed marker, y toward the fingers, z out",
        "# of the palm). docs/formats.md describes every field.",
        f'format = "{FORMAT_NAME}"',
        f"version = {FORMAT_VERSION}",
        f'hand = "{glove.handedness}"',
        f"hand_length_mm = {_fmt(glove.hand_length_mm)}",
        f"palm_size_mm = {_vec(np.asarray(glove.palm_size_mm))}  # width, length (display only)",
        f"wrist_mm = {_vec(glove.wrist_palm_mm)}  # wrist joint centre (display only)",
        "",
        "[marker]",
        f'dictionary = "{glove.marker.dictionary}"',
        f"id = {int(glove.marker.marker_id)}",
        f"size_mm = {_fmt(glove.marker.size_mm)}  # printed side of the black square",
        *_marker_params_toml(glove.marker_params),
        "",
        "[caps]  # reference sRGB colour of each fingertip cap",
    ]
    for name, rgb in zip(DIGITS, glove.cap_colors_rgb, strict=True):
        lines.append(f'{name} = "{_rgb_to_hex(rgb)}"')
    for d in glove.hand.digits:
        R = d.T_palm_base[:3, :3]
        c = d.coupling
        lines += [
            "",
            f"[digits.{d.name}]",
            f"base_mm = {_vec(d.T_palm_base[:3, 3])}  # first joint (MCP / CM) centre",
            f"axis_x = {_vec(R[:, 0])}  # along the digit at zero angles",
            f"axis_z = {_vec(R[:, 2])}  # palmar: the way flexion bends it",
            f"lengths_mm = {_vec(d.lengths_mm)}  # L1, L2, L3 (to the cap centre)",
            "limits_deg = [" + ", ".join(_vec(r) for r in np.degrees(d.limits_rad)) + "]",
            f"radius_mm = {_fmt(d.radius_mm)}",
            f"cap_radius_mm = {_fmt(d.cap_radius_mm)}",
            "# couplings, eqs. 4.4-4.5 with angles in radians:",
            "# flexion1 = alpha*t^3 + beta*t^2 + gamma*t, flexion3 = delta*t, t = flexion2",
            f"coupling = {{ alpha = {_fmt(c.alpha)}, beta = {_fmt(c.beta)}, "
            f"gamma = {_fmt(c.gamma)}, delta = {_fmt(c.delta)} }}",
        ]
    if glove.colors is not None:
        lines += _colors_toml(glove.colors)
    return "\n".join(lines) + "\n"


def _exact(x: float) -> str:
    return repr(float(x))  # the learned model's covariances are ~1e-5: keep every digit


def _marker_params_toml(params: MarkerParams) -> list[str]:
    """The ``[marker.params]`` table: only the values that differ from the defaults."""
    changed = params_to_table(params)
    if not changed:
        return []
    lines = ["", "[marker.params]  # detector tuning that differs from the defaults"]
    for key, value in changed.items():
        if isinstance(value, list):
            text = "[" + ", ".join(_exact(x) for x in value) + "]"
        elif isinstance(value, int):
            text = str(value)
        else:
            text = _exact(value)
        lines.append(f"{key} = {text}")
    return lines


def _gaussian_toml(g: ColorGaussian) -> list[str]:
    c = g.covariance
    return [
        f"mean = [{_exact(g.mean[0])}, {_exact(g.mean[1])}]",
        f"covariance = [[{_exact(c[0, 0])}, {_exact(c[0, 1])}], "
        f"[{_exact(c[1, 0])}, {_exact(c[1, 1])}]]",
    ]


def _colors_toml(model: ColorModel) -> list[str]:
    lines = [
        "",
        "# cap colours learned from this camera by 'imageglove calibrate colors'",
        "# (docs/calibration-colors.md): a Gaussian per cap and a background mixture in one",
        "# chromaticity space; a pixel is a cap when max(R, G, B) >= min_value, its squared",
        "# Mahalanobis distance is within the cap's threshold and the cap's density beats",
        "# every background component's. Delete this table to track by [caps] hues.",
        "[colors]",
        f'space = "{model.space}"',
        f"min_value = {_exact(model.min_value)}",
    ]
    for name, g, t in zip(DIGITS, model.caps, model.thresholds, strict=True):
        lines += ["", f"[colors.caps.{name}]", *_gaussian_toml(g), f"threshold = {_exact(t)}"]
    for g in model.background:
        lines += ["", "[[colors.background]]", *_gaussian_toml(g)]
    return lines


def _gaussian_from(t: _Fields) -> ColorGaussian:
    mean = t.vector("mean", 2)
    raw = t._get("covariance")
    if not isinstance(raw, list) or len(raw) != 2:
        raise InputError(f"{t.where}.covariance: must be a 2x2 matrix [[a, b], [b, c]]")
    rows = [
        _Fields({f"covariance[{i}]": r}, t.where).vector(f"covariance[{i}]", 2)
        for i, r in enumerate(raw)
    ]
    try:
        return ColorGaussian(mean, np.stack(rows))
    except InputError as exc:
        raise InputError(f"{t.where}.covariance: {exc}") from None


def _colors_from(f: _Fields) -> ColorModel:
    space = f.text("space")
    if space not in COLOR_SPACES:
        raise InputError(
            f"{f.where}.space: must be one of {', '.join(COLOR_SPACES)}, got {space!r}"
        )
    min_value = f.number("min_value", 0.0, 255.0)
    caps_t = f.table_("caps")
    caps, thresholds = [], []
    for name in DIGITS:
        c = caps_t.table_(name)
        caps.append(_gaussian_from(c))
        thresholds.append(c.number("threshold", 1e-6, 1e6))
    bg = f._get("background")
    if not isinstance(bg, list) or not bg or not all(isinstance(b, dict) for b in bg):
        raise InputError(f"{f.where}.background: must be one or more [[colors.background]] tables")
    background = [
        _gaussian_from(_Fields(b, f"{f.where}.background[{i}]")) for i, b in enumerate(bg)
    ]
    return ColorModel(
        space, tuple(caps), np.array(thresholds), tuple(background), min_value=min_value
    )


def save_glove(glove: GloveProfile, path: str | Path) -> None:
    """Write a profile ``load_glove`` reads back, after ``validate_glove``."""
    validate_glove(glove, where=str(path))
    try:
        Path(path).write_text(glove_to_toml(glove), encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the glove profile ({exc.strerror})") from None


class _Fields:
    """Typed access to a TOML table that names the file and key in every error."""

    def __init__(self, table: dict[str, Any], where: str) -> None:
        self.table, self.where = table, where

    def _get(self, key: str) -> Any:
        if key not in self.table:
            raise InputError(f"{self.where}: missing field '{key}'")
        return self.table[key]

    def number(self, key: str, lo: float = -math.inf, hi: float = math.inf) -> float:
        v = self._get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{self.where}.{key}: must be a number, got {v!r}")
        if not lo <= v <= hi:
            raise InputError(f"{self.where}.{key}: must be between {lo} and {hi}, got {v}")
        return float(v)

    def vector(self, key: str, n: int) -> np.ndarray:
        v = self._get(key)
        if (
            not isinstance(v, list)
            or len(v) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        ):
            raise InputError(f"{self.where}.{key}: must be a list of {n} numbers, got {v!r}")
        a = np.array(v, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise InputError(f"{self.where}.{key}: values must be finite, got {v!r}")
        return a

    def table_(self, key: str) -> _Fields:
        v = self._get(key)
        if not isinstance(v, dict):
            raise InputError(f"{self.where}.{key}: must be a table")
        return _Fields(v, f"{self.where}.{key}")

    def text(self, key: str) -> str:
        v = self._get(key)
        if not isinstance(v, str):
            raise InputError(f"{self.where}.{key}: must be a string, got {v!r}")
        return v


def glove_from_toml(text: str, where: str = "glove profile") -> GloveProfile:
    """Parse and validate profile text; every error names the field and the fix."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where}: not valid TOML ({exc})") from None
    f = _Fields(data, where)
    if f.text("format") != FORMAT_NAME:
        raise InputError(f"{where}: format must be '{FORMAT_NAME}'; is this a glove profile?")
    version = f.number("version")
    if version != FORMAT_VERSION:
        raise InputError(
            f"{where}: version {version:g} is not supported (this imageglove "
            f"reads version {FORMAT_VERSION})"
        )
    handedness = f.text("hand")
    if handedness not in ("right", "left"):
        raise InputError(f"{where}.hand: must be 'right' or 'left', got {handedness!r}")
    hand_length = f.number("hand_length_mm", 100.0, 300.0)
    palm = f.vector("palm_size_mm", 2)
    wrist = f.vector("wrist_mm", 3)
    m = f.table_("marker")
    mid = m.number("id", 0, 1e6)
    if not float(mid).is_integer():
        raise InputError(f"{where}.marker.id: must be a whole number, got {mid}")
    try:
        marker = MarkerSpec(m.text("dictionary"), int(mid), m.number("size_mm"))
    except InputError as exc:
        raise InputError(f"{where}.marker: {exc}") from None
    marker_params = DEFAULT_MARKER_PARAMS
    if "params" in m.table:
        raw = m.table["params"]
        if not isinstance(raw, dict):
            raise InputError(f"{where}: marker.params must be a table ([marker.params])")
        marker_params = params_from_table(raw, f"{where}: marker.params")
    caps = f.table_("caps")
    colors = []
    for name in DIGITS:
        try:
            colors.append(_hex_to_rgb(caps.text(name)))
        except ValueError:
            raise InputError(f'{where}.caps.{name}: must be a colour like "#d8262a"') from None
    digits_t = f.table_("digits")
    sign = handedness_sign(handedness)  # type: ignore[arg-type]
    digits = []
    for name in DIGITS:
        d = digits_t.table_(name)
        base = d.vector("base_mm", 3)
        x, z = d.vector("axis_x", 3), d.vector("axis_z", 3)
        for key, v in (("axis_x", x), ("axis_z", z)):
            length = math.hypot(*v)  # no overflow warning for 1e300
            if abs(length - 1.0) > 1e-3:
                raise InputError(f"{d.where}.{key}: must be a unit vector (length {length:.4g})")
        if abs(float(np.dot(x, z))) > 1e-3:
            raise InputError(
                f"{d.where}: axis_x and axis_z must be perpendicular "
                f"(dot product {np.dot(x, z):.4f})"
            )
        lengths = d.vector("lengths_mm", 3)
        if np.any(lengths < 3.0) or np.any(lengths > 150.0):
            raise InputError(
                f"{d.where}.lengths_mm: each link must be 3-150 mm, got {lengths.tolist()}"
            )
        lim_raw = d._get("limits_deg")
        if not isinstance(lim_raw, list) or len(lim_raw) != 4:
            raise InputError(f"{d.where}.limits_deg: must be four [min, max] pairs")
        lim = np.stack(
            [
                _Fields({"pair": p}, f"{d.where}.limits_deg[{i}]").vector("pair", 2)
                for i, p in enumerate(lim_raw)
            ]
        )
        if np.any(lim[:, 0] > lim[:, 1]) or np.any(np.abs(lim) > 180.0):
            raise InputError(
                f"{d.where}.limits_deg: each pair must be [min, max] with "
                f"min <= max, within ±180°, got {lim.tolist()}"
            )
        cp = d.table_("coupling")
        coupling = Coupling(
            cp.number("alpha"), cp.number("beta"), cp.number("gamma"), cp.number("delta", 0.0, 3.0)
        )
        radius = d.number("radius_mm", 2.0, 30.0)
        cap_r = d.number("cap_radius_mm", 2.0, 40.0)
        T = np.eye(4)
        T[:3, :3] = _frame(x, z)
        T[:3, 3] = base
        digits.append(
            DigitModel(
                name,
                T,
                lengths,
                np.radians(lim),
                coupling,
                sign,
                radius_mm=radius,
                cap_radius_mm=cap_r,
            )
        )
    glove = GloveProfile(
        hand=HandModel(handedness, tuple(digits)),  # type: ignore[arg-type]
        marker=marker,
        cap_colors_rgb=np.array(colors, dtype=np.uint8),
        hand_length_mm=hand_length,
        palm_size_mm=(float(palm[0]), float(palm[1])),
        wrist_palm_mm=wrist,
        colors=_colors_from(f.table_("colors")) if "colors" in data else None,
        marker_params=marker_params,
    )
    validate_glove(glove, where=where)
    return glove


def load_glove(path: str | Path) -> GloveProfile:
    p = Path(path)
    if not p.is_file():
        raise InputError(
            f"{p}: glove profile not found; create one with "
            "'imageglove glove init --hand right --out glove.toml'"
        )
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the glove profile ({exc})") from None
    return glove_from_toml(text, where=str(p))


# --------------------------------------------------------------------------- validation

#: Anatomical ranges (mm, palm-marker frame) ``validate_glove`` holds a profile to. Each
#: is several times wider than any adult hand needs (``default_glove`` at 100–300 mm sits
#: well inside), so only typing errors and wrong units fall outside.
BASE_RANGE_MM = (-150.0, 150.0)  # each coordinate of a digit's first joint
WRIST_RANGE_MM = (-250.0, 250.0)  # each coordinate of the wrist joint
PALM_SIZE_RANGE_MM = (20.0, 250.0)  # palm width and length
LINK_RANGE_MM = (3.0, 150.0)
RADIUS_RANGE_MM = (2.0, 30.0)
CAP_RADIUS_RANGE_MM = (2.0, 40.0)
#: Coupling coefficients (radians based), and the most flexion1 may reach over θ2's range.
COUPLING_RANGE = (-100.0, 100.0)
COUPLING_DELTA_RANGE = (0.0, 3.0)
FLEXION1_MAX_DEG = 180.0


def validate_glove(glove: GloveProfile, *, where: str = "glove profile") -> None:
    """Refuse a profile the tracker cannot use, naming the key and the allowed range.

    Every command's profile passes here (``glove_from_toml``, ``save_glove``): lengths,
    radii and positions within anatomical ranges (the constants above), couplings that keep
    the first flexion joint within ±``FLEXION1_MAX_DEG`` over the second's range, and cap
    colours the tracker can tell apart (``_check_cap_colors``).

    Raises
    ------
    InputError
        One line, e.g. ``glove.toml: digits.index.base_mm[0] = 1e+300 is outside
        -150..150 mm``.
    """

    def within(key: str, values: Any, rng: tuple[float, float], unit: str = " mm") -> None:
        a = np.atleast_1d(np.asarray(values, dtype=np.float64))
        lo, hi = rng
        for i, v in enumerate(a):
            if not (math.isfinite(v) and lo <= v <= hi):
                index = f"[{i}]" if np.ndim(values) > 0 else ""
                raise InputError(f"{where}: {key}{index} = {v:g} is outside {lo:g}..{hi:g}{unit}")

    within("hand_length_mm", glove.hand_length_mm, (100.0, 300.0))
    within("palm_size_mm", glove.palm_size_mm, PALM_SIZE_RANGE_MM)
    within("wrist_mm", glove.wrist_palm_mm, WRIST_RANGE_MM)
    within("marker.size_mm", glove.marker.size_mm, (5.0, 500.0))
    for d in glove.hand.digits:
        key = f"digits.{d.name}"
        T = np.asarray(d.T_palm_base, dtype=np.float64)
        if not np.all(np.isfinite(T)):
            raise InputError(f"{where}: {key}: base_mm and axes must be finite numbers")
        within(f"{key}.base_mm", T[:3, 3], BASE_RANGE_MM)
        within(f"{key}.lengths_mm", d.lengths_mm, LINK_RANGE_MM)
        within(f"{key}.radius_mm", d.radius_mm, RADIUS_RANGE_MM)
        within(f"{key}.cap_radius_mm", d.cap_radius_mm, CAP_RADIUS_RANGE_MM)
        within(f"{key}.limits_deg", np.degrees(d.limits_rad).reshape(-1), (-180.0, 180.0), "°")
        c = d.coupling
        for name in ("alpha", "beta", "gamma"):
            within(f"{key}.coupling.{name}", getattr(c, name), COUPLING_RANGE, "")
        within(f"{key}.coupling.delta", c.delta, COUPLING_DELTA_RANGE, "")
        t = np.linspace(d.limits_rad[2, 0], d.limits_rad[2, 1], 33)
        f1 = np.degrees(c.flexion1(t))
        worst = int(np.argmax(np.abs(f1)))
        if abs(f1[worst]) > FLEXION1_MAX_DEG:
            raise InputError(
                f"{where}: {key}.coupling makes the first flexion joint {f1[worst]:.0f}° "
                f"at {math.degrees(t[worst]):.0f}° of the second (allowed "
                f"±{FLEXION1_MAX_DEG:g}°); check alpha, beta and gamma (radians)"
            )
    _check_cap_colors(glove, where)


def _check_cap_colors(glove: GloveProfile, where: str) -> None:
    """Caps the tracker can tell apart: no two ``[caps]`` colours alike; without a learned
    ``[colors]`` model, ``color.build_lut``'s own gates (vivid enough, hues more than
    2·``HUE_TOL_DEG`` apart); with one, each cap's learned mean colour labelled as that cap
    rather than another."""
    from imageglove.color import HUE_TOL_DEG, MIN_SATURATION, MIN_VALUE
    from imageglove.colorspace import hsv_from_rgb, hue_distance_deg

    rgb = glove.cap_colors_rgb
    hexes = [_rgb_to_hex(c) for c in rgb]
    for i in range(len(DIGITS)):
        for j in range(i):
            if hexes[i] == hexes[j]:
                raise InputError(
                    f"{where}: caps.{DIGITS[j]} and caps.{DIGITS[i]} are both {hexes[i]}; "
                    "each cap needs its own colour"
                )
    if glove.colors is None:
        hue, sat, val = hsv_from_rgb(rgb)
        for i, name in enumerate(DIGITS):
            if sat[i] < MIN_SATURATION or val[i] < MIN_VALUE:
                raise InputError(
                    f"{where}: caps.{name} = {hexes[i]} is too grey or too dark for a cap "
                    f"(saturation {sat[i]:.2f}, value {val[i]:.0f}; need >= "
                    f"{MIN_SATURATION:g} and >= {MIN_VALUE:g}); choose a more vivid colour"
                )
        gap = 2.0 * HUE_TOL_DEG
        for i in range(len(DIGITS)):
            for j in range(i):
                dh = float(hue_distance_deg(hue[i], hue[j]))
                if dh <= gap:
                    raise InputError(
                        f"{where}: caps.{DIGITS[j]} = {hexes[j]} and caps.{DIGITS[i]} = "
                        f"{hexes[i]} are {dh:.0f}° apart in hue; caps need hues more than "
                        f"{gap:g}° apart to be told apart (choose other colours, or learn "
                        "them with 'imageglove calibrate colors')"
                    )
        return
    caps = glove.colors.caps
    for j, g in enumerate(caps):
        own = float(g.log_density(g.mean))
        for i, other in enumerate(caps):
            if i != j and float(other.mahalanobis2(g.mean)) <= glove.colors.thresholds[i]:
                theirs = float(other.log_density(g.mean))
                if theirs > own or (theirs == own and i < j):  # ties go to the first cap
                    raise InputError(
                        f"{where}: colors.caps.{DIGITS[j]}'s own mean colour would be "
                        f"labelled {DIGITS[i]}: the two learned caps overlap; recalibrate "
                        "with 'imageglove calibrate colors' or use caps of other colours"
                    )
