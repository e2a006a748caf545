"""Palm marker under partial occlusion: the printed pattern's model, the edge fit, tracking
through covered frames, detections checked and refined on the pattern's edges (a covered
corner, an uncovered marker), and rendered glove sequences.

Occluders are painted over markers drawn with ``test_marker``'s exact renderer (print 30 on
220, background 110): a band like a finger entering from one side, in the glove cloth's
grey relative to the paper (170) or the background's, a disc over a corner, a cover over
everything. Every pose returned is checked against the truth. The rendered sequences check
the issue's target: a pose within 5 mm / 3° in at least 95 % of the frames in which at least
half of the marker is visible, counted from the first frame with a pose (a marker covered
from the very first frame leaves nothing to track from; that is a cold start, not tracking).
"""

from __future__ import annotations

import math
from functools import cache

import cv2
import numpy as np
import pytest

import imageglove.marker as marker_module
from imageglove.bench import render_sequence
from imageglove.camera import default_camera
from imageglove.errors import InputError
from imageglove.glove import MarkerSpec, default_glove
from imageglove.marker import (
    MarkerDetector,
    MarkerPose,
    MarkerSource,
    PrintLevels,
    accept_pattern_fit,
    aruco_dictionary,
    cells_per_side,
    evaluate_pattern_pose,
    fit_pattern_pose,
    marker_pattern,
    pattern_corners,
    print_levels,
)
from test_marker import (
    BACKGROUND,
    DARK,
    LIGHT,
    SPEC,
    angle_deg,
    marker_frame,
    marker_texture,
    project_corners,
    render_texture,
    view,
)

#: The issue's target for a pose to count as available, and the share of frames.
TARGET_MM, TARGET_DEG, TARGET_SHARE = 5.0, 3.0, 0.95
#: Grey levels of occluders: the glove's cloth next to the paper (0.77 of it, as the
#: renderer's CLOTH_RGB against PAPER_RGB), and paper-white.
CLOTH, WHITE = 170.0, 235.0
LEVELS = PrintLevels(DARK, LIGHT)


# --------------------------------------------------------------------------- helpers


def covered_frame(
    T_camera_palm: np.ndarray,
    rng: np.random.Generator,
    occluders_palm: list[np.ndarray],
    level: float,
    *,
    noise: float = 2.0,
) -> tuple[np.ndarray, float]:
    """(H, W) uint8 frame of the marker at ``T_camera_palm`` with each polygon of
    ``occluders_palm`` ((K, 2) mm, palm plane, in front of the print) painted ``level``,
    and the fraction of the printed square they cover (pixel count)."""
    camera = default_camera()
    texture, extent = marker_texture(SPEC)
    image = render_texture(camera, T_camera_palm, texture, extent, BACKGROUND)
    square = np.zeros(image.shape, np.uint8)
    cv2.fillPoly(square, [_fixed(project_corners(camera, T_camera_palm))], 1, shift=4)
    covered = np.zeros(image.shape, np.uint8)
    for polygon in occluders_palm:
        p = np.column_stack([polygon, np.zeros(len(polygon))])
        uv = camera.project(p @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3])
        cv2.fillPoly(covered, [_fixed(uv)], 1, shift=4)
    image = np.where(covered > 0, level, image) + rng.normal(0.0, noise, image.shape)
    fraction = float((covered & square).sum()) / float(square.sum())
    return np.clip(np.rint(image), 0, 255).astype(np.uint8), fraction


def _fixed(uv: np.ndarray) -> np.ndarray:
    """Pixel centres to cv2.fillPoly's 4-bit fixed point."""
    return np.round(uv * 16.0).astype(np.int32)


def band(depth_mm: float, direction: tuple[float, float]) -> np.ndarray:
    """A wide band over the marker from the side ``direction`` points to (palm plane),
    reaching ``depth_mm`` in from the marker's outline on that side; (4, 2) mm."""
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    n = np.array([-d[1], d[0]])
    half = SPEC.size_mm / 2.0
    reach = half * np.abs(d).sum()  # the square's extent along d
    start, far = reach - depth_mm, 4.0 * SPEC.size_mm
    return np.array(
        [start * d + far * n, start * d - far * n, far * d - far * n, far * d + far * n]
    )


def disc(centre_mm: tuple[float, float], radius_mm: float) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    return np.column_stack(
        [centre_mm[0] + radius_mm * np.cos(a), centre_mm[1] + radius_mm * np.sin(a)]
    )


