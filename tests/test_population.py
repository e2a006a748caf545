"""The wearer population and the population bench (issue 12): seeded draws within the stated
ranges, both hands, a marker stuck off centre that shows in the image and the truth, and
the bench's population section and reliability table end to end."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from imageglove.bench import MODEL_FIGURE_LABEL
from imageglove.bench_population import (
    CONFIDENCE_BINS,
    FIGURES,
    GROUPS,
    WINDOWS,
    PopulationConfig,
    confident_wrong_fraction,
    format_population,
    reliability_table,
    run_population,
)
from imageglove.camera import default_camera
from imageglove.cli import main
from imageglove.glove import default_glove, load_glove
from imageglove.pipeline import Method, Tracker
from imageglove.synth.population import PopulationSpec, Wearer, draw_population, draw_wearer
from imageglove.synth.render import GloveRenderer, SceneOptions

SPEC = PopulationSpec()
WEARERS = draw_population(40, seed=7)


def _nominal(w: Wearer):
    """The ratio-based hand of the wearer's true length: what the draws perturb."""
    return default_glove(w.handedness, w.hand_length_mm)


def test_the_population_is_seeded_and_each_wearer_its_own_draw() -> None:
    again = draw_population(40, seed=7)
    other = draw_population(40, seed=8)
    for a, b in zip(WEARERS, again, strict=True):
        assert a.summary() == b.summary()
        for da, db in zip(a.hand.hand.digits, b.hand.hand.digits, strict=True):
            np.testing.assert_array_equal(da.T_palm_base, db.T_palm_base)
            np.testing.assert_array_equal(da.lengths_mm, db.lengths_mm)
    assert [w.summary() for w in WEARERS] != [w.summary() for w in other]
    # wearer i does not depend on how many are drawn
    assert draw_population(3, seed=7)[2].summary() == WEARERS[2].summary()
    assert draw_wearer(11, seed=7).summary() == WEARERS[11].summary()


def test_every_draw_is_within_its_stated_range() -> None:
    for w in WEARERS:
        nominal = _nominal(w)
        assert 150.0 <= w.hand_length_mm <= 215.0
        assert abs(w.told_length_mm - w.hand_length_mm) <= 8.0
        for d, n in zip(w.hand.hand.digits, nominal.hand.digits, strict=True):
            ratio = d.lengths_mm / n.lengths_mm
            assert np.all((ratio >= 0.88 - 1e-12) & (ratio <= 1.12 + 1e-12)), (d.name, ratio)
            shift = d.T_palm_base[:3, 3] - n.T_palm_base[:3, 3]
            assert np.all(np.abs(shift) <= 4.0 + 1e-9), (d.name, shift)
            for got, want in ((d.radius_mm, n.radius_mm), (d.cap_radius_mm, n.cap_radius_mm)):
                assert 0.85 - 1e-12 <= got / want <= 1.15 + 1e-12
            turn = np.degrees(
                np.arccos(
                    np.clip(
                        (np.trace(n.T_palm_base[:3, :3].T @ d.T_palm_base[:3, :3]) - 1) / 2, -1, 1
                    )
                )
            )
            if d.name == "thumb":
                assert turn <= 30.0  # three turns of at most 10 deg each
            else:
                assert turn < 1e-6  # only the thumb's axes turn
        assert np.linalg.norm(w.marker_offset_mm) <= 10.0 + 1e-9
        assert abs(w.marker_turn_deg) <= 15.0 + 1e-9
        T = w.T_anatomy_marker
        np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-12)  # turned about the normal
        assert T[2, 3] == 0.0  # on the palm's surface
        assert all(abs(a) <= 10.0 for a in w.draws["thumb_axes_deg"])


def test_the_draws_fill_their_ranges() -> None:
    """Forty wearers span most of every range (a draw stuck at one value would not)."""
    lengths = np.array([w.hand_length_mm for w in WEARERS])
    told = np.array([w.told_length_mm - w.hand_length_mm for w in WEARERS])
    offsets = np.array([np.linalg.norm(w.marker_offset_mm) for w in WEARERS])
    turns = np.array([w.marker_turn_deg for w in WEARERS])
    factors = np.array([w.draws["length_factors"] for w in WEARERS]).ravel()
    assert np.ptp(lengths) > 40.0 and np.ptp(told) > 10.0
    assert offsets.max() > 7.0 and np.ptp(turns) > 20.0
    assert factors.min() < 0.9 and factors.max() > 1.1


