"""BVH export: the hand skeleton and its joint angles for animation tools (docs/formats.md).

The hierarchy is the glove profile's skeleton: a root ``Palm`` (the palm-marker frame, placed
by ``T_camera_palm``) and per digit a fixed ``<Digit>_Base`` joint at the first joint's centre,
whose constant rotation turns the palm's axes into the digit's joint axes, then the digit's
three joints and an End Site at the tip (the cap's centre). In the joint axes every channel
is one anatomical angle in degrees with the stream's signs: ``Zrotation`` abduction (MCP /
thumb CM radial), ``Yrotation`` flexion (MCP / CM palmar, PIP / MP, DIP / IP), ``Xrotation``
always 0. So a BVH reader gets the stream's angles back verbatim, and standard BVH forward
kinematics (``Translate(OFFSET) · Rz · Ry · Rx`` per joint, parent first) reproduces
:meth:`imageglove.hand.HandModel.joint_points_palm`.

Lengths are millimetres; the world is the camera frame (OpenCV: x right, y down, z forward).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from imageglove.errors import InputError
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS, DigitModel
from imageglove.io.posestream import PoseStream
from imageglove.pose import HandPose

#: The rotation channels of every joint, in this order: R = Rz · Ry · Rx (intrinsic ZYX).
ROTATION_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")

#: The BVH names of each digit's three moving joints, in chain order.
BVH_JOINTS: dict[str, tuple[str, str, str]] = {
    "thumb": ("Thumb_CM", "Thumb_MP", "Thumb_IP"),
    **{
        d: (f"{d.capitalize()}_MCP", f"{d.capitalize()}_PIP", f"{d.capitalize()}_DIP")
        for d in DIGITS[1:]
    },
}

#: The fixed joint of each digit, at its first joint's centre.
BVH_BASES: dict[str, str] = {d: f"{d.capitalize()}_Base" for d in DIGITS}


def R_base_joint(digit: DigitModel) -> np.ndarray:
    """The digit's BVH joint axes in its base frame, (3, 3): columns X, Y, Z.

    ``Y = -y_base`` is the flexion axis (a positive rotation bends the digit toward
    ``z_base``, the palm), ``Z = s · z_base`` with ``s`` the abduction sign is the abduction
    axis (a positive rotation turns the digit toward the thumb, whatever the hand), and
    ``X = Y × Z = -s · x_base``: along the digit for a right hand, against it for a left.
    """
    s = digit.abduction_sign
    return np.diag([-s, -1.0, s])


def euler_zyx_deg(R: np.ndarray) -> np.ndarray:
    """Angles ``(z, y, x)`` in degrees with ``R = Rz(z) · Ry(y) · Rx(x)``.

    At gimbal lock (``|y| = 90°``) ``x`` is set to 0 and ``z`` takes the whole rotation
    about the vertical axis.
    """
    R = np.asarray(R, dtype=np.float64)
    sy = -R[2, 0]
    cy = math.hypot(R[0, 0], R[1, 0])
    y = math.atan2(sy, cy)
    if cy > 1e-9:
        z = math.atan2(R[1, 0], R[0, 0])
        x = math.atan2(R[2, 1], R[2, 2])
    else:
        z = math.atan2(-R[0, 1], R[1, 1])
        x = 0.0
    return np.degrees([z, y, x])


def frame_time_s(poses: Sequence[HandPose], fps: float | None = None) -> float:
    """The BVH frame time: ``1 / fps``, else the median step between timestamps.

    Raises
    ------
    InputError
        ``fps`` is not positive, or it is absent and the stream has fewer than two frames
        or timestamps that do not increase.
    """
    if fps is not None:
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(f"the frame rate must be positive, got {fps}")
        return 1.0 / float(fps)
    steps = np.diff(np.array([p.timestamp_s for p in poses], dtype=np.float64))
    step = float(np.median(steps)) if steps.size else math.nan
    if not (math.isfinite(step) and step > 0):
        raise InputError(
            "cannot tell the frame time from the stream's timestamps "
            f"({len(poses)} frame(s)); give the frame rate (--fps)"
        )
    return step


def held_palm_poses(poses: Sequence[HandPose]) -> tuple[np.ndarray, int]:
    """``T_camera_palm`` per frame with every gap filled, and how many frames were filled.

    A frame without a palm pose holds the last pose before it; frames before the first
    pose take the first one; with no pose at all the palm stays at the camera's origin
    (identity). Returns ``(N, 4, 4)`` mm and the count of filled frames.
    """
    T = PoseStream.from_poses(poses).T_camera_palm
    have = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    filled = int(np.count_nonzero(~have))
    if not have.any():
        return np.broadcast_to(np.eye(4), T.shape).copy(), filled
    last = T[int(np.argmax(have))]
    out = np.empty_like(T)
    for i in range(len(T)):
        if have[i]:
            last = T[i]
        out[i] = last
    return out, filled


def tip_mismatch_mm(poses: Sequence[HandPose], glove: GloveProfile) -> float:
    """Median distance (mm) between the poses' tips (``DigitPose.tip_camera``) and this
    profile's skeleton at the poses' angles and palm poses; NaN when no frame has both.

    A tracker reports the tip of the skeleton it fitted, so poses tracked with this
    profile give about 0 mm (0.001 mm from a version-1 file, which rounded them; read such
    a file without a hand model, or its tips are this profile's by construction); another
    profile or the other hand gives tens of millimetres.
    """
    stream = PoseStream.from_poses(poses)
    T = stream.T_camera_palm
    dists = []
    for i in range(len(stream)):
        if not np.all(np.isfinite(T[i])):
            continue
        p = glove.hand.tips_palm(stream.angles_rad[i]) @ T[i, :3, :3].T + T[i, :3, 3]
        d = np.linalg.norm(p - stream.tips_camera[i], axis=1)
        dists.extend(d[np.isfinite(d)].tolist())
    return float(np.median(dists)) if dists else math.nan


def _num(x: float, digits: int) -> str:
    v = round(float(x), digits)
    return repr(v + 0.0)  # + 0.0 turns -0.0 into 0.0


def _vec(v: np.ndarray | Sequence[float], digits: int = 6) -> str:
    return " ".join(_num(x, digits) for x in v)


def _hierarchy(glove: GloveProfile) -> list[str]:
    rot = " ".join(ROTATION_CHANNELS)
    lines = [
        "HIERARCHY",
        "ROOT Palm",
        "{",
        "\tOFFSET 0.0 0.0 0.0",
        f"\tCHANNELS 6 Xposition Yposition Zposition {rot}",
    ]
    for digit in glove.hand.digits:
        along = R_base_joint(digit).T @ np.array([1.0, 0.0, 0.0])  # x_base, joint axes
        offsets = [
            digit.T_palm_base[:3, 3],
            np.zeros(3),
            digit.lengths_mm[0] * along,
            digit.lengths_mm[1] * along,
        ]
        names = (BVH_BASES[digit.name], *BVH_JOINTS[digit.name])
        for depth, (name, offset) in enumerate(zip(names, offsets, strict=True), start=1):
            tab = "\t" * depth
            lines += [
                f"{tab}JOINT {name}",
                f"{tab}{{",
                f"{tab}\tOFFSET {_vec(offset)}",
                f"{tab}\tCHANNELS 3 {rot}",
            ]
        tab = "\t" * (len(names) + 1)
        lines += [
            f"{tab}End Site",
            f"{tab}{{",
            f"{tab}\tOFFSET {_vec(digit.lengths_mm[2] * along)}",
            f"{tab}}}",
        ]
        for depth in range(len(names), 0, -1):
            lines.append("\t" * depth + "}")
    lines.append("}")
    return lines


def bvh_text(poses: Sequence[HandPose], glove: GloveProfile, *, fps: float | None = None) -> str:
    """The poses as BVH text: the profile's hand hierarchy and one motion frame per pose.

    Parameters
    ----------
    poses : the poses, in order (``io.posestream.read_poses``)
    glove : the profile the stream was tracked with (its skeleton gives the OFFSETs)
    fps : frames per second of the motion; default: from the median timestamp step

    Returns
    -------
    str
        BVH with millimetres and degrees (docs/formats.md, "BVH export"). Frames without a
        palm pose hold the last pose (:func:`held_palm_poses`).

    Raises
    ------
    InputError
        An empty stream, non-finite joint angles, or no frame time (:func:`frame_time_s`).
    """
    n = len(poses)
    if n == 0:
        raise InputError("the pose stream holds no frames")
    angles = PoseStream.from_poses(poses).angles_rad
    if not np.all(np.isfinite(angles)):
        raise InputError("the pose stream has joint angles that are not numbers")
    dt = frame_time_s(poses, fps)
    T, _ = held_palm_poses(poses)
    bases = [euler_zyx_deg(d.T_palm_base[:3, :3] @ R_base_joint(d)) for d in glove.hand.digits]
    deg = np.degrees(angles)
    lines = _hierarchy(glove)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {dt:.8f}"]
    for i in range(n):
        values = [_vec(T[i, :3, 3]), _vec(euler_zyx_deg(T[i, :3, :3]))]
        for k in range(len(DIGITS)):
            a = deg[i, k]
            values += [
                _vec(bases[k]),
                _vec([a[0], a[1], 0.0]),  # abduction, first flexion
                _vec([0.0, a[2], 0.0]),
                _vec([0.0, a[3], 0.0]),
            ]
        lines.append(" ".join(values))
    return "\n".join(lines) + "\n"


def write_bvh(
    poses: Sequence[HandPose], glove: GloveProfile, path: str | Path, *, fps: float | None = None
) -> None:
    """Write :func:`bvh_text` to ``path``.

    Raises
    ------
    InputError
        As :func:`bvh_text`, or the file cannot be written.
    """
    text = bvh_text(poses, glove, fps=fps)
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the BVH file ({exc.strerror})") from None
