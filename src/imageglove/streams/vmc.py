"""``--vmc HOST:PORT``: the avatar's fingers over the VMC protocol (docs/streams.md, "VMC").

The VMC protocol (protocol.vmc.info) is OSC over UDP between VTuber applications. We send,
per frame, one bundle: ``/VMC/Ext/T`` (our clock), the 15 finger bones of the glove's
hand as ``/VMC/Ext/Bone/Pos`` (Unity ``HumanBodyBones`` name, local position, local
rotation quaternion x y z w), then ``/VMC/Ext/OK 1``. A receiver such as VSeeFace, EVMC4U
or VMagicMirror then bends the avatar's fingers the way the glove's bend.

The conversion assumes what the VMC protocol's VRM 0.x avatars are: a normalized humanoid
in the VRM T-pose, whose every bone has the identity as its rest rotation, so that a
bone's local rotation is its rotation away from the T-pose, and its local axes are Unity's
(left-handed: +X the avatar's right, +Y up, +Z forward). In that T-pose the four fingers
point along +X (right hand) or −X (left hand), palm down (−Y); the thumbs point 45°
between the fingers and +Z, in the horizontal plane, their pads turned toward the fingers
(VRM 1.0 spec, ``tpose.md`` definitions 1.6–1.8, there in glTF axes, mirrored in X).

How we get there (docs/streams.md gives the derivation):

1. ``palm → rh``: a fixed rotation from our palm frame to a right-handed frame ``rh``
   whose axes are the avatar's hand axes Unity +X, +Y and −Z: distal → the fingers'
   T-pose direction, palmar → down, radial (thumb side) → forward.
2. Each bone's world rotation in ``rh`` takes the avatar's T-pose frame of that bone
   (x along it, z palmar) onto our frame of the same link from forward kinematics, so the
   avatar's bone points exactly where ours points. The parent of the proximal bones is
   the Hand bone, whose frame is ``rh`` itself (the receiver places the hand).
3. Local rotations (parent⁻¹ · child), conjugated by ``diag(1, 1, −1)`` from ``rh`` into
   Unity's left-handed numbers, as quaternions x y z w.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from imageglove.geometry import frame_from_axes, quat_xyzw_from_matrix
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS, Handedness
from imageglove.streams import LiveOutput, SinkStats
from imageglove.streams.osc import MAX_DATAGRAM_BYTES, UdpSender, encode_message

#: The VMC protocol's usual receiving port (Marionettes, VSeeFace's receiver).
VMC_PORT = 39539

#: Unity ``HumanBodyBones`` segment names, proximal to distal. For the thumb Unity's
#: ThumbProximal is the metacarpal (our CM joint), Intermediate the proximal phalanx (MP),
#: Distal the distal phalanx (IP) — VRM 1.0's thumbMetacarpal/Proximal/Distal.
SEGMENTS: tuple[str, str, str] = ("Proximal", "Intermediate", "Distal")

_UNITY_DIGIT = {
    "thumb": "Thumb",
    "index": "Index",
    "middle": "Middle",
    "ring": "Ring",
    "little": "Little",
}

#: Unity's numbers from the right-handed ``rh`` frame and back (its own inverse, det −1).
M_UNITY_RH = np.diag([1.0, 1.0, -1.0])
M_UNITY_RH.setflags(write=False)


def bone_names(handedness: Handedness) -> tuple[str, ...]:
    """The 15 finger bones, ``DIGITS`` order × ``SEGMENTS``: ``RightThumbProximal``, …"""
    side = "Right" if handedness == "right" else "Left"
    return tuple(f"{side}{_UNITY_DIGIT[d]}{s}" for d in DIGITS for s in SEGMENTS)


def U_unity_palm(handedness: Handedness) -> np.ndarray:
    """(3, 3) palm-frame vectors → the avatar hand's Unity coordinates (det −1).

    Palm x is radial on a right hand and ulnar on a left one (docs/conventions.md); the
    radial side maps to Unity +Z (the T-pose thumbs point forward), distal (palm +y) to
    +X for a right hand and −X for a left one, palmar (palm +z) to −Y.
    """
    r = 1.0 if handedness == "right" else -1.0
    return np.array([[0.0, r, 0.0], [0.0, 0.0, -1.0], [r, 0.0, 0.0]])


def R_rh_palm(handedness: Handedness) -> np.ndarray:
    """(3, 3) rotation: palm frame → ``rh`` (Unity's hand axes with Z reversed)."""
    return M_UNITY_RH @ U_unity_palm(handedness)


def rest_frames_rh(handedness: Handedness) -> np.ndarray:
    """(5, 3, 3) the avatar's T-pose bone frames in ``rh``, ``DIGITS`` order: columns x
    along the bone, y = z × x, z its palmar side (the way flexion bends it).

    Fingers: along ±X (Unity), palmar side −Y. Thumbs: along (±X + Z)/√2, the pad toward
    the fingers, (±X − Z)/√2 (VRM T-pose, definition 1.8).
    """
    s = 1.0 if handedness == "right" else -1.0
    rt = 1.0 / math.sqrt(2.0)
    M = M_UNITY_RH
    finger = frame_from_axes(M @ np.array([s, 0.0, 0.0]), M @ np.array([0.0, -1.0, 0.0]))
    thumb = frame_from_axes(M @ np.array([s * rt, 0.0, rt]), M @ np.array([s * rt, 0.0, -rt]))
    return np.stack([thumb] + [finger] * 4)


def _rot_z(a: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations by ``a`` (n,) about z."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = 1.0
    return R


def _flex(a: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations by ``a`` (n,) about −y: x turns toward +z (our flexion,
    docs/conventions.md)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 2, 0], R[..., 2, 2] = c, -s, s, c
    R[..., 1, 1] = 1.0
    return R


@dataclass(frozen=True)
class VmcHand:
    """What is fixed for one glove: its bone names and the avatar-side geometry.

    ``names`` (15,) bone names; ``R_rh_base`` (5, 3, 3) each digit's base frame in ``rh``;
    ``R_rh_rest`` (5, 3, 3) the avatar's T-pose bone frames (:func:`rest_frames_rh`);
    ``abduction_sign`` (5,) DH θ0 per unit abduction; ``positions_unity_m`` (5, 3, 3)
    each bone's local position, metres, Unity numbers: the proximal bones' from the wrist
    (the Hand bone), the others ``L1``/``L2`` along the parent's T-pose direction.
    """

    handedness: Handedness
    names: tuple[str, ...]
    R_rh_base: np.ndarray
    R_rh_rest: np.ndarray
    abduction_sign: np.ndarray
    positions_unity_m: np.ndarray


def vmc_hand(glove: GloveProfile) -> VmcHand:
    """The :class:`VmcHand` of a glove profile (its side, digit frames and link lengths)."""
    h = glove.handedness
    hand = glove.hand
    R_rh = R_rh_palm(h)
    U = U_unity_palm(h)
    rest = rest_frames_rh(h)
    R_rh_base = np.stack([R_rh @ d.T_palm_base[:3, :3] for d in hand.digits])
    pos = np.zeros((5, 3, 3))
    for i, d in enumerate(hand.digits):
        along_unity = M_UNITY_RH @ rest[i][:, 0]
        pos[i, 0] = U @ (d.T_palm_base[:3, 3] - glove.wrist_palm_mm) / 1e3
        pos[i, 1] = along_unity * d.lengths_mm[0] / 1e3
        pos[i, 2] = along_unity * d.lengths_mm[1] / 1e3
    for a in (R_rh_base, rest, pos):
        a.setflags(write=False)
    signs = np.array([d.abduction_sign for d in hand.digits])
    signs.setflags(write=False)
    return VmcHand(
        handedness=h,
        names=bone_names(h),
        R_rh_base=R_rh_base,
        R_rh_rest=rest,
        abduction_sign=signs,
        positions_unity_m=pos,
    )


def local_rotations_unity(vh: VmcHand, angles_rad: np.ndarray) -> np.ndarray:
    """Each bone's local rotation matrix, in Unity's numbers.

    Parameters
    ----------
    angles_rad : (5, 4) radians, anatomical, chain order (docs/conventions.md)

    Returns
    -------
    (5, 3, 3, 3) float64: digit × segment × 3×3; proximal bones relative to the Hand bone,
    the others to their parent bone.
    """
    a = np.asarray(angles_rad, dtype=np.float64)
    rest = vh.R_rh_rest
    rest_T = np.swapaxes(rest, -1, -2)
    link1 = vh.R_rh_base @ _rot_z(vh.abduction_sign * a[:, 0]) @ _flex(a[:, 1])
    local = np.empty((5, 3, 3, 3))
    local[:, 0] = link1 @ rest_T
    # parent⁻¹ · child = rest · flex(θk) · restᵀ: a pure flexion about the bone's own axis
    local[:, 1] = rest @ _flex(a[:, 2]) @ rest_T
    local[:, 2] = rest @ _flex(a[:, 3]) @ rest_T
    return M_UNITY_RH @ local @ M_UNITY_RH


def local_quats_xyzw(vh: VmcHand, angles_rad: np.ndarray) -> np.ndarray:
    """(5, 3, 4) the local rotations as unit quaternions x y z w (Unity's order), w ≥ 0."""
    return quat_xyzw_from_matrix(local_rotations_unity(vh, angles_rad))


def vmc_messages(vh: VmcHand, angles_rad: np.ndarray, *, time_s: float) -> list[bytes]:
    """One frame's VMC messages in bundle order: ``/VMC/Ext/T``, 15 × ``/VMC/Ext/Bone/Pos``,
    ``/VMC/Ext/OK``."""
    q = local_quats_xyzw(vh, angles_rad).reshape(15, 4).tolist()
    p = vh.positions_unity_m.reshape(15, 3).tolist()
    msgs = [encode_message("/VMC/Ext/T", (float(time_s),), types="f")]
    for name, pos, quat in zip(vh.names, p, q, strict=True):
        msgs.append(encode_message("/VMC/Ext/Bone/Pos", (name, *pos, *quat), types="sfffffff"))
    msgs.append(encode_message("/VMC/Ext/OK", (1,), types="i"))
    return msgs


class VmcSink:
    """A :class:`~imageglove.streams.PoseSink` animating a VMC receiver's avatar fingers.

    Each frame is one OSC bundle (:func:`vmc_messages`) over UDP, sent the way
    :class:`~imageglove.streams.osc.OscSink` sends: never blocking, a frame the socket does
    not take now counted in ``stats.dropped``.

    Every frame carries all 15 bones, whatever the digits' statuses and even when the palm
    is lost (the bones are relative to the hand): a ``lost`` or ``predicted`` digit keeps
    the angles the tracker gives it (the last it knew), and a digit whose angles are not
    finite keeps the last finite ones this sink sent (zero before any).

    Parameters
    ----------
    host, port : the receiver (VSeeFace, EVMC4U, VMagicMirror, ...)
    glove : the glove profile: its side names the bones (``Right…``/``Left…``), its digit
        frames and link lengths set the rotations and positions

    Raises
    ------
    InputError
        The host cannot be resolved.
    """

    def __init__(self, host: str, port: int = VMC_PORT, *, glove: GloveProfile) -> None:
        self.stats = SinkStats(f"vmc {host}:{port}")
        self.hand = vmc_hand(glove)
        self._angles = np.zeros((5, 4))
        self._t0 = time.perf_counter()
        self._udp = UdpSender(host, port, max_datagram_bytes=MAX_DATAGRAM_BYTES)

    @property
    def address(self) -> Any:
        """The resolved socket address the bundles go to."""
        return self._udp.address

    def send(self, out: LiveOutput) -> None:
        angles = out.pose.angles_rad()
        ok = np.all(np.isfinite(angles), axis=1)
        self._angles[ok] = angles[ok]
        msgs = vmc_messages(self.hand, self._angles, time_s=time.perf_counter() - self._t0)
        if self._udp.send_bundle(msgs):
            self.stats.sent_one(out.arrival_s)
        else:
            self.stats.dropped_one()

    def close(self) -> None:
        self._udp.close()