def errors(pose: MarkerPose, T_camera_palm: np.ndarray) -> tuple[float, float]:
    """Position error (mm) of the marker's centre and rotation error (degrees)."""
    return (
        float(np.linalg.norm(pose.t_camera_palm_mm - T_camera_palm[:3, 3])),
        angle_deg(pose.R_camera_palm, T_camera_palm[:3, :3]),
    )


def nudged(
    T_camera_palm: np.ndarray, rng: np.random.Generator, *, shift_mm: float, turn_deg: float
) -> np.ndarray:
    """``T_camera_palm`` moved ``shift_mm`` in the marker's plane and turned ``turn_deg``
    about a random axis through its centre."""
    axis = rng.normal(size=3)
    axis *= math.radians(turn_deg) / np.linalg.norm(axis)
    a = rng.uniform(0.0, 2.0 * np.pi)
    delta = np.eye(4)
    delta[:3, :3] = cv2.Rodrigues(axis)[0]
    delta[:3, 3] = [shift_mm * math.cos(a), shift_mm * math.sin(a), 0.0]
    return T_camera_palm @ delta


# --------------------------------------------------------------------------- the pattern


@pytest.mark.parametrize(
    "spec", [SPEC, MarkerSpec("DICT_6X6_250", 11, 20.0), MarkerSpec("DICT_APRILTAG_36h11", 3, 55.0)]
)
def test_pattern_edges_separate_ink_from_paper(spec: MarkerSpec) -> None:
    # Read every model point off the dictionary's own image of the marker, 20 px a cell,
    # with a one-cell white margin.
    pattern = marker_pattern(spec)
    n, k = cells_per_side(spec), 20
    image = cv2.aruco.generateImageMarker(
        aruco_dictionary(spec), spec.marker_id, n * k, borderBits=1
    )
    image = np.pad(image, k, constant_values=255)

    def read(p_palm: np.ndarray) -> np.ndarray:
        col = ((p_palm[:, 0] / spec.size_mm + 0.5) * n + 1) * k
        row = ((0.5 - p_palm[:, 1] / spec.size_mm) * n + 1) * k
        return image[np.floor(row).astype(int), np.floor(col).astype(int)]

    step = 0.25 * pattern.cell_mm * pattern.edge_normals_palm
    assert np.all(read(pattern.edge_points_palm - step) == 0)  # ink on the dark side
    assert np.all(read(pattern.edge_points_palm + step) == 255)  # paper on the light side
    np.testing.assert_array_equal(read(pattern.cell_points_palm) == 255, pattern.cell_points_white)
    np.testing.assert_allclose(
        np.sum(pattern.edge_normals_palm * pattern.edge_tangents_palm, axis=1), 0.0
    )
    on_outline = np.isclose(np.abs(pattern.edge_points_palm[:, :2]), spec.size_mm / 2.0).any(axis=1)
    np.testing.assert_array_equal(pattern.edge_outline, on_outline)
    np.testing.assert_array_equal(pattern.corners_palm, spec.object_points())
    assert len(pattern.feature_points_palm) >= 4
    assert pattern.cell_mm == pytest.approx(spec.size_mm / n)


def test_print_levels_read_ink_and_paper(rng: np.random.Generator) -> None:
    T = view(30.0, 450.0)
    levels = print_levels(
        marker_frame(default_camera(), T, rng), marker_pattern(SPEC), T, default_camera()
    )
    assert levels is not None
    np.testing.assert_allclose([levels.ink, levels.paper], [DARK, LIGHT], atol=3.0)


# --------------------------------------------------------------------------- the fit


@pytest.mark.parametrize(
    "tilt_deg, distance_mm", [(0.0, 350.0), (25.0, 450.0), (45.0, 400.0), (35.0, 650.0)]
)
def test_fit_converges_from_a_nearby_start(
    rng: np.random.Generator, tilt_deg: float, distance_mm: float
) -> None:
    camera = default_camera()
    pattern = marker_pattern(SPEC)
    T = view(tilt_deg, distance_mm)
    frame = marker_frame(camera, T, rng, blur_px=0.5)
    start = nudged(T, rng, shift_mm=0.3 * pattern.cell_mm, turn_deg=3.0)
    fit = fit_pattern_pose(frame, pattern, camera, start, LEVELS)
    assert fit is not None and accept_pattern_fit(fit)
    position_mm, rotation_deg = errors(MarkerPose(fit.T_camera_palm, np.zeros((4, 2)), 0.0, 1.0), T)
    assert position_mm < 0.005 * distance_mm
    assert rotation_deg < 0.5
    assert fit.inlier_count == fit.found_count == len(pattern.edge_points_palm)
    assert fit.rms_px < 0.1
    assert fit.visible_fraction > 0.95 and fit.contradicted_fraction == 0.0
    # The homography of the edges found gives the corners whatever the pose.
    corners = pattern_corners(fit, pattern, camera)
    assert corners is not None
    np.testing.assert_allclose(corners, project_corners(camera, T), atol=0.1)  # px


