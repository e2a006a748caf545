"""Real recorded hand motion replayed on the glove: joint angles from ManipNet and
fingertip trajectories from hand_embodiment, mapped onto our hand model.

Nothing here was recorded by this project. The recordings live in ``../shared/data/mocap``
beside the repository (or ``$IMAGEGLOVE_SHARED_DATA/mocap``) and are never copied into it;
:func:`mocap_motions` returns ``[]`` when they are absent. Each recording becomes a
:class:`MocapMotion`: the recorded fingers, resampled to the frame rate, clipped to the
glove's joint limits, on a palm held in front of the camera (``motions._tilted_path``; the
recordings' own wrist motion would turn the marker away from the camera).

ManipNet (``manipnet/*.bvh``, Zhang et al. 2021, CC BY-NC 4.0)
-------------------------------------------------------------
BVH, 120 Hz, a right hand. Every joint has the three channels ``Yrotation Xrotation
Zrotation`` (the local rotation is ``Ry·Rx·Rz``, applied in the declared order), offsets in
decimetres (only directions are used: our glove has its own link lengths). What the data
shows:

- **Hinge channel.** In every PIP, DIP, thumb CMC, MP and IP joint the Y and X channels
  are constant (s.d. at most 0.5° over both files); only Z moves (s.d. 8–23°). Z is the
  hinge and ``Ry·Rx`` only orients its axis. The angles are measured geometrically all
  the same: the signed angle between the two bones about the hinge axis (the joint's z
  after its Y and X channels), 0 for a straight joint. That comes out as Z plus a constant
  (s.d. of the difference at most 0.5°): DIP = Z, thumb IP = Z − 0.8°, thumb MP = Z − 36°,
  and PIP = Z + 45°, 42°, 36°, 56° (index to little), about the Y channel (42°, 39°, 31°,
  49°): the PIPs' X ≈ −84…−88° is close to the YXZ gimbal lock, where Y and Z turn about
  nearly the same axis. End sites have zero length, so the distal phalanx continues its
  parent bone's direction.
- **Finger MCPs** turn on all three channels, Y and Z near ±180° (the finger's frame is
  flipped about the bone). Read geometrically (below), MCP flexion is −(Y − 180°)
  (r = −1.00 for every finger in both files) and abduction follows Z − 180° (r = 0.96–1.00
  for the index and middle).
- **Hand frame.** In the wrist frame the finger bases lie along −x; the palmar normal is the
  normal of the plane through the wrist and the four MCPs, signed so that the fingers curl
  toward it (it is −z: the middle phalanges point 0.72–0.86 along −z on average). The
  radial axis is the mean PIP hinge axis in that plane, signed toward the index MCP; it is
  17–20° off +y, the fingers' flexion axes (and so the fingers) turned ulnar of the wrist's
  −x by that much. The file's coordinates are left-handed (Unity's): the determinant of
  (radial, distal, palmar) is −1. Reading the components by name mirrors the hand into our
  right-handed palm frame.
- **Signs.** Flexion is positive where the bend moves the child bone toward the palm (for the
  thumb: toward our model's thumb flexion direction); abduction positive toward the thumb.

The 20 angles (chain order of docs/conventions.md):

================  ===========================================================================
ours              from the recording
================  ===========================================================================
MCP abduction     in-plane angle of the finger's flexion plane (⟂ its PIP hinge axis) from the
                  hand's distal axis, radial positive
MCP flexion       elevation of the proximal phalanx out of the palm plane, within that plane
PIP, DIP          the ``*_PIP_FE``, ``*_DIP_FE`` hinges, as above
CM radial,        the thumb metacarpal's direction (after ``THUMB_CMC_FE`` and ``THUMB_CMC_AA``)
CM palmar         in our thumb's base frame: its azimuth about ``z_base`` is CM radial, its
                  elevation toward ``z_base`` CM palmar. ``CMC_FE``'s axis is 29° out of the
                  palm plane and swings the metacarpal across the palm; ``CMC_AA``'s is 12° out
                  of it and swings the metacarpal out of the palm. CM palmar follows −AA
                  (r = −0.82, −0.92 in cup1, mug1); CM radial both (FE r = −0.82, −0.50; AA
                  r = −0.74, −0.89), since our thumb's ``z_base`` is oblique
MP, IP            the ``THUMB_MCP_FE``, ``THUMB_IP_FE`` hinges
================  ===========================================================================

Where the recording leaves our limits (thesis table 3.2; frames of cup1, mug1 clipped):
the thumb's CM radial goes to −19° and −25° (79 %, 62 %) and its MP hyperextends to −15°
(43 %, 49 %): the recorded thumb sits just inside our model's zero. The finger MCPs
hyperextend to −17…−26° (16–54 %; a hard floor in the source, its 1st and 5th percentiles
within a degree). DIPs dip a few degrees below 0 and reach 87–89°, past our 80° (up to 51
%); the middle, ring and little PIPs reach 101–113° in cup1. The real motion breaks the
DIP/PIP coupling (where PIP > 20°, DIP/PIP spans 0.1–1.4 from the 10th to the 90th
percentile in cup1; the glove's coupling holds it at 2/3) and is kept: that is the point.

hand_embodiment (``hand_embodiment/recording.tsv``, A. Fabisch, DFKI, BSD-3-Clause)
-----------------------------------------------------------------------------------
A Qualisys export, 100 Hz, mm: header lines, then a ``Frame Time <marker> X …`` line; lost
markers are blank or ``nan`` (here the thumb tip for 4.9 s in gaps up to 0.49 s, the ring and
middle tips for under 1 s). Markers, all on the back of a right-hand glove: ``hand_top``,
``hand_left``, ``hand_right`` on the back of the hand, and per digit ``*_tip`` (on the nail)
and ``*_middle`` (on the proximal phalanx: the index's stays 60–64 mm from its tip while the
tip–middle segment turns through 60° against the back of the hand).

- **Hand frame.** Origin midway between ``hand_left`` and ``hand_right``; distal toward
  ``hand_top``; ulnar toward ``hand_right`` (the thumb lies on the other side); palmar
  = distal × ulnar (fingertips move that way when they close). A left glove gets the mirror
  image.
- **Alignment.** The open hand is the 1 % of frames in which the four fingertips rise
  highest above the palm (the straightest fingers). A similarity (Umeyama: scale, rotation,
  offset) takes their median tip markers onto the model's tip markers in its open pose
  (``motions._open_angles``): scale 0.86 for the default 185 mm hand, a 24° turn mostly
  about the distal axis (the marker plate sits tilted on the back of the hand: the
  fingertips of the open hand fall 36 mm, index to little, below its plane). The thumb is
  left out (it opposes the fingers in the open frames); where its CM joint sits relative to
  the fingers is what the model knows least, so its recorded path is then shifted by the
  mean of what the model thumb cannot reach (28 mm, mostly palmar). A tip marker is
  modelled ``radius_mm + 7 mm`` dorsal of the cap centre (``tip``), along the distal link's
  dorsal normal (hand_embodiment's marker stand-off is 7 mm).
- **Joint angles.** Per frame and digit, a damped least-squares fit of the four joints
  (inside their limits) to the tip marker, with a weak pull (0.5 mm per radian) toward the
  glove's coupling and toward the centre of the abduction range, which only
  chooses among the poses that reach the marker; then twice again, each frame pulled toward
  its neighbours' mean pose (10 mm per radian, σ = 3 frames), because a fingertip is reached
  by an MCP-bent or a PIP-bent finger and independent fits jump between them.
  ``tip_residual_mm`` is what is left: well under a millimetre typically, a few where the
  model's digit cannot reach the recorded tip.
- **Held-out check.** The ``*_middle`` markers are not fitted: each is fixed rigidly to its
  proximal phalanx where the open hand's fit put it, then predicted from the fitted angles;
  ``middle_residual_mm`` is the distance to where it was recorded: millimetres typically,
  centimetres at the worst, growing with the finger's fitted PIP. A
  fingertip alone cannot say how a finger shares its flexion between MCP and PIP; the fit's
  pull toward the thesis coupling puts it in the PIP where this recording has it in the MCP.

The recorded positions are low-pass filtered (Gaussian, σ = 0.4 output frames) and
resampled to the output rate before either mapping; lost samples are bridged linearly and
their residuals are NaN.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imageglove.errors import InputError
from imageglove.geometry import apply_transform, rotate, unit
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS, DigitModel
from imageglove.synth.motions import (
    Motion,
    _open_angles,
    _rotation,
    _tilted_path,
)

#: Palm tilt (fingertips away from the camera) and sway of the replayed motions, degrees:
#: between the open hand's 8° and the fist's 35°, so the camera sees the marker under
#: half-closed fingers.
PALM_BACK_DEG = 25.0
PALM_SWAY_DEG = 6.0

#: Width of the anti-aliasing filter, output frame intervals (Gaussian σ).
RESAMPLE_SIGMA_FRAMES = 0.4

#: hand_embodiment: marker centre above the glove's surface (its ``VERTEX_OFFSET``), mm.
MARKER_STANDOFF_MM = 7.0
#: Fraction of the recording taken as the open hand for the alignment.
OPEN_HAND_FRACTION = 0.01
#: Pull of the least-squares fit toward the coupling and toward mid-range abduction, mm of
#: tip distance per radian.
COUPLING_PULL_MM_PER_RAD = 0.5
ABDUCTION_PULL_MM_PER_RAD = 0.5
#: The fit's second and third passes pull each frame toward its neighbours' mean pose
#: (Gaussian, σ = ``SMOOTHING_SIGMA_FRAMES``), mm per radian: a fingertip is reached by an
#: MCP-bent or by a PIP-bent finger, and frame-by-frame fits jump between the two.
SMOOTHING_PULL_MM_PER_RAD = 10.0
SMOOTHING_SIGMA_FRAMES = 3.0

_FINGERS_BVH = ("INDEX", "MIDDLE", "RING", "PINKY")
_THUMB_BVH = ("THUMB_CMC_FE", "THUMB_CMC_AA", "THUMB_MCP_FE", "THUMB_IP_FE")
_HAND_MARKERS = ("hand_top", "hand_left", "hand_right")


# --------------------------------------------------------------------------- the data folder


def shared_mocap_dir() -> Path | None:
    """``$IMAGEGLOVE_SHARED_DATA/mocap``, else ``../shared/data/mocap`` beside the repository,
    if it exists."""
    env = os.environ.get("IMAGEGLOVE_SHARED_DATA")
    candidates = [Path(env) / "mocap"] if env else []
    candidates.append(Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "mocap")
    for c in candidates:
        if c.is_dir():
            return c.resolve()
    return None


# --------------------------------------------------------------------------- the motion


@dataclass(frozen=True)
class MocapMotion(Motion):
    """A :class:`Motion` replayed from a recording, with what the conversion measured.

    Parameters
    ----------
    name : ``"mocap:<source>"``, e.g. ``"mocap:manipnet-cup1"`` (not a ``MotionName``)
    timestamps_s, T_camera_palm, angles_rad : as in :class:`Motion` (angles clipped)
    clipped_fraction : (5, 4) float64 in [0, 1]; per joint, the fraction of frames held at
        one of the glove's limits: ManipNet, the recorded angle lay beyond it and was
        clipped; hand_embodiment, the fit pressed against it
    tip_residual_mm : (N, 5) float64, mm, or None; hand_embodiment: distance from each
        fitted tip marker to the recorded one (NaN where the marker was lost)
    middle_residual_mm : (N, 5) float64, mm, or None; hand_embodiment: the held-out
        ``*_middle`` markers' distance from where the fitted angles put them
    source : the file it came from
    """

    clipped_fraction: np.ndarray = field(default_factory=lambda: np.zeros((5, 4)))
    tip_residual_mm: np.ndarray | None = None
    middle_residual_mm: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.startswith("mocap:")):
            raise InputError(f"MocapMotion: name must start with 'mocap:', got {self.name!r}")
        super().__post_init__()
        clip = np.asarray(self.clipped_fraction, dtype=np.float64)
        if clip.shape != (5, 4):
            raise InputError(f"MocapMotion: clipped_fraction must be (5, 4), got {clip.shape}")
        clip.setflags(write=False)
        object.__setattr__(self, "clipped_fraction", clip)
        for key in ("tip_residual_mm", "middle_residual_mm"):
            value = getattr(self, key)
            if value is None:
                continue
            r = np.asarray(value, dtype=np.float64)
            if r.shape != (len(self), 5):
                raise InputError(f"MocapMotion: {key} must be (N, 5), got {r.shape}")
            r.setflags(write=False)
            object.__setattr__(self, key, r)


# --------------------------------------------------------------------------- BVH files


@dataclass(frozen=True)
class BVHJoint:
    """One joint of a BVH hierarchy.

    ``offset`` (3,) in the file's unit, in the parent's frame; ``channels`` as declared
    (e.g. ``("Yrotation", "Xrotation", "Zrotation")``); ``first_channel`` its first column
    in the motion table; ``end_offset`` (3,) of an End Site child, or None.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    first_channel: int
    end_offset: np.ndarray | None = None


