"""Fitting the hand model to the user: link lengths, digit bases and couplings from a recording.

The user performs the calibration motion (``synth.motions`` ``calibrate``,
docs/calibration-hand.md): hand shapes held in turn — open, spread, thumb across, a third,
two thirds closed, a fist — while the palm keeps rocking. Per frame the palm marker gives
``T_camera_palm`` and each cap its centroid, the same measurements the tracker makes
(``Tracker.marker_detector``, ``Tracker.cap_detector``).

The fit, in four steps:

1. the hand's size: a 1-D search on the start profile scaled about the marker
   (``scaled_glove``), scoring each size by the tracker's per-frame estimator
   (``fingertip.estimate_on_surface``): a wrong size makes the fingers seem to move in
   step with the rocking palm. The same search on the mirrored profile refuses a
   recording of the other hand. The size-fitted profile is the start and the prior.
2. holds, without a model (``find_holds``): stretches in which every ray of a cap, in the
   palm frame, passes within ``hold_tolerance_px`` of one point. A profile of the wrong
   size cannot break them (its angles sway with the rocking or sit on the wrong branch).
3. per digit, least squares (``scipy.optimize.least_squares``, ``trf``, exact
   trust-region steps): its free parameters (``FittedParameters``: base position, link
   lengths, coupling constants — eqs. 4.4–4.5, the S-curve's in units of the digit's θ2
   range) and per hold the digit's two free angles within the joint limits; residuals
   each held cap's reprojection error (pixels) and weak priors toward the start.
4. per digit, the model (``SIZE``, ``GEOMETRY``, ``COUPLINGS``) chosen by cross-validation
   over the holds: a richer one only if it predicts left-out holds better.

Each hold is one point on the digit's coupled-tip surface, which gives one number per hold
about the digit (its distance from the surface); the calibration motion's twelve shapes
determine a digit's base and lengths, while the couplings change the surface's shape in
ways the lengths absorb (docs/calibration-hand.md). ``DigitFit.determined`` says, per
parameter, how much came from the recording.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, TypedDict

import numpy as np
from scipy.optimize import least_squares

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.fingertip import digit_profile, estimate_on_surface, ray_in_palm
from imageglove.geometry import frame_from_axes
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS, Coupling, DigitModel, HandModel
from imageglove.io.sources import Frame
from imageglove.pipeline import Tracker, hand_box, hand_workspace_palm

#: Names of a digit's fitted parameters, in the order of ``DigitFit.values``.
PARAMETER_NAMES: tuple[str, ...] = (
    "base_x_mm",
    "base_y_mm",
    "base_z_mm",
    "l1_mm",
    "l2_mm",
    "l3_mm",
    "coupling_a",
    "coupling_b",
    "coupling_c",
    "coupling_delta",
)
_N_GLOBAL = len(PARAMETER_NAMES)


class FittedParameters(str, Enum):
    """Which of a digit's parameters a model fits (the rest stay at the size-fitted start).

    ``SIZE`` none (the start profile scaled to the hand); ``GEOMETRY`` the base position
    and the three link lengths; ``COUPLINGS`` those and the four coupling constants.
    """

    SIZE = "size"
    GEOMETRY = "geometry"
    COUPLINGS = "couplings"


#: The parameters (``PARAMETER_NAMES`` order) each model fits.
_FREE: dict[FittedParameters, np.ndarray] = {
    FittedParameters.SIZE: np.zeros(10, bool),
    FittedParameters.GEOMETRY: np.r_[np.ones(6, bool), np.zeros(4, bool)],
    FittedParameters.COUPLINGS: np.ones(10, bool),
}


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of ``calibrate_hand``.

    Parameters
    ----------
    min_frames : frames with the marker measured (and at least three caps seen) below which
        the recording is refused
    hold_tolerance_px, min_hold_s, min_hold_frames : a digit holds still over a stretch of
        at least ``min_hold_s`` seconds and ``min_hold_frames`` frames whose cap rays (in
        the palm frame) all pass within ``hold_tolerance_px`` of one point
    min_holds : held stretches a digit needs for its parameters to be fitted
    models : the models each digit may choose from by cross-validation (the simplest
        that predicts held-out holds as well as any, see ``select_margin``)
    folds : the cross-validation's folds (holds interleaved in time)
    select_margin : a richer model is chosen only when its held-out RMS is below this
        fraction of the simpler one's
    max_frames : frames used at most (evenly thinned beyond it: the fit's cost grows with
        them)
    step_scale_deg : the scale (degrees) of the frame-to-frame change of a free angle in
        the size search's robust cost
    prior_base_mm, prior_length_mm, prior_split_mm, prior_coupling : the priors' standard
        deviations toward the size-fitted start profile: base (mm), a digit's total length
        (mm), each link's departure from the start's share of that total (mm), couplings
        (radians of flexion over the digit's range)
    outlier_px : a cap centroid this far from the first fit's prediction (and 4× the RMS)
        is dropped and the fit repeated
    max_rms_px : a final reprojection RMS above this means the model cannot explain the
        recording (wrong profile, wrong camera, a cap mistaken for another)
    """

    min_frames: int = 30
    hold_tolerance_px: float = 0.7
    min_hold_s: float = 0.4
    min_hold_frames: int = 3
    min_holds: int = 6
    models: tuple[FittedParameters, ...] = tuple(FittedParameters)
    folds: int = 4
    select_margin: float = 0.97
    max_frames: int = 240
    step_scale_deg: float = 1.0
    prior_base_mm: float = 10.0
    prior_length_mm: float = 20.0
    prior_split_mm: float = 6.0
    prior_coupling: float = 0.15
    outlier_px: float = 6.0
    max_rms_px: float = 3.0

    def __post_init__(self) -> None:
        if self.min_frames < 5 or self.min_hold_frames < 2 or self.min_holds < 1:
            raise InputError(
                "min_frames must be at least 5, min_hold_frames at least 2 and min_holds at least 1"
            )
        if self.max_frames < self.min_frames:
            raise InputError(
                f"max_frames ({self.max_frames}) must be at least min_frames ({self.min_frames})"
            )
        if self.folds < 2:
            raise InputError(f"folds must be at least 2, got {self.folds}")
        models = tuple(FittedParameters(m) for m in self.models)
        if not models:
            raise InputError(
                "models must name at least one of " + ", ".join(m.value for m in FittedParameters)
            )
        object.__setattr__(self, "models", models)
        for key in (
            "hold_tolerance_px",
            "min_hold_s",
            "step_scale_deg",
            "prior_base_mm",
            "prior_length_mm",
            "prior_split_mm",
            "prior_coupling",
            "outlier_px",
            "max_rms_px",
        ):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{key} must be a positive number, got {v!r}")
        if not (0.0 < self.select_margin <= 1.0):
            raise InputError(f"select_margin must be in (0, 1], got {self.select_margin!r}")


