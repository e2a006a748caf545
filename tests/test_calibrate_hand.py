"""``imageglove calibrate hand``: fitting link lengths, bases and couplings to a recording."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.bench import render_sequence, track_sequence
from imageglove.calibrate.hand import (
    CalibrationOptions,
    HandCalibration,
    HandObservations,
    calibrate_hand,
    find_holds,
    mirrored_glove,
    observe,
    scaled_glove,
)
from imageglove.camera import default_camera
from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.evaluation import score
from imageglove.glove import GloveProfile, default_glove, load_glove, save_glove
from imageglove.hand import DIGITS, HandModel
from imageglove.io.sources import Frame
from imageglove.pipeline import Method, Tracker
from imageglove.synth.motions import MotionName, make_motion
from pose_factory import as_stream

CAMERA = default_camera()
START = default_glove("right", 185.0)
#: The calibration recordings: the motion's 19 s at 10 fps (the fit thins a 30 fps
#: recording to at most 240 frames anyway); and the frames of the scored fist.
CAL_FPS = 10.0
CAL_FRAMES = 186
FIST_FRAMES = 60


def _frames(seq) -> list[Frame]:
    return [
        Frame(k, float(t), im)
        for k, (im, t) in enumerate(zip(seq.images, seq.timestamps_s, strict=True))
    ]


def _perturbed(
    glove: GloveProfile, delta_mm: dict[str, tuple[float, float, float]]
) -> GloveProfile:
    digits = tuple(
        replace(d, lengths_mm=d.lengths_mm + np.array(delta_mm.get(d.name, (0, 0, 0))))
        for d in glove.hand.digits
    )
    return replace(glove, hand=HandModel(glove.handedness, digits))


#: Per-digit departures from the Buchholz ratios (mm): each digit longer or shorter than
#: the global scale says, not in proportion to its links.
PERTURBATION = {
    "thumb": (3.0, 2.0, 0.0),
    "index": (-4.0, -1.0, 0.0),
    "middle": (4.0, 2.0, 1.0),
    "ring": (0.0, -3.0, -2.0),
    "little": (-3.0, -2.0, 0.0),
}

TRUTHS = {
    "small": default_glove("right", 185.0 * 0.85),
    "large": default_glove("right", 185.0 * 1.15),
    "perturbed": _perturbed(default_glove("right", 185.0 * 0.95), PERTURBATION),
}


@pytest.fixture(scope="module")
def calibrations() -> dict[str, tuple[HandCalibration, HandObservations]]:
    out = {}
    for k, (name, truth) in enumerate(TRUTHS.items()):
        seq = render_sequence(
            MotionName.CALIBRATION.value, CAMERA, truth, frames=CAL_FRAMES, seed=10 + k, fps=CAL_FPS
        )
        obs = observe(_frames(seq), CAMERA, START)
        out[name] = (calibrate_hand(obs, CAMERA, START), obs)
    return out


def _fist_error(truth: GloveProfile, tracked_with: GloveProfile) -> tuple[float, float]:
    seq = render_sequence("fist", CAMERA, truth, frames=FIST_FRAMES, seed=3)
    est = track_sequence(seq, CAMERA, tracked_with, Method.FULL)
    s = score(as_stream(est), as_stream(list(seq.truth)))
    return s["fingertip_error_mm_median"], s["fingertip_error_mm_p95"]


# --------------------------------------------------------------------------- fast


def test_scaled_glove_is_the_default_of_that_length() -> None:
    a, b = scaled_glove(START, 0.85), default_glove("right", 185.0 * 0.85)
    for da, db in zip(a.hand.digits, b.hand.digits, strict=True):
        np.testing.assert_allclose(da.T_palm_base, db.T_palm_base, atol=1e-9)
        np.testing.assert_allclose(da.lengths_mm, db.lengths_mm, atol=1e-9)
    assert a.hand_length_mm == pytest.approx(b.hand_length_mm)


def test_mirrored_glove_is_the_other_hand() -> None:
    left = mirrored_glove(START)
    assert left.handedness == "left"
    ref = default_glove("left", 185.0)
    angles = np.radians(np.tile([10.0, 20.0, 30.0, 20.0], (5, 1)))
    np.testing.assert_allclose(left.hand.tips_palm(angles), ref.hand.tips_palm(angles), atol=1e-6)
    back = mirrored_glove(left)
    np.testing.assert_allclose(back.hand.tips_palm(angles), START.hand.tips_palm(angles), atol=1e-9)


def test_calibration_motion_holds_shapes_on_the_couplings() -> None:
    m = make_motion(
        MotionName.CALIBRATION,
        START,
        n_frames=CAL_FRAMES,
        fps=CAL_FPS,
        rng=np.random.default_rng(0),
    )
    for i, digit in enumerate(START.hand.digits):
        np.testing.assert_allclose(
            m.angles_rad[:, i],
            digit.clamp(digit.coupled_angles(m.angles_rad[:, i, 2], m.angles_rad[:, i, 0])),
            atol=1e-9,
        )
    still = np.all(np.abs(np.diff(m.angles_rad, axis=0)) < np.radians(0.05), axis=(1, 2))
    assert still.sum() >= 100  # the held shapes: twelve of about a second each
    # runs of still frames: twelve holds of 0.8 s or more
    edges = np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0]))
    runs = (edges[1::2] - edges[0::2]) / CAL_FPS
    assert np.count_nonzero(runs >= 0.8) == 12
    pip = np.degrees(m.angles_rad[:, 1:, 2])
    assert pip.min() < 8.0 and pip.max() > 70.0  # open to a fist
    assert np.degrees(np.ptp(m.angles_rad[:, 1:, 0], axis=0)).min() > 2.0  # spread


def test_no_marker_is_refused() -> None:
    blank = [
        Frame(k, k / 30.0, np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8))
        for k in range(5)
    ]
    obs = observe(blank, CAMERA, START)
    assert obs.marker_frames == 0
    with pytest.raises(InputError, match="marker .* is in none of the 5 frames"):
        calibrate_hand(obs, CAMERA, START)


def test_too_few_frames_are_refused() -> None:
    seq = render_sequence("calibrate", CAMERA, START, frames=12, seed=0)
    obs = observe(_frames(seq), CAMERA, START)
    assert obs.marker_frames == 12
    with pytest.raises(InputError, match="only 12 of 12 frames"):
        calibrate_hand(obs, CAMERA, START)


def test_frames_of_another_size_are_refused() -> None:
    with pytest.raises(InputError, match="frame 0: shape"):
        observe([Frame(0, 0.0, np.zeros((100, 100, 3), np.uint8))], CAMERA, START)


def _one_line_error(code: int, err: str, text: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], err


def test_cli_refuses_a_corrupt_recording(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "rec.mp4"
    bad.write_bytes(b"not a video")
    glove = tmp_path / "glove.toml"
    save_glove(START, glove)
    code = main(
        [
            "calibrate",
            "hand",
            str(bad),
            "--glove",
            str(glove),
            "--out",
            str(tmp_path / "fitted.toml"),
        ]
    )
    _one_line_error(code, capsys.readouterr().err, "cannot open this video")
    assert not (tmp_path / "fitted.toml").exists()


def test_cli_refuses_a_missing_profile(tmp_path: Path, capsys) -> None:
    code = main(
        [
            "calibrate",
            "hand",
            str(tmp_path),
            "--glove",
            str(tmp_path / "none.toml"),
            "--out",
            str(tmp_path / "fitted.toml"),
        ]
    )
    _one_line_error(code, capsys.readouterr().err, "glove profile not found")


# --------------------------------------------------------------------------- slow


def test_holds_are_found_without_a_model(rng) -> None:
    # a cap fixed in the palm frame seen from a rocking palm: one hold; then it moves
    R = np.stack(
        [
            cv2.Rodrigues(np.array([0.0, a, 0.0]))[0]
            for a in np.radians(10.0 * np.sin(np.linspace(0, 6, 30)))
        ]
    )
    C = np.einsum("fji,j->fi", R, np.array([0.0, 0.0, -450.0]))  # camera centre, palm frame
    # still for 1.5 s, then moving along the digit (3 mm a frame)
    k = np.arange(30)[:, None]
    tip = np.array([10.0, 80.0, 5.0]) + np.where(k < 15, 0.0, 3.0 * (k - 15)) * [0.0, 1.0, 0.3]
    e = tip - C
    e += 1e-4 * rng.standard_normal(e.shape)
    e /= np.linalg.norm(e, axis=-1, keepdims=True)
    Cs, es = np.repeat(C[:, None], 5, axis=1), np.repeat(e[:, None], 5, axis=1)
    seen = np.zeros((30, 5), bool)
    seen[:, 1] = True
    holds = find_holds(
        Cs,
        es,
        np.full(30, 450.0),
        np.arange(30) / 10.0,
        seen,
        focal_px=600.0,
        tolerance_px=0.7,
        min_duration_s=0.4,
        min_frames=3,
    )
    assert len(holds) == 1
    d, frames, p = holds[0]
    assert d == 1 and frames[0] == 0 and frames[-1] in (14, 15)
    np.testing.assert_allclose(p, [10.0, 80.0, 5.0], atol=0.5)


def test_options_are_validated() -> None:
    with pytest.raises(InputError, match="hold_tolerance_px"):
        CalibrationOptions(hold_tolerance_px=0.0)
    with pytest.raises(ValueError):
        CalibrationOptions(models=("everything",))  # type: ignore[arg-type]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["small", "large", "perturbed"])
def test_recovers_the_link_lengths(calibrations, name: str) -> None:
    result, _ = calibrations[name]
    truth = TRUTHS[name]
    errors = np.array(
        [d.lengths_mm - t.lengths_mm for d, t in zip(result.digits, truth.hand.digits, strict=True)]
    )
    base_errors = np.array(
        [
            np.linalg.norm(d.base_mm - t.T_palm_base[:3, 3])
            for d, t in zip(result.digits, truth.hand.digits, strict=True)
        ]
    )
    print(
        f"\n{name}: size {result.scale:.3f}, rms {result.rms_px:.3f} px, holds "
        f"{result.holds}; length errors (mm) by digit\n{np.round(errors, 2)}\n"
        f"base errors (mm) {np.round(base_errors, 2)}; models "
        f"{[d.model.value for d in result.digits]}"
    )
    assert result.converged
    assert result.rms_px < 0.5
    assert all(d.holds >= 10 for d in result.digits)  # every shape held, nearly
    assert '"rms_px"' in json.dumps(result.report())
    assert np.abs(errors).max() < 3.0, dict(zip(DIGITS, errors.round(2).tolist(), strict=True))
    assert base_errors.max() < 3.0
    # uniform scale alone would miss the perturbed digits by up to 5 mm
    if name == "perturbed":
        uniform = scaled_glove(START, result.scale)
        miss = np.array(
            [
                u.lengths_mm - t.lengths_mm
                for u, t in zip(uniform.hand.digits, truth.hand.digits, strict=True)
            ]
        )
        assert np.abs(miss).max() > 3.5


@pytest.mark.slow
@pytest.mark.parametrize("name", ["small", "large"])
def test_calibrated_profile_tracks_better(calibrations, name: str) -> None:
    result, _ = calibrations[name]
    truth = TRUTHS[name]
    before = _fist_error(truth, START)
    after = _fist_error(truth, result.glove)
    print(
        f"\n{name}: fist fingertip error median/p95 before {before[0]:.2f}/{before[1]:.2f} "
        f"mm, after {after[0]:.2f}/{after[1]:.2f} mm"
    )
    assert before[0] > 8.0
    assert after[0] < 1.5 and after[0] < 0.1 * before[0]
    # the p95 sits on a knife's edge: even the true profile scaled by 1.005 (0.4 mm on a
    # finger) puts ~8 % of this fist's fingertips on the wrong branch (p95 83 mm), a
    # property of the tracker's branch choice; the fit is close enough to stay clear of it
    assert after[1] < 10.0


@pytest.mark.slow
def test_left_profile_for_a_right_hand_is_refused(calibrations) -> None:
    _, obs = calibrations["large"]
    with pytest.raises(InputError, match="shows a right hand but the profile is for a left"):
        calibrate_hand(obs, CAMERA, default_glove("left", 185.0))


@pytest.mark.slow
def test_cli_writes_a_profile_the_tracker_uses(tmp_path: Path, capsys) -> None:
    truth = TRUTHS["large"]
    seq = render_sequence("calibrate", CAMERA, truth, frames=CAL_FRAMES, seed=21, fps=CAL_FPS)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(seq.images):
        cv2.imwrite(str(folder / f"{k:05d}.png"), img)
    start, out = tmp_path / "glove.toml", tmp_path / "fitted.toml"
    save_glove(START, start)
    code = main(
        [
            "calibrate",
            "hand",
            str(folder),
            "--glove",
            str(start),
            "--out",
            str(out),
            "--fps",
            str(CAL_FPS),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "px RMS" in text and f"wrote {out}" in text
    fitted = load_glove(out)
    for d, t in zip(fitted.hand.digits, truth.hand.digits, strict=True):
        np.testing.assert_allclose(d.lengths_mm, t.lengths_mm, atol=3.0)
    pose = Tracker(CAMERA, fitted).process(seq.images[0], 0.0)
    assert pose.T_camera_palm is not None
