"""Palm marker: corner accuracy against an exact renderer, pose against OpenCV, the mirror
ambiguity, real photos, bad input.

The renderer here is independent of the code under test: it point-samples the marker's
texture at the centres of a ×4 finer pixel grid (``CameraModel.scaled``) through the camera
model, then averages 4×4 blocks, so every pixel holds the area fraction of ink to 1/16.
``test_renderer_pins_pixel_centres`` checks it against ``camera.project`` before any bias
is measured with it. Point sampling puts an edge that runs along a pixel row or column
anywhere within ±1/8 px of its true place; along an edge oblique to the pixel grid that
error changes sign and averages out, so the accuracy tests keep every edge at least
``MIN_OBLIQUITY_DEG`` off the pixel axes (``oblique_view``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import imageglove.marker as marker_module
from imageglove.camera import CameraModel, default_camera
from imageglove.errors import InputError
from imageglove.geometry import rotation_angle_rad
from imageglove.glove import MarkerSpec
from imageglove.marker import (
    AMBIGUITY_FLOOR_PX,
    CornerRefinement,
    MarkerDetector,
    MarkerPose,
    aruco_dictionary,
    cells_per_side,
    detect_corners,
    estimate_pose,
    make_aruco_detector,
    refine_corners,
)

SUPERSAMPLE = 4
SPEC = MarkerSpec()  # DICT_4X4_50, id 0, 40 mm
QUIET_CELLS = 1  # white margin printed around the marker, in cells
DARK, LIGHT, BACKGROUND = 30.0, 220.0, 110.0  # grey levels: ink, paper, the hand behind

#: Corner accuracy required of the refinement, pixels.
CORNER_TOL_PX = 0.15
BIAS_TOL_PX = 0.1
#: Smallest angle between a rendered edge and the pixel axes in the accuracy tests.
MIN_OBLIQUITY_DEG = 10.0


# --------------------------------------------------------------------------- helpers


def view(
    tilt_deg: float,
    distance_mm: float,
    *,
    azimuth_deg: float = 30.0,
    spin_deg: float = 20.0,
    offset_mm: tuple[float, float] = (15.0, -10.0),
) -> np.ndarray:
    """T_camera_palm of a marker facing the camera, tilted by ``tilt_deg`` about an in-plane
    axis at ``azimuth_deg``, turned by ``spin_deg`` about its normal; (4, 4), mm."""
    facing = np.diag([1.0, -1.0, -1.0])  # palm x right, y up the image, z toward the camera
    a = math.radians(azimuth_deg)
    tilt = cv2.Rodrigues(np.array([math.cos(a), math.sin(a), 0.0]) * math.radians(tilt_deg))[0]
    spin = cv2.Rodrigues(np.array([0.0, 0.0, math.radians(spin_deg)]))[0]
    T = np.eye(4)
    T[:3, :3] = tilt @ facing @ spin
    T[:3, 3] = [offset_mm[0], offset_mm[1], distance_mm]
    return T


def obliquity_deg(corners_px: np.ndarray) -> float:
    """Smallest angle between an edge of the quadrilateral and the pixel axes, degrees."""
    d = np.roll(corners_px, -1, axis=0) - corners_px
    a = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90.0
    return float(np.min(np.minimum(a, 90.0 - a)))


def oblique_view(
    camera: CameraModel, tilt_deg: float, distance_mm: float, *, azimuth_deg: float = 30.0
) -> np.ndarray:
    """``view`` with the spin (whole degrees) that keeps the image edges most oblique."""
    return max(
        (view(tilt_deg, distance_mm, azimuth_deg=azimuth_deg, spin_deg=spin) for spin in range(90)),
        key=lambda T: obliquity_deg(project_corners(camera, T)),
    )


def project_corners(
    camera: CameraModel, T_camera_palm: np.ndarray, spec: MarkerSpec = SPEC
) -> np.ndarray:
    """(4, 2) px: where the marker's corners truly are in the image."""
    p_palm = spec.object_points()
    return camera.project(p_palm @ T_camera_palm[:3, :3].T + T_camera_palm[:3, 3])