def test_fit_leaves_a_marker_shifted_by_cells_unaccepted(rng: np.random.Generator) -> None:
    # A pose two cells off finds the edges that coincide with the shifted pattern, and
    # fits them well; the cells it reads there contradict the print.
    camera = default_camera()
    pattern = marker_pattern(SPEC)
    T = view(20.0, 400.0)
    frame = marker_frame(camera, T, rng)
    for direction in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)):
        shifted = T.copy()
        shifted[:3, 3] += T[:3, :3] @ (2.0 * pattern.cell_mm * np.array([*direction, 0.0]))
        here = evaluate_pattern_pose(frame, pattern, camera, shifted, LEVELS)
        assert here is not None and not accept_pattern_fit(here)
        assert here.contradicted_fraction > 0.1


# --------------------------------------------------------------------------- tracking


FINGERS = [  # depth of the band over the 40 mm marker (mm), the side it comes from, grey
    (8.0, (0.0, 1.0), CLOTH),
    (14.0, (0.0, 1.0), CLOTH),
    (20.0, (0.0, 1.0), CLOTH),
    (14.0, (1.0, 0.0), CLOTH),
    (20.0, (-1.0, 0.0), BACKGROUND),
    (24.0, (1.0, 1.0), CLOTH),
    (28.0, (-1.0, -1.0), BACKGROUND),
]


@pytest.mark.parametrize("depth_mm, side, level", FINGERS)
@pytest.mark.parametrize("tilt_deg, distance_mm", [(20.0, 350.0), (30.0, 450.0)])
def test_tracking_through_a_covering_finger(
    rng: np.random.Generator,
    depth_mm: float,
    side: tuple[float, float],
    level: float,
    tilt_deg: float,
    distance_mm: float,
) -> None:
    camera = default_camera()
    T0 = view(tilt_deg, distance_mm)
    T1 = view(tilt_deg + 1.0, distance_mm + 3.0, azimuth_deg=33.0, offset_mm=(16.0, -9.0))
    frame, covered = covered_frame(T1, rng, [band(depth_mm, side)], level)
    assert 0.15 <= covered <= 0.55
    assert MarkerDetector(SPEC, camera, track_partial=False).detect(frame) is None, (
        "ArUco must lose this marker for the test to mean anything"
    )

    detector = MarkerDetector(SPEC, camera)
    first = detector.detect(marker_frame(camera, T0, rng))
    assert first is not None and first.source is MarkerSource.DETECTED
    pose = detector.detect(frame)
    assert pose is not None and pose.source is MarkerSource.TRACKED
    position_mm, rotation_deg = errors(pose, T1)
    assert position_mm < 1.0 and rotation_deg < 0.5
    assert detector.previous is pose
    assert pose.edge_inliers >= marker_module.MIN_INLIERS
    # The cells read the print where it is not covered.
    assert pose.visible_fraction_estimate == pytest.approx(1.0 - covered, abs=0.2)
    np.testing.assert_allclose(pose.corners_px, project_corners(camera, T1), atol=0.3)


