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


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame(x_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation whose columns are x, y = z × x, z, with z the part of ``z_hint`` ⟂ x."""
    x = _unit(np.asarray(x_axis, dtype=np.float64))
    z = _unit(z_hint - np.dot(z_hint, x) * x)
    return np.column_stack([x, np.cross(z, x), z])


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
    if len(t) != 6:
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
            if abs(np.linalg.norm(v) - 1.0) > 1e-3:
                raise InputError(
                    f"{d.where}.{key}: must be a unit vector (length {np.linalg.norm(v):.4f})"
                )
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
    return GloveProfile(
        hand=HandModel(handedness, tuple(digits)),  # type: ignore[arg-type]
        marker=marker,
        cap_colors_rgb=np.array(colors, dtype=np.uint8),
        hand_length_mm=hand_length,
        palm_size_mm=(float(palm[0]), float(palm[1])),
        wrist_palm_mm=wrist,
        colors=_colors_from(f.table_("colors")) if "colors" in data else None,
        marker_params=marker_params,
    )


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