def test_both_hands_are_present_and_the_profile_is_glove_init(tmp_path) -> None:
    hands = [w.handedness for w in WEARERS]
    assert hands.count("right") == hands.count("left") == 20
    w = WEARERS[3]
    path = tmp_path / "glove.toml"
    told = f"{w.told_length_mm!r}"
    assert (
        main(
            ["glove", "init", "--hand", w.handedness, "--hand-length-mm", told, "--out", str(path)]
        )
        == 0
    )
    typed = load_glove(path)
    profile = w.profile()
    assert profile.handedness == typed.handedness == w.handedness == "left"
    assert profile.marker == typed.marker
    for a, b in zip(profile.hand.digits, typed.hand.digits, strict=True):
        np.testing.assert_allclose(a.T_palm_base, b.T_palm_base, atol=1e-5)
        np.testing.assert_allclose(a.lengths_mm, b.lengths_mm, atol=1e-5)
    # and it is not the wearer's true hand
    true_lengths = np.stack([d.lengths_mm for d in w.hand.hand.digits])
    told_lengths = np.stack([d.lengths_mm for d in profile.hand.digits])
    assert np.max(np.abs(true_lengths - told_lengths)) > 1.0


def _stuck(offset_mm: tuple[float, float], turn_deg: float) -> Wearer:
    w = draw_wearer(0, seed=1)
    T = np.eye(4)
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = offset_mm
    return Wearer(w.index, w.hand, T, w.told_length_mm)


