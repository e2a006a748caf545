"""``imageglove calibrate colors``: learning the cap colours, the profile's [colors] table."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.bench import RenderedSequence, render_sequence, track_sequence
from imageglove.calibrate.colors import (
    apply_gains,
    calibrate_colors,
    paper_gains,
    with_colors,
)
from imageglove.camera import default_camera
from imageglove.cli import main
from imageglove.color import (
    COLOR_SPACES,
    ColorGaussian,
    ColorModel,
    build_lut,
    chromaticity,
    lut_for,
    lut_from_model,
)
from imageglove.errors import InputError
from imageglove.evaluation import score
from imageglove.glove import (
    GloveProfile,
    default_glove,
    glove_from_toml,
    glove_to_toml,
    load_glove,
    save_glove,
)
from imageglove.pipeline import Method
from imageglove.synth.render import PAPER_RGB, SceneOptions, white_balance_gains
from pose_factory import as_stream

WARM = SceneOptions(color_temperature_k=3000.0)
NEUTRAL = SceneOptions()
CAL_FRAMES = 8


def _render(
    name: str, scene: SceneOptions, *, frames: int, seed: int, glove: GloveProfile | None = None
) -> RenderedSequence:
    return render_sequence(
        name, default_camera(), glove or default_glove(), frames=frames, seed=seed, scene=scene
    )


@pytest.fixture(scope="module")
def warm_calibration_frames() -> RenderedSequence:
    # a moving hand: caps at several orientations and shades, not the test sequence's draw
    return _render("free", WARM, frames=CAL_FRAMES, seed=11)


def _track(seq: RenderedSequence, glove: GloveProfile) -> dict[str, float]:
    est = track_sequence(seq, default_camera(), glove, Method.FULL)
    return score(as_stream(est), as_stream(list(seq.truth)))


def _random_model(rng: np.random.Generator, space: str = "hs") -> ColorModel:
    def gaussian() -> ColorGaussian:
        a = rng.normal(size=(2, 2)) * 1e-2
        return ColorGaussian(rng.normal(size=2), a @ a.T + 1e-5 * np.eye(2))

    return ColorModel(
        space,
        tuple(gaussian() for _ in range(5)),
        rng.uniform(5.0, 30.0, 5),
        tuple(gaussian() for _ in range(3)),
        min_value=float(rng.uniform(10, 80)),
    )


# --------------------------------------------------------------------------- colour model


@pytest.mark.parametrize("space", ["rg", "hs"])
def test_scale_invariant_spaces_ignore_exposure(space: str, rng: np.random.Generator) -> None:
    rgb = rng.uniform(20, 120, size=(50, 3))
    np.testing.assert_allclose(chromaticity(rgb, space), chromaticity(2.0 * rgb, space), atol=1e-12)


def test_ab_space_matches_opencv_lab() -> None:
    rgb = np.array([[216, 38, 42], [31, 160, 69], [242, 242, 238]], dtype=np.uint8)
    lab = cv2.cvtColor(rgb[None], cv2.COLOR_RGB2Lab)[0].astype(float) - (0, 128, 128)
    np.testing.assert_allclose(chromaticity(rgb, "ab"), lab[:, 1:], atol=1.0)


def test_unknown_space_is_an_input_error() -> None:
    with pytest.raises(InputError, match="colour space 'xyz'"):
        chromaticity(np.zeros((1, 3)), "xyz")


@pytest.mark.parametrize(
    "cov", [[[1.0, 0.0], [0.0, -1.0]], [[1.0, 2.0], [2.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]]
)
def test_gaussian_rejects_non_positive_definite(cov: list[list[float]]) -> None:
    with pytest.raises(InputError, match="positive definite"):
        ColorGaussian(np.zeros(2), np.array(cov))


def test_profile_without_colors_keeps_the_nominal_table() -> None:
    glove = default_glove()
    assert glove.colors is None
    np.testing.assert_array_equal(lut_for(glove).table, build_lut(glove.cap_colors_rgb).table)


def test_lut_from_model_labels_each_cap_mean_and_rejects_background() -> None:
    # caps at the five nominal colours' chromaticities; background the glove's grey
    glove = default_glove()
    x = chromaticity(glove.cap_colors_rgb, "rg")
    caps = tuple(ColorGaussian(m, 1e-4 * np.eye(2)) for m in x)
    grey = ColorGaussian(chromaticity(np.array([186.0, 186.0, 180.0]), "rg"), 1e-3 * np.eye(2))
    lut = lut_from_model(ColorModel("rg", caps, np.full(5, 16.0), (grey,)))
    q = glove.cap_colors_rgb >> 3
    np.testing.assert_array_equal(lut.table[q[:, 2], q[:, 1], q[:, 0]], np.arange(1, 6))
    assert lut.table[186 >> 3, 186 >> 3, 180 >> 3] == 0  # grey cloth
    assert lut.table[1, 0, 3] == 0  # too dark for any class


# --------------------------------------------------------------------------- TOML


@pytest.mark.parametrize("space", COLOR_SPACES)
def test_colors_toml_round_trip(space: str, rng: np.random.Generator) -> None:
    model = _random_model(rng, space)
    glove = with_colors(default_glove(), model)
    back = glove_from_toml(glove_to_toml(glove), "glove.toml")
    assert back.colors is not None
    assert back.colors.space == space
    assert back.colors.min_value == model.min_value
    np.testing.assert_array_equal(back.colors.thresholds, model.thresholds)
    for a, b in zip(
        back.colors.caps + back.colors.background, model.caps + model.background, strict=True
    ):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.covariance, b.covariance)
    assert len(back.colors.background) == len(model.background)
    assert glove_to_toml(back) == glove_to_toml(glove)


def test_profile_without_colors_table_parses_as_before() -> None:
    text = glove_to_toml(default_glove())
    assert "[colors]" not in text
    assert glove_from_toml(text).colors is None


def _edit(text: str, old: str, new: str, count: int = 1) -> str:
    assert old in text, old
    return text.replace(old, new, count)


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda t: re.sub(r'space = "\w+"', 'space = "xyz"', t), "glove.toml.colors.space"),
        (
            lambda t: re.sub(r"(\[colors\.caps\.index\]\nmean = )\[[^\]]*\]", r"\1[1.0]", t),
            "glove.toml.colors.caps.index.mean",
        ),
        (
            lambda t: re.sub(
                r"(\[colors\.caps\.ring\]\nmean = [^\n]*\ncovariance = )[^\n]*",
                r"\1[[1.0, 0.0], [0.0, -2.0]]",
                t,
            ),
            "glove.toml.colors.caps.ring.covariance",
        ),
        (
            lambda t: re.sub(
                r"(\[colors\.caps\.thumb\]\nmean = [^\n]*\ncovariance = )[^\n]*",
                r"\1[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]",
                t,
            ),
            "glove.toml.colors.caps.thumb.covariance",
        ),
        (
            lambda t: re.sub(r"threshold = [^\n]*", "threshold = -3.0", t, count=1),
            "glove.toml.colors.caps.thumb.threshold",
        ),
        (
            lambda t: t.split("[[colors.background]]")[0],
            "glove.toml.colors: missing field 'background'",
        ),
        (
            lambda t: re.sub(
                r"(\[\[colors\.background\]\]\nmean = [^\n]*\ncovariance = )[^\n]*",
                r"\1[[1.0, 5.0], [5.0, 1.0]]",
                t,
                count=1,
            ),
            "glove.toml.colors.background[0].covariance",
        ),
    ],
)
def test_colors_validation_names_the_file_and_key(edit, key: str, rng: np.random.Generator) -> None:
    text = glove_to_toml(with_colors(default_glove(), _random_model(rng)))
    with pytest.raises(InputError) as info:
        glove_from_toml(edit(text), "glove.toml")
    assert re.match(re.escape(key) + r"(\[\d\])?(: |$)", str(info.value)), str(info.value)


# --------------------------------------------------------------------------- calibration


def test_paper_gains_undo_the_rendered_cast(warm_calibration_frames: RenderedSequence) -> None:
    camera, glove = default_camera(), default_glove()
    img = warm_calibration_frames.images[0]
    T = warm_calibration_frames.truth[0].pose.T_camera_palm
    gains = paper_gains(img[..., ::-1], T, glove, camera)
    assert gains is not None
    cast = white_balance_gains(3000.0, 5500.0)
    # the gains make the cast paper grey: gains · cast · paper is the same on every channel
    paper = (np.array(PAPER_RGB) / 255.0) ** 2.2
    product = gains * cast * paper
    np.testing.assert_allclose(product / product[1], 1.0, atol=0.04)


def test_apply_gains_identity(rng: np.random.Generator) -> None:
    rgb = rng.integers(0, 256, size=(100, 3)).astype(np.uint8)
    np.testing.assert_array_equal(apply_gains(rgb, np.ones(3)), rgb)


@pytest.mark.slow
def test_calibration_under_warm_light_separates_the_caps(
    warm_calibration_frames: RenderedSequence,
) -> None:
    cal = calibrate_colors(warm_calibration_frames.images, default_camera(), default_glove())
    assert len(cal.frames_used) >= CAL_FRAMES // 2  # the thumb crosses the marker later
    assert np.all(cal.pixel_counts > 200)
    assert {s.space for s in cal.scores} == set(COLOR_SPACES)
    assert cal.chosen.error == min(s.error for s in cal.scores)
    assert np.all(cal.chosen.recall > 0.95)
    assert cal.chosen.background_fp.sum() < 1e-3
    off = cal.bhattacharyya[~np.eye(5, dtype=bool)]
    assert off.min() > 10.0
    assert cal.warnings == ()


@pytest.mark.slow
def test_calibrated_profile_tracks_under_warm_light(
    warm_calibration_frames: RenderedSequence, tmp_path: Path
) -> None:
    camera, glove = default_camera(), default_glove()
    test_seq = _render("open", WARM, frames=30, seed=5)
    nominal = _track(test_seq, glove)
    assert nominal["tracked_fraction"] < 0.5  # the failure calibration is for

    cal = calibrate_colors(warm_calibration_frames.images, camera, glove)
    save_glove(with_colors(glove, cal.model), tmp_path / "glove.toml")
    learned = _track(test_seq, load_glove(tmp_path / "glove.toml"))
    baseline = _track(_render("open", NEUTRAL, frames=30, seed=5), glove)
    assert learned["tracked_fraction"] >= 0.95
    assert learned["fingertip_error_mm_median"] <= baseline["fingertip_error_mm_median"] + 1.0


@pytest.mark.slow
def test_calibration_under_neutral_light_does_no_harm() -> None:
    camera, glove = default_camera(), default_glove()
    cal = calibrate_colors(
        _render("free", NEUTRAL, frames=CAL_FRAMES, seed=11).images, camera, glove
    )
    test_seq = _render("open", NEUTRAL, frames=30, seed=5)
    nominal = _track(test_seq, glove)
    learned = _track(test_seq, with_colors(glove, cal.model))
    assert learned["tracked_fraction"] >= nominal["tracked_fraction"] - 0.01
    assert learned["fingertip_error_mm_median"] <= nominal["fingertip_error_mm_median"] + 0.5


def test_caps_too_alike_are_warned_about() -> None:
    glove = default_glove()
    colors = glove.cap_colors_rgb.copy()
    colors[3] = colors[1] + np.array([0, 3, 0], dtype=np.uint8)  # ring nearly the index's red
    alike = GloveProfile(
        glove.hand,
        glove.marker,
        colors,
        glove.hand_length_mm,
        glove.palm_size_mm,
        glove.wrist_palm_mm,
    )
    seq = _render("open", NEUTRAL, frames=4, seed=3, glove=alike)
    cal = calibrate_colors(seq.images, default_camera(), alike)
    alike_warnings = [w for w in cal.warnings if "too alike" in w]
    assert len(alike_warnings) == 1
    assert "index and ring caps" in alike_warnings[0]


def test_no_marker_in_any_frame_is_an_input_error(rng: np.random.Generator) -> None:
    frames = [rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8) for _ in range(3)]
    with pytest.raises(InputError, match="palm marker .* not found in any of 3 frame"):
        calibrate_colors(frames, default_camera(), default_glove())


def test_wrong_frame_size_is_an_input_error() -> None:
    with pytest.raises(InputError, match="640x480"):
        calibrate_colors([np.zeros((10, 10, 3), np.uint8)], default_camera(), default_glove())


def test_frames_without_caps_are_an_input_error(warm_calibration_frames: RenderedSequence) -> None:
    grey = warm_calibration_frames.images[0].copy()
    hsv = cv2.cvtColor(grey, cv2.COLOR_BGR2HSV)
    hsv[..., 1] //= 4  # every cap washed out to grey
    washed = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    with pytest.raises(InputError, match="cap\\(s\\) were not found"):
        calibrate_colors([washed], default_camera(), default_glove())


# --------------------------------------------------------------------------- CLI


def _write_frames(seq: RenderedSequence, folder: Path) -> Path:
    folder.mkdir()
    for i, img in enumerate(seq.images):
        cv2.imwrite(str(folder / f"frame{i:03d}.png"), img)
    return folder


def test_cli_writes_the_model_and_keeps_a_backup(
    warm_calibration_frames: RenderedSequence, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = _write_frames(warm_calibration_frames, tmp_path / "frames")
    glove_path = tmp_path / "glove.toml"
    save_glove(default_glove(), glove_path)
    before = glove_path.read_text()
    assert (
        main(
            [
                "calibrate",
                "colors",
                str(frames),
                "--glove",
                str(glove_path),
                "--frames",
                "4",
                "--json",
            ]
        )
        == 0
    )
    rep = json.loads(capsys.readouterr().out)
    assert rep["space"] in COLOR_SPACES
    assert len(rep["frames_used"]) == 4
    assert set(rep["caps"]) == {"thumb", "index", "middle", "ring", "little"}
    assert all(c["recall"] > 0.9 for c in rep["caps"].values())
    assert (tmp_path / "glove.toml.bak").read_text() == before
    learned = load_glove(glove_path)
    assert learned.colors is not None and learned.colors.space == rep["space"]


def test_cli_text_report_and_out(
    warm_calibration_frames: RenderedSequence, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = []
    for i, img in enumerate(warm_calibration_frames.images[:3]):
        files.append(tmp_path / f"f{i}.png")
        cv2.imwrite(str(files[-1]), img)
    glove_path = tmp_path / "glove.toml"
    save_glove(default_glove(), glove_path)
    out = tmp_path / "calibrated.toml"
    assert (
        main(
            ["calibrate", "colors", *map(str, files), "--glove", str(glove_path), "--out", str(out)]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "chosen" in text and "ring" in text and str(out) in text
    assert load_glove(out).colors is not None
    assert load_glove(glove_path).colors is None  # --out leaves the input alone
    assert not (tmp_path / "glove.toml.bak").exists()


@pytest.mark.parametrize("case", ["corrupt", "no_marker", "missing"])
def test_cli_bad_input_is_one_line_and_exit_2(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    glove_path = tmp_path / "glove.toml"
    save_glove(default_glove(), glove_path)
    img = tmp_path / "frame.png"
    if case == "corrupt":
        img.write_bytes(b"\x89PNG not really")
    elif case == "no_marker":
        cv2.imwrite(str(img), np.full((480, 640, 3), 128, np.uint8))
    else:
        img = tmp_path / "nothing.mp4"
    assert main(["calibrate", "colors", str(img), "--glove", str(glove_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("imageglove: error: ")
    assert glove_from_toml(glove_path.read_text()).colors is None  # untouched
