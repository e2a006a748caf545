"""Recorded hand motion: the BVH and Qualisys parsers, the ManipNet joint mapping (against a
synthetic skeleton with known angles, then on the real files), the hand_embodiment
fingertip fit and its held-out markers, and the renders they drive.

The real recordings are read from ../shared/data/mocap and the tests that need them skip
when it is absent; the bounds on them were measured on those files (see the module
docstring of ``imageglove.synth.mocap``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imageglove.camera import default_camera
from imageglove.errors import InputError
from imageglove.glove import default_glove
from imageglove.synth import GloveRenderer, Motion, mocap
from imageglove.synth.mocap import (
    MocapMotion,
    hinge_channel,
    load_hand_embodiment,
    load_manipnet,
    local_rotation,
    manipnet_angles,
    parse_bvh,
    parse_qualisys_tsv,
)

GLOVE = default_glove()
LIMITS = GLOVE.hand.limits_rad()

TINY_BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 0.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Knee
\t{
\t\tOFFSET 0.0 -1.5 0.25
\t\tCHANNELS 3 Yrotation Xrotation Zrotation
\t\tJOINT Ankle
\t\t{
\t\t\tOFFSET 0.0 -2.0 0.0
\t\t\tCHANNELS 3 Yrotation Xrotation Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.0 0.0 0.5
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0083333
1 2 3 10 20 30 40 0 0 0 5 0
1 2 3 10 20 30 41 0 10 0 5 0
1 2 3 10 20 30 42 0 20 0 5 0
"""


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


# --------------------------------------------------------------------------- BVH parser


def test_tiny_bvh_parses_hierarchy_channels_and_motion() -> None:
    bvh = parse_bvh(TINY_BVH)
    assert [j.name for j in bvh.joints] == ["Hips", "Knee", "Ankle"]
    assert [j.parent for j in bvh.joints] == [-1, 0, 1]
    assert bvh.joints[0].channels == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Xrotation",
        "Yrotation",
    )
    assert [j.first_channel for j in bvh.joints] == [0, 6, 9]
    np.testing.assert_array_equal(bvh.joints[1].offset, [0.0, -1.5, 0.25])
    assert bvh.joints[1].end_offset is None
    np.testing.assert_array_equal(bvh.joints[2].end_offset, [0.0, 0.0, 0.5])
    assert len(bvh) == 3 and bvh.motion.shape == (3, 12)
    assert bvh.frame_time_s == pytest.approx(1 / 120, rel=1e-4)
    np.testing.assert_array_equal(bvh.channel_values("Knee")[:, 0], [40, 41, 42])
    np.testing.assert_array_equal(bvh.channel_values("Ankle"), [[0, 5, 0]] * 3)