def render_texture(
    camera: CameraModel,
    T_camera_palm: np.ndarray,
    texture: np.ndarray,
    extent_mm: float,
    background: float,
) -> np.ndarray:
    """Image of a square ``texture`` lying on the palm plane: the texture point-sampled at
    the centres of the ×``SUPERSAMPLE`` grid, then ``SUPERSAMPLE``² blocks averaged.

    ``texture`` (n, n) covers ``[-e/2, e/2]²`` mm of the palm frame (``e = extent_mm``), row
    0 at the top (+y), texel (r, c) spanning x in ``[-e/2 + c·e/n, -e/2 + (c+1)·e/n]``.
    Returns (H, W) float64.
    """
    k = SUPERSAMPLE
    fine = camera.scaled(k)
    R, t = T_camera_palm[:3, :3], T_camera_palm[:3, 3]
    # Fine-pixel box around the texture's outline (densely sampled: distortion bends it).
    s = np.linspace(-0.5, 0.5, 33) * extent_mm
    h = np.full_like(s, extent_mm / 2.0)
    outline = np.concatenate(
        [
            np.column_stack([s, h]),
            np.column_stack([s, -h]),
            np.column_stack([h, s]),
            np.column_stack([-h, s]),
        ]
    )
    uv = fine.project(np.column_stack([outline, np.zeros(len(outline))]) @ R.T + t)
    lo = np.maximum(np.floor(uv.min(axis=0) / k).astype(int) - 2, 0)
    hi = np.minimum(np.ceil(uv.max(axis=0) / k).astype(int) + 2, [camera.width, camera.height])
    us, vs = np.meshgrid(np.arange(lo[0] * k, hi[0] * k), np.arange(lo[1] * k, hi[1] * k))
    xy = fine.normalized(np.column_stack([us.ravel(), vs.ravel()]).astype(np.float64))
    rays = np.column_stack([xy, np.ones(len(xy))])
    # Intersect each fine pixel's ray with the palm plane z_palm = 0.
    normal = R[:, 2]
    depth = (normal @ t) / (rays @ normal)
    p_palm = (rays * depth[:, None] - t) @ R
    n = texture.shape[0]
    col = np.floor((p_palm[:, 0] + extent_mm / 2.0) / extent_mm * n).astype(int)
    row = np.floor((extent_mm / 2.0 - p_palm[:, 1]) / extent_mm * n).astype(int)
    inside = (depth > 0) & (col >= 0) & (col < n) & (row >= 0) & (row < n)
    values = np.full(len(xy), background)
    values[inside] = texture[row[inside], col[inside]]
    bh, bw = hi[1] - lo[1], hi[0] - lo[0]
    image = np.full((camera.height, camera.width), background)
    # Block means of k×k fine pixels: cv2.resize(..., INTER_AREA) for an integer factor.
    image[lo[1] : hi[1], lo[0] : hi[0]] = values.reshape(bh, k, bw, k).mean(axis=(1, 3))
    return image


def marker_texture(spec: MarkerSpec, quiet_cells: int = QUIET_CELLS) -> tuple[np.ndarray, float]:
    """The printed marker with its white margin, in grey levels, and its extent in mm."""
    n = cells_per_side(spec)
    bits = cv2.aruco.generateImageMarker(aruco_dictionary(spec), spec.marker_id, n, borderBits=1)
    bits = np.pad(bits, quiet_cells, constant_values=255)
    return np.where(bits > 127, LIGHT, DARK), spec.size_mm * (n + 2 * quiet_cells) / n