@dataclass(frozen=True)
class HandObservations:
    """What the calibration reads from a recording: the frames with a measured palm.

    ``timestamps_s`` (F,) s; ``T_camera_palm`` (F, 4, 4) mm; ``tips_px`` (F, 5, 2) pixels,
    each cap's centroid, NaN where not seen; ``frames_read`` every frame of the recording,
    ``marker_frames`` those with the marker measured.
    """

    timestamps_s: np.ndarray
    T_camera_palm: np.ndarray
    tips_px: np.ndarray
    frames_read: int
    marker_frames: int

    def __post_init__(self) -> None:
        f = np.asarray(self.timestamps_s, np.float64).shape[0]
        if np.shape(self.T_camera_palm) != (f, 4, 4) or np.shape(self.tips_px) != (f, 5, 2):
            raise InputError(
                "HandObservations: expected timestamps (F,), T_camera_palm "
                "(F, 4, 4) and tips_px (F, 5, 2)"
            )

    @property
    def seen(self) -> np.ndarray:
        """(F, 5) bool: the cap was seen."""
        return np.all(np.isfinite(self.tips_px), axis=-1)


def observe(
    frames: Iterable[Frame], camera: CameraModel, glove: GloveProfile, *, where: str = "recording"
) -> HandObservations:
    """Measure the palm pose and the cap centroids in every frame.

    The marker detector is the tracker's (it tracks a partly covered marker); caps are
    searched in the image box where a hand up to 1.4× the profile's could reach.

    Raises
    ------
    InputError
        A frame of the wrong size or a corrupt recording (from the source), naming the frame.
    """
    tracker = Tracker(camera, glove)
    markers, caps = tracker.marker_detector, tracker.cap_detector
    # caps are searched where a hand up to 1.4x the profile's could reach, not where the
    # (possibly too small) profile's could
    workspace = hand_workspace_palm(glove) * 1.4
    ts, poses, tips = [], [], []
    n = 0
    for frame in frames:
        n += 1
        image = frame.image_bgr
        if image.shape != (camera.height, camera.width, 3) or image.dtype != np.uint8:
            raise InputError(
                f"{where} frame {frame.index}: shape {image.shape} does not "
                f"match the camera ({camera.height}, {camera.width}, 3); use "
                f"the camera file calibrated at this resolution"
            )
        pose = markers.detect(image)
        if pose is None:
            continue
        T = pose.T_camera_palm
        obs = caps.detect(image, roi=hand_box(T, workspace, camera, margin_mm=0.0))
        ts.append(float(frame.timestamp_s))
        poses.append(T)
        tips.append(np.where(obs.seen[:, None], obs.pixels, np.nan))
    if n == 0:
        raise InputError(f"{where}: no frames")
    return HandObservations(
        np.array(ts),
        np.array(poses).reshape(-1, 4, 4),
        np.array(tips).reshape(-1, 5, 2),
        n,
        len(ts),
    )


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class DigitFit:
    """One digit's fit.

    ``values`` (10,) the fitted parameters (``PARAMETER_NAMES``: base mm, lengths mm,
    coupling a, b, c — the S-curve's cubic, quadratic and linear terms in radians of
    flexion 1 over the digit's θ2 range — and δ); ``std`` (10,) their standard deviations;
    ``determined`` (10,) in [0, 1], the share of each parameter's information that came
    from the recording (near 0: the prior, i.e. the start profile, set it); ``start`` (10,)
    the start profile's values; ``rms_px`` the digit's reprojection RMS; ``observations``
    caps used; ``outliers`` caps dropped; ``total_std_mm`` the standard deviation of
    L1 + L2 + L3; ``model`` which parameters were fitted (the rest, and every parameter of
    a digit kept at ``SIZE``, are the size-fitted start's: ``std`` NaN, ``determined`` 0);
    ``held_out_rms_px`` each candidate model's cross-validated reprojection RMS (pixels),
    by which it was chosen; ``holds`` the held stretches used.
    """

    name: str
    values: np.ndarray
    std: np.ndarray
    determined: np.ndarray
    start: np.ndarray
    rms_px: float
    observations: int
    outliers: int
    total_std_mm: float = math.nan
    model: FittedParameters = FittedParameters.GEOMETRY
    held_out_rms_px: dict[str, float] = field(default_factory=dict)
    holds: int = 0

    @property
    def total_mm(self) -> float:
        """L1 + L2 + L3, mm."""
        return float(self.values[3:6].sum())

    @property
    def lengths_mm(self) -> np.ndarray:
        return self.values[3:6]

    @property
    def lengths_std_mm(self) -> np.ndarray:
        return self.std[3:6]

    @property
    def base_mm(self) -> np.ndarray:
        return self.values[0:3]


