"""The full estimator (``--method full``, the default): all 20 joints, filtered over time.

Each cap's ray, in its digit's base frame, meets the surface that the fingertip sweeps over
the digit's abduction range with the couplings holding (``fingertip.surface_hits_each``,
every digit at once); of the intersections, the one continuous with where the digit's
branch predictor (``tracking.BranchPredictor``) expects it wins
(``fingertip.estimate_on_surface``), and the other two joints follow from the couplings in
closed form, no iterative IK. The thumb is estimated like the fingers.

Over time (``TrackingPolicy``, all on): the palm marker is tracked through partial
occlusion and filtered, and predicted while unseen; the angles are One Euro filtered;
unseen digits are ``predicted`` before they are ``lost``.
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
from imageglove.fingertip import (
    ProfileSet,
    SurfaceEstimate,
    digit_profile,
    estimate_on_surface,
    ray_in_palm,
    surface_hits_each,
)
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS
from imageglove.pose import DigitStatus
from imageglove.tracking import BranchPredictor, BranchSettings

if TYPE_CHECKING:
    from imageglove.pipeline import TrackerOptions

#: The share of last frame's angular velocity carried into where a local fit starts when
#: a ray meets no intersection (``FullEstimator._fit_start``). Which branch a finger took
#: through a fold is told by ``tracking.BranchPredictor`` instead (it replaced this guess
#: there; docs/methods.md).
VELOCITY_GUESS_GAIN = 0.5


class FullEstimator:
    """Ray ∩ coupled-tip surface for all five digits, continuity by a branch predictor.

    ``options.trajectory_samples`` vertices per digit profile; ``options.max_gap_mm`` the
    ray-to-surface distance above which a digit is not measured.
    """

    policy = TrackingPolicy(
        partial_marker=True, palm_filter=True, angle_filter=True, predict_digits=True
    )

    def __init__(self, camera: CameraModel, glove: GloveProfile, options: TrackerOptions) -> None:
        self._hand = glove.hand
        self._options = options
        self._profiles = ProfileSet(
            tuple(digit_profile(d, samples=options.trajectory_samples) for d in glove.hand.digits)
        )
        # each digit's base frame: a ray goes palm -> base for all five at once
        self._R_palm_base = np.stack([d.T_palm_base[:3, :3] for d in glove.hand.digits])
        self._t_palm_base = np.stack([d.T_palm_base[:3, 3] for d in glove.hand.digits])
        self._branches = [BranchPredictor(BranchSettings()) for _ in DIGITS]

    def reset(self) -> None:
        """Forget every digit's branch velocity."""
        for b in self._branches:
            b.reset()

    def estimate(self, observations: Observations, previous: Previous) -> Estimate:
        opts = self._options
        caps = observations.caps
        ts = observations.timestamp_s
        # every seen cap's intersections at once, in its digit's base frame
        ta = time.perf_counter()
        C_palm, e_palm = ray_in_palm(observations.T_camera_palm, observations.rays_camera)
        c_base = np.einsum("dji,dj->di", self._R_palm_base, C_palm - self._t_palm_base)
        e_base = np.einsum("dji,dj->di", self._R_palm_base, e_palm)
        e_base[~caps.seen] = np.nan  # no hits for a cap not seen
        hits = surface_hits_each(c_base, e_base, self._profiles)
        t_fingertip = time.perf_counter() - ta
        digits: list[DigitEstimate | None] = []
        for i in range(len(DIGITS)):
            if not caps.seen[i]:
                digits.append(None)
                continue
            ta = time.perf_counter()
            est = estimate_on_surface(
                self._hand.digits[i],
                self._profiles.profiles[i],
                C_palm,
                e_palm[i],
                self._continuity_guess(i, ts, previous),
                start_rad=self._fit_start(i, previous),
                hits=hits[i],
            )
            if est.gap_mm <= opts.max_gap_mm:
                self._branch_update(i, est, ts)
            t_fingertip += time.perf_counter() - ta
            gap = est.gap_mm
            if gap <= opts.max_gap_mm:
                confidence = seen_confidence(
                    caps.confidence[i], est.geometry, observations.palm_weight, gap, opts.max_gap_mm
                )
                # no IK: the gap is what is left over
                digits.append(DigitEstimate(DigitStatus.SEEN, confidence, est.angles_rad, gap, gap))
            else:  # seen where the hand model cannot put it
                digits.append(None)
        return Estimate(tuple(digits), t_fingertip, 0.0)

    def _continuity_guess(self, i: int, ts: float, previous: Previous) -> np.ndarray:
        """Where digit i should be now: its (abduction, θ2) carried at their velocity by
        the branch predictor (``tracking.BranchPredictor``), the other joints as last
        frame's (only abduction and θ2 choose between intersections).

        Where a cap's image path folds back (an extended and a curled finger project to
        one pixel), the two intersections meet and part again; which one the finger took
        is told by its velocity, not its position: the nearest to the last pose is a coin
        toss at the fold. At the fold the ray grazes the surface and the measured angles
        are poor, so the velocity is the predictor's, which weights each frame by its
        geometry, not last frame's difference.
        """
        if not previous.tracked[i]:
            self._branches[i].reset()  # no velocity across an acquisition
            return previous.angles_rad[i]
        pred = self._branches[i].predict(ts)
        if pred is None:
            return previous.angles_rad[i]
        lim = self._hand.digits[i].limits_rad
        guess = previous.angles_rad[i].copy()
        # only the abduction and θ2 are read (estimate_on_surface); clamped like the angles
        guess[0] = min(max(float(pred[0]), lim[0, 0]), lim[0, 1])
        guess[2] = min(max(float(pred[1]), lim[2, 0]), lim[2, 1])
        return guess

    def _fit_start(self, i: int, previous: Previous) -> np.ndarray:
        """Where digit i's local fit starts when its ray meets no intersection: last
        frame's (filtered) angles plus ``VELOCITY_GUESS_GAIN`` of their velocity. Along a
        ray that misses the surface the fit stays near its start, so this must be as
        steady as the output."""
        angles = previous.angles_rad[i]
        if not previous.tracked[i]:
            return angles
        guess = angles + VELOCITY_GUESS_GAIN * (angles - previous.before_rad[i])
        return self._hand.digits[i].clamp(guess)

    def _branch_update(self, i: int, est: SurfaceEstimate, ts: float) -> None:
        """Fold digit i's measured (abduction, θ2) into its branch predictor, with the
        noise its geometry implies."""
        bs = self._branches[i].settings
        std = (
            bs.measurement_rad / max(est.geometry, bs.geometry_floor)
            if est.solutions > 0
            else bs.unintersected_rad
        )
        self._branches[i].update(est.angles_rad[[0, 2]], ts, std)
