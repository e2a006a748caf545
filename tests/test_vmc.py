"""``--vmc``: the VMC protocol to avatar fingers, received on 127.0.0.1 by python-osc and
checked against our own forward kinematics through Unity's conventions, written out here
independently of the implementation."""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_server import BlockingOSCUDPServer
from pythonosc.parsing import osc_types
from scipy.spatial.transform import Rotation

from imageglove.glove import GloveProfile, default_glove
from imageglove.hand import DIGITS, Handedness
from imageglove.pose import HandPose
from imageglove.streams import RECENT_SAMPLES, LiveOutput
from imageglove.streams.vmc import VMC_PORT, VmcSink, bone_names, rest_frames_rh
from pose_factory import make_pose

TIMEOUT_S = 5.0

#: Palm-frame axes in the avatar hand's Unity coordinates, from docs/streams.md: the
#: thumb side (radial) forward (+Z), distal along the T-pose arm (+X right, −X left),
#: palmar down (−Y). Palm +x is radial on a right hand and ulnar on a left one.
UNITY_FROM_PALM = {
    "right": np.column_stack([[0, 0, 1], [1, 0, 0], [0, -1, 0]]).astype(float),
    "left": np.column_stack([[0, 0, -1], [-1, 0, 0], [0, -1, 0]]).astype(float),
}

#: Each bone's direction in the VRM T-pose (Unity axes): fingers along the arm, thumbs 45°
#: forward of it in the horizontal plane (VRM 1.0 tpose.md, definitions 1.7 and 1.8).
_S = 1 / math.sqrt(2)
T_POSE_DIRECTION = {
    "right": {"thumb": (_S, 0, _S), **{f: (1, 0, 0) for f in DIGITS[1:]}},
    "left": {"thumb": (-_S, 0, _S), **{f: (-1, 0, 0) for f in DIGITS[1:]}},
}

#: Where each bone's nail faces in the VRM T-pose (Unity axes): the fingers' up (+Y), the
#: thumbs' rolled 90° outward, away from the fingers (definition 1.8).
T_POSE_NAIL = {
    "right": {"thumb": (-_S, 0, _S), **{f: (0, 1, 0) for f in DIGITS[1:]}},
    "left": {"thumb": (_S, 0, _S), **{f: (0, 1, 0) for f in DIGITS[1:]}},
}


# --------------------------------------------------------------------------- receivers


@contextlib.contextmanager
def vmc_receiver() -> Iterator[tuple[int, list[tuple[str, tuple]], threading.Lock]]:
    """python-osc's UDP server on 127.0.0.1 keeping every /VMC message it dispatches."""
    got: list[tuple[str, tuple]] = []
    lock = threading.Lock()

    def keep(address: str, *args: object) -> None:
        with lock:
            got.append((address, args))

    dispatcher = Dispatcher()
    dispatcher.map("/VMC/*", keep)
    server = BlockingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02})
    thread.start()
    try:
        yield server.server_address[1], got, lock
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


def wait_for(got: list, lock: threading.Lock, n: int) -> list[tuple[str, tuple]]:
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        with lock:
            if len(got) >= n:
                return list(got)
        time.sleep(0.005)
    raise AssertionError(f"received {len(got)} of {n} messages")


def record_for(
    angles_deg: np.ndarray,
    *,
    frame: int = 0,
    palm_lost: bool = False,
    statuses: tuple[str, ...] = ("seen",) * 5,
) -> HandPose:
    T = np.eye(4)
    T[2, 3] = 450.0
    return make_pose(
        frame_index=frame,
        timestamp_s=frame / 30.0,
        palm_status="lost" if palm_lost else "measured",
        T_camera_palm=None if palm_lost else T,
        digit_statuses=statuses,
        confidences=[1.0] * 5,
        tips_px=np.zeros((5, 2)),
        tips_camera=np.zeros((5, 3)),
        angles_rad=np.radians(angles_deg),
    )


def send_and_receive(glove: GloveProfile, records: list[HandPose]) -> list[dict[str, tuple]]:
    """Send the poses through a VmcSink; per frame, the received bones by name."""
    with vmc_receiver() as (port, got, lock):
        sink = VmcSink("127.0.0.1", port, glove=glove)
        try:
            for r in records:
                sink.send(LiveOutput(pose=r))
            msgs = wait_for(got, lock, 17 * len(records))
        finally:
            sink.close()
    frames = []
    for k in range(len(records)):
        chunk = msgs[17 * k : 17 * (k + 1)]
        assert chunk[0][0] == "/VMC/Ext/T" and chunk[-1] == ("/VMC/Ext/OK", (1,))
        frames.append(
            {args[0]: args[1:] for address, args in chunk[1:-1] if address == "/VMC/Ext/Bone/Pos"}
        )
    return frames


# --------------------------------------------------------------------------- the avatar


