"""The two validators every command shares: ``camera.validate_camera`` and
``glove.validate_glove``; what they refuse, in one line naming the key and the range, and
that ``glove check`` and ``doctor`` refuse with them (exit 2, one line)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imageglove.camera import CameraModel, default_camera, save_camera, validate_camera
from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.glove import (
    default_glove,
    glove_from_toml,
    glove_to_toml,
    load_glove,
    save_glove,
    validate_glove,
)

K = np.array([[612.0, 0.0, 322.4], [0.0, 615.5, 241.8], [0.0, 0.0, 1.0]])
FISHEYE_K = [[290.0, 0.0, 318.0], [0.0, 291.0, 243.0], [0.0, 0.0, 1.0]]


def camera(K_: np.ndarray = K, d=(0.0,) * 5, w: int = 640, h: int = 480, model="pinhole"):
    return CameraModel(np.asarray(K_, dtype=float), np.asarray(d, dtype=float), w, h, model)


def with_K(**values: float) -> np.ndarray:
    out = K.copy()
    index = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}
    for key, v in values.items():
        out[index[key]] = v
    return out


# ----------------------------------------------------------------------------- camera


@pytest.mark.parametrize(
    "cam",
    [
        default_camera(),
        default_camera(1920, 1080),
        camera(d=(-0.21, 0.08, 0.0012, -0.0007, -0.01)),
        # OpenCV's reference calibration of its left01..14 photos (strong barrel)
        camera(
            [[532.81, 0.0, 342.50], [0.0, 532.93, 233.89], [0.0, 0.0, 1.0]],
            (-0.2813, 0.0291, 0.0012, -0.00014, 0.1549),
        ),
        camera(FISHEYE_K, (0.08, -0.04, 0.012, -0.002), model="fisheye"),
        camera(FISHEYE_K, (0.0,) * 4, model="fisheye"),
    ],
    ids=["default", "default_1080p", "distorted", "opencv_reference", "fisheye", "fisheye_ideal"],
)  # fmt: skip
def test_real_cameras_pass(cam: CameraModel) -> None:
    validate_camera(cam)


@pytest.mark.parametrize(
    "cam, says",
    [
        (
            camera(with_K(fx=3.6, fy=3.6)),
            r"cam.yaml: camera_matrix fx = 3.6 is below 0.1 x the image's 640 px side "
            r"\(64 px\): looks like millimetres; focal lengths must be in pixels",
        ),
        (camera(with_K(fx=2e5)), "fx = 200000 is above 100 x"),
        (camera(with_K(cx=900.0)), r"cx = 900 is outside the 640 px wide image \(-0.5..639.5 px\)"),
        (camera(with_K(cy=-3.0)), r"cy = -3 is outside the 480 px high image"),
        (camera(w=4, h=3, K_=with_K(fx=6, fy=6, cx=2, cy=1)), "image_width = 4 is outside 8.."),
        (camera(w=640, h=100000, K_=with_K(fx=6e4, fy=6e4)), "image_height = 100000 is outside"),
        (camera(d=(-0.5, 0, 0, 0, 0)), "distortion_coefficients fold the image over 33[34] px"),
        (camera(d=(0, 0, 5.0, 0, 0)), "distortion_coefficients fold the image over"),
        (camera(d=(1e30, 0, 0, 0, 0)), r"distortion_coefficients scale the image by 2.\d+e\+25"),
        (
            camera(FISHEYE_K, (-0.5, 0, 0, 0), model="fisheye"),
            "fold the image over .* fisheye lens model",
        ),
    ],
    ids=["millimetres", "too_long", "cx_outside", "cy_outside", "tiny", "huge", "fold_k1",
         "fold_tangential", "k1_absurd", "fisheye_fold"],
)  # fmt: skip
def test_impossible_cameras_are_refused_by_name(cam: CameraModel, says: str) -> None:
    with pytest.raises(InputError, match=says) as info:
        validate_camera(cam, where="cam.yaml")
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "matrix, says",
    [
        ([[np.nan, 0, 320], [0, 600, 240], [0, 0, 1]], "must be finite"),
        ([[np.inf, 0, 320], [0, 600, 240], [0, 0, 1]], "must be finite"),
        ([[-600, 0, 320], [0, 600, 240], [0, 0, 1]], "focal lengths must be positive"),
        ([[0, 0, 320], [0, 600, 240], [0, 0, 1]], "focal lengths must be positive"),
    ],
)
def test_camera_model_refuses_nan_inf_and_non_positive_focal_lengths(matrix, says) -> None:
    with pytest.raises(InputError, match=says):
        camera(np.array(matrix, dtype=float))


def test_a_millimetre_camera_file_is_refused_on_load(tmp_path: Path) -> None:
    from imageglove.camera import load_camera

    path = tmp_path / "mm.yaml"
    # a phone's 4 mm lens written in millimetres, principal point too
    path.write_text(
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 4.0, 0., 2.4, 0., 4.0, 1.8, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        "   data: [ 0., 0., 0., 0., 0. ]\n"
    )
    with pytest.raises(InputError, match="looks like millimetres"):
        load_camera(path)


def test_save_camera_refuses_what_load_camera_would(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="outside the 640 px wide image"):
        save_camera(camera(with_K(cx=900.0)), tmp_path / "cam.yaml")
    assert not (tmp_path / "cam.yaml").exists()


# ----------------------------------------------------------------------------- glove


@pytest.mark.parametrize("hand", ["right", "left"])
@pytest.mark.parametrize("length", [100.0, 150.0, 185.0, 240.0, 300.0])
def test_default_gloves_pass(hand: str, length: float) -> None:
    validate_glove(default_glove(hand, length))  # type: ignore[arg-type]


def digit_line(text: str, digit: str, key: str) -> tuple[int, int]:
    start = text.index(f"[digits.{digit}]")
    i = text.index(f"\n{key} = ", start) + 1
    return i, text.index("\n", i)


def set_digit(text: str, digit: str, key: str, value: str) -> str:
    i, j = digit_line(text, digit, key)
    return text[:i] + f"{key} = {value}" + text[j:]


def set_caps(text: str, colours: dict[str, str]) -> str:
    for name, hex_ in colours.items():
        text = re.sub(rf'\n{name} = "#[0-9a-f]{{6}}"', f'\n{name} = "{hex_}"', text, count=1)
    return text


TEXT = glove_to_toml(default_glove())
COUPLING = "{{ alpha = {alpha}, beta = 0.77, gamma = 0.45, delta = 0.67 }}"
ALL_RED = dict.fromkeys(["thumb", "index", "middle", "ring", "little"], "#d8262a")

BAD_PROFILES = [
    (
        set_digit(TEXT, "index", "base_mm", "[1e300, 42.55, -12.025]"),
        r"glove.toml: digits.index.base_mm\[0\] = 1e\+300 is outside -150..150 mm",
    ),
    (
        set_digit(TEXT, "ring", "base_mm", "[5000, 0, 0]"),
        r"glove.toml: digits.ring.base_mm\[0\] = 5000 is outside -150..150 mm",
    ),
    (
        set_digit(TEXT, "middle", "base_mm", "[9.25, 44.4, -400]"),
        r"digits.middle.base_mm\[2\] = -400 is outside -150..150 mm",
    ),
    (set_caps(TEXT, ALL_RED), "caps.thumb and caps.index are both #d8262a"),
    (
        set_caps(TEXT, {"middle": "#d8402a"}),
        "caps.index = #d8262a and caps.middle = #d8402a are 9° apart in hue; caps need hues "
        "more than 30° apart",
    ),
    (set_caps(TEXT, {"ring": "#808080"}), "caps.ring = #808080 is too grey or too dark"),
    (set_caps(TEXT, {"ring": "#-1ff00"}), "caps.ring: must be a colour like"),  # not -1
    (
        set_digit(TEXT, "index", "coupling", COUPLING.format(alpha="1e300")),
        "digits.index.coupling.alpha = 1e\\+300 is outside -100..100",
    ),
    (
        set_digit(TEXT, "index", "coupling", COUPLING.format(alpha="5.0")),
        "digits.index.coupling makes the first flexion joint .*° at 100° of the second "
        "\\(allowed ±180°\\)",
    ),
    (TEXT.replace("palm_size_mm = [83.25", "palm_size_mm = [8325.0"), r"palm_size_mm\[0\] = 8325"),
    (TEXT.replace("wrist_mm = [0.0", "wrist_mm = [900.0"), r"wrist_mm\[0\] = 900 is outside"),
    (set_digit(TEXT, "little", "radius_mm", "1e300"), "radius_mm"),
]  # fmt: skip


@pytest.mark.parametrize("text, says", BAD_PROFILES)
def test_profiles_the_tracker_cannot_use_are_refused_by_name(text: str, says: str) -> None:
    with pytest.raises(InputError, match=says) as info:
        glove_from_toml(text, where="glove.toml")
    assert "\n" not in str(info.value)


def test_learned_colours_may_not_overlap() -> None:
    from imageglove.color import ColorGaussian, ColorModel

    g = ColorGaussian(np.array([0.4, 0.3]), np.diag([1e-4, 1e-4]))
    caps = tuple(ColorGaussian(np.array([0.1 * k, 0.2]), np.diag([1e-4, 1e-4])) for k in range(5))
    ok = ColorModel("rg", caps, np.full(5, 9.0), (g,))
    base = default_glove()
    validate_glove(type(base)(**{**base.__dict__, "colors": ok}))
    twins = ColorModel("rg", (caps[0], caps[0], *caps[2:]), np.full(5, 9.0), (g,))
    with pytest.raises(
        InputError, match="colors.caps.index's own mean colour would be labelled thumb"
    ):
        validate_glove(type(base)(**{**base.__dict__, "colors": twins}))


def test_save_glove_refuses_what_load_glove_would(tmp_path: Path) -> None:
    bad = glove_from_toml(TEXT).__dict__ | {"cap_colors_rgb": np.full((5, 3), [216, 38, 42])}
    with pytest.raises(InputError, match="are both #d8262a"):
        save_glove(type(default_glove())(**bad), tmp_path / "g.toml")
    assert not (tmp_path / "g.toml").exists()


# ----------------------------------------------------------------------------- CLI


@pytest.mark.parametrize("text, says", BAD_PROFILES[:5])
def test_glove_check_exits_2_with_one_line(tmp_path: Path, capsys, text: str, says: str) -> None:
    path = tmp_path / "glove.toml"
    path.write_text(text)
    assert main(["glove", "check", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert re.search(says.replace("glove.toml", re.escape(str(path))), err)


def test_glove_check_accepts_a_good_profile(tmp_path: Path, capsys) -> None:
    path = tmp_path / "glove.toml"
    path.write_text(TEXT)
    assert main(["glove", "check", str(path)]) == 0
    assert "valid" in capsys.readouterr().out


@pytest.mark.parametrize("text, says", BAD_PROFILES[:4])
def test_doctor_refuses_an_unusable_profile(tmp_path: Path, capsys, text: str, says: str) -> None:
    path = tmp_path / "glove.toml"
    path.write_text(text)
    assert main(["doctor", "--glove", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    "matrix, says",
    [
        ("4.0, 0., 2.4, 0., 4.0, 1.8, 0., 0., 1.", "looks like millimetres"),
        ("600., 0., 900., 0., 600., 240., 0., 0., 1.", "principal point must lie in the image"),
        (".nan, 0., 320., 0., 600., 240., 0., 0., 1.", "must hold finite numbers"),
    ],
)
def test_doctor_and_track_refuse_an_impossible_camera_file(
    tmp_path: Path, capsys, matrix: str, says: str
) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
        f"camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {matrix} ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        "   data: [ 0., 0., 0., 0., 0. ]\n"
    )
    frames = tmp_path / "frames"
    frames.mkdir()
    for argv in (
        ["doctor", "--calibration", str(path)],
        ["track", str(frames), "--calibration", str(path), "--out", str(tmp_path / "p.jsonl")],
    ):
        assert main(argv) == 2
        out, err = capsys.readouterr()
        assert err.count("\n") == 1 and says in err and "Traceback" not in err


# ----------------------------------------------------------------------------- damage

NUMBERS = st.sampled_from(
    ["nan", "inf", "-inf", "1e300", "-1e300", "0", "-0.0", "1e-300", "5000", "-5000",
     "99999999999999999999999", "true", '"x"', "[]", "{}", "[1, 2]", "0.5", "-1"]
)  # fmt: skip
GARBAGE = st.text(alphabet=st.sampled_from(list('[]{}=,."#\n 0123456789-+eaxz_')), max_size=30)


@st.composite
def damaged_profile(draw: st.DrawFn) -> str:
    text = TEXT
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["number", "number", "cut", "insert", "colour", "line"]))
        if op == "number":
            spans = [m.span() for m in re.finditer(r"-?\d+(\.\d*)?(e[-+]?\d+)?", text)]
            a, b = draw(st.sampled_from(spans)) if spans else (0, 0)
            text = text[:a] + draw(NUMBERS) + text[b:]
        elif op == "cut" and text:
            a = draw(st.integers(0, len(text) - 1))
            text = text[:a] + text[a + draw(st.integers(1, 40)) :]
        elif op == "insert":
            a = draw(st.integers(0, len(text)))
            text = text[:a] + draw(GARBAGE) + text[a:]
        elif op == "colour":
            name = draw(st.sampled_from(["thumb", "index", "middle", "ring", "little"]))
            rgb = draw(st.tuples(*[st.integers(0, 255)] * 3))
            text = set_caps(text, {name: "#{:02x}{:02x}{:02x}".format(*rgb)})
        elif op == "line":
            lines = text.splitlines(keepends=True)
            i = draw(st.integers(0, len(lines) - 1))
            del lines[i]
            text = "".join(lines)
    return text


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(text=damaged_profile())
def test_damaged_profiles_never_crash(text: str, tmp_path: Path) -> None:
    path = tmp_path / "glove.toml"
    path.write_text(text, encoding="utf-8")
    try:
        glove = load_glove(path)
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:  # what loads is a profile the tracker can build its colour table and model from
        from imageglove.color import lut_for

        validate_glove(glove)
        lut_for(glove)
        pts = glove.hand.joint_points_palm(np.zeros((5, 4)))
        assert np.all(np.isfinite(pts)) and np.all(np.abs(pts) < 1000.0)
