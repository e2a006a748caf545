"""``imageglove doctor``: each check on rendered frames with one thing wrong, and the CLI."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove import doctor
from imageglove.camera import CameraModel, default_camera, save_camera
from imageglove.cli import main
from imageglove.doctor import Check, Diagnosis, Status, diagnose
from imageglove.glove import GloveProfile, MarkerSpec, default_glove, save_glove
from imageglove.io.sources import Frame
from imageglove.synth.motions import make_motion
from imageglove.synth.render import SceneOptions

# A cloth-grey occluder (the glove's cloth, render.CLOTH_RGB), BGR.
CLOTH_BGR = (180, 186, 186)


def _render(
    glove: GloveProfile,
    *,
    scene: SceneOptions | None = None,
    scale: float = 1.0,
    shift_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """One frame of the open hand (its first pose), the palm's distance scaled by
    ``scale`` and moved by ``shift_mm``; returns the image and T_camera_palm."""
    from imageglove.synth.render import GloveRenderer

    camera = default_camera()
    motion = make_motion("open", glove, n_frames=2, rng=np.random.default_rng(seed))
    T = motion.T_camera_palm[0].copy()
    T[:3, 3] = T[:3, 3] * scale + np.asarray(shift_mm)
    renderer = GloveRenderer(
        camera, glove, options=scene or SceneOptions(), rng=np.random.default_rng(seed)
    )
    return renderer.render(T, motion.angles_rad[0]).image_bgr, T


@pytest.fixture(scope="module")
def frames() -> dict[str, np.ndarray]:
    """Every frame the tests look at, rendered once."""
    right = default_glove()
    out: dict[str, np.ndarray] = {}
    out["good"], T = _render(right)
    out["dark"], _ = _render(right, scene=SceneOptions(brightness=0.2))
    out["bright"], _ = _render(right, scene=SceneOptions(brightness=2.5))
    out["far"], _ = _render(right, scale=950.0 / 440.0)
    out["outside"], _ = _render(right, shift_mm=(260.0, 0.0, 0.0))
    out["id3"], _ = _render(default_glove(marker=MarkerSpec("DICT_4X4_50", 3, 40.0)))
    out["5x5"], _ = _render(default_glove(marker=MarkerSpec("DICT_5X5_50", 0, 40.0)))
    out["left"], _ = _render(default_glove("left"), seed=2)
    out["warm"], _ = _render(right, scene=SceneOptions(color_temperature_k=3000.0))
    # the marker and its paper covered by a cloth-grey patch (a fold of the glove)
    covered = out["good"].copy()
    camera = default_camera()
    corners = camera.project(right.marker.object_points() * 1.6 @ T[:3, :3].T + T[:3, 3])
    cv2.fillConvexPoly(covered, np.rint(corners).astype(np.int32), CLOTH_BGR)
    out["covered"] = covered
    return out


def _diagnose(
    image: np.ndarray, glove: GloveProfile | None = None, camera: CameraModel | None = None
) -> Diagnosis:
    return diagnose(
        [Frame(0, 0.0, image)],
        camera=camera,
        glove=glove,
        camera_source=None if camera is None else "camera.yaml",
        glove_source=None if glove is None else "glove.toml",
    )


def _statuses(d: Diagnosis) -> dict[str, Status]:
    return {c.name: c.status for c in d.checks}


# --------------------------------------------------------------------------- frames


def test_good_frame_has_no_fail_and_sees_marker_and_all_caps(frames) -> None:
    d = _diagnose(frames["good"])
    s = _statuses(d)
    assert Status.FAIL not in s.values(), d.lines()
    for name in (
        "frame",
        "resolution",
        "lighting",
        "noise",
        "colour cast",
        "marker",
        "framing",
        "caps",
        "clutter",
        "handedness",
    ):
        assert s[name] is Status.OK, (name, d.by_name(name).line())
    marker = d.by_name("marker")
    assert marker.message.startswith("DICT_4X4_50 id 0 found, ")
    assert 50 <= marker.measured["side_px"] <= 60  # 40 mm at ~440 mm, focal 600 px
    assert 420 <= marker.measured["distance_mm"] <= 460
    assert d.by_name("caps").measured["missing"] == []
    assert d.exit_code == 0
    # no files given: the defaults are assumed, and said so
    assert s["camera"] is Status.WARN and "calibrate camera" in d.by_name("camera").advice
    assert s["hand"] is Status.WARN and "calibrate hand" in d.by_name("hand").advice
    assert "calibrate colors" in d.by_name("cap colours").advice


@pytest.mark.parametrize(
    "key, words", [("dark", "dark (mean brightness"), ("bright", "clipped white")]
)
def test_bad_exposure_is_reported_with_numbers(frames, key: str, words: str) -> None:
    d = _diagnose(frames[key])
    light = d.by_name("lighting")
    assert light.status is Status.FAIL
    assert words in light.message and light.advice
    if key == "dark":
        assert light.measured["mean_luma"] < doctor.DARK_FAIL_LUMA
        # the caps are lost for want of light, and the doctor says so
        assert d.by_name("caps").status is Status.FAIL
        assert "too dark" in d.by_name("caps").message
    else:
        assert light.measured["clipped_fraction"] >= doctor.CLIPPED_FAIL_FRACTION
    assert d.exit_code == 1


def test_noise_estimate_tracks_the_rendered_noise(frames) -> None:
    assert doctor.estimate_noise_sigma(frames["good"]) == pytest.approx(2.0, abs=1.0)
    noisy = cv2.add(
        frames["good"],
        np.random.default_rng(0).normal(0.0, 10.0, frames["good"].shape).astype(np.int16),
        dtype=cv2.CV_8U,
    )
    sigma = doctor.estimate_noise_sigma(noisy)
    assert 8.0 <= sigma <= 13.0
    check = doctor.check_noise(doctor.measure_lighting(noisy))
    assert check.status is Status.WARN and "grainy" in check.message


def test_far_hand_gets_the_marker_small_advice(frames) -> None:
    marker = _diagnose(frames["far"]).by_name("marker")
    assert marker.status is Status.WARN
    assert "that is small" in marker.message and "move closer" in marker.advice
    assert marker.measured["distance_mm"] > 900


@pytest.mark.parametrize("key", ["outside", "covered"])
def test_marker_out_of_view_or_covered_fails_with_advice(frames, key: str) -> None:
    d = _diagnose(frames[key])
    marker = d.by_name("marker")
    assert marker.status is Status.FAIL
    assert marker.message == "DICT_4X4_50 id 0 not found in the frame"
    assert "whole marker" in marker.advice and "uncovered" in marker.advice
    assert d.exit_code == 1


def test_other_marker_id_is_named_exactly(frames) -> None:
    marker = _diagnose(frames["id3"]).by_name("marker")
    assert marker.status is Status.FAIL
    assert marker.message == "the camera sees DICT_4X4_50 id 3 but your profile expects id 0"
    assert "set id = 3" in marker.advice


def test_other_marker_dictionary_is_named_exactly(frames) -> None:
    marker = _diagnose(frames["5x5"]).by_name("marker")
    assert marker.message == (
        "the camera sees DICT_5X5_50 id 0 but your profile expects DICT_4X4_50 id 0"
    )
    assert 'dictionary = "DICT_5X5_50"' in marker.advice


def test_left_hand_profile_on_a_right_hand_is_flagged(frames) -> None:
    hand = _diagnose(frames["good"], glove=default_glove("left")).by_name("handedness")
    assert hand.status is Status.FAIL
    assert "profile is for a left hand but this looks like a right hand" in hand.message


def test_left_hand_with_its_own_profile_is_fine(frames) -> None:
    d = _diagnose(frames["left"], glove=default_glove("left"))
    assert d.by_name("handedness").status is Status.OK
    assert d.by_name("caps").status is Status.OK


def test_profile_colours_that_do_not_match_name_the_missing_caps(frames) -> None:
    base = default_glove()
    colors = base.cap_colors_rgb.copy()
    colors[1] = (208, 32, 176)  # index: magenta, 50° of hue from the rendered red
    colors[4] = (32, 64, 224)  # little: blue, 31° from the rendered light blue
    glove = replace(base, cap_colors_rgb=colors)
    caps = _diagnose(frames["good"], glove=glove).by_name("caps")
    assert caps.status is Status.WARN
    assert caps.measured["missing"] == ["index", "little"]
    assert "missing index (colour" in caps.message and "little (colour" in caps.message
    assert "calibrate colors" in caps.advice


def test_warm_light_is_read_off_the_paper(frames) -> None:
    d = _diagnose(frames["warm"])
    cast = d.by_name("colour cast")
    assert cast.status is Status.FAIL and "orange (warm light)" in cast.message
    assert "white balance" in cast.advice
    r, g, b = cast.measured["paper_ratio_rgb"]
    assert r > g > b
    assert (
        _diagnose(frames["good"]).by_name("colour cast").measured["cap_hue_shift_deg"]["middle"]
        < doctor.CAST_WARN_HUE_DEG
    )


# --------------------------------------------------------------------------- files


def test_camera_file_of_another_resolution_fails(frames, tmp_path: Path) -> None:
    d = _diagnose(frames["good"], camera=default_camera(1280, 720))
    res = d.by_name("resolution")
    assert res.status is Status.FAIL
    assert "for 1280x720 but the frames are 640x480" in res.message
    assert "calibrate" in res.advice
    # the frame checks go on with the default camera at the frames' size
    assert d.by_name("marker").status is Status.OK


def test_calibrated_looking_camera_passes_and_default_numbers_warn() -> None:
    K = np.array([[612.0, 0.0, 322.5], [0.0, 611.0, 236.0], [0.0, 0.0, 1.0]])
    good = CameraModel(K, np.array([0.08, -0.2, 0.001, 0.0, 0.1]), 640, 480)
    assert doctor.check_camera(good, source="cam.yaml").status is Status.OK
    check = doctor.check_camera(default_camera(), source="cam.yaml")
    assert check.status is Status.WARN and "default uncalibrated" in check.message


def test_marker_spec_too_large_for_the_palm() -> None:
    glove = default_glove(marker=MarkerSpec("DICT_4X4_50", 0, 90.0))
    check = doctor.check_marker_spec(glove.marker, glove, default_camera())
    assert check.status is Status.WARN and "wider than the palm" in check.message


def test_measured_hand_is_ok_only_when_its_links_are_fitted() -> None:
    assert doctor.check_hand(default_glove(hand_length_mm=172.0)).status is Status.WARN
    g = default_glove(hand_length_mm=172.0)
    digits = tuple(replace(d, lengths_mm=d.lengths_mm * 1.03) for d in g.hand.digits)
    fitted = replace(g, hand=replace(g.hand, digits=digits))
    assert doctor.check_hand(fitted).status is Status.OK


def test_check_rejects_a_free_string_status() -> None:
    with pytest.raises(TypeError):
        Check("x", "ok", "message")  # type: ignore[arg-type]


def test_diagnosis_exit_codes() -> None:
    ok = Check("a", Status.OK, "fine")
    warn = Check("b", Status.WARN, "hm", "do this")
    fail = Check("c", Status.FAIL, "bad", "fix it")
    assert Diagnosis((ok, warn)).exit_code == 0
    assert Diagnosis((ok, warn, fail)).exit_code == 1
    assert warn.line() == "[WARN] b: hm — do this" and ok.line() == "[ OK ] a: fine"


# --------------------------------------------------------------------------- CLI


def run(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_good_image_with_files(frames, tmp_path: Path, capsys) -> None:
    image = tmp_path / "hand.png"
    cv2.imwrite(str(image), frames["good"])
    save_camera(default_camera(), tmp_path / "camera.yaml")
    save_glove(default_glove(), tmp_path / "glove.toml")
    code, out, err = run(
        [
            "doctor",
            "--calibration",
            str(tmp_path / "camera.yaml"),
            "--glove",
            str(tmp_path / "glove.toml"),
            str(image),
        ],
        capsys,
    )
    assert code == 0 and err == ""
    lines = out.strip().splitlines()
    assert any(ln.startswith("[ OK ] marker: DICT_4X4_50 id 0 found, ") for ln in lines)
    assert lines[-1].startswith("verdict: usable")
    assert all(ln[:6] in ("[ OK ]", "[WARN]", "[FAIL]") for ln in lines[:-1])


def test_cli_json_parses(frames, tmp_path: Path, capsys) -> None:
    image = tmp_path / "dark.png"
    cv2.imwrite(str(image), frames["dark"])
    code, out, _ = run(["doctor", "--json", str(image)], capsys)
    assert code == 1
    report = json.loads(out)
    assert report["status"] == "fail" and report["exit_code"] == 1
    by_name = {c["name"]: c for c in report["checks"]}
    assert by_name["lighting"]["status"] == "fail"
    assert by_name["lighting"]["measured"]["mean_luma"] < doctor.DARK_FAIL_LUMA


def test_cli_resolution_mismatch(frames, tmp_path: Path, capsys) -> None:
    image = tmp_path / "hand.png"
    cv2.imwrite(str(image), frames["good"])
    save_camera(default_camera(1280, 720), tmp_path / "hd.yaml")
    code, out, _ = run(["doctor", "--calibration", str(tmp_path / "hd.yaml"), str(image)], capsys)
    assert code == 1
    assert "[FAIL] resolution: the camera file is for 1280x720 but the frames are 640x480" in out


def test_cli_folder_summarises_frames(frames, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "rec"
    folder.mkdir()
    for k, key in enumerate(("good", "good", "outside")):
        cv2.imwrite(str(folder / f"{k:03d}.png"), frames[key])
    code, out, _ = run(["doctor", "--json", str(folder)], capsys)
    by_name = {c["name"]: c for c in json.loads(out)["checks"]}
    assert by_name["frames"]["measured"]["frames"] == 3
    assert by_name["frames"]["measured"]["marker_fraction"] == pytest.approx(2 / 3, abs=1e-3)
    assert by_name["frames"]["status"] == "warn"
    assert by_name["marker"]["status"] == "ok"  # judged on the best frame
    assert "frame rate" not in by_name  # a folder's timestamps are not measured
    assert code == 0


def test_cli_video_measures_frame_rate(frames, tmp_path: Path, capsys) -> None:
    from imageglove.io.video import VideoSink

    path = tmp_path / "rec.mp4"
    with VideoSink(path, fps=30.0, size=(640, 480)) as v:
        for _ in range(4):
            v.write(frames["good"])
    code, out, _ = run(["doctor", "--json", "--frames", "4", str(path)], capsys)
    by_name = {c["name"]: c for c in json.loads(out)["checks"]}
    assert by_name["frame rate"]["measured"]["fps"] == pytest.approx(30.0, rel=0.05)
    assert by_name["frames"]["measured"]["frames"] == 4


def test_cli_corrupt_image_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG not really")
    code, out, err = run(["doctor", str(bad)], capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "not a readable image" in err


def test_cli_wrong_file_as_glove_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    save_camera(default_camera(), tmp_path / "camera.yaml")
    code, _, err = run(["doctor", "--glove", str(tmp_path / "camera.yaml")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1


class _NoCamera:
    def __init__(self, index: int | str, api: int = 0) -> None:
        self.index = index

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return False

    def release(self) -> None:
        pass


def test_cli_live_without_a_camera_fails_cleanly(monkeypatch, capsys) -> None:
    monkeypatch.setattr(cv2, "VideoCapture", _NoCamera)
    code, out, err = run(["doctor", "--camera", "0"], capsys)
    assert code == 1 and err == ""
    assert "[FAIL] live: no camera 0: OpenCV cannot open it" in out
    assert out.strip().splitlines()[-1].startswith("verdict: not ready")


@pytest.mark.skipif(
    bool(list(Path("/dev").glob("video*"))),
    reason="a video device exists: tests never open a camera",
)
def test_cli_live_on_this_camera_less_machine(capsys) -> None:
    code, out, err = run(["doctor", "--camera", "0"], capsys)
    assert code == 1 and "Traceback" not in err
    assert "[FAIL] live: no camera 0:" in out


def test_cli_live_device_path_opens_that_device_by_index(monkeypatch, capsys) -> None:
    # OpenCV's V4L2 backend opens devices by index; a /dev/videoN path must reach it as N.
    opened: list[tuple[object, int]] = []

    class Recorder(_NoCamera):
        def __init__(self, index: int | str, api: int = 0) -> None:
            super().__init__(index, api)
            opened.append((index, api))

    monkeypatch.setattr(cv2, "VideoCapture", Recorder)
    code, out, _ = run(["doctor", "--camera", "/dev/video7"], capsys)
    assert code == 1 and "no camera /dev/video7" in out
    if sys.platform.startswith("linux"):
        assert opened == [(7, cv2.CAP_V4L2)]