class DigitFitReport(TypedDict):
    """One digit in ``HandCalibration.report`` (lengths in mm, residuals in pixels)."""

    model: str
    holds: int
    held_out_rms_px: dict[str, float]
    rms_px: float
    observations: int
    outliers: int
    lengths_mm: list[float]
    lengths_std_mm: list[float]
    total_mm: float
    total_std_mm: float
    start_lengths_mm: list[float]
    base_mm: list[float]
    base_std_mm: list[float]
    start_base_mm: list[float]
    coupling: dict[str, float]
    determined: dict[str, float]


class _HandRunFields(TypedDict, total=False):
    """What ``imageglove calibrate-hand`` adds to the report: its input and output paths
    and the recording's frame counts."""

    recording: str
    out: str
    frames_read: int
    marker_frames: int


class HandCalibrationReport(_HandRunFields):
    """``HandCalibration.report``: the fit's summary, as JSON (lengths mm, residuals px)."""

    frames: int
    holds: int
    scale: float
    hand_length_mm: float
    rms_px: float
    converged: bool
    iterations: int
    condition: float
    notes: list[str]
    digits: dict[str, DigitFitReport]


@dataclass(frozen=True)
class HandCalibration:
    """The result of ``calibrate_hand``.

    ``glove`` the fitted profile (``save_glove`` it); ``start`` the profile it started from;
    ``scale`` the first fit's size of the hand relative to ``start``; ``digits`` per digit;
    ``rms_px`` the reprojection RMS over every cap used; ``frames`` the frames used;
    ``converged``, ``iterations`` the solver's; ``condition`` the condition number of the
    fitted parameters' information matrix (in prior-scaled units; large: some combination
    is barely determined).
    """

    glove: GloveProfile
    start: GloveProfile
    scale: float
    digits: tuple[DigitFit, ...]
    rms_px: float
    frames: int
    holds: int
    converged: bool
    iterations: int
    condition: float
    notes: tuple[str, ...] = field(default_factory=tuple)

    def digit(self, name: str) -> DigitFit:
        return self.digits[DIGITS.index(name)]

    def report(self) -> HandCalibrationReport:
        """A JSON-ready summary (lengths in mm, residuals in pixels)."""
        return {
            "frames": self.frames,
            "holds": self.holds,
            "scale": round(self.scale, 4),
            "hand_length_mm": round(self.glove.hand_length_mm, 2),
            "rms_px": round(self.rms_px, 4),
            "converged": self.converged,
            "iterations": self.iterations,
            "condition": float(f"{self.condition:.3g}"),
            "notes": list(self.notes),
            "digits": {
                d.name: {
                    "model": d.model.value,
                    "holds": d.holds,
                    "held_out_rms_px": {k: round(v, 4) for k, v in d.held_out_rms_px.items()},
                    "rms_px": round(d.rms_px, 4),
                    "observations": d.observations,
                    "outliers": d.outliers,
                    "lengths_mm": [round(float(v), 2) for v in d.lengths_mm],
                    "lengths_std_mm": [round(float(v), 2) for v in d.lengths_std_mm],
                    "total_mm": round(d.total_mm, 2),
                    "total_std_mm": round(d.total_std_mm, 2),
                    "start_lengths_mm": [round(float(v), 2) for v in d.start[3:6]],
                    "base_mm": [round(float(v), 2) for v in d.base_mm],
                    "base_std_mm": [round(float(v), 2) for v in d.std[0:3]],
                    "start_base_mm": [round(float(v), 2) for v in d.start[0:3]],
                    "coupling": dict(
                        zip(
                            ("a", "b", "c", "delta"),
                            (round(float(v), 4) for v in d.values[6:]),
                            strict=True,
                        )
                    ),
                    "determined": dict(
                        zip(
                            PARAMETER_NAMES, (round(float(v), 3) for v in d.determined), strict=True
                        )
                    ),
                }
                for d in self.digits
            },
        }


# --------------------------------------------------------------------------- the model


def _digit_values(digit: DigitModel) -> np.ndarray:
    """(10,) a digit's parameters in the fit's units."""
    m = float(digit.limits_rad[2, 1])
    c = digit.coupling
    return np.r_[
        digit.T_palm_base[:3, 3],
        digit.lengths_mm,
        c.alpha * m**3,
        c.beta * m**2,
        c.gamma * m,
        c.delta,
    ]


def _coupling_of(values: np.ndarray, digit: DigitModel) -> Coupling:
    m = float(digit.limits_rad[2, 1])
    return Coupling(
        alpha=float(values[6] / m**3),
        beta=float(values[7] / m**2),
        gamma=float(values[8] / m),
        delta=float(values[9]),
    )


def _with_values(digit: DigitModel, values: np.ndarray, scale: float) -> DigitModel:
    T = digit.T_palm_base.copy()
    T[:3, 3] = values[0:3]
    return replace(
        digit,
        T_palm_base=T,
        lengths_mm=np.maximum(values[3:6], 1e-3),
        coupling=_coupling_of(values, digit),
        radius_mm=digit.radius_mm * scale,
        cap_radius_mm=digit.cap_radius_mm * scale,
    )