def avatar_chain(glove: GloveProfile, bones: dict[str, tuple]) -> dict[str, np.ndarray]:
    """What a Unity receiver does with the bones: compose local rotations and positions
    down each finger from the Hand bone (at the origin, identity rotation), Unity's way
    (world = parent · local, position = parent position + parent rotation · local
    position). Returns per digit (4, 3) joint positions (the three bones' origins and the
    tip, metres) and (3, 3) bone directions (each bone's T-pose direction, rotated)."""
    side = "Right" if glove.handedness == "right" else "Left"
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(DIGITS):
        rest = np.array(T_POSE_DIRECTION[glove.handedness][name], dtype=float)
        world = Rotation.identity()
        pos = np.zeros(3)
        nail = np.array(T_POSE_NAIL[glove.handedness][name], dtype=float)
        joints, dirs, nails = [], [], []
        for seg in ("Proximal", "Intermediate", "Distal"):
            v = bones[f"{side}{name.capitalize()}{seg}"]
            pos = pos + world.apply(np.array(v[:3]))
            world = world * Rotation.from_quat(np.array(v[3:7]))
            joints.append(pos)
            dirs.append(world.apply(rest))
            nails.append(world.apply(nail))
        tip_length_m = glove.hand.digits[i].lengths_mm[2] / 1e3
        joints.append(pos + world.apply(rest) * tip_length_m)
        out[name] = np.array(joints)
        out[name + "/dirs"] = np.array(dirs)
        out[name + "/nails"] = np.array(nails)
    return out


def expected_chain(glove: GloveProfile, angles_deg: np.ndarray) -> dict[str, np.ndarray]:
    """Our forward kinematics, seen in the avatar hand's Unity coordinates (metres, from
    the wrist): the same joints and each link's direction."""
    p = glove.hand.joint_points_palm(np.radians(angles_deg))  # (5, 4, 3) mm
    U = UNITY_FROM_PALM[glove.handedness]
    q = (p - glove.wrist_palm_mm) @ U.T / 1e3
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(DIGITS):
        seg = np.diff(q[i], axis=0)
        out[name] = q[i]
        out[name + "/dirs"] = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    return out


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose(*, thumb: tuple = (0, 0, 0, 0), finger: tuple = (0, 0, 0, 0)) -> np.ndarray:
    return np.array([thumb] + [finger] * 4, dtype=float)


POSES = {
    "open": pose(),
    "fist": pose(thumb=(30, 60, 50, 60), finger=(0, 90, 100, 80)),
    "half": pose(thumb=(20, 30, 20, 20), finger=(0, 45, 45, 30)),
    "spread": pose(thumb=(60, 0, 0, 0), finger=(20, 0, 0, 0)),
    "together": pose(finger=(-20, 10, 10, 5)),
    "thumb palmar": pose(thumb=(0, 60, 0, 0)),
    "thumb bent": pose(thumb=(0, 0, 50, 60)),
}


# --------------------------------------------------------------------------- tests