def test_tracking_a_covered_marker_for_many_frames_does_not_drift(rng: np.random.Generator) -> None:
    # 40 frames nodding 3° a frame at 500 mm with a finger over a third to a half of the
    # marker: no detection to lean on and no drift; then the uncovered marker is detected.
    # Where the tilt turns about an axis the visible strip hardly constrains, the fit's
    # rotation uncertainty exceeds MAX_ROTATION_STD_RAD and the answer is None (3 frames).
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera)
    poses = [
        view(15.0, 500.0, azimuth_deg=3.0 * i, offset_mm=(15.0 + 0.5 * i, -10.0)) for i in range(42)
    ]
    assert detector.detect(marker_frame(camera, poses[0], rng)) is not None
    tracked, worst_mm, worst_deg = 0, 0.0, 0.0
    for i, T in enumerate(poses[1:-1], start=1):
        depth = 14.0 + 4.0 * math.sin(i / 5.0)
        frame, covered = covered_frame(T, rng, [band(depth, (0.0, 1.0))], CLOTH)
        assert 0.25 < covered < 0.55
        pose = detector.detect(frame)
        if pose is None:
            continue
        assert pose.source is MarkerSource.TRACKED, i
        tracked += 1
        position_mm, rotation_deg = errors(pose, T)
        worst_mm, worst_deg = max(worst_mm, position_mm), max(worst_deg, rotation_deg)
    assert tracked >= 0.9 * (len(poses) - 2)
    assert worst_mm < 1.5 and worst_deg < 1.0
    last = detector.detect(marker_frame(camera, poses[-1], rng))
    assert last is not None and last.source is MarkerSource.DETECTED


def test_tracking_keeps_the_mirror_pose_away(rng: np.random.Generator) -> None:
    # Far and 12° from frontal the mirror pose is ~24° from the truth (see
    # test_marker.test_previous_pose_keeps_the_mirror_away); half covered, the visible
    # edges must not slide the tracked pose over to it.
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera)
    poses = [view(12.0, 700.0, azimuth_deg=3.0 * i) for i in range(25)]
    assert detector.detect(marker_frame(camera, poses[0], rng)) is not None
    tracked = 0
    for T in poses[1:]:
        frame, _ = covered_frame(T, rng, [band(16.0, (1.0, 0.2))], CLOTH)
        pose = detector.detect(frame)
        if pose is None:
            continue
        tracked += 1
        position_mm, rotation_deg = errors(pose, T)
        assert rotation_deg < TARGET_DEG and position_mm < TARGET_MM
    assert tracked >= 20


def test_a_fully_covered_marker_gives_none(rng: np.random.Generator) -> None:
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera)
    T = view(25.0, 450.0)
    assert detector.detect(marker_frame(camera, T, rng)) is not None
    whole = band(SPEC.size_mm * 1.6, (0.0, 1.0))  # beyond the white margin on every side
    for level in (CLOTH, BACKGROUND, DARK, WHITE):
        frame, covered = covered_frame(
            nudged(T, rng, shift_mm=0.5, turn_deg=0.5), rng, [whole], level
        )
        assert covered == 1.0
        assert detector.detect(frame) is None
    # Gone for more than TRACK_MAX_AGE_FRAMES: the next frame is searched, not tracked.
    assert detector.detect(np.full((camera.height, camera.width), 128, np.uint8)) is None
    again = detector.detect(marker_frame(camera, T, rng))
    assert again is not None and again.source is MarkerSource.DETECTED


@pytest.mark.parametrize(
    "depth_mm, side", [(12.0, (0.0, 1.0)), (18.0, (1.0, 0.0)), (24.0, (1.0, 1.0))]
)
def test_a_paper_white_cover_never_gives_a_wrong_pose(
    rng: np.random.Generator, depth_mm: float, side: tuple[float, float]
) -> None:
    # White over black cells reads as the print's paper: the cells contradict the pattern,
    # so the answer is None or, where enough stays visible, the right pose; never a wrong
    # one.
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera)
    T0 = view(30.0, 450.0)
    assert detector.detect(marker_frame(camera, T0, rng)) is not None
    T1 = nudged(T0, rng, shift_mm=1.0, turn_deg=1.0)
    pose = detector.detect(covered_frame(T1, rng, [band(depth_mm, side)], WHITE)[0])
    if pose is not None:
        position_mm, rotation_deg = errors(pose, T1)
        assert position_mm < TARGET_MM and rotation_deg < TARGET_DEG


