"""MarkerParams: every tuning value of the palm-marker detector in one frozen object, set from
code and from the glove profile's ``[marker.params]`` table, validated with the key named,
written back only when it differs from the defaults, and reaching the detector the tracker
builds."""

from __future__ import annotations

import inspect
import math
import re
from dataclasses import fields, replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import imageglove.marker.params as params_module
from imageglove.bench import render_sequence
from imageglove.camera import default_camera
from imageglove.errors import InputError
from imageglove.glove import default_glove, glove_from_toml, glove_to_toml, load_glove, save_glove
from imageglove.marker import (
    DEFAULT_MARKER_PARAMS,
    MarkerDetector,
    MarkerParams,
    MarkerSource,
    params_from_table,
    params_to_table,
)
from imageglove.pipeline import Tracker
from imageglove.pose import PalmSource


def profile_with(params_toml: str) -> str:
    """The default profile's TOML with a ``[marker.params]`` table of ``params_toml``."""
    text = glove_to_toml(default_glove())
    return text.replace("\n[caps]", f"\n[marker.params]\n{params_toml}\n\n[caps]", 1)


# --------------------------------------------------------------------------- the dataclass


def test_every_field_has_a_unit_or_is_a_count_and_is_documented() -> None:
    source = inspect.getsource(params_module)
    for f in fields(MarkerParams):
        # each field is preceded by its ``#:`` comment (unit and why it has its default)
        before = source.split(f"    {f.name}: ", 1)[0].rstrip().splitlines()[-1]
        assert before.strip().startswith("#:"), f.name