def _palm_facing(distance_mm: float = 420.0) -> np.ndarray:
    """The anatomy frame facing the camera (its z toward it), fingers up the image."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (0.0, 20.0, distance_mm)
    return T


def test_the_marker_stuck_off_centre_moves_in_the_image_and_the_truth() -> None:
    camera = default_camera()
    angles = np.zeros((5, 4))
    angles[:, 2] = 0.3
    T_camera_anatomy = _palm_facing()
    wearer = _stuck((8.0, -6.0), 14.0)
    renderer = GloveRenderer(
        camera, wearer.rendered_glove(), options=SceneOptions(), rng=np.random.default_rng(0)
    )
    T_camera_marker = wearer.T_camera_marker(T_camera_anatomy)
    frame = renderer.render(T_camera_marker, angles)
    # the truth: the palm pose is the marker's, the tips are the anatomy's
    np.testing.assert_allclose(frame.truth.T_camera_palm, T_camera_marker, atol=1e-9)
    tips_anatomy = wearer.hand.hand.tips_palm(angles)
    tips_camera = tips_anatomy @ T_camera_anatomy[:3, :3].T + T_camera_anatomy[:3, 3]
    np.testing.assert_allclose(frame.truth.tips_camera, tips_camera, atol=1e-9)
    # the image: the printed marker sits where T_camera_marker puts it, not at the anatomy's
    # nominal marker place, and turned by the wearer's turn
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(dictionary, params)
    corners, ids, _ = detector.detectMarkers(frame.image_bgr)
    assert ids is not None and 0 in ids.ravel()
    found = corners[list(ids.ravel()).index(0)].reshape(4, 2)
    object_points = wearer.profile().marker.object_points()
    where = camera.project(object_points @ T_camera_marker[:3, :3].T + T_camera_marker[:3, 3])
    nominal = camera.project(object_points @ T_camera_anatomy[:3, :3].T + T_camera_anatomy[:3, 3])
    assert np.max(np.linalg.norm(found - where, axis=1)) < 0.5
    assert np.linalg.norm(found.mean(axis=0) - nominal.mean(axis=0)) > 10.0  # 10 mm ~ 14 px
    top = found[1] - found[0]  # top edge, marker x as seen
    nominal_top = nominal[1] - nominal[0]
    seen_turn = math.degrees(
        math.atan2(
            nominal_top[0] * top[1] - nominal_top[1] * top[0], float(np.dot(nominal_top, top))
        )
    )
    assert abs(abs(seen_turn) - 14.0) < 1.0
    # and the tracker's palm (its marker) is the truth's palm: like is scored with like
    pose = Tracker(camera, wearer.profile()).process(frame.image_bgr, 0.0)
    assert pose.T_camera_palm is not None
    assert np.linalg.norm(pose.T_camera_palm[:3, 3] - T_camera_marker[:3, 3]) < 2.0


def test_confident_wrong_and_reliability_bins() -> None:
    conf = np.array([0.1, 0.3, 0.5, 0.6, 0.8, 1.0, 0.9])
    err = np.array([40.0, 2.0, 20.0, 3.0, 1.0, 16.0, 4.0])
    assert confident_wrong_fraction(conf, err) == pytest.approx(2 / 5)
    assert math.isnan(confident_wrong_fraction(conf[:2], err[:2]))
    rows = reliability_table(conf, err)
    assert [r["confidence"] for r in rows] == [list(b) for b in CONFIDENCE_BINS]
    assert [r["tips"] for r in rows] == [1, 1, 2, 3]
    assert rows[2]["over_15mm_fraction"] == pytest.approx(0.5)
    assert rows[3]["error_mm_median"] == pytest.approx(4.0)


def _check_section(section: dict, methods: list[str]) -> None:
    cfg = section["config"]
    assert cfg["right"] >= 1 and cfg["left"] >= 1
    assert section["label"].startswith("population figure")
    assert set(section["summary"]) == set(methods)
    for m in methods:
        for g in GROUPS:
            for win in WINDOWS:
                assert set(section["summary"][m][g][win]) == set(FIGURES)
        rows = section["reliability"][m]
        assert len(rows) == len(CONFIDENCE_BINS) and sum(r["tips"] for r in rows) > 0
    assert len(section["wearers"]) == cfg["wearers"]
    assert {w["hand"] for w in section["wearers"]} == {"right", "left"}


def test_a_tiny_population_runs_and_reports_every_figure() -> None:
    section = run_population(
        PopulationConfig(
            wearers=2, frames_per_motion=3, motions=("fist",), mocap=False, methods=(Method.FULL,)
        )
    )
    _check_section(section, ["full"])
    # a session shorter than 10 s: the after-10 s window is empty and says so
    assert section["config"]["session_s"] < 10.0
    assert "less than 10 s" in section["config"]["after_10s"]
    assert (
        section["summary"]["full"]["all"]["after_10s"]["fingertip_error_mm_median"]["median"]
        is None
    )
    assert section["summary"]["full"]["all"]["all_frames"]["tracked_fraction"]["wearers"] == 2
    for w in section["wearers"]:
        assert 0.0 <= w["scores"]["full"]["all_frames"]["palm_measured_fraction_all"] <= 1.0
    text = format_population(section)
    assert "population figure" in text and "reliability" in text and "0.75-1.00" in text


def test_the_after_10s_window_counts_session_time() -> None:
    section = run_population(
        PopulationConfig(
            wearers=2,
            frames_per_motion=3,
            motions=("fist", "open"),
            mocap=False,
            methods=(Method.THESIS,),
            after_s=0.1,
        )
    )
    for w in section["wearers"]:
        s = w["scores"]["thesis"]
        assert s["all_frames"]["frames"] == 6 and s["after_10s"]["frames"] == 3  # 0.1 s on


def test_bench_text_labels_the_model_figure(capsys) -> None:
    assert (
        main(["bench", "--frames", "2", "--conditions", "--population", "0", "--method", "thesis"])
        == 0
    )
    out = capsys.readouterr().out
    assert out.splitlines()[0] == MODEL_FIGURE_LABEL
    assert MODEL_FIGURE_LABEL.startswith("model figure: the tracker's own hand model")


@pytest.mark.slow
def test_bench_population_json_end_to_end(capsys) -> None:
    args = ["bench", "--json", "--frames", "3", "--conditions", "--population", "2"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["model_figure"] == MODEL_FIGURE_LABEL
    _check_section(report["population"], ["thesis", "full"])
    assert report["population"]["config"]["session"][:4] == ["fist", "scissors", "open", "free"]