def marker_frame(
    camera: CameraModel,
    T_camera_palm: np.ndarray,
    rng: np.random.Generator,
    *,
    spec: MarkerSpec = SPEC,
    blur_px: float = 0.0,
    noise: float = 2.0,
) -> np.ndarray:
    """(H, W) uint8 frame of the marker: exact area sampling, optional Gaussian blur
    (symmetric, so it does not move edges), Gaussian sensor noise, rounding."""
    texture, extent = marker_texture(spec)
    image = render_texture(camera, T_camera_palm, texture, extent, BACKGROUND)
    if blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_px)
    image = image + rng.normal(0.0, noise, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def radial_offsets(corners: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(4,) px: each corner's error along the direction from the marker's centre to it
    (positive outward)."""
    out = truth - truth.mean(axis=0)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return np.sum((corners - truth) * out, axis=1)


def angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return math.degrees(rotation_angle_rad(R_a, R_b))


def ippe_solutions(
    corners: np.ndarray, camera: CameraModel, spec: MarkerSpec = SPEC
) -> list[np.ndarray]:
    """Both IPPE_SQUARE poses as (4, 4) transforms, straight from OpenCV."""
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        spec.object_points(),
        corners,
        camera.camera_matrix,
        camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    out = []
    for r, t in zip(rvecs, tvecs, strict=True):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(r)[0]
        T[:3, 3] = t.ravel()
        out.append(T)
    return out


CORNER_VIEWS = [  # tilt deg, distance mm, blur px, azimuth of the tilt axis deg
    (0.0, 300.0, 0.0, 0.0),
    (0.0, 800.0, 0.6, 0.0),
    (20.0, 500.0, 0.0, 45.0),
    (40.0, 300.0, 0.6, 120.0),
    (40.0, 800.0, 0.0, 200.0),
    (60.0, 300.0, 0.0, 300.0),
    (60.0, 500.0, 0.6, 75.0),
    (60.0, 800.0, 0.0, 160.0),
]


# --------------------------------------------------------------------------- renderer


@pytest.mark.parametrize("tilt_deg, distance_mm", [(0.0, 400.0), (35.0, 300.0), (60.0, 700.0)])
def test_renderer_pins_pixel_centres(tilt_deg: float, distance_mm: float) -> None:
    # A plain ink square: its ink mass is the projected quadrilateral's area and its ink
    # centroid the quadrilateral's centroid. Mixing up pixel centres and pixel corners
    # would move the centroid by 0.5 px.
    camera = default_camera()
    T = view(tilt_deg, distance_mm)
    ink = 1.0 - render_texture(camera, T, np.zeros((1, 1)), SPEC.size_mm, background=1.0)
    v, u = np.indices(ink.shape)
    mass = ink.sum()
    centroid = np.array([(ink * u).sum(), (ink * v).sum()]) / mass

    quad = project_corners(camera, T)
    x, y = quad[:, 0], quad[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2.0
    quad_centroid = np.array(
        [((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]
    ) / (6.0 * area)
    np.testing.assert_allclose(mass, abs(area), rtol=1e-3)
    np.testing.assert_allclose(centroid, quad_centroid, atol=0.01)  # px


# --------------------------------------------------------------------------- corners


@pytest.mark.parametrize("tilt_deg, distance_mm, blur_px, azimuth_deg", CORNER_VIEWS)
def test_refined_corners_match_projection(
    rng: np.random.Generator,
    tilt_deg: float,
    distance_mm: float,
    blur_px: float,
    azimuth_deg: float,
) -> None:
    camera = default_camera()
    T = oblique_view(camera, tilt_deg, distance_mm, azimuth_deg=azimuth_deg)
    truth = project_corners(camera, T)
    assert obliquity_deg(truth) >= MIN_OBLIQUITY_DEG
    frame = marker_frame(camera, T, rng, blur_px=blur_px)
    pose = MarkerDetector(SPEC, camera).detect(frame)
    assert pose is not None
    error = np.linalg.norm(pose.corners_px - truth, axis=1)
    assert error.max() < CORNER_TOL_PX, error
    assert abs(radial_offsets(pose.corners_px, truth).mean()) < BIAS_TOL_PX


def test_unrefined_corners_lie_inside_the_outline(rng: np.random.Generator) -> None:
    # The bias the refinement removes, seen by the same renderer and measure: ArUco's contour
    # corners sit inside the marker.
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera, refine=CornerRefinement.NONE)
    offsets = []
    for tilt_deg, distance_mm, blur_px, azimuth_deg in CORNER_VIEWS:
        T = oblique_view(camera, tilt_deg, distance_mm, azimuth_deg=azimuth_deg)
        pose = detector.detect(marker_frame(camera, T, rng, blur_px=blur_px))
        assert pose is not None
        offsets.append(radial_offsets(pose.corners_px, project_corners(camera, T)))
    assert np.mean(offsets) < -0.3  # px, inward


def test_refined_corners_with_lens_distortion(rng: np.random.Generator) -> None:
    # Barrel distortion bends the marker's edges; the lines are fitted after undistortion.
    base = default_camera()
    camera = CameraModel(
        base.camera_matrix, np.array([-0.4, 0.12, 0.001, -0.0005, 0.0]), base.width, base.height
    )
    T = view(30.0, 350.0, offset_mm=(160.0, 105.0))  # near the image's corner
    truth = project_corners(camera, T)
    frame = marker_frame(camera, T, rng)
    pose = MarkerDetector(SPEC, camera).detect(frame)
    assert pose is not None
    error = np.linalg.norm(pose.corners_px - truth, axis=1).max()
    assert error < CORNER_TOL_PX
    # Straight lines fitted in the distorted image, as if the lens were perfect, do worse.
    naive = refine_corners(
        frame, detect_corners(frame, make_aruco_detector(SPEC), 0), base, cells=cells_per_side(SPEC)
    )
    assert np.linalg.norm(naive - truth, axis=1).max() > 3 * error


def test_refinement_keeps_corners_without_edges() -> None:
    camera = default_camera()
    corners = np.array([[300.0, 200.0], [340.0, 201.0], [339.0, 241.0], [299.0, 240.0]])
    flat = np.full((camera.height, camera.width), 128, np.uint8)
    np.testing.assert_array_equal(refine_corners(flat, corners, camera, cells=6), corners)


# --------------------------------------------------------------------------- pose


def test_reprojection_error_matches_opencv(rng: np.random.Generator) -> None:
    camera = default_camera()
    T = view(30.0, 450.0)
    # ArUco's corners' own pose: with track_partial the detector refines it on the
    # printed pattern's edges (test_marker_tracking), off OpenCV's IPPE minimum.
    pose = MarkerDetector(SPEC, camera, track_partial=False).detect(marker_frame(camera, T, rng))
    assert pose is not None
    rvec = cv2.Rodrigues(pose.R_camera_palm)[0]
    projected, _ = cv2.projectPoints(
        SPEC.object_points(), rvec, pose.t_camera_palm_mm, camera.camera_matrix, camera.dist_coeffs
    )
    residual = projected.reshape(4, 2) - pose.corners_px
    rms = math.sqrt(np.mean(np.sum(residual**2, axis=1)))
    np.testing.assert_allclose(pose.reprojection_error_px, rms, rtol=1e-9)
    assert rms < 0.1  # px
    # OpenCV's own error for the chosen solution is per coordinate: ours is sqrt(2) times it.
    _, _, _, cv_errors = cv2.solvePnPGeneric(
        SPEC.object_points(),
        pose.corners_px,
        camera.camera_matrix,
        camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    np.testing.assert_allclose(
        pose.reprojection_error_px, math.sqrt(2) * cv_errors.min(), rtol=1e-6
    )


@pytest.mark.parametrize(
    "tilt_deg, distance_mm", [(25.0, 300.0), (35.0, 450.0), (45.0, 600.0), (60.0, 400.0)]
)
def test_pose_matches_truth(rng: np.random.Generator, tilt_deg: float, distance_mm: float) -> None:
    camera = default_camera()
    T = oblique_view(camera, tilt_deg, distance_mm, azimuth_deg=rng.uniform(0.0, 360.0))
    pose = MarkerDetector(SPEC, camera).detect(marker_frame(camera, T, rng, blur_px=0.5))
    assert pose is not None
    t_error = np.linalg.norm(pose.t_camera_palm_mm - T[:3, 3])
    assert t_error < 0.01 * np.linalg.norm(T[:3, 3])  # 1 %
    assert angle_deg(pose.R_camera_palm, T[:3, :3]) < 0.5


def test_exact_corners_give_opencvs_pose_with_distortion() -> None:
    base = default_camera()
    camera = CameraModel(
        base.camera_matrix, np.array([-0.2, 0.05, 0.0, 0.0, 0.0]), base.width, base.height
    )
    T = view(40.0, 400.0, offset_mm=(-80.0, 50.0))
    rvec = cv2.Rodrigues(T[:3, :3])[0]
    corners, _ = cv2.projectPoints(
        SPEC.object_points(), rvec, T[:3, 3], camera.camera_matrix, camera.dist_coeffs
    )
    pose = estimate_pose(corners.reshape(4, 2), SPEC, camera)
    np.testing.assert_allclose(pose.t_camera_palm_mm, T[:3, 3], atol=1e-6)  # mm
    assert rotation_angle_rad(pose.R_camera_palm, T[:3, :3]) < 1e-8
    ok, r_cv, t_cv = cv2.solvePnP(
        SPEC.object_points(),
        corners,
        camera.camera_matrix,
        camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    assert ok
    np.testing.assert_allclose(pose.t_camera_palm_mm, t_cv.ravel(), atol=1e-6)
    assert pose.reprojection_error_px < 1e-6


# --------------------------------------------------------------------------- ambiguity


def wobble(frames: int, tilt_deg: float, distance_mm: float) -> list[np.ndarray]:
    """A marker nodding slowly: its tilt axis turns 3° per frame."""
    return [view(tilt_deg, distance_mm, azimuth_deg=3.0 * i) for i in range(frames)]


def test_previous_pose_keeps_the_mirror_away(rng: np.random.Generator) -> None:
    # Far (30 px across), 12° from fronto-parallel, 0.1 px corner noise: the mirror pose is
    # ~24° from the truth and often reprojects better.
    camera = default_camera()
    poses = wobble(60, 12.0, 800.0)
    corners = [project_corners(camera, T) + rng.normal(0.0, 0.1, (4, 2)) for T in poses]

    alone = [
        angle_deg(estimate_pose(c, SPEC, camera).R_camera_palm, T[:3, :3])
        for c, T in zip(corners, poses, strict=True)
    ]
    assert max(alone) > 15.0, "the sequence must be ambiguous for this test to mean anything"

    # Start from a pose known from an earlier, unambiguous frame.
    previous = MarkerPose(poses[0], project_corners(camera, poses[0]), 0.0, 1.0)
    for c, T in zip(corners, poses, strict=True):
        pose = estimate_pose(c, SPEC, camera, previous)
        assert pose.ambiguity_ratio >= 1.0
        assert angle_deg(pose.R_camera_palm, T[:3, :3]) < 10.0
        previous = pose


def test_clear_geometry_overrides_previous(rng: np.random.Generator) -> None:
    # Close and steep, the mirror reprojects far worse: a wrong previous must not win.
    camera = default_camera()
    T = view(40.0, 300.0)
    corners = project_corners(camera, T) + rng.normal(0.0, 0.05, (4, 2))
    mirror = max(ippe_solutions(corners, camera), key=lambda S: angle_deg(S[:3, :3], T[:3, :3]))
    assert angle_deg(mirror[:3, :3], T[:3, :3]) > 30.0
    pose = estimate_pose(corners, SPEC, camera, MarkerPose(mirror, corners, 0.0, 1.0))
    assert pose.ambiguity_ratio > 3.0
    assert angle_deg(pose.R_camera_palm, T[:3, :3]) < 1.0


def test_ambiguity_ratio_and_error_against_both_solutions(rng: np.random.Generator) -> None:
    camera = default_camera()
    for _ in range(40):
        T = view(
            rng.uniform(0.0, 60.0),
            rng.uniform(250.0, 900.0),
            azimuth_deg=rng.uniform(0.0, 360.0),
            spin_deg=rng.uniform(0.0, 360.0),
        )
        corners = project_corners(camera, T) + rng.normal(0.0, 0.2, (4, 2))
        pose = estimate_pose(corners, SPEC, camera)
        _, _, _, cv_errors = cv2.solvePnPGeneric(
            SPEC.object_points(),
            corners,
            camera.camera_matrix,
            camera.dist_coeffs,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
        e = math.sqrt(2) * np.sort(cv_errors.ravel())  # OpenCV's RMS is per coordinate
        assert pose.ambiguity_ratio >= 1.0
        np.testing.assert_allclose(pose.ambiguity_ratio, e[1] / e[0], rtol=1e-6)
        np.testing.assert_allclose(pose.reprojection_error_px, e[0], rtol=1e-6)


def test_detector_disambiguates_with_the_pose_it_holds(rng: np.random.Generator) -> None:
    camera = default_camera()
    T = view(10.0, 800.0)
    frame = marker_frame(camera, T, rng)
    detector = MarkerDetector(SPEC, camera)
    first = detector.detect(frame)
    assert first is not None
    # An ambiguous view: the mirror (the worse solution) reprojects within the floor too.
    _, _, _, cv_errors = cv2.solvePnPGeneric(
        SPEC.object_points(),
        first.corners_px,
        camera.camera_matrix,
        camera.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    assert math.sqrt(2) * cv_errors.max() < AMBIGUITY_FLOOR_PX  # OpenCV's RMS is per axis
    truth_pose = MarkerPose(T, first.corners_px, 0.0, 1.0)
    mirror = max(
        ippe_solutions(first.corners_px, camera), key=lambda S: angle_deg(S[:3, :3], T[:3, :3])
    )
    mirror_pose = MarkerPose(mirror, first.corners_px, 0.0, 1.0)

    for told, other in ((mirror_pose, truth_pose), (truth_pose, mirror_pose)):
        pose = detector.detect(frame, previous=told)
        assert pose is not None and detector.previous is pose
        near = angle_deg(pose.R_camera_palm, told.R_camera_palm)
        assert near < angle_deg(pose.R_camera_palm, other.R_camera_palm)
        held = detector.detect(frame)  # no previous given: the held one decides
        assert held is not None
        np.testing.assert_allclose(held.T_camera_palm, pose.T_camera_palm, atol=1e-9)
    detector.reset()
    assert detector.previous is None


# --------------------------------------------------------------------------- real photos


@pytest.fixture
def aruco_photos(shared_data: Path) -> tuple[Path, dict]:
    """The folder of OpenCV's ArUco tutorial photos and its reference.json."""
    folder = shared_data / "aruco"
    if not (folder / "reference.json").is_file():
        pytest.skip(f"{folder / 'reference.json'} is not present")
    return folder, json.loads((folder / "reference.json").read_text(encoding="utf-8"))


#: reference.json: OpenCV's gold corners hold "each within 1 px". They are OpenCV's
#: unrefined corners (integer contour vertices), which lie inside the outline; refined
#: corners are allowed this much more.
REFERENCE_TOL_PX = 1.0
UNREFINED_BIAS_PX = 0.5


@pytest.mark.realdata
@pytest.mark.parametrize("image_name", ["singlemarkersoriginal.jpg", "choriginal.jpg"])
def test_real_photo_finds_every_reference_marker(
    aruco_photos: tuple[Path, dict], image_name: str
) -> None:
    folder, reference = aruco_photos
    gray = cv2.imread(str(folder / image_name), cv2.IMREAD_GRAYSCALE)
    assert gray is not None
    camera = default_camera(gray.shape[1], gray.shape[0])
    offsets = []
    for marker_id, corners in reference["images"][image_name].items():
        spec = MarkerSpec(reference["dictionary"], int(marker_id), 40.0)
        gold = np.array(corners, dtype=np.float64)
        raw = detect_corners(gray, make_aruco_detector(spec), spec.marker_id)
        assert raw is not None, f"marker {marker_id} not detected"
        assert np.abs(raw - gold).max() <= REFERENCE_TOL_PX, marker_id
        pose = MarkerDetector(spec, camera).detect(gray)
        assert pose is not None, f"marker {marker_id} lost"
        assert np.abs(pose.corners_px - gold).max() <= REFERENCE_TOL_PX + UNREFINED_BIAS_PX
        offsets.append(radial_offsets(pose.corners_px, gold))
    # Refinement moves the corners out onto the outline, by about the unrefined bias.
    assert 0.2 < np.mean(offsets) < 1.0


@pytest.mark.realdata
def test_real_charuco_board_corners_are_coplanar(aruco_photos: tuple[Path, dict]) -> None:
    # choriginal.jpg shows OpenCV's tutorial ChArUco board: 5×7 squares, markers half a
    # square wide, ids 0..16 on the white squares. A flat board maps to the image by a
    # homography: corners that follow the marker outlines fit it better than the gold.
    folder, reference = aruco_photos
    gold = {
        int(k): np.array(v, dtype=np.float64)
        for k, v in reference["images"]["choriginal.jpg"].items()
    }
    gray = cv2.imread(str(folder / "choriginal.jpg"), cv2.IMREAD_GRAYSCALE)
    assert gray is not None
    camera = default_camera(gray.shape[1], gray.shape[0])
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, reference["dictionary"]))
    board = cv2.aruco.CharucoBoard((5, 7), 1.0, 0.5, dictionary)
    board_xy = {
        int(i): p[:, :2] for i, p in zip(board.getIds().ravel(), board.getObjPoints(), strict=True)
    }
    refined = {}
    for marker_id in gold:
        pose = MarkerDetector(MarkerSpec(reference["dictionary"], marker_id, 20.0), camera).detect(
            gray
        )
        assert pose is not None
        refined[marker_id] = pose.corners_px

    def homography_rms(corners: dict[int, np.ndarray]) -> float:
        src = np.concatenate([board_xy[k] for k in sorted(corners)])
        dst = np.concatenate([corners[k] for k in sorted(corners)])
        H, _ = cv2.findHomography(src, dst, 0)
        fit = cv2.perspectiveTransform(src.reshape(-1, 1, 2), H).reshape(-1, 2)
        return float(np.sqrt(np.mean(np.sum((fit - dst) ** 2, axis=1))))

    assert homography_rms(refined) < 0.6  # px
    assert homography_rms(refined) < 0.5 * homography_rms(gold)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "frame, message",
    [
        (np.zeros((480, 640), np.float32), "uint8"),
        (np.zeros((480, 640, 4), np.uint8), "shape"),
        (np.zeros((240, 320), np.uint8), "camera model is 640x480"),
        (np.zeros((480, 640, 3, 1), np.uint8), "shape"),
        ([[0, 0], [0, 0]], "NumPy array"),
    ],
)
def test_bad_frames_are_rejected(frame: object, message: str) -> None:
    detector = MarkerDetector(SPEC, default_camera())
    with pytest.raises(InputError, match=message):
        detector.detect(frame)  # type: ignore[arg-type]


