"""The tracker's result: one typed hand pose per frame (docs/formats.md, "Pose stream").

``HandPose`` is what ``Tracker.process`` returns and what every output takes (the pose
stream file, OSC, VMC, WebSocket, the live view, BVH, CSV, the overlay, ``score``). Inside
it everything is in the project's units (docs/conventions.md): millimetres, radians,
pixels, seconds. ``T_a_b`` maps frame-b coordinates to frame a.

Arrays held here are made read-only when a pose is built, so a pose can be shared by every
sink without one changing what another sees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from enum import Enum

import numpy as np

from imageglove.hand import DIGITS


class DigitStatus(str, Enum):
    """How a digit's angles in this frame were obtained."""

    SEEN = "seen"  # measured from its mark(s) in this frame
    PREDICTED = "predicted"  # not seen now; carried from recent frames
    LOST = "lost"  # not seen; the angles are the last known, not a measurement
    FIXED = "fixed"  # not estimated by this method (the thesis's rigid thumb)


class PalmStatus(str, Enum):
    """How the palm's pose in this frame was obtained."""

    MEASURED = "measured"  # from the marker in this frame
    PREDICTED = "predicted"  # marker not seen; carried from recent frames
    LOST = "lost"  # no pose


class PalmSource(str, Enum):
    """What a measured palm pose came from."""

    DETECTED = "detected"  # the whole marker
    PARTIAL = "partial"  # the marker with a covered corner
    TRACKED = "tracked"  # its visible edges, from the last pose


