from __future__ import annotations

import numpy as np
import pytest

from imageglove.errors import InputError
from imageglove.glove import (
    MarkerSpec,
    default_glove,
    glove_from_toml,
    glove_to_toml,
    load_glove,
    save_glove,
)
from imageglove.hand import DIGITS


@pytest.mark.parametrize("hand", ["right", "left"])
@pytest.mark.parametrize("length", [150.0, 185.0, 215.0])
def test_save_load_round_trip(tmp_path, hand: str, length: float) -> None:
    g = default_glove(hand, length)
    save_glove(g, tmp_path / "g.toml")
    back = load_glove(tmp_path / "g.toml")
    assert back.handedness == hand and back.hand_length_mm == length
    assert back.marker == g.marker
    np.testing.assert_array_equal(back.cap_colors_rgb, g.cap_colors_rgb)
    for a, b in zip(g.hand.digits, back.hand.digits, strict=True):
        np.testing.assert_allclose(b.T_palm_base, a.T_palm_base, atol=2e-6)
        np.testing.assert_allclose(b.lengths_mm, a.lengths_mm, atol=1e-6)
        np.testing.assert_allclose(b.limits_rad, a.limits_rad, atol=1e-9)
        for k in ("alpha", "beta", "gamma", "delta"):
            assert getattr(b.coupling, k) == pytest.approx(getattr(a.coupling, k), abs=1e-6)
        # the kinematics agree, not just the numbers
        angles = np.radians([10.0, 40.0, 50.0, 30.0])
        np.testing.assert_allclose(b.tip_palm(angles), a.tip_palm(angles), atol=1e-4)


def test_defaults_scale_with_hand_length() -> None:
    small, large = default_glove(hand_length_mm=160), default_glove(hand_length_mm=200)
    for a, b in zip(small.hand.digits, large.hand.digits, strict=True):
        np.testing.assert_allclose(b.lengths_mm / a.lengths_mm, 200 / 160)
    # Buchholz et al.: the index proximal phalanx is 0.265 of hand length
    assert default_glove().hand.digit("index").lengths_mm[0] == pytest.approx(0.265 * 185)


def test_thesis_defaults() -> None:
    g = default_glove()
    assert g.marker.dictionary == "DICT_4X4_50"
    np.testing.assert_allclose(
        np.degrees(g.hand.digit("index").limits_rad), [[-20, 20], [0, 90], [0, 100], [0, 80]]
    )
    np.testing.assert_allclose(
        np.degrees(g.hand.digit("thumb").limits_rad), [[0, 60], [0, 90], [0, 60], [0, 80]]
    )
    assert g.hand.digit("index").coupling.delta == pytest.approx(2 / 3)
    # thumb green, index red, middle purple, ring yellow, little light blue (fig. 4.2)
    r, gr, b = g.cap_colors_rgb.T.astype(int)
    assert gr[0] > r[0] and gr[0] > b[0]
    assert r[1] > gr[1] + 100
    assert b[2] > gr[2] and r[2] > gr[2]
    assert r[3] > 200 and gr[3] > 180 and b[3] < 100
    assert b[4] > r[4] + 100


def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


BAD = [
    (lambda t: _edit(t, 'hand = "right"', 'hand = "middle"'), "hand: must be 'right' or 'left'"),
    (lambda t: _edit(t, "hand_length_mm = 185.0", ""), "missing field 'hand_length_mm'"),
    (
        lambda t: _edit(t, 'dictionary = "DICT_4X4_50"', 'dictionary = "DICT_9X9_1"'),
        "unknown marker dictionary 'DICT_9X9_1'",
    ),
    (lambda t: _edit(t, "id = 0", "id = 77"), "marker id 77 is not in DICT_4X4_50"),
    (lambda t: _edit(t, "size_mm = 40.0", "size_mm = -4.0"), "size_mm"),
    (lambda t: _edit(t, 'index = "#', 'index = "red'), "caps.index: must be a colour"),
    (
        lambda t: t.replace("lengths_mm = [", "lengths_mm = [-1.0, ", 1),
        "lengths_mm: must be a list of 3 numbers",
    ),
    (
        lambda t: _edit(t, "lengths_mm = [46.435", "lengths_mm = [-46.435"),
        "each link must be 3-150 mm",
    ),
    (
        lambda t: _edit(t, "limits_deg = [[0.0, 60.0]", "limits_deg = [[60.0, 0.0]"),
        "each pair must be \\[min, max\\]",
    ),
    (lambda t: _edit(t, "version = 1", "version = 9"), "version 9 is not supported"),
    (lambda t: t + "\n[[[", "not valid TOML"),
]


@pytest.mark.parametrize("mutate, message", BAD)
def test_validation_names_the_field(mutate, message: str) -> None:
    text = mutate(glove_to_toml(default_glove()))
    with pytest.raises(InputError, match=message):
        glove_from_toml(text, where="glove.toml")


def test_axis_validation() -> None:
    text = glove_to_toml(default_glove())
    start = text.index("[digits.index]")
    i = text.index("axis_z = ", start)
    j = text.index("\n", i)
    bad = text[:i] + "axis_z = [0.0, 1.0, 0.0]" + text[j:]
    with pytest.raises(InputError, match="digits.index: axis_x and axis_z must be perpendicular"):
        glove_from_toml(bad, where="glove.toml")


def test_missing_and_unreadable_files(tmp_path) -> None:
    with pytest.raises(InputError, match="glove profile not found"):
        load_glove(tmp_path / "none.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match="cannot read the glove profile"):
        load_glove(tmp_path / "bin.toml")


def test_default_glove_rejects_impossible_values() -> None:
    with pytest.raises(InputError, match="hand length"):
        default_glove(hand_length_mm=20)
    with pytest.raises(InputError, match="'right' or 'left'"):
        default_glove("both")  # type: ignore[arg-type]


def test_marker_object_points_are_in_aruco_order() -> None:
    p = MarkerSpec(size_mm=40).object_points()
    np.testing.assert_allclose(p[0], [-20, 20, 0])  # top-left first, clockwise
    np.testing.assert_allclose(p[2], [20, -20, 0])


def test_digits_are_in_order() -> None:
    assert tuple(d.name for d in default_glove().hand.digits) == DIGITS
