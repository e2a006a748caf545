"""Scripted hand motions: the thesis's four experiments (§5) with exact joint angles and
palm poses, and three more the benchmark's conditions need.

- ``fist`` (グー): open → fist → open. Each finger follows its coupling
  (``DigitModel.coupled_angles``: PIP drives MCP and DIP), the little finger a little ahead
  of the index; the thumb closes over the index and middle fingers.
- ``scissors`` (チョキ): index and middle stay extended, ring and little curl, the thumb
  folds over them; then back to open.
- ``open`` (パー): a flat hand with small natural motion.

In these three the fingers' abduction stays at the centre of its range, the thesis's own
model (§4.5: it fixes abduction there and its observers saw abduction errors only in free
motion), so they measure the thesis method on the hands it was designed for.
- ``free``: every one of the 20 joints moves smoothly and on its own inside its limits,
  MCP and DIP departing from the coupling by up to ±15° and ±10°; the palm translates and
  turns, its distance from the camera ranging over ``2/3 … 14/9 × distance_mm``
  (300–700 mm for the default 450 mm).

The palm faces the camera (the marker toward it) with natural tilts, and the marker stays
in view of a camera with the default field of view (56° horizontally) or wider. For the fist
and the scissors the hand is tilted back (fingertips away from the camera) so that the
camera looks from the wrist side, under the curled fingers, at the marker low on the palm.

The benchmark's motions:

- ``curl``: caps hidden by other fingers. The fingers curl into a fist in a wave (MCP 70°,
  PIP 100°, DIP 70° at full curl, off the coupling), the thumb wraps over them and slides
  along them, and the hand turns its little-finger side away from the camera by 15–40°
  (tilted back 10–20°; ``rng`` moves the keyframes by a few degrees), so that the curled
  fingertips disappear behind the thumb, the knuckles and each other (about a fifth of
  the fingers' caps are less than 5 % visible); the thumb and the curled fingers also
  cover part of the marker (about 60 % of the frames leave it 50–99.9 % visible).
- ``still``: a relaxed hand held perfectly still (palm and fingers fixed; the pose itself is
  drawn from ``rng``): whatever moves in its estimate is noise.
- ``sweep``: the same still hand translated, not turned, at a constant 0.5 m/s
  (``SWEEP_SPEED_MM_S``) round a circle of 60 mm radius in the plane facing the camera, so
  every tip moves at exactly that speed; its estimate's lag is measurable.

The hand calibration's motion (``imageglove calibrate hand``, docs/calibration-hand.md):

- ``calibrate``: twelve hand shapes, each held for about a second (of the motion's 19 s)
  while the palm keeps rocking (±10° about its long axis, ±4° in the image plane, ±3° of
  tilt, about one rock per shape): the fingers at twelve flexion levels from open to a
  fist, spread and together in turn, the thumb visiting its own positions (out, across,
  straight, bent) independently of them. Every digit stays on its coupling; the palm
  tilts back from 25° (open) to 35° (fist) so the camera sees the curled caps and the
  marker well. The rocking while a shape is held is what lets a single camera triangulate
  each cap in the palm frame; the many shapes are what determine a digit's lengths.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

import numpy as np

from imageglove.errors import InputError
from imageglove.glove import GloveProfile
from imageglove.hand import DigitModel, handedness_sign


class MotionName(str, Enum):
    """The scripted motions: the thesis's four experiments (§5), then the benchmark's."""

    FIST = "fist"
    SCISSORS = "scissors"
    OPEN = "open"
    FREE = "free"
    CURL = "curl"
    STILL = "still"
    SWEEP = "sweep"
    CALIBRATION = "calibrate"


#: The thesis's four experiments, in the order the bench reports them.
THESIS_EXPERIMENTS: tuple[MotionName, ...] = (
    MotionName.FIST,
    MotionName.SCISSORS,
    MotionName.OPEN,
    MotionName.FREE,
)
#: The sweep's tip speed (mm/s) and the radius of its circle (mm).
SWEEP_SPEED_MM_S = 500.0
SWEEP_RADIUS_MM = 60.0


@dataclass(frozen=True)
class Motion:
    """A motion sampled at frame times.

    Parameters
    ----------
    name : a ``MotionName`` for the scripted motions, or any other non-empty name (a
        recorded motion)
    timestamps_s : (N,) float64, seconds, from 0, increasing
    T_camera_palm : (N, 4, 4) float64, mm; the palm (marker) frame in the camera frame
    angles_rad : (N, 5, 4) float64, radians; anatomical, ``DIGITS`` × chain order, inside
        the glove's joint limits
    """

    name: MotionName | str
    timestamps_s: np.ndarray
    T_camera_palm: np.ndarray
    angles_rad: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.timestamps_s, dtype=np.float64)
        T = np.asarray(self.T_camera_palm, dtype=np.float64)
        a = np.asarray(self.angles_rad, dtype=np.float64)
        n = t.shape[0] if t.ndim == 1 else -1
        if n < 1 or T.shape != (n, 4, 4) or a.shape != (n, 5, 4):
            raise InputError(
                f"Motion: expected timestamps (N,), T_camera_palm (N, 4, 4) and "
                f"angles (N, 5, 4); got {t.shape}, {T.shape}, {a.shape}"
            )
        if np.any(np.diff(t) <= 0):
            raise InputError("Motion: timestamps_s must increase")
        for value in (t, T, a):
            value.setflags(write=False)
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"Motion: name must be a non-empty string, got {self.name!r}")
        if self.name in _MOTION_VALUES:
            object.__setattr__(self, "name", MotionName(self.name))
        object.__setattr__(self, "timestamps_s", t)
        object.__setattr__(self, "T_camera_palm", T)
        object.__setattr__(self, "angles_rad", a)

    def __len__(self) -> int:
        return len(self.timestamps_s)


_MOTION_VALUES = frozenset(m.value for m in MotionName)


@dataclass(frozen=True)
class _Options:
    """What ``make_motion`` passes every script: the tilt override (degrees, None for the
    script's own) and the depth range as multiples of the distance (None likewise)."""

    tilt_deg: float | None
    distance_range_ratio: tuple[float, float] | None


def make_motion(
    name: MotionName | str,
    glove: GloveProfile,
    *,
    n_frames: int = 90,
    fps: float = 30.0,
    distance_mm: float = 450.0,
    tilt_deg: float | None = None,
    distance_range_ratio: tuple[float, float] | None = None,
    rng: np.random.Generator,
) -> Motion:
    """Script one motion for a glove.

    Parameters
    ----------
    name : ``MotionName`` or its value (``"fist"``, ``"scissors"``, ``"open"``, ``"free"``,
        ``"curl"``, ``"still"``, ``"sweep"``, ``"calibrate"``)
    glove : the glove whose joint limits and couplings the motion follows
    n_frames : number of frames (>= 2); the scripted gestures span them all
    fps : frame rate, Hz
    distance_mm : distance of the marker from the camera (the centre of the free motion's
        range)
    tilt_deg : float in [0, 80], degrees, or None
        The palm's tilt away from the camera (fingertips away; the angle between the
        marker's normal and the optical axis before the other turns). ``fist``,
        ``scissors`` and ``open`` hold it (with their sway) instead of 35°, 35° and 8°;
        ``free`` ranges from 5° (or less, if ``tilt_deg`` is less) up to it instead of up
        to 35°; ``curl`` shifts its tilt profile so that its largest tilt is ``tilt_deg``
        instead of 20°; ``still`` and ``sweep`` hold it exactly instead of 20°. None: the
        script's own.
    distance_range_ratio : (lo, hi) with 0 < lo <= hi, or None
        The range the marker's depth covers, as multiples of ``distance_mm``: ``free``
        instead of (2/3, 14/9), the other swaying scripts instead of (0.97, 1.03). ``still``
        and ``sweep`` hold the depth at ``distance_mm`` and refuse it.
    rng : source of the motion's natural variation; the same seed gives the same motion

    Returns
    -------
    Motion

    Raises
    ------
    InputError
        An unknown name, a non-positive frame count, rate or distance, or an option out of
        range or not applicable to the motion.
    """
    try:
        motion = MotionName(name)
    except ValueError:
        choices = ", ".join(m.value for m in MotionName)
        raise InputError(f"unknown motion {name!r}; choose one of {choices}") from None
    if int(n_frames) != n_frames or n_frames < 2:
        raise InputError(f"n_frames must be a whole number >= 2, got {n_frames}")
    if not (fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be positive, got {fps}")
    if not (distance_mm > 0 and np.isfinite(distance_mm)):
        raise InputError(f"distance_mm must be positive, got {distance_mm}")
    if tilt_deg is not None and not (np.isfinite(tilt_deg) and 0.0 <= tilt_deg <= 80.0):
        raise InputError(f"tilt_deg must be in [0, 80] degrees or None, got {tilt_deg}")
    if distance_range_ratio is not None:
        lo, hi = (float(v) for v in distance_range_ratio)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo <= hi):
            raise InputError(
                f"distance_range_ratio must be (lo, hi) with 0 < lo <= hi, "
                f"got {distance_range_ratio}"
            )
        if motion in (MotionName.STILL, MotionName.SWEEP):
            raise InputError(
                f"the {motion.value} motion holds the hand at distance_mm; "
                f"distance_range_ratio does not apply to it"
            )
        distance_range_ratio = (lo, hi)
    t = np.arange(int(n_frames)) / float(fps)
    opts = _Options(None if tilt_deg is None else float(tilt_deg), distance_range_ratio)
    angles, poses = _SCRIPTS[motion](glove, t, float(distance_mm), rng, opts)
    limits = glove.hand.limits_rad()
    return Motion(
        name=motion,
        timestamps_s=t,
        T_camera_palm=poses,
        angles_rad=np.clip(angles, limits[..., 0], limits[..., 1]),
    )


# --------------------------------------------------------------------------- building blocks


def _ease(x: np.ndarray) -> np.ndarray:
    """0 → 1 with zero slope at both ends (half a cosine), x clipped to [0, 1]."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def _gesture(u: np.ndarray, lead: float) -> np.ndarray:
    """0 → 1 → 0 over normalised time ``u`` in [0, 1]: close, hold, open.

    ``lead`` (0 … 0.1 of the motion) starts and ends the gesture earlier for a digit.
    """
    w = 0.9 * u + lead
    return _ease((w - 0.1) / 0.35) * _ease((0.9 - w) / 0.35)


def _smooth_noise(
    rng: np.random.Generator,
    t: np.ndarray,
    shape: tuple[int, ...],
    *,
    f_lo: float = 0.12,
    f_hi: float = 0.45,
) -> np.ndarray:
    """Smooth random signals in [-1, 1], shape ``(len(t),) + shape``: each a sum of three
    sinusoids of random frequency (Hz) and phase, scaled so that its largest magnitude
    over ``t`` is 1 (short motions still reach the ends of their ranges)."""
    freq = rng.uniform(f_lo, f_hi, (3,) + shape)
    phase = rng.uniform(0.0, 2.0 * np.pi, (3,) + shape)
    weight = rng.uniform(0.5, 1.0, (3,) + shape)
    tt = t.reshape((1, -1) + (1,) * len(shape))
    s = np.sum(weight[:, None] * np.sin(2.0 * np.pi * freq[:, None] * tt + phase[:, None]), axis=0)
    return s / np.maximum(np.abs(s).max(axis=0), 1e-9)


def _in_range(signal: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """A signal in [-1, 1] mapped onto [lo, hi]."""
    return lo + (hi - lo) * 0.5 * (signal + 1.0)


def _rotation(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about a coordinate axis."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    one, zero = np.ones_like(c), np.zeros_like(c)
    rows = {
        "x": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


@dataclass(frozen=True)
class _PalmPath:
    """A palm pose per frame, in camera angles: where the hand is and how it is turned.

    ``depth_mm``: the marker's depth; ``aim_rad`` (N, 2): horizontal and vertical angle of
    the hand's centre from the optical axis; ``back_rad``: tilt of the fingertips away from
    the camera; ``yaw_rad``: turn about the palm's long axis; ``roll_rad``: turn in the
    image plane.
    """

    depth_mm: np.ndarray
    aim_rad: np.ndarray
    back_rad: np.ndarray
    yaw_rad: np.ndarray
    roll_rad: np.ndarray

    def poses(self, glove: GloveProfile) -> np.ndarray:
        """(N, 4, 4) ``T_camera_palm``: the palm faces the camera (its z against the optical
        axis, its y up the image), then turns by roll, tilt and yaw in its own frame."""
        facing = np.diag([1.0, -1.0, -1.0])  # marker upright, facing the camera
        R = (
            facing
            @ _rotation("z", self.roll_rad)
            @ _rotation("x", -self.back_rad)
            @ _rotation("y", self.yaw_rad)
        )
        # The hand's centre, a third of the way from the wrist to the fingertips.
        centre_palm = np.array([0.0, 0.3 * glove.hand_length_mm, 0.0])
        direction = np.column_stack([np.tan(self.aim_rad), np.ones(len(self.depth_mm))])
        T = np.tile(np.eye(4), (len(self.depth_mm), 1, 1))
        T[:, :3, :3] = R
        centre_camera = direction * self.depth_mm[:, None]
        T[:, :3, 3] = centre_camera - R @ centre_palm
        # Depth is the marker's: slide along the ray until the marker sits at depth_mm.
        T[:, :3, 3] *= (self.depth_mm / T[:, 2, 3])[:, None]
        return T


def _open_angles(
    glove: GloveProfile, n: int, spread_deg: tuple[float, ...] = (0.0,) * 5
) -> np.ndarray:
    """(n, 5, 4) radians: a relaxed open hand, fingers abducted by ``spread_deg``, thumb
    out."""
    spread = np.radians(np.asarray(spread_deg, dtype=np.float64))
    a = np.zeros((n, 5, 4))
    for i, digit in enumerate(glove.hand.digits[1:], start=1):
        a[:, i] = digit.coupled_angles(np.full(n, np.radians(4.0)), spread[i])
    a[:, 0] = np.radians([35.0, 10.0, 8.0, 8.0])
    return a


def _curl(
    digit: DigitModel, amount: np.ndarray, pip_max_rad: float, abduction_rad: np.ndarray
) -> np.ndarray:
    """(n, 4) a finger on its coupling curve: PIP = amount · pip_max."""
    return digit.coupled_angles(np.clip(amount, 0.0, 1.0) * pip_max_rad, abduction_rad)


#: The depth range of the swaying scripts, as multiples of the distance.
_SWAY_DEPTH_RATIO = (0.97, 1.03)


def _tilted_path(
    t: np.ndarray,
    distance_mm: float,
    rng: np.random.Generator,
    *,
    back_deg: float | np.ndarray,
    sway_deg: float,
    depth_ratio: tuple[float, float] | None = None,
) -> _PalmPath:
    """A palm held in front of the camera at ``back_deg`` of tilt with gentle sway, its
    depth inside ``depth_ratio × distance_mm`` (default ±3 %)."""
    n = len(t)
    lo, hi = depth_ratio or _SWAY_DEPTH_RATIO
    sway = _smooth_noise(rng, t, (6,), f_lo=0.1, f_hi=0.35)
    return _PalmPath(
        depth_mm=distance_mm * _in_range(sway[:, 0], lo, hi),
        aim_rad=np.radians(np.column_stack([2.0 * sway[:, 1], -3.0 + 1.5 * sway[:, 2]])),
        back_rad=np.radians(np.full(n, back_deg) + 0.3 * sway_deg * sway[:, 3]),
        yaw_rad=np.radians(sway_deg * sway[:, 4]),
        roll_rad=np.radians(0.6 * sway_deg * sway[:, 5]),
    )


# --------------------------------------------------------------------------- the four scripts


def _fist(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """Open → fist → open, fingers on their couplings, little finger leading."""
    n = len(t)
    u = t / t[-1]
    a = _open_angles(glove, n)
    leads = np.array([0.0, 0.0, 0.02, 0.04, 0.06]) + rng.uniform(0.0, 0.01, 5)
    thumb_closed = np.radians([30.0, 15.0, 45.0, 45.0])  # curled beside the index
    for i, digit in enumerate(glove.hand.digits):
        s = _gesture(u, leads[i])
        if i == 0:
            a[:, 0] = a[:, 0] * (1.0 - s[:, None]) + thumb_closed * s[:, None]
        else:
            pip_max = np.radians(rng.uniform(80.0, 88.0))
            a[:, i] = _curl(digit, s, pip_max, a[:, i, 0] * (1.0 - s))
    path = _tilted_path(
        t,
        distance_mm,
        rng,
        back_deg=_or(opts.tilt_deg, 35.0),
        sway_deg=5.0,
        depth_ratio=opts.distance_range_ratio,
    )
    return a, path.poses(glove)


def _scissors(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """Index and middle stay extended; ring and little curl; the thumb folds over them."""
    n = len(t)
    u = t / t[-1]
    a = _open_angles(glove, n)
    s = _gesture(u, 0.0)
    digits = glove.hand.digits
    for i in (3, 4):
        pip_max = np.radians(rng.uniform(80.0, 88.0))
        a[:, i] = _curl(digits[i], _gesture(u, 0.03 * (i - 2)), pip_max, a[:, i, 0] * (1.0 - s))
    thumb_folded = np.radians([0.0, 30.0, 30.0, 70.0])  # its tip on the ring's middle link
    a[:, 0] = a[:, 0] * (1.0 - s[:, None]) + thumb_folded * s[:, None]
    path = _tilted_path(
        t,
        distance_mm,
        rng,
        back_deg=_or(opts.tilt_deg, 35.0),
        sway_deg=5.0,
        depth_ratio=opts.distance_range_ratio,
    )
    return a, path.poses(glove)


def _open(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """A flat hand, fingers breathing a few degrees, the palm swaying gently."""
    n = len(t)
    a = _open_angles(glove, n)
    wobble = _smooth_noise(rng, t, (5, 2), f_lo=0.2, f_hi=0.6)
    for i, digit in enumerate(glove.hand.digits[1:], start=1):
        pip = np.radians(_in_range(wobble[:, i, 0], 2.0, 10.0))
        a[:, i] = digit.coupled_angles(pip, a[:, i, 0])
    a[:, 0] += np.radians(5.0) * wobble[:, 0, :1] * np.array([1.0, 0.6, 0.6, 0.6])
    path = _tilted_path(
        t,
        distance_mm,
        rng,
        back_deg=_or(opts.tilt_deg, 8.0),
        sway_deg=8.0,
        depth_ratio=opts.distance_range_ratio,
    )
    return a, path.poses(glove)


#: Sub-ranges (degrees) the free motion's abduction uses per finger, so neighbours do not
#: cross; and the thumb's joints, kept off the palm and the fingers.
_FREE_ABDUCTION_DEG = {
    "index": (-4.0, 18.0),
    "middle": (-8.0, 8.0),
    "ring": (-12.0, 5.0),
    "little": (-18.0, 3.0),
}
_FREE_THUMB_DEG = ((15.0, 55.0), (0.0, 35.0), (0.0, 45.0), (0.0, 60.0))


def _free(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """All 20 joints moving on their own; the palm translating and turning."""
    n = len(t)
    joints = _smooth_noise(rng, t, (5, 4), f_lo=0.1, f_hi=0.35)
    a = np.zeros((n, 5, 4))
    for i, digit in enumerate(glove.hand.digits):
        lo, hi = np.degrees(digit.limits_rad).T
        if i == 0:
            for j, (a_lo, a_hi) in enumerate(_FREE_THUMB_DEG):
                a[:, 0, j] = np.radians(
                    _in_range(joints[:, 0, j], max(a_lo, lo[j]), min(a_hi, hi[j]))
                )
            continue
        pip = np.radians(_in_range(joints[:, i, 2], lo[2], 0.65 * hi[2]))
        mcp = digit.coupling.flexion1(pip) + np.radians(15.0) * joints[:, i, 1]
        dip = digit.coupling.flexion3(pip) + np.radians(10.0) * joints[:, i, 3]
        ab_lo, ab_hi = _FREE_ABDUCTION_DEG[digit.name]
        abduction = np.radians(_in_range(joints[:, i, 0], ab_lo, ab_hi))
        # Flexing the MCP draws abduction toward the middle of its range (thesis §4.5).
        mcp = np.clip(mcp, *digit.limits_rad[1])
        abduction *= 1.0 - 0.6 * mcp / digit.limits_rad[1, 1]
        a[:, i] = np.column_stack([abduction, mcp, pip, dip])
    palm = _smooth_noise(rng, t, (6,), f_lo=0.08, f_hi=0.25)
    near, far = opts.distance_range_ratio or (2.0 / 3.0, 14.0 / 9.0)
    tilt_hi = _or(opts.tilt_deg, 35.0)
    path = _PalmPath(
        depth_mm=distance_mm * np.exp(_in_range(palm[:, 0], np.log(near), np.log(far))),
        aim_rad=np.radians(np.column_stack([9.0 * palm[:, 1], -3.0 + 5.0 * palm[:, 2]])),
        back_rad=np.radians(_in_range(palm[:, 3], min(5.0, tilt_hi), tilt_hi)),
        yaw_rad=np.radians(28.0 * palm[:, 4]),
        roll_rad=np.radians(25.0 * palm[:, 5]),
    )
    return a, path.poses(glove)


# --------------------------------------------------------------------------- the bench's


def _keyed(
    u: np.ndarray, values: np.ndarray | list[Any], knots: np.ndarray | None = None
) -> np.ndarray:
    """Keyframes ``values`` (K, ...) at normalised times ``knots`` (K,) (default: evenly
    spaced over [0, 1]) joined by half cosines: smooth, zero velocity at every key."""
    v = np.asarray(values, dtype=np.float64)
    k_t = np.linspace(0.0, 1.0, len(v)) if knots is None else np.asarray(knots, np.float64)
    k = np.clip(np.searchsorted(k_t, u, side="right") - 1, 0, len(k_t) - 2)
    e = _ease((u - k_t[k]) / (k_t[k + 1] - k_t[k]))
    e = e.reshape(e.shape + (1,) * (v.ndim - 1))
    return v[k] + (v[k + 1] - v[k]) * e


#: The curl's keyframes (normalised times; finger curl 0–1; thumb degrees in chain order;
#: the turn of the hand, degrees, little-finger side away; its tilt, degrees).
_CURL_KNOTS = np.array([0.0, 0.3, 0.45, 0.6, 0.75, 0.88, 1.0])
_CURL_FINGERS = np.array([0.0, 0.9, 1.0, 0.9, 1.0, 0.9, 0.6])
_CURL_THUMB_DEG = np.array(
    [
        [35.0, 10.0, 8.0, 8.0],
        [25.0, 15.0, 35.0, 45.0],
        [20.0, 20.0, 60.0, 80.0],
        [0.0, 40.0, 60.0, 80.0],
        [20.0, 40.0, 60.0, 40.0],
        [20.0, 20.0, 60.0, 80.0],
        [25.0, 15.0, 40.0, 50.0],
    ]
)
_CURL_TURN_DEG = np.array([15.0, 35.0, 40.0, 30.0, 20.0, 35.0, 25.0])
_CURL_TILT_DEG = np.array([20.0, 20.0, 20.0, 12.0, 20.0, 10.0, 15.0])
#: A curled finger at full curl (degrees, chain order): a fist, tighter at the MCP than the
#: coupling would put it.
_CURLED_DEG = np.array([0.0, 70.0, 100.0, 70.0])


def _curl_motion(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """Fingers curl in a wave (little first), the thumb wraps over them and slides along
    them, the hand turns: caps hidden by other digits (module docstring)."""
    n = len(t)
    u = t / t[-1]
    a = np.zeros((n, 5, 4))
    leads = 0.03 * np.arange(4)[::-1] + rng.uniform(0.0, 0.01, 4)
    for i, lead in zip(range(1, 5), leads, strict=True):
        curl = _keyed(np.clip(u - lead, 0.0, 1.0), _CURL_FINGERS, _CURL_KNOTS)
        a[:, i] = curl[:, None] * np.radians(_CURLED_DEG)
    thumb = _CURL_THUMB_DEG + rng.uniform(-4.0, 4.0, _CURL_THUMB_DEG.shape)
    a[:, 0] = np.radians(_keyed(u, thumb, _CURL_KNOTS))
    tilt = _CURL_TILT_DEG + rng.uniform(-3.0, 3.0, len(_CURL_KNOTS))
    if opts.tilt_deg is not None:
        tilt = tilt - tilt.max() + opts.tilt_deg
    turn = _CURL_TURN_DEG + rng.uniform(-4.0, 4.0, len(_CURL_KNOTS))
    path = _tilted_path(
        t,
        distance_mm,
        rng,
        back_deg=_keyed(u, tilt, _CURL_KNOTS),
        sway_deg=3.0,
        depth_ratio=opts.distance_range_ratio,
    )
    # Turning the little-finger side away is a negative yaw for a right hand (the palm's x
    # points to the thumb) and a positive one for a left hand.
    side = handedness_sign(glove.handedness)
    path = replace(path, yaw_rad=path.yaw_rad + side * np.radians(_keyed(u, turn, _CURL_KNOTS)))
    return a, path.poses(glove)


def _still_hand(
    glove: GloveProfile, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, tuple[float, float, float, float, float]]:
    """One relaxed hand pose (5, 4) rad and its palm's (aim u, aim v, tilt, turn, roll),
    degrees, drawn from ``rng``."""
    a = np.zeros((5, 4))
    for i, digit in enumerate(glove.hand.digits[1:], start=1):
        a[i] = digit.coupled_angles(np.radians([rng.uniform(10.0, 25.0)]))[0]
    a[0] = np.radians([35.0, 10.0, 8.0, 8.0]) + np.radians(rng.uniform(-3.0, 3.0, 4))
    tilt = _or(opts.tilt_deg, 20.0 + rng.uniform(-3.0, 3.0))
    palm = (
        rng.uniform(-2.0, 2.0),
        -3.0 + rng.uniform(-1.5, 1.5),
        tilt,
        rng.uniform(-8.0, 8.0),
        rng.uniform(-8.0, 8.0),
    )
    return a, palm


def _held(n: int, distance_mm: float, palm: tuple[float, float, float, float, float]) -> _PalmPath:
    aim_u, aim_v, tilt, turn, roll = palm
    return _PalmPath(
        depth_mm=np.full(n, distance_mm),
        aim_rad=np.radians(np.tile([aim_u, aim_v], (n, 1))),
        back_rad=np.radians(np.full(n, tilt)),
        yaw_rad=np.radians(np.full(n, turn)),
        roll_rad=np.radians(np.full(n, roll)),
    )


def _still(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """Palm and fingers fixed for the whole motion."""
    a, palm = _still_hand(glove, rng, opts)
    n = len(t)
    return np.tile(a, (n, 1, 1)), _held(n, distance_mm, palm).poses(glove)


def _sweep(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """The still hand translated round a circle facing the camera at SWEEP_SPEED_MM_S."""
    a, palm = _still_hand(glove, rng, opts)
    n = len(t)
    T = _held(n, distance_mm, palm).poses(glove)
    phase = rng.uniform(0.0, 2.0 * np.pi) + t * (SWEEP_SPEED_MM_S / SWEEP_RADIUS_MM)
    # The circle's centre is the held pose: it starts a radius away from it.
    T[:, 0, 3] += SWEEP_RADIUS_MM * np.cos(phase)
    T[:, 1, 3] += SWEEP_RADIUS_MM * np.sin(phase)
    return np.tile(a, (n, 1, 1)), T


#: The calibration's hand shapes, held in turn: the fingers' PIP (degrees), how far they
#: spread (0 together … 1 spread), the thumb's CM radial and MP (degrees) and the palm's tilt
#: back (degrees). Twelve flexion levels from open to a fist, spread and together in turn;
#: the thumb visits its own grid of positions independently of the fingers (each held shape
#: is one point on each digit's coupled-tip surface: the fit needs many distinct points).
_CALIB_SHAPES = np.array(
    [
        # PIP, spread, thumb CM radial, thumb MP, tilt
        [3.0, 0.0, 35.0, 5.0, 25.0],  # 1 open, together, thumb out
        [3.0, 1.0, 55.0, 20.0, 25.0],  # 2 spread
        [10.0, 1.0, 45.0, 35.0, 26.0],  # 3 spread, a little bent
        [18.0, 0.0, 20.0, 45.0, 27.0],  # 4 together, thumb across the palm
        [26.0, 1.0, 30.0, 55.0, 28.0],  # 5 spread, thumb bent across
        [34.0, 0.0, 50.0, 45.0, 29.0],  # 6 together
        [42.0, 0.7, 40.0, 10.0, 30.0],  # 7 half spread
        [50.0, 0.0, 25.0, 25.0, 31.0],  # 8 together, half closed
        [58.0, 0.5, 55.0, 35.0, 32.0],  # 9 a little spread
        [66.0, 0.0, 45.0, 55.0, 33.0],  # 10 together
        [74.0, 0.0, 55.0, 0.0, 34.0],  # 11 nearly a fist, thumb straight out
        [84.0, 0.0, 50.0, 30.0, 35.0],  # 12 a fist, the thumb out of the fingers' way
    ]
)
#: Seconds a shape is held and a move from one to the next takes, as the motion's own
#: duration spans them (``n_frames / fps`` of about 19 s spreads them as written).
_CALIB_HOLD_S, _CALIB_MOVE_S = 1.0, 0.6
#: Each finger's abduction when spread (degrees, toward the thumb).
_CALIB_SPREAD_DEG = {"index": 15.0, "middle": 3.0, "ring": -10.0, "little": -17.0}
#: Rocking while held: turns about the palm's long axis (±deg), in the image plane (±deg)
#: and of tilt (±deg), and how many cycles of each per shape.
_CALIB_ROCK_DEG = (10.0, 4.0, 3.0)
_CALIB_ROCK_CYCLES = (1.0, 0.6, 0.75)


def _calibration(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator, opts: _Options
) -> tuple[np.ndarray, np.ndarray]:
    """Shapes held in turn while the palm rocks (module docstring)."""
    n = len(t)
    u = t / t[-1]
    k = len(_CALIB_SHAPES)
    spans = np.r_[np.tile([_CALIB_HOLD_S, _CALIB_MOVE_S], k - 1), _CALIB_HOLD_S]
    knots = np.r_[0.0, np.cumsum(spans)] / spans.sum()
    keys = np.repeat(_CALIB_SHAPES, 2, axis=0)
    keys[:, [0, 2, 3]] += np.repeat(rng.uniform(-2.0, 2.0, (k, 3)), 2, axis=0)
    keys[:, [0, 3]] = np.clip(keys[:, [0, 3]], 0.0, None)
    v = _keyed(u, keys, knots)
    a = np.zeros((n, 5, 4))
    pip = np.radians(v[:, 0])
    for i, digit in enumerate(glove.hand.digits[1:], start=1):
        a[:, i] = digit.coupled_angles(pip, np.radians(_CALIB_SPREAD_DEG[digit.name]) * v[:, 1])
    a[:, 0] = glove.hand.digits[0].coupled_angles(np.radians(v[:, 3]), np.radians(v[:, 2]))
    tilt = v[:, 4]
    if opts.tilt_deg is not None:
        tilt = tilt - tilt.max() + opts.tilt_deg
    phase = rng.uniform(0.0, 2.0 * np.pi, 3)
    sway = _smooth_noise(rng, t, (3,), f_lo=0.1, f_hi=0.3)
    lo, hi = opts.distance_range_ratio or _SWAY_DEPTH_RATIO
    yaw, roll, rock = _CALIB_ROCK_DEG
    c_yaw, c_roll, c_tilt = (k * c for c in _CALIB_ROCK_CYCLES)
    path = _PalmPath(
        depth_mm=distance_mm * _in_range(sway[:, 0], lo, hi),
        aim_rad=np.radians(np.column_stack([2.0 * sway[:, 1], -3.0 + 1.5 * sway[:, 2]])),
        back_rad=np.radians(
            np.clip(tilt + rock * np.sin(2.0 * np.pi * c_tilt * u + phase[2]), 0.0, 80.0)
        ),
        yaw_rad=np.radians(yaw * np.sin(2.0 * np.pi * c_yaw * u + phase[0])),
        roll_rad=np.radians(roll * np.sin(2.0 * np.pi * c_roll * u + phase[1])),
    )
    return a, path.poses(glove)


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


_SCRIPTS: dict[
    MotionName,
    Callable[
        [GloveProfile, np.ndarray, float, np.random.Generator, _Options],
        tuple[np.ndarray, np.ndarray],
    ],
] = {
    MotionName.FIST: _fist,
    MotionName.SCISSORS: _scissors,
    MotionName.OPEN: _open,
    MotionName.FREE: _free,
    MotionName.CURL: _curl_motion,
    MotionName.STILL: _still,
    MotionName.SWEEP: _sweep,
    MotionName.CALIBRATION: _calibration,
}
