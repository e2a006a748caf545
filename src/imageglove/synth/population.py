"""A population of synthetic wearers: hands that are not the tracker's own model.

The bench's single-model figures render exactly the hand the tracker models. A wearer here
is a hand drawn from stated distributions (docs/benchmark.md, "Population"): its length,
every phalanx, the digits' bases, the thumb's axes, the radii, its side, where the palm
marker was stuck and how it was turned, and the hand length its owner typed into
``imageglove glove init``. The renderer draws the wearer's true hand; the tracker gets only
the ``glove init`` profile (:meth:`Wearer.profile`).

Frames (docs/conventions.md):

- ``anatomy``: the wearer's anatomical palm frame. Where ``glove init`` would put the palm
  (= marker) frame for the wearer's true hand length: on the palm's midline,
  ``glove.MARKER_CENTER_RATIO`` of the hand length distal of the wrist crease, on the palm's
  surface, x toward the thumb of a right hand, y toward the fingers, z out of the palm.
  The wearer's digits are drawn in this frame.
- ``marker``: the printed marker as stuck on this wearer's palm, ``T_anatomy_marker``: its
  centre moved within the palm's plane and turned about the palm's normal. The renderer
  and the tracker's palm frame are this one (the renderer prints the marker at the origin
  of the profile it draws, so the wearer's hand is handed to it expressed in the marker
  frame: :meth:`Wearer.rendered_glove`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from imageglove.errors import InputError
from imageglove.glove import GloveProfile, MarkerSpec, default_glove
from imageglove.hand import Handedness, HandModel


@dataclass(frozen=True)
class PopulationSpec:
    """The distributions wearers are drawn from; every draw is uniform and independent.

    Parameters
    ----------
    hand_length_mm : (lo, hi) mm; wrist crease to the middle fingertip
    phalanx_ratio : each link length (15 of them) is the ratio-based one times
        ``1 + U(-phalanx_ratio, phalanx_ratio)``
    base_mm : each digit's first joint moves by ``U(-base_mm, base_mm)`` along each of the
        palm frame's three axes
    thumb_axes_deg : the thumb's base frame (its CM joint axes) turns by
        ``U(-thumb_axes_deg, thumb_axes_deg)`` about each of its own x, y and z axes in turn
    radius_ratio : each digit's skin radius and, independently, its cap radius is the
        ratio-based one times ``1 + U(-radius_ratio, radius_ratio)``
    marker_offset_mm : the marker's centre lies uniformly (by area) in the disc of this
        radius about the nominal centre, in the palm's plane
    marker_turn_deg : the marker turns by ``U(-marker_turn_deg, marker_turn_deg)`` about
        the palm's normal
    told_length_error_mm : the length typed into ``glove init`` is the true one plus
        ``U(-told_length_error_mm, told_length_error_mm)``
    """

    hand_length_mm: tuple[float, float] = (150.0, 215.0)
    phalanx_ratio: float = 0.12
    base_mm: float = 4.0
    thumb_axes_deg: float = 10.0
    radius_ratio: float = 0.15
    marker_offset_mm: float = 10.0
    marker_turn_deg: float = 15.0
    told_length_error_mm: float = 8.0

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.hand_length_mm)
        if not (100.0 <= lo <= hi <= 300.0):
            raise InputError(
                f"hand_length_mm must be (lo, hi) with 100 <= lo <= hi <= 300, "
                f"got {self.hand_length_mm}"
            )
        for key in (
            "phalanx_ratio",
            "base_mm",
            "thumb_axes_deg",
            "radius_ratio",
            "marker_offset_mm",
            "marker_turn_deg",
            "told_length_error_mm",
        ):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"PopulationSpec.{key} must be a finite number >= 0, got {v}")
        if self.phalanx_ratio >= 0.5 or self.radius_ratio >= 0.5:
            raise InputError("PopulationSpec: phalanx_ratio and radius_ratio must be below 0.5")
        if hi + self.told_length_error_mm > 300.0 or lo - self.told_length_error_mm < 100.0:
            raise InputError(
                "PopulationSpec: the told hand length must stay within glove init's "
                "100-300 mm; narrow hand_length_mm or told_length_error_mm"
            )

    def as_dict(self) -> dict[str, Any]:
        """The spec for a report (JSON-ready)."""
        return {
            "hand_length_mm": list(self.hand_length_mm),
            "phalanx_ratio": self.phalanx_ratio,
            "base_mm": self.base_mm,
            "thumb_axes_deg": self.thumb_axes_deg,
            "radius_ratio": self.radius_ratio,
            "marker_offset_mm": self.marker_offset_mm,
            "marker_turn_deg": self.marker_turn_deg,
            "told_length_error_mm": self.told_length_error_mm,
            "handedness": "alternating: even wearers right, odd wearers left",
        }


def _rot(axis: int, angle_rad: float) -> np.ndarray:
    """3×3 rotation by ``angle_rad`` about coordinate axis ``axis`` (0 x, 1 y, 2 z)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