def test_bone_names_are_unity_humanbodybones() -> None:
    right = bone_names("right")
    assert right == tuple(
        f"Right{d}{s}"
        for d in ("Thumb", "Index", "Middle", "Ring", "Little")
        for s in ("Proximal", "Intermediate", "Distal")
    )
    assert right[0] == "RightThumbProximal" and right[-1] == "RightLittleDistal"
    assert bone_names("left") == tuple(n.replace("Right", "Left", 1) for n in right)
    assert VMC_PORT == 39539


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_one_bundle_per_frame_ending_with_ok(
    handedness: Handedness, rng: np.random.Generator
) -> None:
    glove = default_glove(handedness)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(TIMEOUT_S)
    sink = VmcSink("127.0.0.1", rx.getsockname()[1], glove=glove)
    try:
        for k in range(3):
            sink.send(LiveOutput(pose=record_for(rng.uniform(0, 60, (5, 4)), frame=k)))
        datagrams = [rx.recv(65536) for _ in range(3)]
        rx.setblocking(False)
        with pytest.raises(BlockingIOError):
            rx.recv(65536)  # nothing more: one datagram per frame
    finally:
        sink.close()
        rx.close()
    names = bone_names(handedness)
    times = []
    for d in datagrams:
        assert len(d) <= 1472  # one Ethernet frame: never fragmented on a LAN
        assert OscBundle.dgram_is_bundle(d)
        bundle = OscBundle(d)
        assert bundle.timestamp == osc_types.IMMEDIATELY
        msgs = list(bundle)
        assert [m.address for m in msgs] == (
            ["/VMC/Ext/T"] + ["/VMC/Ext/Bone/Pos"] * 15 + ["/VMC/Ext/OK"]
        )
        tags = []
        for m in msgs:
            _, i = osc_types.get_string(m.dgram, 0)
            tags.append(osc_types.get_string(m.dgram, i)[0])
        assert tags == [",f"] + [",sfffffff"] * 15 + [",i"]
        assert tuple(m.params[0] for m in msgs[1:16]) == names
        assert msgs[-1].params == [1]
        for m in msgs[1:16]:
            assert np.linalg.norm(m.params[4:8]) == pytest.approx(1.0, abs=1e-6)
            assert m.params[7] >= 0
        times.append(msgs[0].params[0])
    assert times == sorted(times) and times[0] >= 0
    assert sink.stats.sent == 3 and sink.stats.dropped == 0


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_avatar_fingers_follow_our_forward_kinematics(
    handedness: Handedness, rng: np.random.Generator
) -> None:
    glove = default_glove(handedness)
    lim = np.degrees(glove.hand.limits_rad())
    poses = dict(POSES)
    for k in range(3):
        poses[f"random{k}"] = rng.uniform(lim[..., 0], lim[..., 1])
    received = send_and_receive(
        glove, [record_for(a, frame=k) for k, a in enumerate(poses.values())]
    )
    for (label, angles), bones in zip(poses.items(), received, strict=True):
        got = avatar_chain(glove, bones)
        want = expected_chain(glove, angles)
        for name in DIGITS:
            err_deg = angle_deg(got[name + "/dirs"], want[name + "/dirs"])
            assert err_deg.max() < 0.05, (label, name, err_deg)
            err_mm = np.abs(got[name] - want[name]).max() * 1e3
            assert err_mm < 0.05, (label, name, err_mm)


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_flexion_curls_palmward_and_abduction_goes_thumbward(handedness: Handedness) -> None:
    glove = default_glove(handedness)
    labels = ["open", "half", "fist", "spread", "together", "thumb palmar", "thumb bent"]
    frames = send_and_receive(glove, [record_for(POSES[k], frame=i) for i, k in enumerate(labels)])
    chains = {k: avatar_chain(glove, f) for k, f in zip(labels, frames, strict=True)}
    side = 1.0 if handedness == "right" else -1.0
    for name in DIGITS[1:]:
        open_, half, fist = (chains[k][name] for k in ("open", "half", "fist"))
        # open: the finger lies along the arm (+X right, −X left), level with its knuckle
        assert side * (open_[3, 0] - open_[0, 0]) > 0.05
        assert abs(open_[3, 1] - open_[0, 1]) < 1e-3
        # flexion bends every bone down, toward the palm's side (−Y)
        assert np.all(chains["half"][name + "/dirs"][:, 1] < -0.3)
        assert half[3, 1] < open_[3, 1] - 0.02
        # a fist rolls the tip back under the knuckle, below it and toward the wrist
        assert fist[3, 1] < fist[0, 1] - 0.01
        assert side * (fist[3, 0] - fist[0, 0]) < side * (half[3, 0] - half[0, 0])
        # abduction toward the thumb is toward +Z for both hands (thumbs point forward)
        assert chains["spread"][name][3, 2] > chains["together"][name][3, 2] + 0.01
    # the thumb: CM palmar flexion lifts it off the palm's plane toward the palm's side
    # (−Y); MP and IP flexion bend it across the palm, away from its radial side (−Z)
    thumb = {k: chains[k]["thumb"][3] for k in ("open", "thumb palmar", "thumb bent")}
    assert thumb["thumb palmar"][1] < thumb["open"][1] - 0.03
    assert thumb["thumb bent"][2] < thumb["open"][2] - 0.03


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_avatar_nails_face_the_backs_of_our_digits(handedness: Handedness) -> None:
    # the bones' roll: the T-pose nail of each bone turns to where our link's back (its
    # dorsal side, opposite to where flexion bends it) faces. For flexion sums below 90°
    # that back is the base's −z made perpendicular to the link, in the digit's plane.
    glove = default_glove(handedness)
    poses = [
        pose(),
        pose(thumb=(20, 20, 20, 20), finger=(10, 20, 20, 20)),
        pose(thumb=(40, 30, 10, 10), finger=(-15, 30, 30, 20)),
    ]
    frames = send_and_receive(glove, [record_for(a, frame=k) for k, a in enumerate(poses)])
    U = UNITY_FROM_PALM[handedness]
    for angles, bones in zip(poses, frames, strict=True):
        got = avatar_chain(glove, bones)
        want = expected_chain(glove, angles)
        for i, name in enumerate(DIGITS):
            z_unity = U @ glove.hand.digits[i].T_palm_base[:3, 2]  # palmar, at rest
            for k in range(3):
                u = want[name + "/dirs"][k]
                back = -(z_unity - np.dot(z_unity, u) * u)
                assert angle_deg(got[name + "/nails"][k], back) < 0.05, (name, k)


