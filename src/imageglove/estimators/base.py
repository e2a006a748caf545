"""What every estimator shares: the names of the methods, what a frame gives an estimator,
what it gives back, and the temporal policy it declares.

An estimator turns one frame's measurements (the palm pose and a camera ray per seen cap)
into each digit's joint angles. ``pipeline.Tracker`` does everything around it the same
way for every method: detection, the palm, the temporal filter and the ``HandPose``. What
differs between methods over time, the estimator declares in its ``policy``
(``TrackingPolicy``); the tracker reads it once, when it is built.

The records that pass between the tracker and an estimator every frame (``Observations``,
``Previous``, ``DigitEstimate``, ``Estimate``) are named tuples: as immutable as a frozen
dataclass, and as cheap to build as the plain tuples the tracker used before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from imageglove.camera import CameraModel
from imageglove.color import CapObservations
from imageglove.glove import GloveProfile
from imageglove.pose import DigitStatus

if TYPE_CHECKING:  # the options name the method, so pipeline imports this module
    from imageglove.pipeline import TrackerOptions


class Method(str, Enum):
    """The estimators that ship with imageglove (``--method``); each is a module of this
    package and a line of its registry (``estimators.ESTIMATORS``)."""

    THESIS = "thesis"  # trajectory + CCD, abduction at mid-range, thumb fixed
    FULL = "full"  # ray ∩ coupled-tip surface: abduction and thumb, filtered over time


@dataclass(frozen=True)
class TrackingPolicy:
    """What a method does over time, besides its per-frame estimate; all off is the
    thesis as published (the whole marker or nothing, no filtering, no prediction).

    ``partial_marker``: check every marker detection against the printed pattern and track
    the marker through partial occlusion (``marker.MarkerDetector(track_partial=True)``).
    ``palm_filter``: One Euro filter on the palm pose (``tracking.PalmFilter``) and, while
    the marker is unseen, the pose predicted from it for ``TrackerOptions.gaps.predict_s``.
    ``angle_filter``: One Euro filter on each measured digit's angles
    (``TrackerOptions.filters``). ``predict_digits``: an unmeasured digit is ``predicted``
    (its confidence decaying, ``tracking.GapPolicy``) before it is ``lost``.
    """

    partial_marker: bool = False
    palm_filter: bool = False
    angle_filter: bool = False
    predict_digits: bool = False


class Observations(NamedTuple):
    """One frame's measurements, as an estimator reads them.

    ``timestamp_s`` the frame's time (seconds); ``T_camera_palm`` (4, 4) mm, the palm pose
    the rays are measured with (measured, or predicted while the marker is unseen);
    ``caps`` the cap centroids; ``rays_camera`` (5, 3) unit directions, camera frame, one
    per digit in ``hand.DIGITS`` order (meaningless where ``caps.seen`` is False);
    ``palm_weight`` 0–1, which scales digit confidences while the palm is only predicted.
    """

    timestamp_s: float
    T_camera_palm: np.ndarray
    caps: CapObservations
    rays_camera: np.ndarray
    palm_weight: float


class Previous(NamedTuple):
    """What the tracker reported before this frame, per digit (``hand.DIGITS`` order).

    ``angles_rad`` (5, 4) radians, the last reported angles (the warm start);
    ``before_rad`` (5, 4) the reported angles one measurement earlier, equal to
    ``angles_rad`` where a digit was (re)acquired at its last measurement (no velocity
    across an acquisition); ``tracked`` (5,) bool, seen in the last frame. The arrays are
    the tracker's own, valid during ``estimate``: read them, never write them.
    """

    angles_rad: np.ndarray
    before_rad: np.ndarray
    tracked: np.ndarray


class DigitEstimate(NamedTuple):
    """One digit measured in one frame (or held by the method, ``FIXED``).

    ``status`` ``SEEN`` or ``FIXED``; ``confidence`` 0–1 (``seen_confidence``);
    ``angles_rad`` (4,) radians, anatomical chain order, before any temporal filter;
    ``gap_mm`` the ray's distance from where the hand model can put the tip;
    ``ik_residual_mm`` and ``ik_iterations`` the solver's, where one ran (NaN and 0 when
    not).
    """

    status: DigitStatus
    confidence: float
    angles_rad: np.ndarray
    gap_mm: float = math.nan
    ik_residual_mm: float = math.nan
    ik_iterations: int = 0


class Estimate(NamedTuple):
    """An estimator's answer for one frame: ``digits`` five ``DigitEstimate`` or None (not
    measured: the cap unseen, or seen where the hand model cannot put it), in
    ``hand.DIGITS`` order; ``fingertip_s`` and ``ik_s`` seconds spent finding the tips and
    solving for the angles (the pose's ``fingertip_ms`` and ``ik_ms``)."""

    digits: tuple[DigitEstimate | None, ...]
    fingertip_s: float
    ik_s: float


class Estimator(Protocol):
    """One method: rays in the palm frame → joint angles, one frame at a time.

    Built once per tracker as ``Estimator(camera, glove, options)`` (the tracker's
    ``TrackerOptions``); ``policy`` says what the tracker does around it over time;
    ``reset()`` forgets whatever the estimator carries between frames; ``estimate`` is
    called for every frame in which the palm has a pose.
    """

    policy: TrackingPolicy

    def reset(self) -> None: ...

    def estimate(self, observations: Observations, previous: Previous) -> Estimate: ...


class EstimatorFactory(Protocol):
    """What the registry holds: an estimator class (or any callable like one)."""

    def __call__(
        self, camera: CameraModel, glove: GloveProfile, options: TrackerOptions
    ) -> Estimator: ...


def seen_confidence(
    cap_confidence: float, quality: float, palm_weight: float, gap_mm: float, max_gap_mm: float
) -> float:
    """A measured digit's confidence, 0–1: the cap's (``color.CapObservations``), times the
    estimator's own ``quality`` (0–1), times the palm's weight, times a Gaussian in the
    ray's gap (1 at 0 mm, e⁻¹⁶ at ``max_gap_mm``)."""
    return (
        float(cap_confidence)
        * quality
        * palm_weight
        * math.exp(-((gap_mm / (0.25 * max_gap_mm)) ** 2))
    )