def scaled_glove(glove: GloveProfile, scale: float) -> GloveProfile:
    """The profile of a hand ``scale`` times as large: every position (about the marker's
    centre), length and radius scaled; couplings, axes and limits kept. On a
    ``default_glove(hand, H)`` this is ``default_glove(hand, scale · H)``."""
    s = float(scale)
    digits = []
    for d in glove.hand.digits:
        v = _digit_values(d)
        v[0:6] *= s
        digits.append(_with_values(d, v, s))
    return replace(
        glove,
        hand=HandModel(glove.handedness, tuple(digits)),
        hand_length_mm=glove.hand_length_mm * s,
        palm_size_mm=(glove.palm_size_mm[0] * s, glove.palm_size_mm[1] * s),
        wrist_palm_mm=glove.wrist_palm_mm * s,
    )


def mirrored_glove(glove: GloveProfile) -> GloveProfile:
    """The same profile for the other hand (mirrored across the palm's y–z plane)."""
    M = np.diag([-1.0, 1.0, 1.0])
    other = "left" if glove.handedness == "right" else "right"
    digits = []
    for d in glove.hand.digits:
        R = d.T_palm_base[:3, :3]
        x, z = M @ R[:, 0], M @ R[:, 2]
        T = np.eye(4)
        T[:3, :3] = frame_from_axes(x, z)
        T[:3, 3] = M @ d.T_palm_base[:3, 3]
        digits.append(replace(d, T_palm_base=T, abduction_sign=-d.abduction_sign))
    return replace(
        glove,
        hand=HandModel(other, tuple(digits)),  # type: ignore[arg-type]
        wrist_palm_mm=M @ glove.wrist_palm_mm,
    )


@dataclass(frozen=True)
class _Problem:
    """One digit's fit: one row per cap observation used, the holds, the digit's fixed
    parts and which of its parameters are free."""

    camera: CameraModel
    R_camera_palm: np.ndarray  # (M, 3, 3) of each observation's frame
    t_camera_palm: np.ndarray  # (M, 3)
    px: np.ndarray  # (M, 2) the observed centroid
    hold: np.ndarray  # (M,) int, index into the holds
    n_holds: int
    R_palm_base: np.ndarray  # (3, 3)
    theta2_max: float
    limits: np.ndarray  # (4, 2)
    sign: float
    prior: np.ndarray  # (10,) the size-fitted start (and the fixed parameters' values)
    prior_std: np.ndarray  # (10,)
    free: np.ndarray  # (10,) bool

    @property
    def n_global(self) -> int:
        return int(self.free.sum())


def _tips_palm(g: np.ndarray, ang: np.ndarray, p: _Problem) -> np.ndarray:
    """(M, 3) mm: the model's cap centres for digit parameters ``g`` (10,) and per-row free
    angles ``ang`` (M, 2) [abduction, θ2]."""
    abd, t2 = ang[:, 0], ang[:, 1]
    u = t2 / p.theta2_max
    lim = p.limits
    th1 = np.clip(((g[6] * u + g[7]) * u + g[8]) * u, lim[1, 0], lim[1, 1])
    th3 = np.clip(g[9] * t2, lim[3, 0], lim[3, 1])
    c1, c2 = th1, th1 + t2
    c3 = c2 + th3
    L = g[3:6]
    reach = L[0] * np.cos(c1) + L[1] * np.cos(c2) + L[2] * np.cos(c3)
    height = L[0] * np.sin(c1) + L[1] * np.sin(c2) + L[2] * np.sin(c3)
    th0 = p.sign * abd
    base = np.stack([np.cos(th0) * reach, np.sin(th0) * reach, height], axis=-1)
    return base @ p.R_palm_base.T + g[0:3]


