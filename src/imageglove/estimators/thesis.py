"""The thesis's estimator (§4.5–4.6, ``--method thesis``), run as published.

Each finger's cap ray, moved into the palm frame, meets the fingertip trajectory that the
joint couplings imply at mid-range abduction (``fingertip.nearest_on_trajectory``); Cyclic
Coordinate Descent with joint limits and damping then finds the angles that put the tip
there, warm-started from the last frame (``ik.solve_ccd``). The thumb is held rigid
(``THESIS_THUMB_DEG``, status ``fixed``). Over time nothing: no filtering, no prediction,
and the palm is the whole marker or nothing (ARToolKit's behaviour): all of
``TrackingPolicy`` off.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from imageglove.camera import CameraModel
from imageglove.estimators.base import (
    DigitEstimate,
    Estimate,
    Observations,
    Previous,
    TrackingPolicy,
    seen_confidence,
)
from imageglove.fingertip import Trajectory, digit_trajectory, nearest_on_trajectory, ray_in_palm
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS
from imageglove.ik import solve_ccd
from imageglove.pose import DigitStatus

if TYPE_CHECKING:
    from imageglove.pipeline import TrackerOptions

#: The thesis keeps the thumb rigid; this is the pose it is held in (degrees, chain order:
#: CM radial, CM palmar, MP, IP) — a relaxed thumb beside the index finger.
THESIS_THUMB_DEG = (20.0, 15.0, 10.0, 10.0)


class ThesisEstimator:
    """Ray ∩ coupled fingertip trajectory, then CCD; the thumb fixed.

    ``options.trajectory_samples`` vertices per trajectory polyline, ``options.ccd`` the IK
    settings, ``options.max_gap_mm`` the ray-to-trajectory distance above which a finger
    is not measured, ``options.thumb_fixed_deg`` the rigid thumb.
    """

    policy = TrackingPolicy()

    def __init__(self, camera: CameraModel, glove: GloveProfile, options: TrackerOptions) -> None:
        self._hand = glove.hand
        self._options = options
        self._trajectories: tuple[Trajectory, ...] = tuple(
            digit_trajectory(d, samples=options.trajectory_samples) for d in glove.hand.digits
        )
        self._thumb = glove.hand.digit("thumb").clamp(np.radians(np.array(options.thumb_fixed_deg)))

    def reset(self) -> None:
        """Nothing to forget: the warm start is the tracker's last pose."""

    def estimate(self, observations: Observations, previous: Previous) -> Estimate:
        opts = self._options
        caps = observations.caps
        T_meas = observations.T_camera_palm
        t_fingertip = t_ik = 0.0
        digits: list[DigitEstimate | None] = []
        for i, name in enumerate(DIGITS):
            if name == "thumb":
                digits.append(DigitEstimate(DigitStatus.FIXED, 0.0, self._thumb.copy()))
                continue
            if not caps.seen[i]:
                digits.append(None)
                continue
            ta = time.perf_counter()
            C, e = ray_in_palm(T_meas, observations.rays_camera[i])
            hit = nearest_on_trajectory(C, e, self._trajectories[i])
            tb = time.perf_counter()
            result = solve_ccd(
                self._hand.digits[i], hit.point_palm, previous.angles_rad[i], options=opts.ccd
            )
            tc = time.perf_counter()
            t_fingertip += tb - ta
            t_ik += tc - tb
            gap = hit.gap_mm
            if gap <= opts.max_gap_mm:
                confidence = seen_confidence(
                    caps.confidence[i], 1.0, observations.palm_weight, gap, opts.max_gap_mm
                )
                digits.append(
                    DigitEstimate(
                        DigitStatus.SEEN,
                        confidence,
                        result.angles_rad,
                        gap,
                        result.residual_mm,
                        result.iterations,
                    )
                )
            else:  # seen where the hand model cannot put it
                digits.append(None)
        return Estimate(tuple(digits), t_fingertip, t_ik)