def test_a_fast_jump_is_followed_by_optical_flow(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 8 px between frames, right after the first detection: no motion known yet, and the
    # edge search reaches ~0.45 of a 7.5 px cell; Lucas-Kanade finds where it went.
    camera = default_camera()
    T0, T1 = view(25.0, 450.0), view(25.0, 452.0, offset_mm=(6.0, -3.0))
    assert np.abs(project_corners(camera, T1) - project_corners(camera, T0)).max() > 7.0
    frame, _ = covered_frame(T1, rng, [band(12.0, (0.0, 1.0))], CLOTH)
    clean = marker_frame(camera, T0, rng)

    detector = MarkerDetector(SPEC, camera)
    assert detector.detect(clean) is not None
    pose = detector.detect(frame)
    assert pose is not None and pose.source is MarkerSource.TRACKED
    position_mm, rotation_deg = errors(pose, T1)
    assert position_mm < 1.0 and rotation_deg < 0.5

    monkeypatch.setattr(marker_module.tracking, "flow_start_pose", lambda *args, **kwargs: None)
    without_flow = MarkerDetector(SPEC, camera)
    assert without_flow.detect(clean) is not None
    assert without_flow.detect(frame) is None


# --------------------------------------------------------------------------- detections


@pytest.mark.parametrize(
    "tilt_deg, distance_mm, radius_mm, centre_mm",
    [
        (20.0, 400.0, 5.0, (18.0, 22.0)),
        (35.0, 450.0, 7.0, (23.0, 23.0)),
        (30.0, 550.0, 7.0, (18.0, 22.0)),
        (20.0, 400.0, 7.0, (18.0, 22.0)),
    ],
)
def test_a_covered_corner_is_fitted_not_trusted(
    rng: np.random.Generator,
    tilt_deg: float,
    distance_mm: float,
    radius_mm: float,
    centre_mm: tuple[float, float],
) -> None:
    # ArUco still decodes the marker with a fingertip over one corner, but the corner it
    # reports is the fingertip's: the corners' pose is millimetres and degrees off.
    camera = default_camera()
    T = view(tilt_deg, distance_mm)
    frame, _ = covered_frame(T, rng, [disc(centre_mm, radius_mm)], CLOTH)
    plain = MarkerDetector(SPEC, camera, track_partial=False).detect(frame)
    assert plain is not None
    plain_mm, plain_deg = errors(plain, T)
    assert plain_mm > TARGET_MM or plain_deg > TARGET_DEG, "the corner must mislead ArUco"

    pose = MarkerDetector(SPEC, camera).detect(frame)
    assert pose is not None and pose.source is MarkerSource.PARTIAL
    position_mm, rotation_deg = errors(pose, T)
    assert position_mm < 0.5 and rotation_deg < 0.5
    np.testing.assert_allclose(pose.corners_px, project_corners(camera, T), atol=0.2)


@pytest.mark.parametrize(
    "tilt_deg, distance_mm", [(0.0, 300.0), (30.0, 450.0), (60.0, 500.0), (20.0, 800.0)]
)
def test_an_uncovered_marker_is_detected_and_refined(
    rng: np.random.Generator, tilt_deg: float, distance_mm: float
) -> None:
    # ArUco's detection, its corners kept; the edges confirm them and refine the pose.
    camera = default_camera()
    T = view(tilt_deg, distance_mm, azimuth_deg=70.0)
    frame = marker_frame(camera, T, rng, blur_px=0.5)
    plain = MarkerDetector(SPEC, camera, track_partial=False).detect(frame)
    pose = MarkerDetector(SPEC, camera).detect(frame)
    assert plain is not None and pose is not None
    assert pose.source is MarkerSource.DETECTED and plain.source is MarkerSource.DETECTED
    np.testing.assert_allclose(pose.corners_px, plain.corners_px, atol=1e-9)
    assert pose.ambiguity_ratio == plain.ambiguity_ratio
    projected = project_corners(camera, pose.T_camera_palm)
    rms = math.sqrt(np.mean(np.sum((projected - pose.corners_px) ** 2, axis=1)))
    np.testing.assert_allclose(pose.reprojection_error_px, rms, rtol=1e-9)
    position_mm, rotation_deg = errors(pose, T)
    plain_mm, plain_deg = errors(plain, T)
    assert position_mm < max(plain_mm, 0.002 * distance_mm)
    assert rotation_deg < max(plain_deg, 0.2)
    assert pose.visible_fraction_estimate > 0.95
    assert pose.edge_inliers > 0.9 * len(marker_pattern(SPEC).edge_points_palm)
    assert plain.edge_inliers == 0 and plain.visible_fraction_estimate == 1.0


def test_without_track_partial_a_covered_marker_is_lost(rng: np.random.Generator) -> None:
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera, track_partial=False)
    T = view(30.0, 450.0)
    assert detector.detect(marker_frame(camera, T, rng)) is not None
    frame, _ = covered_frame(T, rng, [band(14.0, (0.0, 1.0))], CLOTH)
    assert detector.detect(frame) is None