def _split(p: _Problem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = p.prior.copy()
    g[p.free] = x[: p.n_global]
    return g, x[p.n_global :].reshape(-1, 2)


def _predict_px(p: _Problem, x: np.ndarray) -> np.ndarray:
    """(M, 2) pixels: where the model puts each observed cap."""
    g, ang = _split(p, x)
    tips = _tips_palm(g, ang[p.hold], p)
    cam = np.einsum("mij,mj->mi", p.R_camera_palm, tips) + p.t_camera_palm
    if p.camera.has_distortion:
        return p.camera.project(cam)
    z = np.maximum(cam[:, 2], 1.0)
    return np.column_stack(
        [p.camera.fx * cam[:, 0] / z + p.camera.cx, p.camera.fy * cam[:, 1] / z + p.camera.cy]
    )


def _prior_residuals(g: np.ndarray, p: _Problem) -> np.ndarray:
    """The priors on the free parameters: base and couplings toward the start; the lengths
    as their total toward the start's and their split toward the start's ratios."""
    d = g - p.prior
    out = []
    if p.free[0]:
        out.append(d[0:3] / p.prior_std[0:3])
    if p.free[3]:
        total0 = p.prior[3:6].sum()
        split = g[3:6] - g[3:6].sum() * p.prior[3:6] / total0
        out += [np.atleast_1d(d[3:6].sum() / p.prior_std[3]), split / p.prior_std[4]]
    if p.free[6]:
        out.append(d[6:] / p.prior_std[6:])
    return np.concatenate(out) if out else np.zeros(0)


def _residuals(x: np.ndarray, p: _Problem) -> np.ndarray:
    g, _ = _split(p, x)
    reproj = (_predict_px(p, x) - p.px).reshape(-1)
    return np.concatenate([reproj, _prior_residuals(g, p)])


def _jacobian(x: np.ndarray, p: _Problem) -> np.ndarray:
    """Forward differences: one evaluation per free digit parameter, and two for every
    hold's angles at once (a hold's angles move only its own rows)."""
    n = x.size
    f0 = _residuals(x, p)
    J = np.zeros((f0.size, n))
    h = 1e-6 * np.maximum(1.0, np.abs(x))
    for c in range(p.n_global):
        step = np.zeros(n)
        step[c] = h[c]
        J[:, c] = (_residuals(x + step, p) - f0) / h[c]
    m = len(p.hold)
    for k in range(2):
        cols = p.n_global + 2 * np.arange(p.n_holds) + k
        step = np.zeros(n)
        step[cols] = h[cols]
        df = (_residuals(x + step, p) - f0)[: 2 * m].reshape(m, 2)
        rows = np.arange(m)
        col = cols[p.hold]
        J[2 * rows, col] = df[:, 0] / h[col]
        J[2 * rows + 1, col] = df[:, 1] / h[col]
    return J


def _bounds(p: _Problem) -> tuple[np.ndarray, np.ndarray]:
    lo_g = np.r_[np.full(3, -np.inf), np.full(3, 3.0), np.full(3, -np.inf), 0.0][p.free]
    hi_g = np.r_[np.full(3, np.inf), np.full(3, 150.0), np.full(3, np.inf), 3.0][p.free]
    lo_a = np.tile([p.limits[0, 0], p.limits[2, 0]], p.n_holds)
    hi_a = np.tile([p.limits[0, 1], p.limits[2, 1]], p.n_holds)
    return np.r_[lo_g, lo_a], np.r_[hi_g, hi_a]


def _solve(p: _Problem, g0: np.ndarray, angles0: np.ndarray) -> Any:
    lo, hi = _bounds(p)
    x0 = np.clip(np.r_[g0[p.free], angles0.reshape(-1)], lo, hi)
    return least_squares(
        _residuals,
        x0,
        args=(p,),
        bounds=(lo, hi),
        method="trf",
        jac=_jacobian,
        tr_solver="exact",
        x_scale="jac",
        xtol=1e-8,
        ftol=1e-8,
        gtol=1e-8,
        max_nfev=200,
    )


def _subset(p: _Problem, rows: np.ndarray) -> _Problem:
    """The observations ``rows`` (bool (M,)), their holds renumbered."""
    kept, hold = np.unique(p.hold[rows], return_inverse=True)
    return replace(
        p,
        R_camera_palm=p.R_camera_palm[rows],
        t_camera_palm=p.t_camera_palm[rows],
        px=p.px[rows],
        hold=hold,
        n_holds=len(kept),
    )


@dataclass(frozen=True)
class _DigitSolution:
    problem: _Problem
    result: Any
    values: np.ndarray  # (10,)
    angles: np.ndarray  # (H, 2)
    err_px: np.ndarray  # (M,)
    outliers: int
    evaluations: int


def _fit_digit(p: _Problem, angles0: np.ndarray, options: CalibrationOptions) -> _DigitSolution:
    """Fit, drop the centroids (and whole holds) the fit cannot explain, fit again."""
    result = _solve(p, p.prior, angles0)
    evaluations = int(result.nfev)
    err = np.linalg.norm(_predict_px(p, result.x) - p.px, axis=-1)
    rms = float(np.sqrt(np.mean(err**2)))
    bad = err > max(options.outlier_px, 4.0 * rms)
    # a hold that caught part of a move: its caps are consistently off
    hold_rms = np.sqrt(
        np.bincount(p.hold, err**2, p.n_holds)
        / np.maximum(np.bincount(p.hold, minlength=p.n_holds), 1)
    )
    bad |= (hold_rms > max(1.0, 4.0 * float(np.median(hold_rms))))[p.hold]
    outliers = int(bad.sum())
    if bad.any() and (~bad).sum() >= 2:
        g, ang = _split(p, result.x)
        kept = np.unique(p.hold[~bad])
        p = _subset(p, ~bad)
        result = _solve(p, g, ang[kept])
        evaluations += int(result.nfev)
        err = np.linalg.norm(_predict_px(p, result.x) - p.px, axis=-1)
    g, ang = _split(p, result.x)
    return _DigitSolution(p, result, g, ang, err, outliers, evaluations)


def _held_out_rms(p: _Problem, angles0: np.ndarray, options: CalibrationOptions) -> float:
    """Cross-validated reprojection RMS (px): the digit's parameters fitted on all but one
    fold of holds, the left-out holds' angles alone then fitted to their caps."""
    k = min(options.folds, p.n_holds)
    fold = np.arange(p.n_holds) % k
    sq, count = 0.0, 0
    for j in range(k):
        train = fold[p.hold] != j
        fit = _fit_digit(_subset(p, train), angles0[fold != j], options)
        test = _subset(replace(p, prior=fit.values, free=np.zeros(10, bool)), ~train)
        res = _solve(test, fit.values, angles0[fold == j])
        e = np.linalg.norm(_predict_px(test, res.x) - test.px, axis=-1)
        # the caps the full fit would drop as outliers do not vote either
        e = e[e <= max(options.outlier_px, 4.0 * float(np.sqrt(np.mean(e**2))))]
        sq += float(np.sum(e**2))
        count += e.size
    return math.sqrt(sq / max(count, 1))


def _initial_angles(
    glove: GloveProfile, obs: HandObservations, camera: CameraModel
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and digit (abduction, θ2) from the tracker's closed-form estimator, and
    the ray-to-model gaps (mm), for a fixed profile; unseen caps carry the last angles."""
    F = len(obs.timestamps_s)
    ang = np.zeros((F, 5, 2))
    gaps = np.full((F, 5), np.nan)
    seen = obs.seen
    rays = camera.pixel_to_ray(np.nan_to_num(obs.tips_px.reshape(-1, 2))).reshape(F, 5, 3)
    for d, digit in enumerate(glove.hand.digits):
        profile = digit_profile(digit, samples=48)
        prev = digit.clamp(np.zeros(4))
        for f in range(F):
            if seen[f, d]:
                C, e = ray_in_palm(obs.T_camera_palm[f], rays[f, d])
                est = estimate_on_surface(digit, profile, C, e, prev)
                prev = est.angles_rad
                gaps[f, d] = est.gap_mm
            ang[f, d] = prev[0], prev[2]
    return ang, gaps


def _cauchy(x: np.ndarray) -> np.ndarray:
    return np.log1p(x * x)


def _size_cost(
    glove: GloveProfile, obs: HandObservations, camera: CameraModel, options: CalibrationOptions
) -> float:
    """How badly a fixed profile explains the recording: the per-frame estimator's miss
    distances (as pixels) and a robust (Cauchy) cost of its angles' frame-to-frame
    changes, which a wrong size makes follow the palm's rocking."""
    ang, gaps = _initial_angles(glove, obs, camera)
    depth = float(np.median(obs.T_camera_palm[:, 2, 3]))
    miss_px = np.nan_to_num(gaps) * camera.fx / depth
    step = _cauchy(np.diff(ang, axis=0) / math.radians(options.step_scale_deg))
    return float(np.sum(miss_px**2) + np.sum(step))


def fit_scale(
    glove: GloveProfile,
    obs: HandObservations,
    camera: CameraModel,
    *,
    options: CalibrationOptions | None = None,
    scales: np.ndarray | None = None,
) -> tuple[float, float]:
    """The hand's size relative to ``glove`` (a 1-D search on ``scaled_glove``), and the
    cost at it. ``scales``: the grid searched (default 0.7–1.4 in 5 % steps), refined by
    a parabola through the best three."""
    options = options or CalibrationOptions()
    grid = np.arange(0.7, 1.4001, 0.05) if scales is None else np.asarray(scales, float)
    costs = np.array([_size_cost(scaled_glove(glove, s), obs, camera, options) for s in grid])
    k = int(np.argmin(costs))
    best, cost = float(grid[k]), float(costs[k])
    if 0 < k < len(grid) - 1:
        c0, c1, c2 = costs[k - 1 : k + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            best = float(grid[k] + 0.5 * (c0 - c2) / den * (grid[k + 1] - grid[k]))
    return best, cost


def find_holds(
    C_palm: np.ndarray,
    e_palm: np.ndarray,
    depth_mm: np.ndarray,
    timestamps_s: np.ndarray,
    seen: np.ndarray,
    *,
    focal_px: float,
    tolerance_px: float,
    min_duration_s: float,
    min_frames: int,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Stretches where a digit holds still: ``(digit, frame indices, p_palm)`` for every
    run of consecutive frames with the cap seen, lasting at least ``min_duration_s`` and
    ``min_frames``, whose rays (``C_palm``, ``e_palm`` (F, 5, 3), palm frame) all pass
    within ``tolerance_px`` (at the frame's depth ``depth_mm`` (F,)) of one point
    ``p_palm`` (3,) mm, the cap's triangulated position. Runs grow greedily from their first
    frame; a gap of more than 0.2 s between frames ends one.

    Model-free: a cap held still is one point in the palm frame whatever the profile says,
    so a profile of the wrong size (whose per-frame angles sway with the rocking, or sit
    on the wrong branch of its surface) cannot break a hold or invent one.
    """
    F = len(timestamps_s)
    t = np.asarray(timestamps_s, np.float64)
    near = np.r_[np.diff(t) <= 0.2, False]  # frame f and f + 1 belong together
    tol_mm = tolerance_px * np.asarray(depth_mm, np.float64) / focal_px
    holds = []
    for d in range(5):
        C, e = C_palm[:, d], e_palm[:, d]
        P = np.eye(3) - e[:, :, None] * e[:, None, :]  # (F, 3, 3) projectors off each ray
        PC = np.einsum("fij,fj->fi", P, C)
        f = 0
        while f < F:
            if not seen[f, d]:
                f += 1
                continue
            g, point = f, C[f] + 100.0 * e[f]
            A, b = P[f].copy(), PC[f].copy()
            while g + 1 < F and seen[g + 1, d] and near[g]:
                A2, b2 = A + P[g + 1], b + PC[g + 1]
                p2 = np.linalg.lstsq(A2, b2, rcond=1e-9)[0]
                k = np.arange(f, g + 2)
                miss = np.linalg.norm(np.einsum("fij,fj->fi", P[k], p2 - C[k]), axis=-1)
                if np.any(miss > tol_mm[k]):
                    break
                A, b, g, point = A2, b2, g + 1, p2
            if g - f + 1 >= min_frames and t[g] - t[f] >= min_duration_s - 1e-9:
                holds.append((d, np.arange(f, g + 1), point))
                f = g + 1
            else:
                f += 1
    return holds


def _hold_angles(digit: DigitModel, C: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(2,) [abduction, θ2] of the digit's coupled-tip surface point nearest (in the
    least-squares sense) to a hold's rays ``C``, ``e`` (n, 3) in the palm frame."""
    lim = digit.limits_rad
    abd, t2 = np.meshgrid(
        np.linspace(lim[0, 0], lim[0, 1], 25), np.linspace(lim[2, 0], lim[2, 1], 51), indexing="ij"
    )
    angles = digit.clamp(digit.coupled_angles(t2.reshape(-1), abd.reshape(-1)))
    p = digit.tip_palm(angles)  # (G, 3)
    v = p[:, None, :] - C[None]  # (G, n, 3)
    along = np.einsum("gni,ni->gn", v, e)
    miss = np.sum(v**2, axis=-1) - along**2
    k = int(np.argmin(miss.sum(axis=1)))
    return np.array([angles[k, 0], angles[k, 2]])


#: The models from the simplest to the richest.
_MODEL_ORDER = (FittedParameters.SIZE, FittedParameters.GEOMETRY, FittedParameters.COUPLINGS)


def calibrate_hand(
    obs: HandObservations,
    camera: CameraModel,
    glove: GloveProfile,
    *,
    options: CalibrationOptions | None = None,
) -> HandCalibration:
    """Fit the profile's digit bases, link lengths and (where the recording determines
    them) couplings to a recording.

    Parameters
    ----------
    obs : ``observe`` of the calibration motion
    camera : the camera it was recorded with
    glove : the start profile (its side, marker, colours, axes and limits are kept)

    Raises
    ------
    InputError
        No marker, too few usable frames, a profile of the other hand, or a fit that does
        not converge or cannot explain the recording.
    """
    options = options or CalibrationOptions()
    if obs.marker_frames == 0:
        raise InputError(
            f"the palm marker ({glove.marker.dictionary} id "
            f"{glove.marker.marker_id}) is in none of the {obs.frames_read} "
            f"frames; check the profile's [marker] and that the palm faces the "
            f"camera"
        )
    usable = np.count_nonzero(obs.seen.sum(axis=1) >= 3)
    if usable < options.min_frames:
        raise InputError(
            f"only {usable} of {obs.frames_read} frames show the marker and at "
            f"least three caps; record the calibration motion for longer "
            f"(docs/calibration-hand.md), at least {options.min_frames} frames"
        )
    keep = np.flatnonzero(obs.seen.sum(axis=1) >= 1)
    if keep.size > options.max_frames:
        keep = keep[np.round(np.linspace(0, keep.size - 1, options.max_frames)).astype(int)]
    obs = HandObservations(
        obs.timestamps_s[keep],
        obs.T_camera_palm[keep],
        obs.tips_px[keep],
        obs.frames_read,
        obs.marker_frames,
    )
    scale, cost = fit_scale(glove, obs, camera, options=options)
    _, cost_other = fit_scale(
        mirrored_glove(glove), obs, camera, options=options, scales=np.arange(0.7, 1.4001, 0.1)
    )
    if cost_other < 0.5 * cost:
        other = "left" if glove.handedness == "right" else "right"
        raise InputError(
            f"the recording shows a {other} hand but the profile is for a "
            f"{glove.handedness} hand; start from a {other}-hand profile "
            f"('imageglove glove init --hand {other}')"
        )
    start = scaled_glove(glove, scale)
    prior_std = np.r_[
        np.full(3, options.prior_base_mm),
        options.prior_length_mm,
        options.prior_split_mm,
        options.prior_split_mm,
        np.full(4, options.prior_coupling),
    ]
    models = [m for m in _MODEL_ORDER if m in options.models]
    F = len(obs.timestamps_s)
    rays = camera.pixel_to_ray(np.nan_to_num(obs.tips_px.reshape(-1, 2))).reshape(F, 5, 3)
    R = obs.T_camera_palm[:, None, :3, :3]
    e_palm = np.einsum("fdji,fdj->fdi", R, rays)
    C_palm = np.broadcast_to(
        -np.einsum("fji,fj->fi", obs.T_camera_palm[:, :3, :3], obs.T_camera_palm[:, :3, 3])[
            :, None
        ],
        (F, 5, 3),
    )
    holds = find_holds(
        C_palm,
        e_palm,
        obs.T_camera_palm[:, 2, 3],
        obs.timestamps_s,
        obs.seen,
        focal_px=camera.fx,
        tolerance_px=options.hold_tolerance_px,
        min_duration_s=options.min_hold_s,
        min_frames=options.min_hold_frames,
    )
    evaluations = 0
    fits: list[_DigitChoice | None] = []
    for d, digit in enumerate(start.hand.digits):
        mine = [f for e, f, _ in holds if e == d]
        if len(mine) < options.min_holds:
            fits.append(None)
            continue
        p = _digit_problem(camera, obs, d, digit, mine, prior_std)
        angles0 = np.stack([_hold_angles(digit, C_palm[f, d], e_palm[f, d]) for f in mine])
        choice = _choose(p, angles0, models, options)
        evaluations += choice.solution.evaluations
        fits.append(choice)
    per_digit = np.bincount([d for d, _, _ in holds], minlength=5)
    notes = [
        f"{DIGITS[d]}: held still in {int(per_digit[d])} stretches, fewer than "
        f"{options.min_holds}; kept at the size-fitted start profile"
        for d in range(5)
        if fits[d] is None
    ]
    if all(c is None for c in fits):
        raise InputError(
            f"no digit was held still long enough to measure it ({len(holds)} "
            f"held stretches in {len(obs.timestamps_s)} frames); hold each shape "
            f"of the calibration motion for a moment while rocking the palm "
            f"(docs/calibration-hand.md)"
        )
    return _finish(fits, glove, start, scale, notes, evaluations, len(obs.timestamps_s), options)


def _digit_problem(
    camera: CameraModel,
    obs: HandObservations,
    d: int,
    digit: DigitModel,
    holds: list[np.ndarray],
    prior_std: np.ndarray,
) -> _Problem:
    frame_of = np.concatenate(holds)
    return _Problem(
        camera=camera,
        R_camera_palm=obs.T_camera_palm[frame_of, :3, :3],
        t_camera_palm=obs.T_camera_palm[frame_of, :3, 3],
        px=obs.tips_px[frame_of, d],
        hold=np.concatenate([np.full(len(f), h) for h, f in enumerate(holds)]),
        n_holds=len(holds),
        R_palm_base=digit.T_palm_base[:3, :3],
        theta2_max=float(digit.limits_rad[2, 1]),
        limits=digit.limits_rad,
        sign=float(digit.abduction_sign),
        prior=_digit_values(digit),
        prior_std=prior_std,
        free=np.zeros(10, bool),
    )


@dataclass(frozen=True)
class _DigitChoice:
    model: FittedParameters
    held_out_rms_px: dict[str, float]
    solution: _DigitSolution


def _choose(
    p: _Problem, angles0: np.ndarray, models: list[FittedParameters], options: CalibrationOptions
) -> _DigitChoice:
    """The simplest of ``models`` that predicts held-out holds as well as the richer ones
    (the fit's own evidence), fitted on every hold."""
    cv: dict[str, float] = {}
    best = models[0]
    if len(models) > 1:
        for m in models:
            cv[m.value] = _held_out_rms(replace(p, free=_FREE[m]), angles0, options)
        for m in models[1:]:
            if cv[m.value] < options.select_margin * cv[best.value]:
                best = m
    solution = _fit_digit(replace(p, free=_FREE[best]), angles0, options)
    return _DigitChoice(best, cv, solution)


def _finish(
    fits: list[_DigitChoice | None],
    glove: GloveProfile,
    start: GloveProfile,
    scale: float,
    notes: list[str],
    evaluations: int,
    n_frames: int,
    options: CalibrationOptions,
) -> HandCalibration:
    digits, out, sq, count, conditions, n_holds = [], [], 0.0, 0, [0.0], 0
    converged = True
    for d, digit in enumerate(start.hand.digits):
        c = fits[d]
        if c is None:
            digits.append(digit)
            out.append(
                DigitFit(
                    name=digit.name,
                    values=_digit_values(digit),
                    std=np.full(_N_GLOBAL, np.nan),
                    determined=np.zeros(_N_GLOBAL),
                    start=_digit_values(glove.hand.digits[d]),
                    rms_px=math.nan,
                    observations=0,
                    outliers=0,
                    model=FittedParameters.SIZE,
                )
            )
            continue
        s = c.solution
        p, result = s.problem, s.result
        if not (result.status > 0 and np.all(np.isfinite(result.x))):
            raise InputError(
                f"the hand fit did not converge for the {digit.name} "
                f"({result.message}); record the calibration motion again "
                f"(docs/calibration-hand.md)"
            )
        rms = float(np.sqrt(np.mean(s.err_px**2)))
        if rms > options.max_rms_px:
            raise InputError(
                f"the fitted {digit.name} explains its cap only to {rms:.1f} px "
                f"RMS (at most {options.max_rms_px:g} px expected): is the "
                f"profile this glove's, the camera file this camera's, and were "
                f"the caps seen as the right colours?"
            )
        sq += float(np.sum(s.err_px**2))
        count += s.err_px.size
        n_holds += p.n_holds
        std, det = np.full(_N_GLOBAL, np.nan), np.zeros(_N_GLOBAL)
        total_sd = math.nan
        n = p.n_global
        if n:
            # the information of every unknown, its digit parameters' block of the inverse
            # scaled by the residual noise; ``determined`` compares it with the prior's
            J = np.asarray(result.jac)
            cov = np.linalg.pinv(J.T @ J)[:n, :n]
            Jp = J[2 * len(p.hold) :, :n]
            prior_var = np.diag(np.linalg.pinv(Jp.T @ Jp))
            det[p.free] = np.clip(1.0 - np.diag(cov) / prior_var, 0.0, 1.0)
            noise = max(rms, 0.05)
            std[p.free] = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * noise
            lengths = np.flatnonzero(p.free)
            in_len = (lengths >= 3) & (lengths < 6)
            if in_len.any():
                total_sd = float(np.sqrt(max(float(cov[np.ix_(in_len, in_len)].sum()), 0.0)))
                total_sd *= noise
            scaled = np.linalg.pinv(cov) * np.sqrt(np.outer(prior_var, prior_var))
            ev = np.linalg.eigvalsh(0.5 * (scaled + scaled.T))
            conditions.append(float(ev.max() / max(ev.min(), 1e-300)))
            weak = [PARAMETER_NAMES[j] for j in np.flatnonzero(p.free) if det[j] < 0.5]
            if weak:
                notes.append(
                    f"{digit.name}: {', '.join(weak)} mostly from the start profile "
                    f"(the recording determines less than half of each)"
                )
        digits.append(_with_values(digit, s.values, 1.0))
        out.append(
            DigitFit(
                name=digit.name,
                values=s.values.copy(),
                std=std,
                determined=det,
                start=_digit_values(glove.hand.digits[d]),
                rms_px=rms,
                observations=int(s.err_px.size),
                outliers=s.outliers,
                total_std_mm=total_sd,
                model=c.model,
                held_out_rms_px=dict(c.held_out_rms_px),
                holds=p.n_holds,
            )
        )
    length = (
        float(np.mean([f.values[3:6].sum() / max(f.start[3:6].sum(), 1e-9) for f in out]))
        * glove.hand_length_mm
    )
    fitted = replace(
        start,
        hand=HandModel(start.handedness, tuple(digits)),
        hand_length_mm=float(np.clip(length, 100.0, 300.0)),
    )
    return HandCalibration(
        glove=fitted,
        start=glove,
        scale=scale,
        digits=tuple(out),
        rms_px=math.sqrt(sq / max(count, 1)),
        frames=n_frames,
        holds=n_holds,
        converged=converged,
        iterations=evaluations,
        condition=max(conditions),
        notes=tuple(notes),
    )
