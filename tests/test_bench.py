"""The benchmark: its plan of conditions, the shape of its report, and its command line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from imageglove.bench import (
    CONDITION_KEYS,
    CONDITION_NAMES,
    CONDITIONS,
    EXPERIMENTS,
    BenchConfig,
    image_motion_px,
    plan_bench,
    render_sequence,
    run_bench,
    track_sequence,
)
from imageglove.camera import default_camera
from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.glove import default_glove
from imageglove.pipeline import Method, Tracker, TrackerOptions
from imageglove.synth import MotionName, make_motion

CAMERA = default_camera()
GLOVE = default_glove()

#: What docs/formats.md promised before the conditions, and what they added.
SUMMARY_KEYS = (
    "fingertip_error_mm_median",
    "fingertip_error_mm_p95",
    "joint_error_deg_median",
    "joint_error_deg_p95",
    "abduction_error_deg_median",
    "thumb_error_deg_median",
    "all_joints_error_deg_median",
    "all_joints_error_deg_p95",
    "palm_rotation_error_deg_median",
    "palm_translation_error_mm_median",
    "tracked_fraction",
    "hidden_flagged_fraction",
    "ms_per_frame_median",
    "jitter_mm_std",
    "lag_frames",
    "palm_available_fraction_partly_covered",
    "palm_rotation_error_deg_partly_covered_median",
    "palm_translation_error_mm_partly_covered_median",
    "conditions",
)
#: The conditions of the issue, by name.
PROMISED = (
    "dim_0.6",
    "bright_1.4",
    "warm_3000k",
    "cool_6500k",
    "motion_blur_8px",
    "jpeg_q60",
    "h264_style",
    "occluded",
    "distance_300",
    "distance_500",
    "distance_800",
    "tilt_60",
    "hand_small",
    "hand_large",
    "still",
    "sweep",
)


@pytest.fixture(scope="module")
def tiny_report() -> dict:
    config = BenchConfig(
        frames_per_experiment=3,
        frames_per_condition=12,
        conditions=("baseline", "occluded", "still", "sweep"),
    )
    return run_bench(config)


@pytest.mark.slow
def test_report_has_every_promised_key(tiny_report: dict) -> None:
    report = json.loads(json.dumps(tiny_report, allow_nan=False))  # strict JSON
    assert report["format"] == "imageglove-bench" and report["version"] == 1
    assert set(report["experiments"]) == set(EXPERIMENTS)
    assert list(report["config"]["conditions"]) == ["baseline", "occluded", "still", "sweep"]
    assert report["config"]["frames_per_condition"] == 12
    for method in Method:
        s = report["summary"][method.value]
        for key in SUMMARY_KEYS:
            assert key in s, (method, key)
        assert list(s["conditions"]) == ["baseline", "occluded", "still", "sweep"]
        for name, metrics in s["conditions"].items():
            assert set(metrics) == set(CONDITION_KEYS), name
        # the headline temporal numbers are the still's and the sweep's
        assert s["jitter_mm_std"] == s["conditions"]["still"]["jitter_mm_std"]
        assert s["lag_frames"] == s["conditions"]["sweep"]["lag_frames"]
        assert s["conditions"]["still"]["frames"] == 12
        assert s["conditions"]["baseline"]["frames"] == 24  # fist and free, 12 frames each
        assert s["conditions"]["still"]["jitter_mm_std"] is not None
        assert s["conditions"]["sweep"]["lag_frames"] is None  # 12 frames are too few
        assert s["conditions"]["occluded"]["hidden_caps"] > 0


def test_every_condition_is_planned_as_documented() -> None:
    plan, described = plan_bench(BenchConfig(), GLOVE)
    static = [name for name in described if not name.startswith("mocap:")]
    assert static == list(CONDITION_NAMES)
    for name in PROMISED:
        assert name in described, name
    by_group: dict[str, list] = {}
    for p in plan:
        by_group.setdefault(p.group, []).append(p)
    assert [p.name for p in by_group["experiments"]] == list(EXPERIMENTS)
    for cond in CONDITIONS:
        entries = by_group[cond.name]
        assert [p.name for p in entries] == [m.value for m in cond.motions]
        for p in entries:
            assert p.scene == cond.scene
            assert len(p.motion) == (60 if cond.seconds else 90)
            assert p.glove.hand_length_mm == pytest.approx(185.0 * cond.hand_scale)
    scene = {c.name: c.scene for c in CONDITIONS}
    assert scene["dim_0.6"].brightness == 0.6 and scene["bright_1.4"].brightness == 1.4
    assert scene["warm_3000k"].color_temperature_k == 3000.0
    assert scene["cool_6500k"].color_temperature_k == 6500.0
    assert scene["motion_blur_8px"].motion_blur_px == 8.0
    assert (scene["jpeg_q60"].jpeg_quality, scene["jpeg_q60"].chroma_subsample) == (60, "4:2:0")
    assert scene["h264_style"].chroma_subsample == "4:2:0"
    for d in (300, 500, 800):
        depth = np.concatenate([p.motion.T_camera_palm[:, 2, 3] for p in by_group[f"distance_{d}"]])
        assert 0.94 * d <= depth.min() and depth.max() <= 1.06 * d
    tilt = {}
    for p in by_group["tilt_60"]:
        T = p.motion.T_camera_palm
        to_camera = -T[:, :3, 3] / np.linalg.norm(T[:, :3, 3], axis=1, keepdims=True)
        tilt[p.name] = np.degrees(np.arccos(np.einsum("ni,ni->n", T[:, :3, 2], to_camera)))
    assert np.median(tilt["fist"]) == pytest.approx(60.0, abs=4.0)
    assert tilt["free"].max() > 45.0  # free ranges from 5 up to 60 degrees of tilt


def test_every_condition_sees_the_same_draw_of_a_motion() -> None:
    plan, _ = plan_bench(BenchConfig(conditions=("baseline", "dim_0.6", "tilt_60")), GLOVE)
    fist = {p.group: p.motion for p in plan if p.name == "fist" and p.group != "experiments"}
    np.testing.assert_array_equal(fist["baseline"].angles_rad, fist["dim_0.6"].angles_rad)
    np.testing.assert_array_equal(fist["baseline"].T_camera_palm, fist["dim_0.6"].T_camera_palm)
    np.testing.assert_array_equal(fist["baseline"].angles_rad, fist["tilt_60"].angles_rad)


def test_conditions_are_chosen_by_name() -> None:
    plan, described = plan_bench(BenchConfig(conditions=()), GLOVE)
    assert described == {} and {p.group for p in plan} == {"experiments"}
    with pytest.raises(InputError, match="unknown condition.*nope"):
        BenchConfig(conditions=("nope",))
    with pytest.raises(InputError, match="frames_per_condition"):
        BenchConfig(frames_per_condition=1)


@pytest.mark.slow
@pytest.mark.parametrize("method", list(Method))
def test_a_reused_tracker_starts_like_a_fresh_one(method: Method) -> None:
    """The bench resets one tracker per method between sequences (building one costs
    0.2 s): the poses must be those of a fresh tracker."""
    warm_up = render_sequence("free", CAMERA, GLOVE, frames=6, seed=1)
    seq = render_sequence("fist", CAMERA, GLOVE, frames=6, seed=2)
    tracker = Tracker(CAMERA, GLOVE, options=TrackerOptions(method=method))
    track_sequence(warm_up, CAMERA, GLOVE, method, tracker=tracker)
    reused = track_sequence(seq, CAMERA, GLOVE, method, tracker=tracker)
    fresh = track_sequence(seq, CAMERA, GLOVE, method)
    for a, b in zip(reused, fresh, strict=True):
        assert dataclasses.replace(a, timings_ms={}) == dataclasses.replace(b, timings_ms={})


def test_image_motion_of_the_sweep() -> None:
    """0.5 m/s at 450 mm and 30 fps: 16.7 mm, 600 · 16.7 / 450 ≈ 22 px a frame."""
    motion = make_motion(MotionName.SWEEP, GLOVE, n_frames=30, rng=np.random.default_rng(0))
    speed = np.linalg.norm(image_motion_px(motion, CAMERA, GLOVE), axis=1)
    np.testing.assert_allclose(speed[1:-1], 600.0 * 500.0 / 30.0 / 450.0, rtol=0.03)
    still = make_motion(MotionName.STILL, GLOVE, n_frames=5, rng=np.random.default_rng(0))
    np.testing.assert_allclose(image_motion_px(still, CAMERA, GLOVE), 0.0, atol=1e-9)


@pytest.mark.slow
def test_bench_command_prints_both_tables(capsys) -> None:
    assert (
        main(["bench", "--frames", "3", "--conditions", "still", "occluded", "--population", "0"])
        == 0
    )
    out = capsys.readouterr().out
    assert "fingertip error" in out
    lines = out.splitlines()
    head = next(
        i for i, line in enumerate(lines) if line.startswith("condition ") and "method" in line
    )
    names = [
        line.split()[0]
        for line in lines[head + 2 :]
        if line and not line[0].isspace() and not line.startswith("bench:")
    ]
    assert names == ["occluded", "still"]
    assert "wall time" in lines[-1]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["bench", "--conditions", "nope"], "unknown condition(s) nope"),
        (["bench", "--quick", "--frames", "5"], "not allowed with argument"),
        (["bench", "--frames", "1", "--conditions"], "at least 2"),
        (["bench", "--population", "-1", "--conditions"], "--population must be 0 or more"),
    ],
)
def test_bench_command_rejects_bad_options(args: list[str], needle: str, capsys) -> None:
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_bench_help_names_every_condition() -> None:
    from imageglove.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    text = " ".join(sub.choices["bench"].format_help().split())
    for name in CONDITION_NAMES:
        assert name in text, name


@pytest.mark.slow
def test_a_calibrated_condition_tracks_with_the_calibrated_profile() -> None:
    # the warm cast defeats the nominal colours; 'calibrate colors' on a separate recording
    # under the same light brings the caps back
    config = BenchConfig(
        frames_per_experiment=2,
        frames_per_condition=15,
        conditions=("warm_3000k", "warm_3000k_calibrated"),
        methods=(Method.FULL,),
    )
    rows = run_bench(config)["summary"]["full"]["conditions"]
    assert rows["warm_3000k"]["tracked_fraction"] < 0.2
    assert rows["warm_3000k_calibrated"]["tracked_fraction"] > 0.9
    assert rows["warm_3000k_calibrated"]["fingertip_error_mm_median"] < 3.0