# --------------------------------------------------------------------------- bad input


def test_track_partial_must_be_a_bool() -> None:
    with pytest.raises(InputError, match="track_partial"):
        MarkerDetector(SPEC, default_camera(), track_partial="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"source": "tracked"}, "MarkerSource"),
        ({"visible_fraction_estimate": 1.5}, "visible_fraction_estimate"),
        ({"visible_fraction_estimate": math.nan}, "visible_fraction_estimate"),
        ({"edge_inliers": -1}, "edge_inliers"),
        ({"edge_inliers": 2.5}, "edge_inliers"),
    ],
)
def test_marker_pose_validates_the_new_fields(fields: dict, message: str) -> None:
    good = {
        "T_camera_palm": np.eye(4),
        "corners_px": np.zeros((4, 2)),
        "reprojection_error_px": 0.1,
        "ambiguity_ratio": 2.0,
    }
    with pytest.raises(InputError, match=message):
        MarkerPose(**good, **fields)


# --------------------------------------------------------------------------- sequences


@cache
def rendered(
    motion: str, seed: int, frames: int
) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """Frames (BGR), truth T_camera_palm (N, 4, 4) and marker_visible_fraction (N,)."""
    seq = render_sequence(motion, default_camera(), default_glove(), frames=frames, seed=seed)
    T = np.array([t.pose.T_camera_palm for t in seq.truth], dtype=np.float64)
    visible = np.array([t.marker_visible_fraction for t in seq.truth])
    return seq.images, T, visible


@pytest.mark.slow
@pytest.mark.parametrize(
    "motion, seed, frames, least_partial",
    [
        ("fist", 1, 90, 15),
        ("scissors", 2, 90, 25),
        ("free", 3, 90, 25),
        ("open", 1, 60, 0),
    ],
)
def test_rendered_sequences_keep_the_palm_pose(
    motion: str, seed: int, frames: int, least_partial: int
) -> None:
    cv2.setNumThreads(1)
    images, truth, visible = rendered(motion, seed, frames)
    detector = MarkerDetector(default_glove().marker, default_camera())
    poses = [detector.detect(image) for image in images]
    first = next(i for i, p in enumerate(poses) if p is not None)
    partial = [i for i in range(first, frames) if 0.5 <= visible[i] < 0.999]
    assert len(partial) >= least_partial

    # No confident wrong pose anywhere.
    for i, pose in enumerate(poses):
        if pose is not None:
            position_mm, rotation_deg = errors(pose, truth[i])
            assert position_mm <= TARGET_MM and rotation_deg <= TARGET_DEG, (i, pose.source)
    # The target on partly covered frames.
    available = [i for i in partial if poses[i] is not None]
    if partial:
        share = len(available) / len(partial)
        assert share >= TARGET_SHARE, f"{motion}: a pose in {share:.0%} of {len(partial)}"
    # A fully visible marker is ArUco's (a fingertip grazing its edge may make one a fit).
    full = [i for i in range(frames) if visible[i] >= 0.999]
    detected = [
        i for i in full if poses[i] is not None and poses[i].source is MarkerSource.DETECTED
    ]
    assert len(detected) >= TARGET_SHARE * len(full)


def test_a_clean_continuing_detection_skips_the_pattern_fit(monkeypatch) -> None:
    from imageglove.bench import render_sequence
    from imageglove.camera import default_camera
    from imageglove.glove import default_glove

    camera, glove = default_camera(), default_glove()
    seq = render_sequence("open", camera, glove, frames=6, seed=11)
    detector = MarkerDetector(glove.marker, camera)
    calls: list[int] = []
    real = MarkerDetector._checked

    def spy(self, *args, **kwargs):
        calls.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(MarkerDetector, "_checked", spy)
    poses = [detector.detect(img) for img in seq.images]
    assert all(p is not None for p in poses)
    assert calls and len(calls) < len(poses)  # the first, with no pose to continue, is fitted
    # a pose the last one cannot explain is fitted again
    detector.detect(seq.images[0], previous=replace_pose_far(poses[-1]))
    assert len(calls) >= 2


def replace_pose_far(pose):
    T = pose.T_camera_palm.copy()
    T[:3, 3] += [80.0, 0.0, 0.0]
    return type(pose)(T, pose.corners_px, pose.reprojection_error_px, pose.ambiguity_ratio)
