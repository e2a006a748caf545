"""BVH export, checked with an independent parser (the ``bvh`` package) and an independent
implementation of BVH forward kinematics written here from the format's definition."""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from bvh import Bvh
from scipy.spatial.transform import Rotation

from imageglove.cli import export, main
from imageglove.errors import InputError
from imageglove.glove import default_glove, save_glove
from imageglove.hand import DIGITS, HandModel
from imageglove.io.bvh import BVH_BASES, BVH_JOINTS, bvh_text, euler_zyx_deg, write_bvh
from imageglove.io.posestream import PoseStreamWriter, read_poses
from pose_factory import as_stream, make_pose

# --------------------------------------------------------------------------- helpers


def _axis_rotation(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def bvh_forward_kinematics(mocap: Bvh, frame: int) -> dict[str, np.ndarray]:
    """World 4x4 of every joint, plus ``<joint>/End`` for end sites, from the BVH alone.

    Standard BVH semantics: a joint's local transform is ``Translate(OFFSET + position
    channels) · R_c1 · R_c2 · R_c3`` with the rotations in the order the channels are
    listed, and its world transform is its parent's times the local one.
    """
    world: dict[str, np.ndarray] = {}
    for joint in mocap.get_joints():  # parents come before children
        name = joint.name
        channels = mocap.joint_channels(name)
        values = mocap.frame_joint_channels(frame, name, channels)
        local = np.eye(4)
        local[:3, 3] = mocap.joint_offset(name)
        for ch, v in zip(channels, values, strict=True):
            if ch.endswith("position"):
                local[:3, 3] += v * np.eye(3)["XYZ".index(ch[0])]
        for ch, v in zip(channels, values, strict=True):
            if ch.endswith("rotation"):
                local[:3, :3] = local[:3, :3] @ _axis_rotation(ch[0], v)
        parent = mocap.joint_parent(name)
        world[name] = local if parent is None else world[parent.name] @ local
        for end in joint.filter("End"):
            tip = np.eye(4)
            tip[:3, 3] = [float(x) for x in end["OFFSET"]]
            world[f"{name}/End"] = world[name] @ tip
    return world


def _random_pose(rng: np.random.Generator, hand: HandModel) -> np.ndarray:
    lim = hand.limits_rad()
    return rng.uniform(lim[..., 0], lim[..., 1])


def _T(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform([-100, -100, 300], [100, 100, 600])
    return T


def _records(glove, angles: list[np.ndarray], Ts: list[np.ndarray | None], dt: float = 1 / 30):
    """Poses whose joints are the glove's hand model's at the angles."""
    return [
        make_pose(
            frame_index=i,
            timestamp_s=i * dt,
            palm_status="measured" if T is not None else "lost",
            T_camera_palm=T,
            tips_px=np.zeros((5, 2)),
            angles_rad=a,
            hand=glove.hand,
        )
        for i, (a, T) in enumerate(zip(angles, Ts, strict=True))
    ]


def _parse(text: str) -> Bvh:
    return Bvh(text)


def _tilted_glove(rng: np.random.Generator, handedness: str):
    """The default profile with every base frame turned at random, one of them into the
    ZYX gimbal lock (y = 90°), so that no axis of any base is a palm axis."""
    g = default_glove(handedness)  # type: ignore[arg-type]
    digits = []
    for k, d in enumerate(g.hand.digits):
        T = d.T_palm_base.copy()
        if k == 2:
            T[:3, :3] = Rotation.from_euler("ZYX", [30.0, 90.0, 0.0], degrees=True).as_matrix()
        else:
            T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        digits.append(dataclasses.replace(d, T_palm_base=T))
    return dataclasses.replace(g, hand=HandModel(g.hand.handedness, tuple(digits)))


# --------------------------------------------------------------------------- tests


def test_hierarchy_names_channels_and_motion_header() -> None:
    glove = default_glove()
    rng = np.random.default_rng(1)
    recs = _records(
        glove,
        [_random_pose(rng, glove.hand) for _ in range(4)],
        [_T(rng) for _ in range(4)],
        dt=0.04,
    )
    mocap = _parse(bvh_text(recs, glove))
    names = mocap.get_joints_names()
    expected = ["Palm"]
    for d in DIGITS:
        expected += [BVH_BASES[d], *BVH_JOINTS[d]]
    assert names == expected
    assert BVH_JOINTS["thumb"] == ("Thumb_CM", "Thumb_MP", "Thumb_IP")
    assert BVH_JOINTS["index"] == ("Index_MCP", "Index_PIP", "Index_DIP")
    assert mocap.joint_parent("Palm") is None
    for d in DIGITS:
        chain = ["Palm", BVH_BASES[d], *BVH_JOINTS[d]]
        for parent, child in zip(chain, chain[1:], strict=False):
            assert mocap.joint_parent(child).name == parent
        # the End Site hangs off the last joint, and only there
        assert len(list(mocap.get_joint(chain[-1]).filter("End"))) == 1
        assert all(not list(mocap.get_joint(j).filter("End")) for j in chain[:-1])
    assert mocap.joint_channels("Palm") == [
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Yrotation",
        "Xrotation",
    ]
    for j in names[1:]:
        assert mocap.joint_channels(j) == ["Zrotation", "Yrotation", "Xrotation"]
    assert mocap.nframes == 4
    assert mocap.frame_time == pytest.approx(0.04, abs=1e-6)
    assert all(len(f) == 6 + 3 * 4 * 5 for f in mocap.frames)
    # the first joint sits at the base origin, the rest are the link lengths
    for d in glove.hand.digits:
        np.testing.assert_allclose(
            mocap.joint_offset(BVH_BASES[d.name]), d.T_palm_base[:3, 3], atol=1e-6
        )
        links = [np.linalg.norm(mocap.joint_offset(j)) for j in BVH_JOINTS[d.name][1:]]
        np.testing.assert_allclose(links, d.lengths_mm[:2], atol=1e-6)


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_named_channels_give_back_the_anatomical_angles(handedness: str) -> None:
    glove = default_glove(handedness)  # type: ignore[arg-type]
    rng = np.random.default_rng(2)
    angles = [_random_pose(rng, glove.hand) for _ in range(6)]
    recs = _records(glove, angles, [_T(rng) for _ in angles])
    stream = as_stream(recs)
    mocap = _parse(bvh_text(recs, glove))
    for i in range(len(stream)):
        deg = np.degrees(stream.angles_rad[i])
        for k, d in enumerate(DIGITS):
            first, second, third = BVH_JOINTS[d]
            z, y, x = mocap.frame_joint_channels(i, first, ["Zrotation", "Yrotation", "Xrotation"])
            np.testing.assert_allclose([z, y, x], [deg[k, 0], deg[k, 1], 0.0], atol=0.01)
            for j, chain in ((second, 2), (third, 3)):
                vals = mocap.frame_joint_channels(i, j, ["Zrotation", "Yrotation", "Xrotation"])
                np.testing.assert_allclose(vals, [0.0, deg[k, chain], 0.0], atol=0.01)
    # the pose's degrees come back to the file's six decimals
    assert mocap.frame_joint_channel(0, "Index_PIP", "Yrotation") == pytest.approx(
        np.degrees(recs[0].digit("index").angles_rad[2]), abs=5e-7
    )


def _check_fk(mocap: Bvh, stream, glove, T_hold: list[np.ndarray]) -> None:
    for i in range(len(stream)):
        world = bvh_forward_kinematics(mocap, i)
        T = T_hold[i]
        np.testing.assert_allclose(world["Palm"][:3, :3], T[:3, :3], atol=1e-6)
        np.testing.assert_allclose(world["Palm"][:3, 3], T[:3, 3], atol=1e-4)  # mm
        pts = glove.hand.joint_points_palm(stream.angles_rad[i])  # (5, 4, 3) palm
        pts_camera = pts @ T[:3, :3].T + T[:3, 3]
        for k, d in enumerate(DIGITS):
            first, second, third = BVH_JOINTS[d]
            got = np.stack(
                [
                    world[BVH_BASES[d]][:3, 3],
                    world[first][:3, 3],
                    world[second][:3, 3],
                    world[third][:3, 3],
                    world[f"{third}/End"][:3, 3],
                ]
            )
            want = np.concatenate([pts_camera[k, :1], pts_camera[k]])
            np.testing.assert_allclose(got, want, atol=0.01, err_msg=f"{d} frame {i}")


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_bvh_forward_kinematics_reproduces_ours(handedness: str) -> None:
    glove = default_glove(handedness)  # type: ignore[arg-type]
    rng = np.random.default_rng(3)
    angles = [_random_pose(rng, glove.hand) for _ in range(5)]
    # the extremes: full abduction both ways, every joint at its limits
    lim = glove.hand.limits_rad()
    angles += [lim[..., 0], lim[..., 1]]
    Ts = [_T(rng) for _ in angles]
    poses = _records(glove, angles, Ts)
    stream = as_stream(poses)
    _check_fk(_parse(bvh_text(poses, glove)), stream, glove, stream.T_camera_palm)


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_fk_with_arbitrary_base_frames_and_gimbal_lock(handedness: str) -> None:
    rng = np.random.default_rng(4)
    glove = _tilted_glove(rng, handedness)
    angles = [_random_pose(rng, glove.hand) for _ in range(4)]
    Ts = [_T(rng) for _ in angles]
    Ts[1][:3, :3] = Rotation.from_euler("ZYX", [-40.0, -90.0, 0.0], degrees=True).as_matrix()
    poses = _records(glove, angles, Ts)
    stream = as_stream(poses)
    _check_fk(_parse(bvh_text(poses, glove)), stream, glove, stream.T_camera_palm)


def test_fk_of_a_rendered_sequence() -> None:
    from imageglove.bench import render_sequence
    from imageglove.camera import default_camera

    glove = default_glove()
    seq = render_sequence("scissors", default_camera(), glove, frames=6, seed=0)
    poses = [t.pose for t in seq.truth]
    stream = as_stream(poses)
    mocap = _parse(bvh_text(poses, glove))
    assert mocap.nframes == 6
    _check_fk(mocap, stream, glove, stream.T_camera_palm)


def test_euler_zyx_round_trip(rng: np.random.Generator) -> None:
    mats = [Rotation.random(random_state=rng).as_matrix() for _ in range(50)]
    mats += [
        Rotation.from_euler("ZYX", [a, b, 0.0], degrees=True).as_matrix()
        for a in (-170.0, 0.0, 35.0)
        for b in (-90.0, 90.0)
    ]
    for R in mats:
        z, y, x = euler_zyx_deg(R)
        back = _axis_rotation("Z", z) @ _axis_rotation("Y", y) @ _axis_rotation("X", x)
        np.testing.assert_allclose(back, R, atol=1e-9)


def test_lost_palm_holds_the_last_pose() -> None:
    glove = default_glove()
    rng = np.random.default_rng(5)
    angles = [_random_pose(rng, glove.hand) for _ in range(6)]
    T1, T4 = _T(rng), _T(rng)
    Ts: list[np.ndarray | None] = [None, T1, None, None, T4, None]
    poses = _records(glove, angles, Ts)
    stream = as_stream(poses)
    mocap = _parse(bvh_text(poses, glove))
    held = [T1, T1, T1, T1, T4, T4]  # before the first pose: the first pose
    _check_fk(mocap, stream, glove, held)


def test_no_palm_pose_at_all_puts_the_palm_at_the_origin() -> None:
    glove = default_glove()
    rng = np.random.default_rng(6)
    angles = [_random_pose(rng, glove.hand) for _ in range(3)]
    poses = _records(glove, angles, [None, None, None])
    stream = as_stream(poses)
    _check_fk(_parse(bvh_text(poses, glove)), stream, glove, [np.eye(4)] * 3)


def test_frame_time_from_fps_and_errors() -> None:
    glove = default_glove()
    rng = np.random.default_rng(7)
    one = _records(glove, [_random_pose(rng, glove.hand)], [_T(rng)])
    with pytest.raises(InputError, match="--fps"):
        bvh_text(one, glove)
    assert _parse(bvh_text(one, glove, fps=25.0)).frame_time == pytest.approx(0.04)
    with pytest.raises(InputError, match="positive"):
        bvh_text(one, glove, fps=0.0)
    # a median: one long gap does not change the frame time
    recs = _records(
        glove,
        [_random_pose(rng, glove.hand) for _ in range(5)],
        [_T(rng) for _ in range(5)],
        dt=0.02,
    )
    recs[4] = dataclasses.replace(recs[4], timestamp_s=1.0)
    assert _parse(bvh_text(recs, glove)).frame_time == pytest.approx(0.02, abs=1e-6)


# --------------------------------------------------------------------------- the CLI


def _stream_file(tmp_path: Path, handedness: str = "right", n: int = 4) -> tuple[Path, list]:
    glove = default_glove(handedness)  # type: ignore[arg-type]
    rng = np.random.default_rng(8)
    recs = _records(
        glove, [_random_pose(rng, glove.hand) for _ in range(n)], [_T(rng) for _ in range(n)]
    )
    path = tmp_path / "poses.jsonl"
    with PoseStreamWriter(path) as w:
        for r in recs:
            w.write(r)
    return path, recs


def _run_registered(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    export.register(sub)
    a = p.parse_args(argv)
    return int(a.handler(a))


def test_export_bvh_command_registered(tmp_path: Path) -> None:
    poses, _ = _stream_file(tmp_path)
    out = tmp_path / "hand.bvh"
    assert _run_registered(["export-bvh", str(poses), "--out", str(out), "--fps", "60"]) == 0
    mocap = _parse(out.read_text())
    assert mocap.nframes == 4
    assert mocap.frame_time == pytest.approx(1 / 60, abs=1e-8)


def test_export_bvh_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    poses, recs = _stream_file(tmp_path, "left")
    glove_path = tmp_path / "left.toml"
    save_glove(default_glove("left"), glove_path)
    out = tmp_path / "hand.bvh"
    assert main(["export-bvh", str(poses), "--out", str(out), "--glove", str(glove_path)]) == 0
    assert "4 frames" in capsys.readouterr().out
    mocap = _parse(out.read_text())
    assert mocap.frame_joint_channel(3, "Thumb_CM", "Zrotation") == pytest.approx(
        np.degrees(recs[3].digit("thumb").angles_rad[0]), abs=5e-7
    )
    stream = as_stream(list(read_poses(poses)))
    _check_fk(mocap, stream, default_glove("left"), stream.T_camera_palm)


def test_export_bvh_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    poses, _ = _stream_file(tmp_path, "left")
    out = tmp_path / "hand.bvh"
    # tracked with a left-hand profile, exported with the default right hand
    assert main(["export-bvh", str(poses), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not tracked with" in err and "--glove" in err and len(err.splitlines()) == 1
    assert not out.exists()
    assert main(["export-bvh", str(tmp_path / "missing.jsonl"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{not json\n{}\n")
    assert main(["export-bvh", str(bad), "--out", str(out)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    (tmp_path / "r").mkdir()
    right, _ = _stream_file(tmp_path / "r")
    assert main(["export-bvh", str(right), "--out", str(tmp_path / "no" / "dir.bvh")]) == 2
    assert "cannot write the BVH file" in capsys.readouterr().err


def test_write_bvh_unwritable(tmp_path: Path) -> None:
    glove = default_glove()
    rng = np.random.default_rng(9)
    poses = _records(glove, [_random_pose(rng, glove.hand)] * 2, [_T(rng)] * 2)
    with pytest.raises(InputError, match="cannot write"):
        write_bvh(poses, glove, tmp_path)  # a folder