@dataclass(frozen=True)
class Wearer:
    """One synthetic wearer.

    Parameters
    ----------
    index : its number in the population
    hand : the true hand in the ``anatomy`` frame (module docstring), with the default
        marker; ``hand.hand_length_mm`` is the true length
    T_anatomy_marker : (4, 4) float64, mm; the printed marker's frame in the anatomy frame
    told_length_mm : the hand length typed into ``glove init``, mm
    draws : the raw draws (factors, offsets, angles in degrees), for the report
    """

    index: int
    hand: GloveProfile
    T_anatomy_marker: np.ndarray
    told_length_mm: float
    draws: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        T = np.array(self.T_anatomy_marker, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise InputError("Wearer: T_anatomy_marker must be a 4x4 rigid transform")
        T.setflags(write=False)
        object.__setattr__(self, "T_anatomy_marker", T)

    @property
    def handedness(self) -> Handedness:
        return self.hand.handedness

    @property
    def hand_length_mm(self) -> float:
        return self.hand.hand_length_mm

    @property
    def marker_offset_mm(self) -> np.ndarray:
        """(2,) mm: the marker's centre in the anatomy frame's palm plane."""
        return self.T_anatomy_marker[:2, 3].copy()

    @property
    def marker_turn_deg(self) -> float:
        """The marker's turn about the palm's normal, degrees (positive: x toward y)."""
        R = self.T_anatomy_marker
        return math.degrees(math.atan2(R[1, 0], R[0, 0]))

    def profile(self) -> GloveProfile:
        """What the tracker gets: ``imageglove glove init --hand H --hand-length-mm told``
        (``cli.cmd_glove_init``: ``default_glove`` with the default marker)."""
        return default_glove(self.handedness, self.told_length_mm, marker=MarkerSpec())

    def rendered_glove(self) -> GloveProfile:
        """The true hand expressed in the marker frame: the profile the renderer draws, so
        that it prints the marker where it was stuck. Digits, caps and radii are the
        wearer's; the palm slab's outline is drawn about the marker (the renderer centres
        it on the marker and aligns it with the marker's axes), so it shifts and turns
        with the marker rather than with the anatomy (docs/benchmark.md, "Population")."""
        T_marker_anatomy = np.linalg.inv(self.T_anatomy_marker)
        digits = tuple(
            replace(d, T_palm_base=T_marker_anatomy @ d.T_palm_base) for d in self.hand.hand.digits
        )
        wrist = T_marker_anatomy[:3, :3] @ self.hand.wrist_palm_mm + T_marker_anatomy[:3, 3]
        return replace(
            self.hand,
            hand=HandModel(self.hand.handedness, digits),
            wrist_palm_mm=wrist,
        )

    def T_camera_marker(self, T_camera_anatomy: np.ndarray) -> np.ndarray:
        """(..., 4, 4) mm: the marker's pose for anatomy-frame poses (..., 4, 4)."""
        return np.asarray(T_camera_anatomy, dtype=np.float64) @ self.T_anatomy_marker

    def summary(self) -> dict[str, Any]:
        """The wearer for a report (JSON-ready; lengths mm, angles degrees)."""
        return {
            "index": self.index,
            "hand": self.handedness,
            "hand_length_mm": round(self.hand_length_mm, 3),
            "told_length_mm": round(self.told_length_mm, 3),
            "marker_offset_mm": [round(float(v), 3) for v in self.marker_offset_mm],
            "marker_turn_deg": round(self.marker_turn_deg, 3),
        }


def draw_wearer(index: int, *, seed: int, spec: PopulationSpec = PopulationSpec()) -> Wearer:
    """Wearer ``index`` of the population ``seed``: its own stream of draws
    (``np.random.default_rng([seed, index])``), so that a wearer does not depend on how
    many others are drawn. Even indices are right hands, odd ones left."""
    if int(index) != index or index < 0:
        raise InputError(f"wearer index must be a whole number >= 0, got {index}")
    rng = np.random.default_rng([int(seed), int(index)])
    handedness: Handedness = "right" if index % 2 == 0 else "left"
    length = float(rng.uniform(*spec.hand_length_mm))
    told = length + float(rng.uniform(-spec.told_length_error_mm, spec.told_length_error_mm))
    nominal = default_glove(handedness, length)
    p = spec.phalanx_ratio
    length_factors = 1.0 + rng.uniform(-p, p, size=(5, 3))
    base_shift = rng.uniform(-spec.base_mm, spec.base_mm, size=(5, 3))
    thumb_deg = rng.uniform(-spec.thumb_axes_deg, spec.thumb_axes_deg, size=3)
    r = spec.radius_ratio
    radius_factors = 1.0 + rng.uniform(-r, r, size=5)
    cap_factors = 1.0 + rng.uniform(-r, r, size=5)
    # uniform by area in the disc: the radius goes as the square root of a uniform draw
    rho = spec.marker_offset_mm * math.sqrt(float(rng.uniform()))
    phi = float(rng.uniform(0.0, 2.0 * math.pi))
    turn = float(rng.uniform(-spec.marker_turn_deg, spec.marker_turn_deg))

    digits = []
    for i, d in enumerate(nominal.hand.digits):
        T = d.T_palm_base.copy()
        T[:3, 3] += base_shift[i]
        if d.name == "thumb":
            a = np.radians(thumb_deg)
            T[:3, :3] = T[:3, :3] @ _rot(0, a[0]) @ _rot(1, a[1]) @ _rot(2, a[2])
        digits.append(
            replace(
                d,
                T_palm_base=T,
                lengths_mm=d.lengths_mm * length_factors[i],
                radius_mm=d.radius_mm * radius_factors[i],
                cap_radius_mm=d.cap_radius_mm * cap_factors[i],
            )
        )
    hand = replace(nominal, hand=HandModel(handedness, tuple(digits)))
    T_anatomy_marker = np.eye(4)
    T_anatomy_marker[:3, :3] = _rot(2, math.radians(turn))
    T_anatomy_marker[:2, 3] = (rho * math.cos(phi), rho * math.sin(phi))
    draws = {
        "length_factors": length_factors.round(5).tolist(),
        "base_shift_mm": base_shift.round(4).tolist(),
        "thumb_axes_deg": thumb_deg.round(4).tolist(),
        "radius_factors": radius_factors.round(5).tolist(),
        "cap_radius_factors": cap_factors.round(5).tolist(),
    }
    return Wearer(index, hand, T_anatomy_marker, told, draws)


def draw_population(
    n: int, *, seed: int = 0, spec: PopulationSpec = PopulationSpec()
) -> tuple[Wearer, ...]:
    """``n`` wearers (:func:`draw_wearer` 0 … n-1); for even ``n`` half are left hands."""
    if int(n) != n or n < 1:
        raise InputError(f"the population needs a whole number of wearers >= 1, got {n}")
    return tuple(draw_wearer(i, seed=seed, spec=spec) for i in range(int(n)))


__all__ = ["PopulationSpec", "Wearer", "draw_population", "draw_wearer"]