def test_defaults_are_the_detectors_historic_values() -> None:
    # the values the detector was tuned with before they became settable; results depend
    # on them bit for bit
    p = MarkerParams()
    assert (p.edge_samples, p.profile_points, p.edge_search_px) == (16, 21, 1.5)
    assert (p.ambiguity_ratio_max, p.ambiguity_floor_px) == (3.0, 0.5)
    assert p.trust_turn_rad == math.radians(8.0)
    assert (p.min_inliers, p.inlier_px, p.segment_fractions) == (12, 0.75, (0.3, 0.7))
    assert p.threshold_window_px is None and p.track_max_age_frames == 2
    assert p == DEFAULT_MARKER_PARAMS


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"min_inliers": 3}, r"min_inliers must be >= 6, got 3"),
        ({"min_inliers": 12.5}, r"min_inliers must be a whole number"),
        ({"edge_search_px": 0.0}, r"edge_search_px must be > 0"),
        ({"level_tolerance": 1.5}, r"level_tolerance must be <= 1"),
        ({"trust_rms_px": math.nan}, r"trust_rms_px must be a finite number"),
        ({"threshold_window_px": 8}, r"threshold_window_px must be an odd whole number"),
        ({"near_window_min_px": True}, r"near_window_min_px must be a whole number"),
        ({"segment_fractions": (0.3, 1.0)}, r"segment_fractions must be a list of .*\(0, 1\)"),
        ({"window_min_px": 3.0}, r"window_min_px must be <= window_max_px"),
    ],
)
def test_bad_values_are_rejected_naming_the_field(kwargs: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        MarkerParams(**kwargs)


def test_the_detector_takes_params_and_its_keywords_override_them() -> None:
    spec, camera = default_glove().marker, default_camera()
    detector = MarkerDetector(spec, camera, params=MarkerParams(ambiguity_ratio_max=4.0))
    assert detector.params.ambiguity_ratio_max == 4.0
    both = MarkerDetector(
        spec, camera, params=MarkerParams(ambiguity_ratio_max=4.0), ambiguity_ratio_max=2.0
    )
    assert both.params.ambiguity_ratio_max == 2.0
    assert MarkerDetector(spec, camera, threshold_window_px=9).params.threshold_window_px == 9
    with pytest.raises(InputError, match="params must be a MarkerParams"):
        MarkerDetector(spec, camera, params={"min_inliers": 20})  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the profile


def test_a_default_profile_has_no_params_table() -> None:
    text = glove_to_toml(default_glove())
    assert "[marker.params]" not in text
    assert glove_from_toml(text).marker_params == MarkerParams()
    assert params_to_table(MarkerParams()) == {}


def test_changed_params_are_written_and_read_back(tmp_path) -> None:
    params = MarkerParams(
        min_inliers=20,
        trust_turn_rad=math.radians(5.0),
        segment_fractions=(0.25, 0.5, 0.75),
        threshold_window_px=9,
        level_tolerance=0.15,
    )
    glove = replace(default_glove(), marker_params=params)
    save_glove(glove, tmp_path / "glove.toml")
    text = (tmp_path / "glove.toml").read_text()
    table = text.split("[marker.params]", 1)[1].split("\n\n", 1)[0]
    # only what differs from the defaults, angles in degrees
    keys = {line.split(" = ")[0] for line in table.splitlines()[1:]}
    assert keys == {
        "min_inliers",
        "trust_turn_deg",
        "segment_fractions",
        "threshold_window_px",
        "level_tolerance",
    }
    assert "min_inliers = 20\n" in text and "threshold_window_px = 9\n" in text
    back = load_glove(tmp_path / "glove.toml").marker_params
    assert back.trust_turn_rad == pytest.approx(math.radians(5.0), rel=1e-15)
    assert replace(back, trust_turn_rad=params.trust_turn_rad) == params


def test_profile_values_in_degrees_become_radians() -> None:
    glove = glove_from_toml(profile_with("trust_turn_deg = 8\nagreement_deg = 3.5"))
    assert glove.marker_params.trust_turn_rad == DEFAULT_MARKER_PARAMS.trust_turn_rad
    assert glove.marker_params.agreement_rad == math.radians(3.5)


@pytest.mark.parametrize(
    "params_toml, message",
    [
        ("min_perimeter_px = 3", r"glove\.toml: marker\.params\.min_perimeter_px is not a"),
        ("trust_turn_rad = 0.1", r"marker\.params\.trust_turn_rad is not a marker parameter"),
        ("min_inliers = 3", r"glove\.toml: marker\.params\.min_inliers must be >= 6, got 3"),
        ("min_inliers = 12.0", r"marker\.params\.min_inliers must be a whole number"),
        ('inlier_px = "0.75"', r"marker\.params\.inlier_px must be a finite number"),
        ("inlier_px = -0.1", r"marker\.params\.inlier_px must be > 0, got -0.1"),
        ("fine_reach_px = true", r"marker\.params\.fine_reach_px must be a finite number"),
        ("trust_turn_deg = -1", r"marker\.params\.trust_turn_deg must be >= 0, got -1"),
        ('agreement_deg = "2"', r"marker\.params\.agreement_deg must be a number of degrees"),
        ("threshold_window_px = 10", r"marker\.params\.threshold_window_px must be an odd"),
        ("segment_fractions = [0.5, 2]", r"marker\.params\.segment_fractions must be a list"),
        ("segment_fractions = 0.5", r"marker\.params\.segment_fractions must be a list"),
        ("window_min_px = 3.0", r"glove\.toml: marker\.params: window_min_px must be <="),
    ],
)
def test_bad_profile_params_name_the_key(tmp_path, params_toml: str, message: str) -> None:
    path = tmp_path / "glove.toml"
    path.write_text(profile_with(params_toml))
    with pytest.raises(InputError, match=message):
        load_glove(path)


def test_params_must_be_a_table() -> None:
    text = glove_to_toml(default_glove()).replace("[marker]\n", "[marker]\nparams = 3\n", 1)
    with pytest.raises(InputError, match=r"marker\.params must be a table"):
        glove_from_toml(text, where="glove.toml")


def test_params_from_table_in_code() -> None:
    p = params_from_table({"min_inliers": 20, "trust_step_mm": 30}, "here")
    assert p == MarkerParams(min_inliers=20, trust_step_mm=30.0)
    with pytest.raises(InputError, match=r"^here\.flow_levels must be >= 0, got -1$"):
        params_from_table({"flow_levels": -1}, "here")


# --------------------------------------------------------------------------- behaviour


@cache
def curl_clip() -> tuple[np.ndarray, ...]:
    """A rendered curl (the bench's occluded condition): the thumb and fingers cover the
    marker on many frames, which the default detector tracks through."""
    seq = render_sequence("curl", default_camera(), default_glove(), frames=40, seed=2)
    return seq.images


def test_profile_params_reach_the_trackers_detector(tmp_path) -> None:
    camera = default_camera()
    # No fit to the printed pattern can have this many inliers: nothing is tracked through
    # occlusion and no partial detection is fitted.
    path = tmp_path / "glove.toml"
    path.write_text(profile_with("min_inliers = 100000"))
    strict = load_glove(path)
    assert strict.marker_params.min_inliers == 100000

    def sources(glove) -> list[PalmSource | None]:
        tracker = Tracker(camera, glove)
        return [tracker.process(image, k / 30.0).palm.source for k, image in enumerate(curl_clip())]

    default = sources(default_glove())
    changed = sources(strict)
    assert default.count(PalmSource.TRACKED) >= 5
    assert PalmSource.TRACKED not in changed and PalmSource.PARTIAL not in changed
    assert changed.count(PalmSource.DETECTED) >= 1  # the marker is still found whole


def test_tracking_params_change_what_the_detector_returns() -> None:
    spec, camera = default_glove().marker, default_camera()

    def tracked(params: MarkerParams) -> int:
        detector = MarkerDetector(spec, camera, params=params)
        poses = [detector.detect(image) for image in curl_clip()]
        return sum(p is not None and p.source is MarkerSource.TRACKED for p in poses)

    assert tracked(MarkerParams()) >= 10
    # No held pose is a starting point and optical flow never follows enough features:
    # nothing is left to track from.
    assert tracked(MarkerParams(track_max_age_frames=0, min_flow_points=10**6)) == 0


def test_formats_md_lists_every_profile_key() -> None:
    doc = (Path(__file__).parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")
    section = doc.split("`[marker.params]` table", 1)[1].split("```toml", 1)[0]
    listed = set(re.findall(r"`([a-z_0-9]+)`", section))
    keys = {params_module._toml_key(f.name) for f in fields(MarkerParams)}
    assert keys <= listed, sorted(keys - listed)