def test_bgr_frames_give_the_gray_result(rng: np.random.Generator) -> None:
    camera = default_camera()
    gray = marker_frame(camera, view(30.0, 400.0), rng)
    a = MarkerDetector(SPEC, camera).detect(gray)
    b = MarkerDetector(SPEC, camera).detect(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    assert a is not None and b is not None
    np.testing.assert_allclose(b.T_camera_palm, a.T_camera_palm, atol=1e-9)


def test_no_marker_gives_none(rng: np.random.Generator) -> None:
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera)
    assert detector.detect(np.full((480, 640), 128, np.uint8)) is None
    # Another id of the same dictionary in view is not the palm marker.
    other = marker_frame(camera, view(20.0, 400.0), rng, spec=MarkerSpec(marker_id=1))
    assert detector.detect(other) is None
    assert detector.previous is None


def test_largest_copy_of_the_id_wins() -> None:
    camera = default_camera()
    texture, extent = marker_texture(SPEC)
    near, far = view(20.0, 300.0, offset_mm=(-40.0, 0.0)), view(20.0, 600.0, offset_mm=(120.0, 0.0))
    # Drawn on white paper, so that each marker keeps its white margin in the other's image.
    image = np.minimum(
        render_texture(camera, near, texture, extent, LIGHT),
        render_texture(camera, far, texture, extent, LIGHT),
    )
    gray = np.rint(image).astype(np.uint8)
    aruco = make_aruco_detector(SPEC)
    assert aruco.detectMarkers(gray)[1].ravel().tolist().count(0) == 2  # both seen
    corners = detect_corners(gray, aruco, 0)
    assert corners is not None
    assert np.abs(corners - project_corners(camera, near)).max() < 2.0  # px, unrefined


