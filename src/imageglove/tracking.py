"""Temporal state: One Euro filtering, short-gap prediction and digit/palm status over time.

The per-frame estimators are pure; what links frames lives here, in small explicit objects
the tracker holds:

- :class:`OneEuroFilter` (Casiez, Roussel & Vogel, "1€ Filter: A Simple Speed-based
  Low-pass Filter for Noisy Input in Interactive Systems", CHI 2012): a first-order
  low-pass whose cutoff rises with the signal's speed, so a still hand is smooth and a
  fast one is not delayed.
- :class:`PalmFilter`: the filter applied to a rigid pose (translation, and rotation as a
  rotation vector relative to the last output), with a constant-velocity prediction for
  frames where the marker is not seen.
- :class:`GapPolicy`: how long a digit or the palm may be carried without a measurement
  (status ``predicted``, decaying confidence) before it is ``lost``.
- :class:`BranchPredictor`: a constant-velocity Kalman filter on a digit's (abduction, θ2)
  that says where the digit should be next, weighting each measurement by how well its ray
  fixes it, so the choice between two ray–surface intersections near a fold rests on the
  velocity of the well-seen frames, not of the frames at the fold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imageglove.geometry import matrix_from_rotvec, rotvec_from_matrix


@dataclass(frozen=True)
class OneEuroParams:
    """``min_cutoff_hz`` the cutoff when still (less jitter, more lag at low speed);
    ``beta`` how fast the cutoff rises with speed (per unit of the signal per second);
    ``d_cutoff_hz`` the cutoff of the speed estimate. Casiez et al. tune by setting
    ``beta = 0`` and lowering ``min_cutoff`` until a still signal is steady, then raising
    ``beta`` until fast motion shows no lag."""

    min_cutoff_hz: float = 1.0
    beta: float = 0.0
    d_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        for name in ("min_cutoff_hz", "d_cutoff_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"beta must be >= 0, got {self.beta}")


def _alpha(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt_s)


class OneEuroFilter:
    """The 1€ filter on an array of any shape (each element filtered on its own).

    ``filter(x, t)`` returns the filtered value; the first call returns ``x``. ``reset()``
    forgets the history (after a gap, so a stale state does not drag the new signal).
    """

    def __init__(self, params: OneEuroParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t: float | None = None

    @property
    def value(self) -> np.ndarray | None:
        return self._x

    def filter(self, x: np.ndarray, t_s: float) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._t is None or self._dx is None:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), float(t_s)
            return x.copy()
        dt = float(t_s) - self._t
        if dt <= 0.0:
            dt = 1e-3  # repeated timestamps: treat as a millisecond apart
        p = self.params
        dx = (x - self._x) / dt
        self._dx = self._dx + _alpha(p.d_cutoff_hz, dt) * (dx - self._dx)
        cutoff = p.min_cutoff_hz + p.beta * np.abs(self._dx)
        self._x = self._x + _alpha(cutoff, dt) * (x - self._x)
        self._t = float(t_s)
        return self._x.copy()


@dataclass(frozen=True)
class FilterSettings:
    """Documented defaults: ``angles`` joint angles in radians (beta per rad/s);
    ``palm_translation`` mm (beta per mm/s); ``palm_rotation`` radians (beta per rad/s).
    ``enabled`` switches all filtering off.

    The per-frame estimates are already quiet (a still rendered hand's tips move by a
    fraction of a millimetre unfiltered), so the filter's job is the last bit of jitter
    without lag: a low cutoff when still that opens fast with speed, with a quick speed
    estimate (8 Hz) for the angles so a closing fist is not held back at its onset. Chosen
    on rendered sequences: these defaults lower the still hand's jitter and cost the fist
    little; the paper's 1 Hz speed cutoff, or a 1.5 Hz cutoff with small betas, lag a
    closing fist by millimetres (the bench's ``still`` and ``sweep`` conditions,
    docs/benchmark.md, measure jitter and lag).
    """

    enabled: bool = True
    angles: OneEuroParams = OneEuroParams(min_cutoff_hz=2.0, beta=100.0, d_cutoff_hz=8.0)
    palm_translation: OneEuroParams = OneEuroParams(min_cutoff_hz=3.0, beta=2.0, d_cutoff_hz=1.0)
    palm_rotation: OneEuroParams = OneEuroParams(min_cutoff_hz=3.0, beta=100.0, d_cutoff_hz=1.0)


@dataclass(frozen=True)
class GapPolicy:
    """``predict_s`` how long an unseen digit or palm is carried as ``predicted`` before it
    becomes ``lost``; ``confidence_start`` its confidence in the first unseen frame (below
    any measurement's) and ``confidence_half_life_s`` how fast that decays."""

    predict_s: float = 0.3
    confidence_start: float = 0.5
    confidence_half_life_s: float = 0.1

    def confidence(self, unseen_s: float) -> float:
        if unseen_s > self.predict_s:
            return 0.0
        return self.confidence_start * 0.5 ** (unseen_s / self.confidence_half_life_s)


#: Predictions never extrapolate faster than this (a hand moves about 1 m/s and turns
#: about 3 rad/s at most in tracking use); a bad last measurement cannot fling the palm.
MAX_PREDICT_SPEED_MM_S = 1000.0
MAX_PREDICT_SPEED_RAD_S = 3.0


def _limit(v: np.ndarray, norm_max: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= norm_max else v * (norm_max / n)


class PalmFilter:
    """Filters palm poses and predicts them over short gaps (constant velocity, damped).

    The rotation is filtered as a rotation vector relative to the last output, so the
    filter never meets the ±π wrap of a global parameterisation.
    """

    def __init__(self, settings: FilterSettings) -> None:
        self.settings = settings
        self._trans = OneEuroFilter(settings.palm_translation)
        self._rot = OneEuroFilter(settings.palm_rotation)
        self.reset()

    def reset(self) -> None:
        self._trans.reset()
        self._rot.reset()
        self._T: np.ndarray | None = None
        self._rotvec_acc = np.zeros(3)
        self._vel_t = np.zeros(3)  # mm/s
        self._vel_w = np.zeros(3)  # rad/s, camera frame
        self._t: float | None = None

    @property
    def last(self) -> np.ndarray | None:
        return None if self._T is None else self._T.copy()

    def update(self, T_camera_palm: np.ndarray, t_s: float) -> np.ndarray:
        """A measured pose in; the filtered pose out."""
        T_meas = np.asarray(T_camera_palm, dtype=np.float64)
        if self._T is None or self._t is None:
            out = T_meas.copy()
            self._rotvec_acc = np.zeros(3)
            self._trans.filter(out[:3, 3], t_s)
            self._rot.filter(self._rotvec_acc, t_s)
        else:
            dt = max(float(t_s) - self._t, 1e-3)
            # the measured rotation relative to the last output, as a rotation vector
            d = rotvec_from_matrix(T_meas[:3, :3] @ self._T[:3, :3].T)
            if not self.settings.enabled:
                out = T_meas.copy()
            else:
                target = self._rotvec_acc + d
                filt = self._rot.filter(target, t_s)
                step = filt - self._rotvec_acc
                self._rotvec_acc = filt
                out = np.eye(4)
                out[:3, :3] = matrix_from_rotvec(step) @ self._T[:3, :3]
                out[:3, 3] = self._trans.filter(T_meas[:3, 3], t_s)
            self._vel_t = _limit((out[:3, 3] - self._T[:3, 3]) / dt, MAX_PREDICT_SPEED_MM_S)
            self._vel_w = _limit(
                rotvec_from_matrix(out[:3, :3] @ self._T[:3, :3].T) / dt,
                MAX_PREDICT_SPEED_RAD_S,
            )
        self._T = out
        self._t = float(t_s)
        return out.copy()

    def predict(self, t_s: float, unseen_s: float) -> np.ndarray | None:
        """The pose carried to ``t_s`` at the last velocity, damped as the gap grows
        (the velocity halves every 0.1 s unseen); None before any measurement."""
        if self._T is None or self._t is None:
            return None
        dt = float(t_s) - self._t
        damp = 0.5 ** (unseen_s / 0.1)
        out = np.eye(4)
        out[:3, 3] = self._T[:3, 3] + self._vel_t * dt * damp
        out[:3, :3] = matrix_from_rotvec(self._vel_w * dt * damp) @ self._T[:3, :3]
        return out


@dataclass(frozen=True)
class BranchSettings:
    """The :class:`BranchPredictor`'s noise model.

    ``acceleration_rad_s2`` the white-noise angular acceleration of a finger (a finger
    reaching 100°/s within 0.2 s: about 8 rad/s²); ``measurement_rad`` the angle noise of a
    well-conditioned measurement (geometry 1), growing as 1/geometry down to
    ``geometry_floor`` (a ray grazing the surface fixes the angle along it poorly);
    ``unintersected_rad`` the noise of a pose fitted where the ray missed the surface;
    ``initial_velocity_rad_s`` the velocity's spread when a digit is (re)acquired.

    Measured on the four experiments of ``imageglove bench`` (seeds 0, 1, 2), against last
    frame's angles plus half their velocity: see docs/methods.md.
    """

    acceleration_rad_s2: float = math.radians(450.0)
    measurement_rad: float = math.radians(0.5)
    geometry_floor: float = 0.05
    unintersected_rad: float = math.radians(3.0)
    initial_velocity_rad_s: float = math.radians(150.0)


class BranchPredictor:
    """Independent constant-velocity Kalman filters on the elements of a small vector
    (a digit's abduction and θ2, radians), each measurement with its own noise.

    ``predict(t_s)`` the expected value at ``t_s`` (None before any measurement);
    ``update(z, t_s, std)`` folds in a measurement; ``reset()`` forgets (an acquisition:
    the pose before it is not this digit's). Scalar arithmetic: it runs for every digit
    in every frame, on two numbers.
    """

    def __init__(self, settings: BranchSettings) -> None:
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        # per element: value, velocity, and the covariance's p00, p01, p11
        self._state: list[list[float]] = []
        self._t: float | None = None

    def predict(self, t_s: float) -> np.ndarray | None:
        if self._t is None:
            return None
        dt = max(float(t_s) - self._t, 0.0)
        return np.array([x + dt * v for x, v, *_ in self._state])

    def update(self, z: np.ndarray, t_s: float, std: float) -> None:
        r = float(std) ** 2
        values = [float(v) for v in np.asarray(z, dtype=np.float64).reshape(-1)]
        if self._t is None:
            v0 = self.settings.initial_velocity_rad_s**2
            self._state = [[x, 0.0, r, 0.0, v0] for x in values]
            self._t = float(t_s)
            return
        dt = max(float(t_s) - self._t, 0.0)
        q = self.settings.acceleration_rad_s2**2
        q00, q01, q11 = q * dt**4 / 4.0, q * dt**3 / 2.0, q * dt * dt
        for st, zk in zip(self._state, values, strict=True):
            x, v, p00, p01, p11 = st
            x += dt * v
            p00 += dt * (2.0 * p01 + dt * p11) + q00
            p01 += dt * p11 + q01
            p11 += q11
            s = p00 + r
            k0, k1 = p00 / s, p01 / s
            innovation = zk - x
            st[:] = [
                x + k0 * innovation,
                v + k1 * innovation,
                (1.0 - k0) * p00,
                (1.0 - k0) * p01,
                p11 - k1 * p01,
            ]
        self._t = float(t_s)