def test_local_rotation_composes_channels_in_declared_order() -> None:
    bvh = parse_bvh(TINY_BVH)
    np.testing.assert_allclose(
        local_rotation(bvh, "Knee")[2], _rot("y", 42) @ _rot("x", 0) @ _rot("z", 20), atol=1e-12
    )
    np.testing.assert_allclose(
        local_rotation(bvh, "Hips")[0], _rot("z", 10) @ _rot("x", 20) @ _rot("y", 30), atol=1e-12
    )
    # Z moves 20°, Y 2°: Z is the hinge.
    assert hinge_channel(bvh, "Knee") == "Zrotation"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (TINY_BVH.replace("MOTION", "MOTON"), "expected 'MOTION'"),
        (TINY_BVH.replace("5 0\n", "5\n", 1), "holds 35"),
        (TINY_BVH.replace("42 0 20", "42 x 20"), "not a number"),
        (
            TINY_BVH.replace(
                "CHANNELS 3 Yrotation Xrotation Zrotation\n\t\tJOINT",
                "CHANNELS 3 Yrotation Xrotation Wrotation\n\t\tJOINT",
            ),
            "line 9",
        ),
        (TINY_BVH.replace("ROOT Hips", "ROOT"), "line"),
    ],
)
def test_malformed_bvh_says_where(text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        parse_bvh(text, where="tiny.bvh")


# --------------------------------------------------------------------------- ManipNet mapping


def _synthetic_manipnet(flex_deg: np.ndarray, abd_deg: np.ndarray, thumb_deg: np.ndarray) -> str:
    """A ManipNet-shaped right hand in left-handed (Unity) coordinates with hinge joints:
    fingers along −x, the index at +y, the palm toward −z. Each finger's MCP turns ``Z``
    (abduction, toward −y for positive values) then ``Y`` (flexion), PIP and DIP ``Y``;
    a positive ``Y`` bends a −x bone toward +z, so flexion is ``−Y``. ``flex_deg`` (F, 4,
    3), ``abd_deg`` (F, 4), ``thumb_deg`` (F, 4): CMC FE, CMC AA, MP, IP as ``−Y``."""
    fingers = {"INDEX": 0.25, "MIDDLE": 0.0, "RING": -0.2, "PINKY": -0.4}
    lines = [
        "HIERARCHY",
        "ROOT WRIST",
        "{",
        "OFFSET 0 0 0",
        "CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation",
    ]
    thumb = [
        ("THUMB_CMC_FE", "-0.2 0.15 -0.05"),
        ("THUMB_CMC_AA", "-0.25 0.15 0"),
        ("THUMB_MCP_FE", "-0.35 0.1 0"),
        ("THUMB_IP_FE", "-0.3 0 0"),
    ]
    for name, off in thumb:
        lines += [f"JOINT {name}", "{", f"OFFSET {off}", "CHANNELS 3 Zrotation Yrotation Xrotation"]
    lines += ["End Site", "{", "OFFSET 0 0 0", "}"] + ["}"] * 4
    for f, y in fingers.items():
        lines += [
            f"JOINT {f}_MCP",
            "{",
            f"OFFSET -1.0 {y} 0",
            "CHANNELS 3 Zrotation Yrotation Xrotation",
            f"JOINT {f}_PIP_FE",
            "{",
            "OFFSET -0.45 0 0",
            "CHANNELS 3 Zrotation Yrotation Xrotation",
            f"JOINT {f}_DIP_FE",
            "{",
            "OFFSET -0.28 0 0",
            "CHANNELS 3 Zrotation Yrotation Xrotation",
            "End Site",
            "{",
            "OFFSET 0 0 0",
            "}",
            "}",
            "}",
            "}",
        ]
    lines += ["}", "MOTION", f"Frames: {len(flex_deg)}", "Frame Time: 0.00833333"]
    for k in range(len(flex_deg)):
        row = [0.0] * 6
        for j in range(4):
            row += [0.0, -thumb_deg[k, j], 0.0]
        for i in range(4):
            row += [
                abd_deg[k, i],
                -flex_deg[k, i, 0],
                0.0,
                0.0,
                -flex_deg[k, i, 1],
                0.0,
                0.0,
                -flex_deg[k, i, 2],
                0.0,
            ]
        lines.append(" ".join(f"{v:.6f}" for v in row))
    return "\n".join(lines) + "\n"


def test_manipnet_mapping_recovers_known_hinge_angles(rng: np.random.Generator) -> None:
    n = 40
    phase = np.linspace(0.0, 2.0 * np.pi, n)[:, None]
    flex = np.stack([10.0 + 30.0 * (1 + np.sin(phase + k)) for k in range(3)], axis=-1)
    flex = np.repeat(flex, 4, axis=1) + rng.uniform(0.0, 5.0, (1, 4, 3))
    abd = 8.0 * np.sin(phase + np.arange(4))  # zero mean: the hand's axes are the file's
    thumb = np.array([5.0, 5.0, 10.0, 10.0]) * (1 + np.sin(phase + np.arange(4))) + 5.0
    angles = np.degrees(manipnet_angles(parse_bvh(_synthetic_manipnet(flex, abd, thumb)), GLOVE))
    np.testing.assert_allclose(angles[:, 1:, 1:], flex, atol=1e-6)  # MCP, PIP, DIP
    # Positive Z turns the finger toward −y, away from the index: ulnar.
    np.testing.assert_allclose(angles[:, 1:, 0], -abd, atol=0.5)
    np.testing.assert_allclose(angles[:, 0, 2:], thumb[:, 2:], atol=1e-6)  # MP, IP


def test_manipnet_mapping_is_the_same_for_a_left_glove(rng: np.random.Generator) -> None:
    flex = rng.uniform(0.0, 60.0, (5, 4, 3))
    text = _synthetic_manipnet(flex, rng.uniform(-5, 5, (5, 4)), rng.uniform(5, 30, (5, 4)))
    bvh = parse_bvh(text)
    np.testing.assert_allclose(
        manipnet_angles(bvh, default_glove("left")), manipnet_angles(bvh, GLOVE), atol=1e-9
    )


def test_manipnet_mapping_needs_the_hand_joints() -> None:
    with pytest.raises(InputError, match="missing joints.*THUMB_CMC_FE"):
        manipnet_angles(parse_bvh(TINY_BVH), GLOVE)


# --------------------------------------------------------------------------- fingertip fit


@pytest.mark.parametrize("digit_index", range(5))
def test_fit_digit_puts_the_tip_marker_back(digit_index: int, rng: np.random.Generator) -> None:
    digit = GLOVE.hand.digits[digit_index]
    lo, hi = digit.limits_rad[:, 0], digit.limits_rad[:, 1]
    truth = rng.uniform(lo, lo + 0.8 * (hi - lo), (50, 4))
    standoff = digit.radius_mm + mocap.MARKER_STANDOFF_MM
    goals = mocap._tip_markers_palm(digit, truth, standoff)
    angles, residual = mocap.fit_digit(digit, goals, standoff_mm=standoff)
    assert np.all(angles >= lo) and np.all(angles <= hi)
    # A tip fixes three of the four joints: compare where the marker lands, not angles.
    np.testing.assert_allclose(mocap._tip_markers_palm(digit, angles, standoff), goals, atol=1.0)
    assert np.median(residual) < 0.05


# --------------------------------------------------------------------------- Qualisys parser


def test_qualisys_tsv_parses_header_trailing_tab_and_lost_markers() -> None:
    text = (
        "NO_OF_FRAMES\t3\r\nFREQUENCY\t100\r\nMARKER_NAMES\ta\tb\r\n"
        "Frame\tTime\ta X\ta Y\ta Z\tb X\tb Y\tb Z\t\r\n"
        "1\t0.00\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\r\n"
        "2\t0.01\t1.5\t2.5\t3.5\t\t\t\r\n"
        "3\t0.02\tnan\tnan\tnan\t4.5\t5.5\t6.5\r\n"
    )
    rec = parse_qualisys_tsv(text)
    assert rec.marker_names == ("a", "b") and rec.frequency_hz == 100.0 and len(rec) == 3
    np.testing.assert_array_equal(rec.marker("a")[0], [1.0, 2.0, 3.0])
    assert np.isnan(rec.marker("b")[1]).all() and np.isnan(rec.marker("a")[2]).all()
    np.testing.assert_array_equal(rec.marker("b")[2], [4.5, 5.5, 6.5])
    with pytest.raises(InputError, match="no marker 'c'"):
        rec.marker("c")


def test_qualisys_tsv_columns_must_match_marker_names() -> None:
    text = "FREQUENCY\t100\nMARKER_NAMES\ta\nFrame\tTime\tb X\tb Y\tb Z\n1\t0\t1\t2\t3\n"
    with pytest.raises(InputError, match="line 3"):
        parse_qualisys_tsv(text)


# --------------------------------------------------------------------------- the motion type


def test_mocap_motion_validates() -> None:
    n = 3
    T = np.tile(np.eye(4), (n, 1, 1))
    kw = dict(timestamps_s=np.arange(n) / 30.0, T_camera_palm=T, angles_rad=np.zeros((n, 5, 4)))
    m = MocapMotion(name="mocap:test", **kw)
    assert isinstance(m, Motion) and m.name == "mocap:test" and len(m) == n
    with pytest.raises(InputError, match="mocap:"):
        MocapMotion(name="fist", **kw)
    with pytest.raises(InputError, match="clipped_fraction"):
        MocapMotion(name="mocap:test", clipped_fraction=np.zeros(4), **kw)
    with pytest.raises(InputError, match="tip_residual_mm"):
        MocapMotion(name="mocap:test", tip_residual_mm=np.zeros((n, 4)), **kw)


def test_no_recordings_no_motions(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mocap, "shared_mocap_dir", lambda: None)
    assert mocap.mocap_motions(GLOVE, frames=10) == []


# --------------------------------------------------------------------------- the real files


@pytest.fixture(scope="module")
def mocap_dir() -> Path:
    d = mocap.shared_mocap_dir()
    if d is None:
        pytest.skip("../shared/data/mocap is not present")
    return d


@pytest.fixture(scope="module")
def manipnet(mocap_dir: Path) -> list[MocapMotion]:
    return [load_manipnet(p, GLOVE) for p in sorted((mocap_dir / "manipnet").glob("*.bvh"))]


@pytest.fixture(scope="module")
def hand_embodiment(mocap_dir: Path) -> MocapMotion:
    return load_hand_embodiment(
        mocap_dir / "hand_embodiment" / "recording.tsv", GLOVE, max_frames=600
    )


@pytest.mark.realdata
@pytest.mark.parametrize("stem", ["cup1", "mug1"])
def test_manipnet_files_parse(mocap_dir: Path, stem: str) -> None:
    bvh = mocap.read_bvh(mocap_dir / "manipnet" / f"{stem}_rightHand.bvh")
    assert len(bvh) == 4000 and bvh.frame_time_s == pytest.approx(1 / 120, rel=1e-4)
    assert len(bvh.joints) == 17 and bvh.motion.shape[1] == 6 + 16 * 3
    assert bvh.joints[0].channels[3:] == ("Yrotation", "Xrotation", "Zrotation")
    assert all(j.channels == ("Yrotation", "Xrotation", "Zrotation") for j in bvh.joints[1:])
    for j in bvh.joints[1:]:
        expected = "Yrotation" if j.name.endswith("_MCP") else "Zrotation"
        assert hinge_channel(bvh, j.name) == expected, j.name


@pytest.mark.realdata
def test_manipnet_motion_is_real_and_inside_the_limits(manipnet: list[MocapMotion]) -> None:
    assert [m.name for m in manipnet] == ["mocap:manipnet-cup1", "mocap:manipnet-mug1"]
    for m in manipnet:
        a = m.angles_rad
        assert len(m) == 1000  # 4000 frames at 120 Hz → 33.3 s at 30 fps
        np.testing.assert_allclose(np.diff(m.timestamps_s), 1 / 30.0)
        assert np.all(a >= LIMITS[..., 0]) and np.all(a <= LIMITS[..., 1])
        assert np.all((m.clipped_fraction >= 0) & (m.clipped_fraction <= 1))
        d = np.degrees(a)
        assert np.all(np.ptp(d[:, 1:, 2], axis=0) > 30.0)  # every PIP moves
        assert np.all(np.ptp(d[:, 1:, 1], axis=0) > 15.0)  # and every MCP
        # The coupling is broken: DIP is no fixed multiple of PIP.
        bent = d[:, 1:, 2] > 20.0
        ratio = d[:, 1:, 3][bent] / d[:, 1:, 2][bent]
        assert np.percentile(ratio, 90) - np.percentile(ratio, 10) > 0.8
        off = d[:, 1:, 3] - 2.0 / 3.0 * d[:, 1:, 2]
        assert np.percentile(off, 90) - np.percentile(off, 10) > 40.0


@pytest.mark.realdata
def test_real_motions_are_smooth(manipnet: list[MocapMotion], hand_embodiment: MocapMotion) -> None:
    for m in [*manipnet, hand_embodiment]:
        step_deg = np.degrees(np.abs(np.diff(m.angles_rad, axis=0)))
        # Fast real finger motion reaches ~20° a frame; ManipNet also holds a joint and
        # then jumps (35° in one 1/30 s at most).
        assert np.percentile(step_deg, 99) < 12.0, m.name
        assert step_deg.max() < 40.0, m.name
        palm_step_mm = np.linalg.norm(np.diff(m.T_camera_palm[:, :3, 3], axis=0), axis=1)
        assert palm_step_mm.max() < 3.0, m.name


@pytest.mark.realdata
def test_manipnet_is_deterministic(mocap_dir: Path, manipnet: list[MocapMotion]) -> None:
    again = load_manipnet(mocap_dir / "manipnet" / "cup1_rightHand.bvh", GLOVE, max_frames=90)
    np.testing.assert_array_equal(again.angles_rad, manipnet[0].angles_rad[:90])
    np.testing.assert_array_equal(again.clipped_fraction.shape, (5, 4))
    other = load_manipnet(
        mocap_dir / "manipnet" / "cup1_rightHand.bvh",
        GLOVE,
        max_frames=90,
        rng=np.random.default_rng(1),
    )
    np.testing.assert_array_equal(other.angles_rad, again.angles_rad)
    assert not np.allclose(other.T_camera_palm, again.T_camera_palm)


@pytest.mark.realdata
def test_hand_embodiment_recording_parses(mocap_dir: Path) -> None:
    rec = mocap.read_qualisys_tsv(mocap_dir / "hand_embodiment" / "recording.tsv")
    assert len(rec) == 6000 and rec.frequency_hz == 100.0 and len(rec.marker_names) == 21
    lost = np.isnan(rec.positions_mm).any(axis=-1).sum(axis=0)
    assert lost[rec.marker_names.index("thumb_tip")] == 493
    assert lost[rec.marker_names.index("hand_top")] == 0


@pytest.mark.realdata
def test_hand_embodiment_fit_reaches_the_tips_and_predicts_the_middles(
    hand_embodiment: MocapMotion,
) -> None:
    m = hand_embodiment
    assert m.name == "mocap:hand_embodiment" and len(m) == 600
    assert np.all(m.angles_rad >= LIMITS[..., 0]) and np.all(m.angles_rad <= LIMITS[..., 1])
    assert m.tip_residual_mm is not None and m.middle_residual_mm is not None
    tip, middle = m.tip_residual_mm, m.middle_residual_mm
    assert np.isnan(tip[:, 0]).any()  # the thumb tip is lost in places
    # Measured on the first 20 s: tips median 0.14 mm, 95th percentile 2.8 mm; the
    # held-out middle markers median 2.5 mm, 95th percentile 28 mm (flexed fingers).
    assert np.nanmedian(tip) < 1.0 and np.nanpercentile(tip, 95) < 5.0
    assert np.nanmedian(middle) < 5.0 and np.nanpercentile(middle, 95) < 35.0
    assert np.all(np.ptp(np.degrees(m.angles_rad[:, 1:, 2]), axis=0) > 30.0)


@pytest.mark.realdata
def test_hand_embodiment_is_deterministic(mocap_dir: Path, hand_embodiment: MocapMotion) -> None:
    again = load_hand_embodiment(
        mocap_dir / "hand_embodiment" / "recording.tsv", GLOVE, max_frames=600
    )
    np.testing.assert_array_equal(again.angles_rad, hand_embodiment.angles_rad)
    np.testing.assert_array_equal(again.T_camera_palm, hand_embodiment.T_camera_palm)


@pytest.mark.realdata
def test_mocap_motions_lists_every_recording(mocap_dir: Path) -> None:
    motions = mocap.mocap_motions(GLOVE, frames=12, fps=15.0)
    assert [m.name for m in motions] == [
        "mocap:manipnet-cup1",
        "mocap:manipnet-mug1",
        "mocap:hand_embodiment",
    ]
    assert all(len(m) == 12 for m in motions)
    np.testing.assert_allclose(motions[0].timestamps_s, np.arange(12) / 15.0)


@pytest.mark.realdata
def test_renders_show_the_marker(manipnet: list[MocapMotion], hand_embodiment: MocapMotion) -> None:
    camera = default_camera()
    for m in [*manipnet, hand_embodiment]:
        renderer = GloveRenderer(camera, GLOVE, rng=np.random.default_rng(0))
        frames = np.linspace(0, len(m) - 1, 12).astype(int)
        visible = np.array(
            [
                renderer.render(m.T_camera_palm[k], m.angles_rad[k]).truth.marker_visible_fraction
                for k in frames
            ]
        )
        assert np.mean(visible > 0.9) >= 0.9, (m.name, visible)