def test_single_threshold_window_still_detects(rng: np.random.Generator) -> None:
    camera = default_camera()
    T = view(30.0, 500.0)
    pose = MarkerDetector(SPEC, camera, threshold_window_px=9).detect(marker_frame(camera, T, rng))
    assert pose is not None
    assert (
        np.linalg.norm(pose.corners_px - project_corners(camera, T), axis=1).max() < CORNER_TOL_PX
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"refine": "edges"}, "CornerRefinement"),
        ({"ambiguity_ratio_max": 0.5}, "ambiguity_ratio_max"),
        ({"ambiguity_floor_px": -1.0}, "ambiguity_floor_px"),
        ({"threshold_window_px": 4}, "odd"),
    ],
)
def test_bad_detector_options_are_rejected(kwargs: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        MarkerDetector(SPEC, default_camera(), **kwargs)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"T_camera_palm": np.eye(3)}, "4x4"),
        ({"corners_px": np.zeros((3, 2))}, "corners_px"),
        ({"ambiguity_ratio": 0.9}, "ambiguity_ratio"),
        ({"reprojection_error_px": math.nan}, "reprojection_error_px"),
    ],
)
def test_marker_pose_validates(fields: dict, message: str) -> None:
    good = {
        "T_camera_palm": np.eye(4),
        "corners_px": np.zeros((4, 2)),
        "reprojection_error_px": 0.1,
        "ambiguity_ratio": 2.0,
    }
    with pytest.raises(InputError, match=message):
        MarkerPose(**{**good, **fields})