def test_left_hand_mirrors_the_right(rng: np.random.Generator) -> None:
    angles = [POSES["half"], POSES["spread"], rng.uniform(0, 50, (5, 4))]
    records = [record_for(a, frame=k) for k, a in enumerate(angles)]
    right = send_and_receive(default_glove("right"), records)
    left = send_and_receive(default_glove("left"), records)
    for r, lf in zip(right, left, strict=True):
        assert len(r) == len(lf) == 15
        for name, args in r.items():
            w = np.array(lf[name.replace("Right", "Left", 1)])
            v = np.array(args)
            # mirroring through Unity's YZ plane: x → −x; a rotation's (x, y, z, w) →
            # (x, −y, −z, w)
            np.testing.assert_allclose(w[:3], v[:3] * [-1, 1, 1], atol=1e-6)
            np.testing.assert_allclose(w[3:], v[3:] * [1, -1, -1, 1], atol=1e-6)


def test_lost_digits_and_lost_palm_still_send_every_bone() -> None:
    glove = default_glove()
    a1 = POSES["half"]
    r1 = record_for(a1, frame=0)
    r2 = record_for(
        POSES["fist"],
        frame=1,
        palm_lost=True,
        statuses=("lost", "predicted", "lost", "seen", "fixed"),
    )
    a3 = np.array(POSES["fist"], dtype=float)
    a3[DIGITS.index("ring"), 2] = np.nan  # not finite: keep the last
    a3[DIGITS.index("little"), 3] = np.nan
    r3 = record_for(a3, frame=2)
    frames = send_and_receive(glove, [r1, r2, r3])
    assert all(len(f) == 15 for f in frames)
    fist = expected_chain(glove, POSES["fist"])
    half = expected_chain(glove, a1)
    # frame 2: lost digits are sent at the angles the record carries, palm lost or not
    got2 = avatar_chain(glove, frames[1])
    for name in DIGITS:
        np.testing.assert_allclose(got2[name], fist[name], atol=5e-5)
    # frame 3: ring and little hold the last finite angles sent (frame 2's fist) ...
    got3 = avatar_chain(glove, frames[2])
    for name in ("ring", "little"):
        np.testing.assert_allclose(got3[name], fist[name], atol=5e-5)
        assert np.abs(got3[name] - half[name]).max() > 1e-3
    # ... and the others move on
    np.testing.assert_allclose(got3["index"], fist["index"], atol=5e-5)


def test_tracked_sequence_drives_the_avatar() -> None:
    from imageglove.bench import render_sequence
    from imageglove.camera import default_camera

    glove = default_glove()
    seq = render_sequence("fist", default_camera(), glove, frames=4, seed=0)
    frames = send_and_receive(glove, [t.pose for t in seq.truth])
    for truth, bones in zip(seq.truth, frames, strict=True):
        angles = np.degrees(truth.pose.angles_rad())
        got, want = avatar_chain(glove, bones), expected_chain(glove, angles)
        for name in DIGITS:
            assert angle_deg(got[name + "/dirs"], want[name + "/dirs"]).max() < 0.05


def closed_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_absent_or_stuck_receiver_never_stalls_tracking() -> None:
    glove = default_glove()
    out = LiveOutput(pose=record_for(POSES["half"]), arrival_s=time.perf_counter())
    stuck = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)  # never read
    stuck.bind(("127.0.0.1", 0))
    try:
        for port in (closed_port(), stuck.getsockname()[1]):
            sink = VmcSink("127.0.0.1", port, glove=glove)
            try:
                for _ in range(10_000):
                    sink.send(out)
            finally:
                sink.close()
            assert sink.stats.sent + sink.stats.dropped == 10_000
            assert len(sink.stats.latency_ms) == min(sink.stats.sent, RECENT_SAMPLES)
    finally:
        stuck.close()


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_rest_frames_are_the_t_pose_axes(handedness: Handedness) -> None:
    s = 1.0 if handedness == "right" else -1.0
    rt = 1.0 / math.sqrt(2.0)
    R = rest_frames_rh(handedness)
    assert R.shape == (5, 3, 3)
    # fingers: along s·x of Unity (x of rh), palmar side -Y of Unity (-y of rh)
    finger = np.array([[s, 0.0, 0.0], [0.0, 0.0, s], [0.0, -1.0, 0.0]]).T  # columns x, y, z
    for i in range(1, 5):
        np.testing.assert_allclose(R[i], finger, atol=1e-15)
    # thumb: along (s·X + Z)/√2 of Unity, pad toward (s·X - Z)/√2; rh flips Unity's z
    x = np.array([s * rt, 0.0, -rt])
    z = np.array([s * rt, 0.0, rt])
    np.testing.assert_allclose(R[0], np.column_stack([x, [0.0, s, 0.0], z]), atol=1e-15)
    np.testing.assert_allclose(
        np.einsum("kji,kjl->kil", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-15
    )