@dataclass(frozen=True)
class BVH:
    """A parsed BVH file: ``joints`` in file order (parents first), ``frame_time_s`` and
    ``motion`` (F, C) float64, one column per declared channel, degrees for rotations."""

    joints: tuple[BVHJoint, ...]
    frame_time_s: float
    motion: np.ndarray

    def __len__(self) -> int:
        return self.motion.shape[0]

    def index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise InputError(
            f"BVH: no joint named {name!r}; joints are {', '.join(j.name for j in self.joints)}"
        )

    def joint(self, name: str) -> BVHJoint:
        return self.joints[self.index(name)]

    def channel_values(self, name: str) -> np.ndarray:
        """(F, n) the joint's channels, in declared order."""
        j = self.joint(name)
        return self.motion[:, j.first_channel : j.first_channel + len(j.channels)]


_CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


def parse_bvh(text: str, where: str = "BVH") -> BVH:
    """Parse BVH text (HIERARCHY then MOTION).

    Raises
    ------
    InputError
        A malformed file; the message names ``where`` and the line.
    """
    lines = text.splitlines()
    tokens: list[tuple[str, int]] = [
        (tok, n + 1) for n, line in enumerate(lines) for tok in line.split()
    ]
    pos = 0

    def fail(message: str, line: int) -> InputError:
        return InputError(f"{where}, line {line}: {message}")

    def take(expected: str | None = None) -> tuple[str, int]:
        nonlocal pos
        if pos >= len(tokens):
            raise fail(f"unexpected end of file (expected {expected or 'more'})", len(lines))
        tok, line = tokens[pos]
        if expected is not None and tok.upper() != expected.upper():
            raise fail(f"expected {expected!r}, found {tok!r}", line)
        pos += 1
        return tok, line

    def numbers(n: int) -> np.ndarray:
        vals = []
        for _ in range(n):
            tok, line = take()
            try:
                vals.append(float(tok))
            except ValueError:
                raise fail(f"expected a number, found {tok!r}", line) from None
        return np.array(vals)

    take("HIERARCHY")
    # each joint's place is taken when its block opens (parents first, as in the file) and
    # filled when it closes
    joints: list[BVHJoint | None] = []
    n_channels = 0

    def joint_block(name: str, parent: int) -> None:
        nonlocal n_channels
        take("{")
        me = len(joints)
        joints.append(None)
        offset: np.ndarray | None = None
        channels: tuple[str, ...] = ()
        first = n_channels
        end: np.ndarray | None = None
        while True:
            tok, line = take()
            key = tok.upper()
            if key == "OFFSET":
                offset = numbers(3)
            elif key == "CHANNELS":
                count_tok, count_line = take()
                if not count_tok.isdigit():
                    raise fail(f"expected a channel count, found {count_tok!r}", count_line)
                chans = tuple(take()[0] for _ in range(int(count_tok)))
                bad = [c for c in chans if c not in _CHANNEL_NAMES]
                if bad:
                    raise fail(f"unknown channel {bad[0]!r} in joint {name!r}", line)
                channels = chans
                first = n_channels
                n_channels += len(chans)
            elif key == "JOINT":
                child, _ = take()
                joint_block(child, me)
            elif key == "END":
                take("Site")
                take("{")
                take("OFFSET")
                end = numbers(3)
                take("}")
            elif key == "}":
                break
            else:
                raise fail(f"unexpected {tok!r} in joint {name!r}", line)
        if offset is None:
            raise fail(f"joint {name!r} has no OFFSET", line)
        joints[me] = BVHJoint(name, parent, offset, channels, first, end)

    take("ROOT")
    root, _ = take()
    joint_block(root, -1)
    tok, line = take("MOTION")
    take("Frames:")
    count_tok, count_line = take()
    if not count_tok.isdigit():
        raise fail(f"expected a frame count, found {count_tok!r}", count_line)
    n_frames = int(count_tok)
    take("Frame")
    take("Time:")
    frame_time = float(numbers(1)[0])
    if not (frame_time > 0 and np.isfinite(frame_time)):
        raise fail(f"frame time must be positive, got {frame_time}", line)
    rest = [t for t, _ in tokens[pos:]]
    if len(rest) != n_frames * n_channels:
        raise InputError(
            f"{where}: MOTION declares {n_frames} frames of {n_channels} "
            f"channels ({n_frames * n_channels} values) but holds {len(rest)}"
        )
    try:
        motion = np.array(rest, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        raise InputError(f"{where}: MOTION holds a value that is not a number") from None
    return BVH(
        joints=tuple(j for j in joints if j is not None),  # every block closed
        frame_time_s=frame_time,
        motion=motion,
    )


def read_bvh(path: str | Path) -> BVH:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the BVH file ({exc})") from None
    return parse_bvh(text, where=str(p))


def _channel_rotations(bvh: BVH, joint: BVHJoint) -> list[tuple[str, np.ndarray]]:
    """Each rotation channel of a joint: its axis letter and (F, 3, 3) rotation."""
    out = []
    for k, ch in enumerate(joint.channels):
        if ch.endswith("rotation"):
            angle = np.radians(bvh.motion[:, joint.first_channel + k])
            out.append((ch[0].lower(), _rotation(ch[0].lower(), angle)))
    return out


def local_rotation(bvh: BVH, name: str) -> np.ndarray:
    """(F, 3, 3) the joint's rotation in its parent's frame: its rotation channels composed
    in the declared order (``Yrotation Xrotation Zrotation`` is ``Ry·Rx·Rz``)."""
    R = np.tile(np.eye(3), (len(bvh), 1, 1))
    for _, Rc in _channel_rotations(bvh, bvh.joint(name)):
        R = R @ Rc
    return R


def hinge_channel(bvh: BVH, name: str) -> str:
    """The rotation channel that moves most (largest circular spread) over the recording."""
    joint = bvh.joint(name)
    best, spread = "", -1.0
    for k, ch in enumerate(joint.channels):
        if ch.endswith("rotation"):
            a = np.radians(bvh.motion[:, joint.first_channel + k])
            s = 1.0 - float(np.hypot(np.cos(a).mean(), np.sin(a).mean()))
            if s > spread:
                best, spread = ch, s
    return best


def _hinge_axis(bvh: BVH, name: str) -> np.ndarray:
    """(F, 3) the hinge channel's axis in the parent's frame: the channels before it turn it,
    its own rotation leaves it where it is."""
    hinge = hinge_channel(bvh, name)
    R = np.tile(np.eye(3), (len(bvh), 1, 1))
    for axis, Rc in _channel_rotations(bvh, bvh.joint(name)):
        R = R @ Rc
        if axis == hinge[0].lower():
            break
    return R[:, :, "xyz".index(hinge[0].lower())]


# --------------------------------------------------------------------------- ManipNet angles


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _hinge_angle(parent_bone: np.ndarray, child_bone: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(F,) signed angle (radians, right-handed about ``axis``) from one bone to the next,
    both projected onto the plane perpendicular to the axis; all (F, 3) in one frame."""
    a = parent_bone - _dot(parent_bone, axis)[:, None] * axis
    b = child_bone - _dot(child_bone, axis)[:, None] * axis
    return np.arctan2(_dot(np.cross(a, b), axis), _dot(a, b))


@dataclass(frozen=True)
class _ManipnetHandFrame:
    """The hand's axes in the BVH wrist frame (unit vectors)."""

    radial: np.ndarray
    distal: np.ndarray
    palmar: np.ndarray

    def to_palm(self, v: np.ndarray, radial_sign: float) -> np.ndarray:
        """(F, 3) wrist-frame directions → our palm frame (x radial for a right hand)."""
        return np.stack(
            [radial_sign * (v @ self.radial), v @ self.distal, v @ self.palmar], axis=-1
        )


def _child_direction(bvh: BVH, name: str) -> np.ndarray:
    """(3,) the unit direction of a joint's bone in its own frame: toward its child joint,
    or its End Site; a zero-length end continues its parent bone's direction."""
    i = bvh.index(name)
    j = bvh.joints[i]
    for child in bvh.joints:
        if child.parent == i:
            return unit(child.offset)
    if j.end_offset is not None and np.linalg.norm(j.end_offset) > 1e-9:
        return unit(j.end_offset)
    return unit(j.offset)


def manipnet_angles(bvh: BVH, glove: GloveProfile) -> np.ndarray:
    """The recording's joint angles on our hand model (module docstring), not clipped.

    Returns
    -------
    (F, 5, 4) float64, radians; anatomical, ``DIGITS`` × chain order

    Raises
    ------
    InputError
        A joint ManipNet's right hand has is missing.
    """
    needed = (
        "WRIST",
        *_THUMB_BVH,
        *(f"{f}_{j}" for f in _FINGERS_BVH for j in ("MCP", "PIP_FE", "DIP_FE")),
    )
    names = {j.name for j in bvh.joints}
    missing = [n for n in needed if n not in names]
    if missing:
        raise InputError(f"BVH: not a ManipNet hand; missing joints {', '.join(missing)}")
    R = {n: local_rotation(bvh, n) for n in needed if n != "WRIST"}
    bone = {n: _child_direction(bvh, n) for n in needed}
    mcp = np.array([bvh.joint(f"{f}_MCP").offset for f in _FINGERS_BVH])

    # The palm plane through the wrist and the MCPs; palmar is where the fingers curl.
    pts = np.vstack([np.zeros(3), mcp])
    palmar = np.linalg.svd(pts - pts.mean(axis=0))[2][2]
    middle_phalanges = [
        rotate(R[f"{f}_MCP"] @ R[f"{f}_PIP_FE"], bone[f"{f}_PIP_FE"]) for f in _FINGERS_BVH
    ]
    if np.mean([m @ palmar for m in middle_phalanges]) < 0:
        palmar = -palmar
    pip_axes = np.concatenate(
        [rotate(R[f"{f}_MCP"], _hinge_axis(bvh, f"{f}_PIP_FE")) for f in _FINGERS_BVH]
    )
    radial = pip_axes.mean(axis=0)
    radial = unit(radial - (radial @ palmar) * palmar)
    if radial @ (mcp[0] - mcp[-1]) < 0:
        radial = -radial
    distal = np.cross(palmar, radial)
    if distal @ mcp[1] < 0:
        distal = -distal
    hand = _ManipnetHandFrame(radial, distal, palmar)
    radial_sign = 1.0 if glove.handedness == "right" else -1.0

    def flexion(
        parent_R: np.ndarray, name: str, parent_bone: np.ndarray, toward: np.ndarray
    ) -> np.ndarray:
        """A hinge's flexion, positive when it bends the child toward ``toward`` (wrist
        frame); ``parent_R`` (F, 3, 3) the parent's frame in the wrist frame."""
        axis = _hinge_axis(bvh, name)
        a = np.broadcast_to(parent_bone, axis.shape)
        angle = _hinge_angle(a, rotate(R[name], bone[name]), axis)
        bend = rotate(parent_R, np.cross(axis, a)) @ toward
        return angle if bend.sum() >= 0 else -angle

    n = len(bvh)
    out = np.zeros((n, 5, 4))
    for i, f in enumerate(_FINGERS_BVH, start=1):
        R_mcp = R[f"{f}_MCP"]
        lateral = rotate(R_mcp, _hinge_axis(bvh, f"{f}_PIP_FE"))
        lateral = lateral - (lateral @ palmar)[:, None] * palmar
        lateral *= np.sign(lateral @ radial)[:, None]
        along = unit(np.cross(lateral, palmar))
        along *= np.sign(along @ distal)[:, None]
        proximal = rotate(R_mcp, bone[f"{f}_MCP"])
        out[:, i, 0] = np.arctan2(along @ radial, along @ distal)
        out[:, i, 1] = np.arctan2(proximal @ palmar, _dot(proximal, along))
        out[:, i, 2] = flexion(R_mcp, f"{f}_PIP_FE", bone[f"{f}_MCP"], palmar)
        out[:, i, 3] = flexion(R_mcp @ R[f"{f}_PIP_FE"], f"{f}_DIP_FE", bone[f"{f}_PIP_FE"], palmar)

    thumb = glove.hand.digits[0]
    R_base = thumb.T_palm_base[:3, :3]
    # Our thumb's flexion direction (z_base), as a direction in the wrist frame.
    z = R_base[:, 2]
    toward = radial_sign * z[0] * radial + z[1] * distal + z[2] * palmar
    R_cm = R["THUMB_CMC_FE"] @ R["THUMB_CMC_AA"]
    metacarpal = hand.to_palm(rotate(R_cm, bone["THUMB_CMC_AA"]), radial_sign) @ R_base
    out[:, 0, 0] = thumb.abduction_sign * np.arctan2(metacarpal[:, 1], metacarpal[:, 0])
    out[:, 0, 1] = np.arctan2(metacarpal[:, 2], np.hypot(metacarpal[:, 0], metacarpal[:, 1]))
    out[:, 0, 2] = flexion(R_cm, "THUMB_MCP_FE", bone["THUMB_CMC_AA"], toward)
    out[:, 0, 3] = flexion(R_cm @ R["THUMB_MCP_FE"], "THUMB_IP_FE", bone["THUMB_MCP_FE"], toward)
    return out


# --------------------------------------------------------------------------- resampling


def _smooth(values: np.ndarray, sigma: float) -> np.ndarray:
    """(F, ...) low-passed along the first axis: a Gaussian of ``sigma`` samples, the ends
    held (no-op below 0.3 samples)."""
    v = np.asarray(values, dtype=np.float64)
    if sigma <= 0.3:
        return v
    flat = v.reshape(v.shape[0], -1)
    half = int(np.ceil(3.0 * sigma))
    x = np.arange(-half, half + 1)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(flat, ((half, half), (0, 0)), mode="edge")
    out = np.stack(
        [np.convolve(padded[:, c], kernel, mode="valid") for c in range(flat.shape[1])], axis=1
    )
    return out.reshape(v.shape)


def _resample(values: np.ndarray, source_hz: float, fps: float, n_out: int) -> np.ndarray:
    """Low-pass (Gaussian, σ = ``RESAMPLE_SIGMA_FRAMES`` output frames) and resample the
    first axis from ``source_hz`` to ``fps``: sample ``k`` is at ``k / fps`` seconds."""
    v = np.asarray(values, dtype=np.float64)
    flat = _smooth(v.reshape(v.shape[0], -1), RESAMPLE_SIGMA_FRAMES * source_hz / fps)
    t_src = np.arange(v.shape[0]) / source_hz
    t_out = np.arange(n_out) / fps
    out = np.stack([np.interp(t_out, t_src, flat[:, c]) for c in range(flat.shape[1])], axis=1)
    return out.reshape((n_out,) + v.shape[1:])


def _frame_count(n_source: int, source_hz: float, fps: float, max_frames: int | None) -> int:
    if not (fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be positive, got {fps}")
    n = int(np.floor((n_source - 1) / source_hz * fps + 1e-9)) + 1
    if max_frames is not None:
        if int(max_frames) != max_frames or max_frames < 2:
            raise InputError(f"max_frames must be a whole number >= 2, got {max_frames}")
        n = min(n, int(max_frames))
    if n < 2:
        raise InputError("the recording is shorter than two output frames")
    return n


def _clip(angles: np.ndarray, glove: GloveProfile) -> tuple[np.ndarray, np.ndarray]:
    """Angles clipped to the glove's limits, and the fraction of frames clipped per joint."""
    lim = glove.hand.limits_rad()
    clipped = np.clip(angles, lim[..., 0], lim[..., 1])
    return clipped, np.mean(clipped != angles, axis=0)


def _check_distance(distance_mm: float) -> None:
    if not (distance_mm > 0 and np.isfinite(distance_mm)):
        raise InputError(f"distance_mm must be positive, got {distance_mm}")


def _palm_poses(
    glove: GloveProfile, t: np.ndarray, distance_mm: float, rng: np.random.Generator
) -> np.ndarray:
    path = _tilted_path(t, distance_mm, rng, back_deg=PALM_BACK_DEG, sway_deg=PALM_SWAY_DEG)
    return path.poses(glove)


def _default_rng(name: str, rng: np.random.Generator | None) -> np.random.Generator:
    """The caller's generator, or one seeded by the motion's name (stable across runs)."""
    return rng if rng is not None else np.random.default_rng(zlib.crc32(name.encode()))


def _manipnet_name(path: Path) -> str:
    stem = path.stem
    for suffix in ("_rightHand", "_leftHand"):
        stem = stem.removesuffix(suffix)
    return f"mocap:manipnet-{stem}"


def load_manipnet(
    path: str | Path,
    glove: GloveProfile,
    *,
    fps: float = 30.0,
    max_frames: int | None = None,
    distance_mm: float = 450.0,
    rng: np.random.Generator | None = None,
) -> MocapMotion:
    """A ManipNet BVH recording as a motion of the glove (mapping: module docstring).

    Parameters
    ----------
    path : a ``*_rightHand.bvh`` file
    glove : the glove whose model, limits and side the angles are mapped onto
    fps : output frame rate, Hz (the recording is 120 Hz)
    max_frames : at most this many frames from the start (None: the whole recording)
    distance_mm : the marker's distance from the camera
    rng : the palm path's sway; None seeds one from the motion's name

    Returns
    -------
    MocapMotion, named ``"mocap:manipnet-<file stem>"``

    Raises
    ------
    InputError
        An unreadable or malformed file, a BVH that is not a ManipNet hand, bad options.
    """
    _check_distance(distance_mm)
    p = Path(path)
    bvh = read_bvh(p)
    source_hz = 1.0 / bvh.frame_time_s
    n = _frame_count(len(bvh), source_hz, fps, max_frames)
    # The whole recording is mapped (its hand frame comes from all of it), then cut.
    angles = _resample(manipnet_angles(bvh, glove), source_hz, fps, n)
    angles, clipped = _clip(angles, glove)
    name = _manipnet_name(p)
    t = np.arange(n) / fps
    poses = _palm_poses(glove, t, distance_mm, _default_rng(name, rng))
    return MocapMotion(
        name=name,
        timestamps_s=t,
        T_camera_palm=poses,
        angles_rad=angles,
        clipped_fraction=clipped,
        source=str(p),
    )


# --------------------------------------------------------------------------- Qualisys files


@dataclass(frozen=True)
class MarkerRecording:
    """A Qualisys TSV export: ``positions_mm`` (F, M, 3) float64, mm, in the capture
    volume's frame, NaN where a marker was lost; ``marker_names`` (M,); ``frequency_hz``."""

    marker_names: tuple[str, ...]
    frequency_hz: float
    positions_mm: np.ndarray

    def __len__(self) -> int:
        return self.positions_mm.shape[0]

    def marker(self, name: str) -> np.ndarray:
        """(F, 3) mm."""
        try:
            return self.positions_mm[:, self.marker_names.index(name)]
        except ValueError:
            raise InputError(
                f"the recording has no marker {name!r}; it has {', '.join(self.marker_names)}"
            ) from None


def parse_qualisys_tsv(text: str, where: str = "TSV") -> MarkerRecording:
    """Parse a Qualisys 3D TSV export: ``KEY<TAB>value`` header lines (``FREQUENCY``,
    ``MARKER_NAMES``), a ``Frame<TAB>Time<TAB><marker> X …`` line (a trailing tab is
    allowed), then one line per frame; blank or ``nan`` cells are lost markers."""
    lines = text.splitlines()
    header: dict[str, list[str]] = {}
    start = None
    for k, line in enumerate(lines):
        cells = line.rstrip("\r").split("\t")
        if cells[0] == "Frame":
            start = k
            break
        header[cells[0]] = [c for c in cells[1:] if c != ""]
    if start is None or "MARKER_NAMES" not in header or "FREQUENCY" not in header:
        raise InputError(
            f"{where}: not a Qualisys 3D TSV export (needs FREQUENCY, "
            "MARKER_NAMES and a 'Frame' column line)"
        )
    names = tuple(header["MARKER_NAMES"])
    try:
        freq = float(header["FREQUENCY"][0])
    except (IndexError, ValueError):
        raise InputError(f"{where}: FREQUENCY is not a number") from None
    columns = [c for c in lines[start].rstrip("\r").split("\t")]
    while columns and columns[-1] == "":
        columns.pop()
    expected = ["Frame", "Time"] + [f"{m} {a}" for m in names for a in "XYZ"]
    if columns[: len(expected)] != expected:
        raise InputError(
            f"{where}, line {start + 1}: columns do not match MARKER_NAMES "
            "(expected Frame, Time, then '<marker> X/Y/Z' per marker)"
        )
    width = len(expected)
    rows = []
    for k, line in enumerate(lines[start + 1 :], start=start + 2):
        if not line.strip():
            continue
        cells = line.rstrip("\r").split("\t")
        if len(cells) < width:
            cells += [""] * (width - len(cells))
        try:
            rows.append([float(c) if c.strip() else np.nan for c in cells[2:width]])
        except ValueError:
            raise InputError(f"{where}, line {k}: a cell is not a number") from None
    if not rows:
        raise InputError(f"{where}: no frames")
    pos = np.array(rows, dtype=np.float64).reshape(len(rows), len(names), 3)
    return MarkerRecording(names, freq, pos)


def read_qualisys_tsv(path: str | Path) -> MarkerRecording:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the marker recording ({exc})") from None
    return parse_qualisys_tsv(text, where=str(p))


# --------------------------------------------------------------------------- fingertip fit


def _bridge_gaps(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, M, 3) with NaN → linearly bridged over time; and the lost mask (F, M)."""
    lost = np.any(~np.isfinite(x), axis=-1)
    out = x.copy()
    t = np.arange(x.shape[0])
    for m in range(x.shape[1]):
        ok = ~lost[:, m]
        if not ok.any():
            raise InputError(f"marker {m} is lost in every frame")
        if not ok.all():
            for a in range(3):
                out[:, m, a] = np.interp(t, t[ok], x[ok, m, a])
    return out, lost


def _hand_frame_points(
    rec: MarkerRecording, names: Sequence[str], radial_sign: float
) -> np.ndarray:
    """(F, len(names), 3) mm: the markers in the back-of-hand frame, axes like our palm
    frame (x radial for a right hand, y distal, z palmar)."""
    top, left, right = (rec.marker(n) for n in _HAND_MARKERS)
    origin = 0.5 * (left + right)
    distal = unit(top - origin)
    ulnar = right - origin
    ulnar = unit(ulnar - _dot(ulnar, distal)[:, None] * distal)
    palmar = np.cross(distal, ulnar)
    # A right hand's radial side is opposite hand_right; a left glove gets the mirror image.
    R = np.stack([-radial_sign * ulnar, distal, palmar], axis=-1)
    pts = np.stack([rec.marker(n) for n in names], axis=1) - origin[:, None]
    return np.einsum("fji,fmj->fmi", R, pts)


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama's least-squares ``dst ≈ s·R·src + t`` for (K, 3) point sets."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.mean(np.sum(a * a, axis=1)))
    return s, R, mu_d - s * R @ mu_s


def _tip_markers_base(digit: DigitModel, angles: np.ndarray, standoff_mm: float) -> np.ndarray:
    """(N, 3) mm, base frame: a tip marker ``standoff_mm`` dorsal of the cap centre."""
    tip = digit.joint_points_base(angles)[..., 3, :]
    th0 = digit.abduction_sign * angles[..., 0]
    c3 = angles[..., 1] + angles[..., 2] + angles[..., 3]
    dorsal = np.stack([np.sin(c3) * np.cos(th0), np.sin(c3) * np.sin(th0), -np.cos(c3)], axis=-1)
    return tip + standoff_mm * dorsal


def _tip_markers_palm(digit: DigitModel, angles: np.ndarray, standoff_mm: float) -> np.ndarray:
    """(N, 3) mm, palm frame: :func:`_tip_markers_base` moved into the palm frame."""
    T = digit.T_palm_base
    return apply_transform(T, _tip_markers_base(digit, angles, standoff_mm))


def _link_frames(digit: DigitModel, angles: np.ndarray, link: int) -> tuple[np.ndarray, np.ndarray]:
    """The frame of link ``link`` (0: joint 1 → joint 2) in the palm frame: origin (N, 3)
    at its proximal joint and rotation (N, 3, 3) with columns along the link, the flexion
    axis, and its palmar normal."""
    pts = digit.joint_points_palm(angles)
    along = unit(pts[:, link + 1] - pts[:, link])
    th0 = digit.abduction_sign * angles[:, 0]
    axis_base = np.stack([-np.sin(th0), np.cos(th0), np.zeros_like(th0)], axis=-1)
    axis = axis_base @ digit.T_palm_base[:3, :3].T
    return pts[:, link], np.stack([along, axis, np.cross(along, axis)], axis=-1)


@dataclass(frozen=True)
class MiddleMarker:
    """A marker fixed to one link of a digit: ``link`` (0: joint 1 → joint 2), ``offset_mm``
    (3,) in that link's frame (see ``_link_frames``)."""

    link: int
    offset_mm: np.ndarray

    def palm(self, digit: DigitModel, angles: np.ndarray) -> np.ndarray:
        """(N, 3) mm, palm frame."""
        o, R = _link_frames(digit, angles, self.link)
        return o + R @ self.offset_mm


def fit_digit(
    digit: DigitModel,
    goals_palm: np.ndarray,
    *,
    standoff_mm: float,
    reference_rad: np.ndarray | None = None,
    iterations: int = 40,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles that put a digit's tip marker on recorded positions, every frame at once.

    Damped least squares (Levenberg–Marquardt) on the four joints, clipped to their limits,
    with a weak pull toward the glove's coupling and toward the centre of the abduction
    range (``COUPLING_PULL_MM_PER_RAD``, ``ABDUCTION_PULL_MM_PER_RAD``): a fingertip fixes
    three of the four joints, the pulls choose among the poses that reach it.

    Parameters
    ----------
    digit : the digit's model
    goals_palm : (N, 3) mm, palm frame; the tip marker's recorded positions
    standoff_mm : the tip marker's height above the cap centre, dorsal, mm
    reference_rad : (N, 4) radians or None; a pose per frame to start from (instead of
        the coupling's nearest) and to pull toward (``SMOOTHING_PULL_MM_PER_RAD``)

    Returns
    -------
    angles_rad : (N, 4) radians, anatomical, inside the limits
    residual_mm : (N,) distance from the fitted tip marker to its goal, mm
    """
    T = digit.T_palm_base
    goals = np.asarray(goals_palm, dtype=np.float64)
    goals_base = (goals - T[:3, 3]) @ T[:3, :3]
    lo, hi = digit.limits_rad[:, 0], digit.limits_rad[:, 1]
    c = digit.coupling
    abd_mid = 0.5 * (lo[0] + hi[0])
    w_c, w_a = COUPLING_PULL_MM_PER_RAD, ABDUCTION_PULL_MM_PER_RAD
    n = goals.shape[0]

    def tip(a: np.ndarray) -> np.ndarray:
        return apply_transform(T, _tip_markers_base(digit, a, standoff_mm))

    def residuals(a: np.ndarray) -> np.ndarray:
        prior = np.stack(
            [
                w_c * (a[:, 1] - c.flexion1(a[:, 2])),
                w_c * (a[:, 3] - c.flexion3(a[:, 2])),
                w_a * (a[:, 0] - abd_mid),
            ],
            axis=-1,
        )
        parts = [tip(a) - goals, prior]
        if reference_rad is not None:
            parts.append(SMOOTHING_PULL_MM_PER_RAD * (a - reference_rad))
        return np.concatenate(parts, axis=-1)

    # Start from the best pose on the coupling curve, abduction aimed at the goal.
    theta2 = np.linspace(lo[2], hi[2], 41)
    curve = digit.clamp(digit.coupled_angles(theta2, abd_mid))
    m = _tip_markers_base(digit, curve, standoff_mm)
    reach_goal = np.hypot(goals_base[:, 0], goals_base[:, 1])
    reach_curve = np.hypot(m[:, 0], m[:, 1])
    d = np.hypot(reach_goal[:, None] - reach_curve[None], goals_base[:, 2:3] - m[None, :, 2])
    a = curve[np.argmin(d, axis=1)].copy()
    a[:, 0] = np.clip(
        digit.abduction_sign * np.arctan2(goals_base[:, 1], goals_base[:, 0]), lo[0], hi[0]
    )
    if reference_rad is not None:
        reference_rad = np.clip(reference_rad, lo, hi)
        a = reference_rad.copy()

    r = residuals(a)
    cost = np.sum(r * r, axis=1)
    mu = np.full(n, 1e2)
    eps = 1e-6
    for _ in range(iterations):
        J = np.stack([(residuals(a + eps * np.eye(4)[k]) - r) / eps for k in range(4)], axis=-1)
        JtJ = np.einsum("nrk,nrl->nkl", J, J)
        g = np.einsum("nrk,nr->nk", J, r)
        H = JtJ + mu[:, None, None] * np.eye(4)
        step = -np.linalg.solve(H, g[..., None])[..., 0]
        trial = np.clip(a + step, lo, hi)
        r_trial = residuals(trial)
        cost_trial = np.sum(r_trial * r_trial, axis=1)
        better = cost_trial < cost
        a[better], r[better], cost[better] = trial[better], r_trial[better], cost_trial[better]
        mu = np.where(better, mu / 3.0, mu * 4.0).clip(1e-6, 1e8)
    return a, np.linalg.norm(tip(a) - goals, axis=1)


def _thumb_shift(
    thumb: DigitModel, goals_palm: np.ndarray, standoff_mm: float, rounds: int = 5
) -> np.ndarray:
    """(3,) mm, palm frame: the shift of the recorded thumb that puts its tip marker's
    trajectory inside the model thumb's reach, on average.

    The alignment is fitted on the fingers; where the thumb's CM joint sits relative to
    them is what the model knows least (``glove.BASE_RATIOS``), so the thumb's recorded
    path moves by the mean of what the fit could not reach, a few times over.
    """
    shift = np.zeros(3)
    for _ in range(rounds):
        goals = goals_palm + shift
        a, _ = fit_digit(thumb, goals, standoff_mm=standoff_mm, iterations=25)
        shift += np.mean(_tip_markers_palm(thumb, a, standoff_mm) - goals, axis=0)
    return shift


def load_hand_embodiment(
    path: str | Path,
    glove: GloveProfile,
    *,
    fps: float = 30.0,
    max_frames: int | None = None,
    distance_mm: float = 450.0,
    rng: np.random.Generator | None = None,
) -> MocapMotion:
    """The hand_embodiment marker recording as a motion of the glove: fingertip markers
    relative to the back of the hand, fitted with the glove's hand model (module docstring).

    Parameters
    ----------
    path : ``recording.tsv``
    glove : the glove whose model the fingertips are fitted with
    fps : output frame rate, Hz (the recording is 100 Hz)
    max_frames : at most this many frames from the start (None: the whole recording)
    distance_mm : the marker's distance from the camera
    rng : the palm path's sway; None seeds one from the motion's name

    Returns
    -------
    MocapMotion named ``"mocap:hand_embodiment"``, with ``tip_residual_mm`` and the held-out
    ``middle_residual_mm``

    Raises
    ------
    InputError
        An unreadable or malformed file, missing markers, bad options.
    """
    _check_distance(distance_mm)
    p = Path(path)
    rec = read_qualisys_tsv(p)
    n = _frame_count(len(rec), rec.frequency_hz, fps, max_frames)
    radial_sign = 1.0 if glove.handedness == "right" else -1.0
    tips = [f"{d}_tip" for d in DIGITS]
    middles = [f"{d}_middle" for d in DIGITS]
    hand_pts = _hand_frame_points(rec, tips + middles, radial_sign)
    hand_pts, lost = _bridge_gaps(hand_pts)

    # The open hand: the frames in which the fingertips rise highest above the palm (the
    # most extended fingers), all markers present.
    reach = -hand_pts[:, 1:5, 2].mean(axis=1)
    reach[lost.any(axis=1)] = -np.inf
    k = max(10, int(OPEN_HAND_FRACTION * len(rec)))
    open_frames = np.argsort(reach)[-k:]
    open_pts = np.median(hand_pts[open_frames], axis=0)  # (10, 3)
    standoff = [d.radius_mm + MARKER_STANDOFF_MM for d in glove.hand.digits]
    open_angles = _open_angles(glove, 1)[0]
    model_open = np.array(
        [
            _tip_markers_base(d, open_angles[i][None], standoff[i])[0] @ d.T_palm_base[:3, :3].T
            + d.T_palm_base[:3, 3]
            for i, d in enumerate(glove.hand.digits)
        ]
    )
    # Fingers only: the recorded thumb is not in the model's open pose (it opposes).
    s, R, t = _similarity(open_pts[1:5], model_open[1:])

    goals = _resample(s * hand_pts @ R.T + t, rec.frequency_hz, fps, n)
    lost_out = _resample(lost.astype(np.float64), rec.frequency_hz, fps, n) > 1e-3

    thumb_shift = _thumb_shift(glove.hand.digits[0], s * hand_pts[::5, 0] @ R.T + t, standoff[0])
    goals[:, [0, 5]] += thumb_shift
    angles = np.zeros((n, 5, 4))
    tip_res = np.zeros((n, 5))
    middle_res = np.zeros((n, 5))
    open_goals = s * open_pts @ R.T + t
    open_goals[[0, 5]] += thumb_shift
    for i, digit in enumerate(glove.hand.digits):
        a, _ = fit_digit(digit, goals[:, i], standoff_mm=standoff[i])
        for _ in range(2):
            reference = _smooth(a, SMOOTHING_SIGMA_FRAMES)
            a, _ = fit_digit(
                digit, goals[:, i], standoff_mm=standoff[i], reference_rad=reference, iterations=20
            )
        angles[:, i] = a
        tip_res[:, i] = np.linalg.norm(
            _tip_markers_palm(digit, a, standoff[i]) - goals[:, i], axis=1
        )
        # Held out: the middle marker rides the proximal phalanx (link 0 of a finger, link
        # 1 of the thumb), fixed to it where the open hand's fit put that phalanx.
        link = 1 if digit.name == "thumb" else 0
        a_open, _ = fit_digit(digit, open_goals[i][None], standoff_mm=standoff[i])
        o_open, R_open = _link_frames(digit, a_open, link)
        marker = MiddleMarker(link, R_open[0].T @ (open_goals[5 + i] - o_open[0]))
        middle_res[:, i] = np.linalg.norm(
            marker.palm(digit, angles[:, i]) - goals[:, 5 + i], axis=1
        )
    tip_res[lost_out[:, :5]] = np.nan
    middle_res[lost_out[:, 5:]] = np.nan
    lim = glove.hand.limits_rad()
    clipped = np.mean((angles <= lim[..., 0] + 1e-9) | (angles >= lim[..., 1] - 1e-9), axis=0)
    name = "mocap:hand_embodiment"
    ts = np.arange(n) / fps
    poses = _palm_poses(glove, ts, distance_mm, _default_rng(name, rng))
    return MocapMotion(
        name=name,
        timestamps_s=ts,
        T_camera_palm=poses,
        angles_rad=angles,
        clipped_fraction=clipped,
        tip_residual_mm=tip_res,
        middle_residual_mm=middle_res,
        source=str(p),
    )


# --------------------------------------------------------------------------- all of them


def mocap_motions(
    glove: GloveProfile, *, frames: int, fps: float = 30.0, distance_mm: float = 450.0
) -> list[MocapMotion]:
    """Every recording in :func:`shared_mocap_dir`, ``frames`` frames each from its start:
    ``mocap:manipnet-<stem>`` per BVH file (sorted), then ``mocap:hand_embodiment``;
    ``[]`` when the folder is absent."""
    root = shared_mocap_dir()
    if root is None:
        return []
    out: list[MocapMotion] = []
    for bvh in sorted((root / "manipnet").glob("*.bvh")):
        out.append(load_manipnet(bvh, glove, fps=fps, max_frames=frames, distance_mm=distance_mm))
    tsv = root / "hand_embodiment" / "recording.tsv"
    if tsv.is_file():
        out.append(
            load_hand_embodiment(tsv, glove, fps=fps, max_frames=frames, distance_mm=distance_mm)
        )
    return out