def test_search_near_last_corners_then_the_whole_frame(
    rng: np.random.Generator, monkeypatch
) -> None:
    camera = default_camera()
    detector = MarkerDetector(SPEC, camera)
    frames = [
        marker_frame(camera, view(20.0, 450.0, offset_mm=off), rng)
        for off in ((0.0, 0.0), (8.0, 5.0), (-150.0, -90.0))
    ]
    calls: list[tuple[int, int]] = []
    real = marker_module.detect_corners

    def spy(gray, aruco_detector, marker_id):
        calls.append(gray.shape)
        return real(gray, aruco_detector, marker_id)

    monkeypatch.setattr(marker_module.detection, "detect_corners", spy)
    first = detector.detect(frames[0])
    near = detector.detect(frames[1])  # small motion: found in the region alone
    assert first is not None and near is not None
    assert calls[0] == (camera.height, camera.width)
    assert len(calls) == 2 and calls[1][0] * calls[1][1] < 0.25 * camera.width * camera.height
    full = MarkerDetector(SPEC, camera).detect(frames[1])
    assert full is not None
    np.testing.assert_allclose(near.corners_px, full.corners_px, atol=1e-9)
    far = detector.detect(frames[2])  # a jump out of the region: the whole frame again
    assert far is not None and calls[-1] == (camera.height, camera.width)
    np.testing.assert_allclose(
        far.corners_px,
        project_corners(camera, view(20.0, 450.0, offset_mm=(-150.0, -90.0)), SPEC),
        atol=0.2,
    )