def _frozen_array(value: object, shape: tuple[int, ...]) -> np.ndarray:
    a = np.array(value, dtype=np.float64)  # a copy: the pose owns its arrays
    if a.shape != shape:
        raise ValueError(f"expected shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


class _ArrayEq:
    """Field-by-field equality where arrays compare by value and NaN equals NaN."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_same(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))  # type: ignore[arg-type]

    __hash__ = None  # type: ignore[assignment]


_NAN2 = np.full(2, np.nan)
_NAN44 = np.full((4, 3), np.nan)


@dataclass(frozen=True, eq=False)
class DigitPose(_ArrayEq):
    """One digit in one frame.

    ``angles_rad`` (4,) radians, anatomical chain order (``hand.JOINT_NAMES``);
    ``joints_palm`` and ``joints_camera`` (4, 3) mm, in the palm and camera frames: joint 1
    (MCP/CM), joint 2, joint 3 and the tip (cap centre), NaN when the palm has no pose;
    ``tip_px`` (2,) pixels of the cap centroid, NaN when not seen; ``confidence`` 0–1;
    ``gap_mm`` the ray's distance from where the hand model can put the tip (NaN when not
    measured); ``ik_residual_mm`` and ``ik_iterations`` from the solver, when it ran.
    """

    name: str
    status: DigitStatus
    confidence: float
    angles_rad: np.ndarray
    joints_palm: np.ndarray = field(default_factory=lambda: _NAN44)
    joints_camera: np.ndarray = field(default_factory=lambda: _NAN44)
    tip_px: np.ndarray = field(default_factory=lambda: _NAN2)
    gap_mm: float = math.nan
    ik_residual_mm: float = math.nan
    ik_iterations: int = 0

    def __post_init__(self) -> None:
        if self.name not in DIGITS:
            raise ValueError(f"unknown digit {self.name!r}")
        object.__setattr__(self, "status", DigitStatus(self.status))
        object.__setattr__(self, "confidence", float(self.confidence))
        object.__setattr__(self, "angles_rad", _frozen_array(self.angles_rad, (4,)))
        object.__setattr__(self, "joints_palm", _frozen_array(self.joints_palm, (4, 3)))
        object.__setattr__(self, "joints_camera", _frozen_array(self.joints_camera, (4, 3)))
        object.__setattr__(self, "tip_px", _frozen_array(self.tip_px, (2,)))
        object.__setattr__(self, "gap_mm", float(self.gap_mm))
        object.__setattr__(self, "ik_residual_mm", float(self.ik_residual_mm))
        object.__setattr__(self, "ik_iterations", int(self.ik_iterations))

    @property
    def tip_palm(self) -> np.ndarray:
        """(3,) mm, palm frame: the tip of the estimated skeleton."""
        return self.joints_palm[3]

    @property
    def tip_camera(self) -> np.ndarray:
        """(3,) mm, camera frame: the tip of the estimated skeleton."""
        return self.joints_camera[3]

    @property
    def seen(self) -> bool:
        return self.status is DigitStatus.SEEN


@dataclass(frozen=True, eq=False)
class PalmPose(_ArrayEq):
    """The palm in one frame.

    ``T_camera_palm`` (4, 4) mm (palm frame → camera frame, docs/conventions.md), None when
    the palm is lost; ``marker_error_px`` the marker's reprojection error when measured
    (NaN otherwise); ``source`` what a measured pose came from.
    """

    status: PalmStatus
    T_camera_palm: np.ndarray | None = None
    marker_error_px: float = math.nan
    source: PalmSource | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", PalmStatus(self.status))
        if self.T_camera_palm is not None:
            object.__setattr__(self, "T_camera_palm", _frozen_array(self.T_camera_palm, (4, 4)))
        if self.source is not None:
            object.__setattr__(self, "source", PalmSource(self.source))
        object.__setattr__(self, "marker_error_px", float(self.marker_error_px))
        if (self.status is PalmStatus.LOST) != (self.T_camera_palm is None):
            raise ValueError("a palm has a pose exactly when it is not lost")


@dataclass(frozen=True, eq=False)
class HandPose(_ArrayEq):
    """The whole hand in one frame.

    ``frame_index`` counts frames from 0 in the run; ``timestamp_s`` the frame's time
    (seconds, the source's clock); ``palm`` its pose; ``digits`` five ``DigitPose`` in
    ``hand.DIGITS`` order; ``method`` the estimator that produced it (``--method``);
    ``timings_ms`` milliseconds per stage of this frame (``marker_ms``, ``caps_ms``,
    ``fingertip_ms``, ``ik_ms``, ``total_ms``).
    """

    frame_index: int
    timestamp_s: float
    palm: PalmPose
    digits: tuple[DigitPose, ...]
    method: str = "full"
    timings_ms: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(d.name for d in self.digits)
        if names != DIGITS:
            raise ValueError(f"digits must be {DIGITS} in that order, got {names}")
        object.__setattr__(self, "frame_index", int(self.frame_index))
        object.__setattr__(self, "timestamp_s", float(self.timestamp_s))
        object.__setattr__(self, "timings_ms", dict(self.timings_ms))

    # convenient views ------------------------------------------------------------------

    @property
    def T_camera_palm(self) -> np.ndarray | None:
        """(4, 4) mm, or None when the palm is lost (``palm.T_camera_palm``)."""
        return self.palm.T_camera_palm

    @property
    def palm_status(self) -> PalmStatus:
        return self.palm.status

    def digit(self, name: str) -> DigitPose:
        return self.digits[DIGITS.index(name)]

    def angles_rad(self) -> np.ndarray:
        """(5, 4) radians, ``DIGITS`` × chain order."""
        return np.stack([d.angles_rad for d in self.digits])

    def joints_camera(self) -> np.ndarray:
        """(5, 4, 3) mm, camera frame (NaN when the palm is lost)."""
        return np.stack([d.joints_camera for d in self.digits])

    def joints_palm(self) -> np.ndarray:
        """(5, 4, 3) mm, palm frame."""
        return np.stack([d.joints_palm for d in self.digits])

    def tips_camera(self) -> np.ndarray:
        """(5, 3) mm, camera frame (NaN when the palm is lost)."""
        return self.joints_camera()[:, 3, :]

    def tips_px(self) -> np.ndarray:
        """(5, 2) pixels, NaN for caps not seen."""
        return np.stack([d.tip_px for d in self.digits])

    def statuses(self) -> tuple[DigitStatus, ...]:
        return tuple(d.status for d in self.digits)

    def confidences(self) -> np.ndarray:
        """(5,) 0–1."""
        return np.array([d.confidence for d in self.digits])


@dataclass(frozen=True, eq=False)
class TruthFrame(_ArrayEq):
    """The ground truth of one rendered frame: the true pose and how much of it the camera saw.

    ``pose`` the true hand (every digit ``seen`` with confidence 1, the palm ``measured``,
    ``method`` ``"truth"``); ``cap_visible_fraction`` (5,) 0–1 in ``DIGITS`` order, each
    cap's area not hidden by the hand, the image border or anything else; and
    ``marker_visible_fraction`` 0–1 the same for the palm marker (``synth.render.FrameTruth``;
    ``evaluation.score`` decides from them which frames count).
    """

    pose: HandPose
    cap_visible_fraction: np.ndarray
    marker_visible_fraction: float

    def __post_init__(self) -> None:
        v = _frozen_array(self.cap_visible_fraction, (5,))
        object.__setattr__(self, "cap_visible_fraction", v)
        object.__setattr__(self, "marker_visible_fraction", float(self.marker_visible_fraction))
