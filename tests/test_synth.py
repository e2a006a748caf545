"""The synthetic renderer and the scripted motions.

Pixel-centre pins use OpenCV as the oracle (``cv2.projectPoints``, ``cv2.aruco``,
``cv2.cornerSubPix``) and an unbiased edge fit of the marker's border; the depth test is
checked against placements whose visibility is known; the truth against the hand model.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from imageglove.camera import CameraModel, default_camera
from imageglove.errors import InputError
from imageglove.glove import default_glove
from imageglove.synth import GloveRenderer, Motion, MotionName, SceneOptions, make_motion
from imageglove.synth.render import CLOTH_RGB

GLOVE = default_glove()
CAMERA = default_camera()
#: An open hand: fingers straight, the thumb out to the side, nothing over the marker.
OPEN_DEG = np.array(
    [[60.0, 0.0, 0.0, 0.0], [5.0, 0, 0, 0], [0, 0, 0, 0], [-4.0, 0, 0, 0], [-8.0, 0, 0, 0]]
)
CLEAN = SceneOptions(noise_sigma=0.0, clutter=False)


@pytest.fixture(scope="module")
def clean_renderer() -> GloveRenderer:
    return GloveRenderer(CAMERA, GLOVE, options=CLEAN, rng=np.random.default_rng(1))


def _pose(
    distance_mm: float,
    *,
    tilt_deg: float = 0.0,
    turn_deg: float = 0.0,
    spin_deg: float = 0.0,
    offset_mm: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """T_camera_palm: the palm facing the camera at ``distance_mm``, then tilted about its
    x axis, turned about its y axis and spun about its z axis (degrees)."""
    R = np.diag([1.0, -1.0, -1.0])
    for axis, deg in ((0, tilt_deg), (1, turn_deg), (2, spin_deg)):
        rvec = np.zeros(3)
        rvec[axis] = np.radians(deg)
        R = R @ cv2.Rodrigues(rvec)[0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (*offset_mm, distance_mm)
    return T


def _project_oracle(camera: CameraModel, points_camera: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(
        points_camera.reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    return uv.reshape(-1, 2)


def _marker_corners_px(T: np.ndarray) -> np.ndarray:
    corners = GLOVE.marker.object_points() @ T[:3, :3].T + T[:3, 3]
    return _project_oracle(CAMERA, corners)


# --------------------------------------------------------------------------- pixel centres


def _edge_fit_corners(
    gray: np.ndarray, corners: np.ndarray, white: float, black: float
) -> np.ndarray:
    """Marker corners from its four border edges, each a line through sub-pixel edge points.

    Across a straight edge, the sum over a pixel column (or row) of the white fraction
    ``(I - black) / (white - black)`` is the distance from the window's end to the edge at
    that column's centre: exact for area-sampled pixels under any symmetric blur, and free
    of cornerSubPix's bias at L-shaped corners. ``corners`` (4, 2) locate the edges to
    ±2 px.
    """
    centre = corners.mean(axis=0)
    lines = []
    for k in range(4):
        p, q = corners[k], corners[(k + 1) % 4]
        horizontal = abs(q[0] - p[0]) >= abs(q[1] - p[1])
        a, b = (0, 1) if horizontal else (1, 0)  # run along axis a, measure along axis b
        outward = np.sign((p + q)[b] / 2 - centre[b])
        samples = []
        for s in np.arange(
            np.ceil(min(p[a], q[a]) + 0.2 * abs(q[a] - p[a])),
            max(p[a], q[a]) - 0.2 * abs(q[a] - p[a]),
        ):
            predicted = p[b] + (q[b] - p[b]) * (s - p[a]) / (q[a] - p[a])
            lo, hi = int(round(predicted)) - 3, int(round(predicted)) + 3
            strip = gray[lo : hi + 1, int(s)] if horizontal else gray[int(s), lo : hi + 1]
            white_sum = float(np.sum((strip - black) / (white - black)))
            edge = lo - 0.5 + white_sum if outward < 0 else hi + 0.5 - white_sum
            samples.append((s, edge))
        s, e = np.array(samples).T
        slope, intercept = np.polyfit(s, e, 1)
        # The line a·x + b·y = c in image coordinates (x = u, y = v).
        line = (np.array([-slope, 1.0]) if horizontal else np.array([1.0, -slope]), intercept)
        lines.append(line)
    out = np.empty((4, 2))
    for k in range(4):
        (n1, c1), (n2, c2) = lines[k - 1], lines[k]  # corner k joins sides k-1 and k
        out[k] = np.linalg.solve(np.array([n1, n2]), [c1, c2])
    return out


def _border_levels(gray: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Paper and ink grey levels: means of 3×3 patches 5 mm outside and half a cell inside
    the black square's sides (middle halves), 20 patches each."""
    h, cell = GLOVE.marker.size_mm / 2, GLOVE.marker.size_mm / 6
    along = np.linspace(-h / 2, h / 2, 5)
    levels = []
    for offset in (h + 5.0, h - cell / 2):
        pts = np.concatenate(
            [
                np.column_stack([along, np.full(5, offset)]),
                np.column_stack([along, np.full(5, -offset)]),
                np.column_stack([np.full(5, offset), along]),
                np.column_stack([np.full(5, -offset), along]),
            ]
        )
        pts = np.column_stack([pts, np.zeros(len(pts))])
        uv = np.round(_project_oracle(CAMERA, pts @ T[:3, :3].T + T[:3, 3])).astype(int)
        levels.append(float(np.median([gray[v - 1 : v + 2, u - 1 : u + 2].mean() for u, v in uv])))
    return levels[0], levels[1]


POSES = {
    "fronto-parallel": dict(distance_mm=380.0, offset_mm=(7.3, -23.1)),
    "tilted 40°": dict(
        distance_mm=420.0, tilt_deg=40.0, turn_deg=-15.0, spin_deg=12.0, offset_mm=(-31.0, 12.4)
    ),
    "turned 50°": dict(distance_mm=330.0, turn_deg=50.0, spin_deg=-25.0, offset_mm=(20.0, 5.0)),
}


@pytest.mark.parametrize("pose", POSES.values(), ids=POSES.keys())
def test_marker_edges_land_on_projected_corners(pose: dict, rng: np.random.Generator) -> None:
    """The printed square's edges, fitted without any corner detector, meet where
    cv2.projectPoints puts the true corners: the pixel-centre convention holds."""
    T = _pose(**pose)
    renderer = GloveRenderer(CAMERA, GLOVE, rng=rng)  # default scene: clutter and noise
    gray = cv2.cvtColor(
        renderer.render(T, np.radians(OPEN_DEG)).image_bgr, cv2.COLOR_BGR2GRAY
    ).astype(np.float64)
    truth = _marker_corners_px(T)
    fitted = _edge_fit_corners(
        gray, truth + rng.uniform(-1.0, 1.0, (4, 2)), *_border_levels(gray, T)
    )
    np.testing.assert_allclose(np.linalg.norm(fitted - truth, axis=1), 0.0, atol=0.08)


def _ideal_marker(T: np.ndarray, rows: slice, cols: slice, k: int = 16) -> np.ndarray:
    """An independent reference: the printed marker and its paper, warped by the exact
    homography into a ``k``× finer ``camera.scaled(k)`` crop and area-averaged back (grey
    0–1, cloth grey around the paper)."""
    spec = GLOVE.marker
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    side = 64 * (dictionary.markerSize + 2)
    paper = np.ones((side * 3 // 2, side * 3 // 2), dtype=np.float32)
    paper[side // 4 : side // 4 + side, side // 4 : side // 4 + side] = (
        cv2.aruco.generateImageMarker(dictionary, spec.marker_id, side, borderBits=1) / 255.0
    )
    tau, half = side / spec.size_mm, 0.75 * spec.size_mm
    mm_from_texel = np.array(
        [[1 / tau, 0, 0.5 / tau - half], [0, -1 / tau, half - 0.5 / tau], [0, 0, 1]]
    )
    fine = CAMERA.scaled(k)
    crop = np.array([[1.0, 0, -cols.start * k], [0, 1.0, -rows.start * k], [0, 0, 1]])
    H = crop @ fine.camera_matrix @ T[:3, [0, 1, 3]] @ mm_from_texel
    size = ((cols.stop - cols.start) * k, (rows.stop - rows.start) * k)
    warped = cv2.warpPerspective(paper, H, size, flags=cv2.INTER_LINEAR, borderValue=0.7)
    return cv2.resize(warped, (size[0] // k, size[1] // k), interpolation=cv2.INTER_AREA)


def _subpix(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    refined = cv2.cornerSubPix(
        gray,
        corners.reshape(4, 1, 2).astype(np.float32),
        (5, 5),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3),
    )
    return refined.reshape(4, 2).astype(np.float64)


@pytest.mark.parametrize(
    "pose", [POSES["fronto-parallel"], POSES["tilted 40°"]], ids=["fronto-parallel", "tilted 40°"]
)
def test_aruco_corners_refined_like_an_ideal_image(pose: dict, rng: np.random.Generator) -> None:
    """cv2.aruco finds the marker; cornerSubPix moves its corners where it moves them on an
    ideal (exactly warped, area-sampled) image of the same pose. What remains is
    cornerSubPix's own bias at L-shaped corners (0.1–0.2 px, also on the ideal image)."""
    T = _pose(**pose)
    renderer = GloveRenderer(CAMERA, GLOVE, rng=rng)
    gray = cv2.cvtColor(renderer.render(T, np.radians(OPEN_DEG)).image_bgr, cv2.COLOR_BGR2GRAY)
    spec = GLOVE.marker
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(gray)
    assert ids is not None and ids.ravel().tolist() == [spec.marker_id]
    truth = _marker_corners_px(T)
    rows = slice(int(truth[:, 1].min()) - 20, int(truth[:, 1].max()) + 20)
    cols = slice(int(truth[:, 0].min()) - 20, int(truth[:, 0].max()) + 20)
    ideal = np.clip(_ideal_marker(T, rows, cols) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    offset = np.array([cols.start, rows.start])
    rendered = _subpix(gray, corners[0])
    reference = _subpix(ideal, corners[0].reshape(4, 2) - offset) + offset
    np.testing.assert_allclose(np.linalg.norm(rendered - reference, axis=1), 0.0, atol=0.1)
    np.testing.assert_allclose(np.linalg.norm(rendered - truth, axis=1), 0.0, atol=0.25)


def _cap_centroid(
    renderer: GloveRenderer, T: np.ndarray, digit: int, *, camera: CameraModel = CAMERA
) -> np.ndarray:
    """Coverage-weighted centroid (u, v) of one cap, found by unmixing every pixel near it
    into cap colour, cloth colour and the bare background (flat shading, no noise)."""
    image = renderer.render(T, np.radians(OPEN_DEG)).image_bgr.astype(np.float64)
    behind = _pose(-500.0)  # the glove behind the camera: the bare background
    background = renderer.render(behind, np.zeros((5, 4))).image_bgr.astype(np.float64)
    u, v = np.round(camera.project(_tips_camera(T)[digit])).astype(int)
    window = (slice(v - 25, v + 26), slice(u - 25, u + 26))
    bg = background[window].reshape(-1, 3)
    basis = np.stack(
        [GLOVE.cap_colors_bgr[digit] - bg, np.array(CLOTH_RGB[::-1]) - bg], axis=-1
    )  # (n, 3, 2)
    solved = np.linalg.solve(
        basis.transpose(0, 2, 1) @ basis,
        basis.transpose(0, 2, 1) @ (image[window].reshape(-1, 3) - bg)[..., None],
    )
    alpha = np.clip(solved[:, 0, 0], 0.0, 1.0).reshape(51, 51)
    vv, uu = np.mgrid[window]
    return np.array([np.sum(alpha * uu), np.sum(alpha * vv)]) / np.sum(alpha)


def _tips_camera(T: np.ndarray) -> np.ndarray:
    return GLOVE.hand.tips_palm(np.radians(OPEN_DEG)) @ T[:3, :3].T + T[:3, 3]


def _silhouette_centre(camera: CameraModel, centre: np.ndarray, radius: float) -> np.ndarray:
    """Centre (u, v) of a sphere's silhouette under a pinhole: the ellipse
    ``pᵀ K⁻ᵀ (c cᵀ - (|c|² - r²) I) K⁻¹ p = 0`` (rays grazing the sphere)."""
    K_inv = np.linalg.inv(camera.camera_matrix)
    Q = K_inv.T @ (np.outer(centre, centre) - (centre @ centre - radius**2) * np.eye(3)) @ K_inv
    return np.linalg.solve(Q[:2, :2], -Q[:2, 2])


@pytest.mark.parametrize("target_px", [(319.5, 239.5), (470.3, 96.8)])
def test_cap_silhouette_centroid_is_projected_centre(target_px: tuple[float, float]) -> None:
    """A cap's silhouette centroid is the projection of its centre (the tip) within 0.2 px
    on the optical axis and 20° off it, and within 0.05 px the centre of the sphere's exact
    silhouette (perspective moves that off the projected centre by ~0.1 px at 20°)."""
    renderer = GloveRenderer(
        CAMERA,
        GLOVE,
        options=SceneOptions(noise_sigma=0.0, clutter=False, ambient=1.0),
        rng=np.random.default_rng(3),
    )
    T = _pose(400.0)
    tip = CAMERA.pixel_to_ray(np.array(target_px)) * 400.0
    T[:3, 3] += tip - _tips_camera(T)[2]
    centroid = _cap_centroid(renderer, T, digit=2)
    centre = _tips_camera(T)[2]
    np.testing.assert_allclose(centroid, _project_oracle(CAMERA, centre)[0], atol=0.2)
    ellipse = _silhouette_centre(CAMERA, centre, GLOVE.hand.digits[2].cap_radius_mm)
    np.testing.assert_allclose(centroid, ellipse, atol=0.05)


# --------------------------------------------------------------------------- depth test


def _cap_pixels(image_bgr: np.ndarray, digit: int) -> int:
    """Pixels with a cap's chromaticity (within 0.06) and at least a third of its
    brightness: the cap at any shade, nothing grey, skin-coloured or dark."""
    color = GLOVE.cap_colors_bgr[digit].astype(np.float64)
    pixels = image_bgr.reshape(-1, 3).astype(np.float64)
    total = pixels.sum(axis=1)
    chroma = pixels / np.maximum(total, 1.0)[:, None]
    near = np.linalg.norm(chroma - color / color.sum(), axis=1) < 0.06
    return int(np.count_nonzero(near & (total > color.sum() / 3)))


def test_cap_behind_the_palm_is_hidden(clean_renderer: GloveRenderer) -> None:
    """The index bent back behind the palm (outside its limits: the renderer does not
    clamp): its cap is reported invisible and its colour is nowhere in the image, while
    the caps in plain view are wholly visible."""
    angles = np.radians(OPEN_DEG)
    angles[1] = np.radians([0.0, -90.0, -90.0, 0.0])
    T = _pose(450.0, offset_mm=(0.0, 40.0))
    frame = clean_renderer.render(T, angles)
    tip_palm = GLOVE.hand.tips_palm(angles)[1]
    assert tip_palm[2] < -40.0  # well behind the palm's back (z = -24 mm)
    assert frame.truth.cap_visible_fraction[1] == 0.0
    assert frame.truth.cap_visible_px[1] == 0
    assert _cap_pixels(frame.image_bgr, 1) == 0
    np.testing.assert_allclose(frame.truth.cap_visible_fraction[2:], 1.0, atol=0.01)
    assert _cap_pixels(frame.image_bgr, 2) >= 0.9 * frame.truth.cap_visible_px[2]


def test_unoccluded_caps_and_marker_are_wholly_visible(clean_renderer: GloveRenderer) -> None:
    frame = clean_renderer.render(_pose(450.0, offset_mm=(0.0, 40.0)), np.radians(OPEN_DEG))
    np.testing.assert_allclose(frame.truth.cap_visible_fraction, 1.0, atol=0.01)
    assert frame.truth.marker_visible_fraction == pytest.approx(1.0, abs=1e-9)
    # A cap 9.6 mm in radius 450 mm away covers about π (600 · 9.6 / 450)² ≈ 520 px.
    assert 450 < frame.truth.cap_visible_px[2] < 600


def test_curled_fingers_hide_part_of_the_marker(clean_renderer: GloveRenderer) -> None:
    angles = np.radians(OPEN_DEG)
    for i, digit in enumerate(GLOVE.hand.digits[1:], start=1):
        angles[i] = digit.coupled_angles(np.radians(95.0))[0]
    frame = clean_renderer.render(_pose(450.0, offset_mm=(0.0, 40.0)), angles)
    assert 0.2 < frame.truth.marker_visible_fraction < 0.95


def test_image_border_counts_as_not_visible(clean_renderer: GloveRenderer) -> None:
    """With the marker's centre on the image's left edge half of it is in view; a cap
    centred on the edge is half visible."""
    T = _pose(450.0)
    T[:3, 3] = (
        CAMERA.pixel_to_ray(np.array([-0.5, 300.0]))
        * 450.0
        / CAMERA.pixel_to_ray(np.array([-0.5, 300.0]))[2]
    )
    assert clean_renderer.render(T, np.radians(OPEN_DEG)).truth.marker_visible_fraction == (
        pytest.approx(0.5, abs=0.01)
    )
    T = _pose(450.0)
    tip = CAMERA.pixel_to_ray(np.array([319.5, -0.5]))
    T[:3, 3] += tip * 450.0 / tip[2] - _tips_camera(T)[2]
    frame = clean_renderer.render(T, np.radians(OPEN_DEG))
    assert frame.truth.cap_visible_fraction[2] == pytest.approx(0.5, abs=0.02)


# --------------------------------------------------------------------------- truth


DISTORTED = CameraModel(
    CAMERA.camera_matrix,
    np.array([-0.28, 0.11, 0.001, -0.0008, -0.02]),
    CAMERA.width,
    CAMERA.height,
)


@pytest.mark.parametrize("camera", [CAMERA, DISTORTED], ids=["pinhole", "distorted"])
def test_truth_matches_the_hand_model(camera: CameraModel, rng: np.random.Generator) -> None:
    renderer = GloveRenderer(camera, GLOVE, rng=rng)
    angles = GLOVE.hand.clamp(rng.uniform(-0.3, 1.2, (5, 4)))
    T = _pose(420.0, tilt_deg=15.0, turn_deg=-10.0, spin_deg=5.0, offset_mm=(10.0, -35.0))
    truth = renderer.render(T, angles).truth
    tips = GLOVE.hand.tips_palm(angles) @ T[:3, :3].T + T[:3, 3]
    joints = GLOVE.hand.joint_points_palm(angles) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(truth.tips_camera, tips, atol=1e-9)
    np.testing.assert_allclose(truth.joints_camera, joints, atol=1e-9)
    np.testing.assert_allclose(truth.tips_px, _project_oracle(camera, tips), atol=1e-6)
    np.testing.assert_array_equal(truth.angles_rad, angles)
    np.testing.assert_array_equal(truth.T_camera_palm, T)
    assert np.all((truth.cap_visible_fraction >= 0) & (truth.cap_visible_fraction <= 1))


def test_rendering_honours_lens_distortion() -> None:
    """Under strong barrel distortion a cap still lands on its distorted projection."""
    renderer = GloveRenderer(
        DISTORTED,
        GLOVE,
        options=SceneOptions(noise_sigma=0.0, clutter=False, ambient=1.0),
        rng=np.random.default_rng(4),
    )
    T = _pose(400.0)
    target = DISTORTED.pixel_to_ray(np.array([500.0, 110.0]))
    T[:3, 3] += target * 400.0 / target[2] - _tips_camera(T)[2]
    expected = _project_oracle(DISTORTED, _tips_camera(T)[2])[0]
    assert np.linalg.norm(expected - CAMERA.project(_tips_camera(T)[2])) > 5.0
    np.testing.assert_allclose(
        _cap_centroid(renderer, T, digit=2, camera=DISTORTED), expected, atol=0.2
    )


def test_same_seed_same_frame(rng: np.random.Generator) -> None:
    T, angles = _pose(450.0), np.radians(OPEN_DEG)
    first = GloveRenderer(CAMERA, GLOVE, rng=np.random.default_rng(7)).render(T, angles)
    second = GloveRenderer(CAMERA, GLOVE, rng=np.random.default_rng(7)).render(T, angles)
    np.testing.assert_array_equal(first.image_bgr, second.image_bgr)
    assert first.image_bgr.shape == (CAMERA.height, CAMERA.width, 3)
    assert first.image_bgr.dtype == np.uint8


@pytest.mark.parametrize(
    ("T", "angles"),
    [
        (np.eye(4)[:3], np.zeros((5, 4))),
        (np.eye(4), np.zeros((4, 5))),
        (np.diag([1.0, 1.0, 2.0, 1.0]), np.zeros((5, 4))),
        (np.eye(4), np.full((5, 4), np.nan)),
    ],
    ids=["T 3x4", "angles 4x5", "T not rigid", "angles nan"],
)
def test_render_rejects_bad_input(
    clean_renderer: GloveRenderer, T: np.ndarray, angles: np.ndarray
) -> None:
    with pytest.raises(InputError):
        clean_renderer.render(T, angles)


@pytest.mark.parametrize(
    "options",
    [
        dict(supersample=0),
        dict(marker_supersample=3, supersample=2),
        dict(noise_sigma=-1.0),
        dict(ambient=1.5),
        dict(color_temperature_k=1000.0),
        dict(color_temperature_k=float("nan")),
        dict(white_balance_k=30000.0),
        dict(motion_blur_px=-1.0),
        dict(motion_blur_px=float("inf")),
        dict(chroma_subsample="4:1:1"),
        dict(jpeg_quality=0),
        dict(jpeg_quality=101),
        dict(jpeg_quality=50.5),
        dict(jpeg_quality=True),
    ],
)
def test_scene_options_are_validated(options: dict) -> None:
    with pytest.raises(InputError, match="SceneOptions: " + next(iter(options))):
        SceneOptions(**options)


# --------------------------------------------------------------------------- motions


@pytest.fixture(scope="module")
def motions() -> dict[MotionName, Motion]:
    return {name: make_motion(name, GLOVE, rng=np.random.default_rng(11)) for name in MotionName}


#: The motions that move at a hand's everyday pace (the sweep is fast on purpose).
PACED = [m for m in MotionName if m is not MotionName.SWEEP]
#: The motions that keep the marker clear (the curl covers part of it on purpose).
CLEAR = [m for m in MotionName if m is not MotionName.CURL]


@pytest.mark.parametrize("name", list(MotionName))
def test_motion_stays_inside_the_joint_limits(
    motions: dict[MotionName, Motion], name: MotionName
) -> None:
    motion = motions[name]
    limits = GLOVE.hand.limits_rad()
    assert motion.angles_rad.shape == (90, 5, 4)
    assert np.all(motion.angles_rad >= limits[..., 0] - 1e-12)
    assert np.all(motion.angles_rad <= limits[..., 1] + 1e-12)
    np.testing.assert_allclose(motion.timestamps_s, np.arange(90) / 30.0)


#: Motions that last longer than the fixture's 3 s when a user performs them, in frames at
#: 30 fps (the calibration motion: twelve shapes held about a second each).
PERFORMED_FRAMES = {MotionName.CALIBRATION: 570}


@pytest.mark.parametrize("name", PACED)
def test_motion_is_smooth(motions: dict[MotionName, Motion], name: MotionName) -> None:
    """At 30 fps no joint moves more than 6° and the palm no more than 15 mm or 4° a frame."""
    motion = motions[name]
    if name in PERFORMED_FRAMES:
        motion = make_motion(
            name, GLOVE, n_frames=PERFORMED_FRAMES[name], rng=np.random.default_rng(11)
        )
    assert np.degrees(np.abs(np.diff(motion.angles_rad, axis=0))).max() < 6.0
    T = motion.T_camera_palm
    assert np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1).max() < 15.0
    R_step = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    angle = np.degrees(np.arccos(np.clip((np.trace(R_step, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert angle.max() < 4.0


@pytest.mark.parametrize("name", list(MotionName))
def test_motion_is_deterministic_for_a_seed(name: MotionName) -> None:
    a = make_motion(name, GLOVE, n_frames=20, rng=np.random.default_rng(5))
    b = make_motion(name.value, GLOVE, n_frames=20, rng=np.random.default_rng(5))
    c = make_motion(name, GLOVE, n_frames=20, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(a.angles_rad, b.angles_rad)
    np.testing.assert_array_equal(a.T_camera_palm, b.T_camera_palm)
    assert not np.array_equal(a.T_camera_palm, c.T_camera_palm)


def test_fist_closes_on_the_coupling_and_opens_again(motions: dict[MotionName, Motion]) -> None:
    angles = motions[MotionName.FIST].angles_rad
    middle = GLOVE.hand.digit("middle")
    np.testing.assert_allclose(
        angles[:, 2], middle.coupled_angles(angles[:, 2, 2], angles[:, 2, 0]), atol=1e-9
    )
    assert np.degrees(angles[45, 1:, 2]).min() > 75.0  # closed
    assert np.degrees(angles[[0, -1], 1:, 2]).max() < 10.0  # open at both ends
    assert np.degrees(angles[45, 0, 2]) > 30.0  # the thumb closes too


def test_scissors_keeps_index_and_middle_extended(motions: dict[MotionName, Motion]) -> None:
    angles = np.degrees(motions[MotionName.SCISSORS].angles_rad[45])
    assert angles[1:3, 2].max() < 10.0 and angles[3:, 2].min() > 70.0


def test_thesis_experiments_hold_abduction_at_mid_range(motions: dict[MotionName, Motion]) -> None:
    for name in (MotionName.FIST, MotionName.SCISSORS, MotionName.OPEN):
        np.testing.assert_allclose(motions[name].angles_rad[:, 1:, 0], 0.0, atol=1e-12)


def test_free_motion_leaves_the_coupling_and_roams(motions: dict[MotionName, Motion]) -> None:
    motion = motions[MotionName.FREE]
    angles = motion.angles_rad
    for i, digit in enumerate(GLOVE.hand.digits[1:], start=1):
        dip_off = np.degrees(angles[:, i, 3] - digit.coupling.flexion3(angles[:, i, 2]))
        assert np.abs(dip_off).max() > 5.0
    assert np.all(np.degrees(np.ptp(angles, axis=0)) > 3.0)  # all 20 joints move
    depth = motion.T_camera_palm[:, 2, 3]
    assert 300.0 <= depth.min() and depth.max() <= 700.0 and np.ptp(depth) > 100.0


@pytest.mark.parametrize("name", CLEAR)
def test_marker_visible_in_most_frames(motions: dict[MotionName, Motion], name: MotionName) -> None:
    """Every motion keeps the marker front-facing, in view and at least 80 % unoccluded in
    nine frames out of ten (every third frame checked)."""
    renderer = GloveRenderer(CAMERA, GLOVE, options=CLEAN, rng=np.random.default_rng(2))
    motion = motions[name]
    visible = [
        renderer.render(motion.T_camera_palm[k], motion.angles_rad[k]).truth.marker_visible_fraction
        for k in range(0, len(motion), 3)
    ]
    assert np.mean(np.array(visible) >= 0.8) >= 0.9


def test_make_motion_rejects_unknown_names() -> None:
    with pytest.raises(InputError, match="fist, scissors, open, free"):
        make_motion("wave", GLOVE, rng=np.random.default_rng(0))


# --------------------------------------------------------------------------- bench motions


def _tips_over(motion: Motion, glove=GLOVE) -> np.ndarray:
    """(N, 5, 3) mm, camera frame: the motion's true tips."""
    tips = np.stack([glove.hand.tips_palm(a) for a in motion.angles_rad])
    T = motion.T_camera_palm
    return np.einsum("nij,nkj->nki", T[:, :3, :3], tips) + T[:, None, :3, 3]


def test_still_is_still(motions: dict[MotionName, Motion]) -> None:
    motion = make_motion(MotionName.STILL, GLOVE, n_frames=60, rng=np.random.default_rng(4))
    assert motion.timestamps_s[-1] == pytest.approx(59 / 30)
    assert np.all(motion.T_camera_palm == motion.T_camera_palm[:1])
    assert np.all(motion.angles_rad == motion.angles_rad[:1])
    assert motion.T_camera_palm[0, 2, 3] == pytest.approx(450.0)


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_sweep_moves_every_tip_at_half_a_metre_per_second(fps: float) -> None:
    from imageglove.synth.motions import SWEEP_RADIUS_MM, SWEEP_SPEED_MM_S

    motion = make_motion(
        MotionName.SWEEP, GLOVE, n_frames=60, fps=fps, rng=np.random.default_rng(4)
    )
    T = motion.T_camera_palm
    assert np.all(T[:, :3, :3] == T[:1, :3, :3])  # translation only
    assert np.all(motion.angles_rad == motion.angles_rad[:1])  # fingers fixed
    np.testing.assert_allclose(T[:, 2, 3], 450.0)  # in the plane facing the camera
    step = np.linalg.norm(np.diff(_tips_over(motion), axis=0), axis=2)  # chords, mm
    chord = 2 * SWEEP_RADIUS_MM * np.sin(SWEEP_SPEED_MM_S / SWEEP_RADIUS_MM / fps / 2)
    np.testing.assert_allclose(step, chord, rtol=1e-9)
    assert chord * fps == pytest.approx(500.0, rel=0.01)  # the arc's speed is exactly 500


def test_sweep_and_still_stay_in_view() -> None:
    renderer = GloveRenderer(
        CAMERA,
        GLOVE,
        options=SceneOptions(noise_sigma=0.0, clutter=False, supersample=1, marker_supersample=1),
        rng=np.random.default_rng(2),
    )
    motion = make_motion(MotionName.SWEEP, GLOVE, n_frames=24, rng=np.random.default_rng(5))
    for k in range(0, 24, 4):
        truth = renderer.render(motion.T_camera_palm[k], motion.angles_rad[k]).truth
        assert truth.marker_visible_fraction > 0.999
        assert truth.cap_visible_fraction.min() > 0.95


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_curl_hides_caps_behind_other_digits(handedness: str) -> None:
    """At least a tenth of the fingers' caps are hidden (< 5 % visible) while the marker
    stays at least half visible in every frame (every third frame checked)."""
    from imageglove.glove import default_glove

    glove = default_glove(handedness)
    renderer = GloveRenderer(
        CAMERA,
        glove,
        options=SceneOptions(noise_sigma=0.0, clutter=False, supersample=1, marker_supersample=1),
        rng=np.random.default_rng(2),
    )
    motion = make_motion(MotionName.CURL, glove, rng=np.random.default_rng(11))
    truths = [
        renderer.render(motion.T_camera_palm[k], motion.angles_rad[k]).truth
        for k in range(0, len(motion), 3)
    ]
    caps = np.array([t.cap_visible_fraction for t in truths])
    marker = np.array([t.marker_visible_fraction for t in truths])
    assert np.mean(caps[:, 1:] < 0.05) > 0.1
    assert marker.min() >= 0.5
    assert np.mean(marker < 0.999) > 0.3  # and it covers part of the marker often


def _marker_tilt_deg(motion: Motion) -> np.ndarray:
    """Angle between the marker's normal and the line of sight to it, degrees."""
    T = motion.T_camera_palm
    to_camera = -T[:, :3, 3] / np.linalg.norm(T[:, :3, 3], axis=1, keepdims=True)
    return np.degrees(np.arccos(np.einsum("ni,ni->n", T[:, :3, 2], to_camera)))


def test_tilt_override() -> None:
    fist = make_motion(MotionName.FIST, GLOVE, tilt_deg=60.0, rng=np.random.default_rng(3))
    assert np.median(_marker_tilt_deg(fist)) == pytest.approx(60.0, abs=4.0)
    free = make_motion(MotionName.FREE, GLOVE, tilt_deg=60.0, rng=np.random.default_rng(3))
    default = make_motion(MotionName.FREE, GLOVE, rng=np.random.default_rng(3))
    assert _marker_tilt_deg(free).max() > _marker_tilt_deg(default).max() + 15.0
    still = make_motion(MotionName.STILL, GLOVE, tilt_deg=45.0, rng=np.random.default_rng(3))
    assert np.all(still.T_camera_palm == still.T_camera_palm[:1])


def test_distance_range_override() -> None:
    free = make_motion(
        MotionName.FREE,
        GLOVE,
        distance_mm=800.0,
        distance_range_ratio=(0.95, 1.05),
        rng=np.random.default_rng(3),
    )
    depth = free.T_camera_palm[:, 2, 3]
    assert 760.0 - 1e-9 <= depth.min() and depth.max() <= 840.0 + 1e-9 and np.ptp(depth) > 40


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (dict(name=MotionName.STILL, distance_range_ratio=(0.9, 1.1)), "does not apply"),
        (dict(name=MotionName.FIST, distance_range_ratio=(1.1, 0.9)), "0 < lo <= hi"),
        (dict(name=MotionName.FIST, tilt_deg=95.0), "tilt_deg"),
        (dict(name=MotionName.FIST, tilt_deg=float("nan")), "tilt_deg"),
    ],
)
def test_motion_options_are_validated(kwargs: dict, needle: str) -> None:
    with pytest.raises(InputError, match=needle):
        make_motion(glove=GLOVE, rng=np.random.default_rng(0), **kwargs)


def test_recorded_motions_keep_their_names() -> None:
    m = make_motion(MotionName.OPEN, GLOVE, n_frames=3, rng=np.random.default_rng(0))
    rec = Motion(
        name="mocap:demo",
        timestamps_s=m.timestamps_s,
        T_camera_palm=m.T_camera_palm,
        angles_rad=m.angles_rad,
    )
    assert rec.name == "mocap:demo" and m.name is MotionName.OPEN
    with pytest.raises(InputError, match="non-empty"):
        Motion(
            name="",
            timestamps_s=m.timestamps_s,
            T_camera_palm=m.T_camera_palm,
            angles_rad=m.angles_rad,
        )


# --------------------------------------------------------------------------- camera effects


@pytest.fixture(scope="module")
def open_hand() -> tuple[np.ndarray, np.ndarray]:
    return _pose(450.0, offset_mm=(0.0, 40.0)), np.radians(OPEN_DEG)


def _render(hand: tuple[np.ndarray, np.ndarray], **options) -> np.ndarray:
    renderer = GloveRenderer(
        CAMERA,
        GLOVE,
        options=SceneOptions(noise_sigma=0.0, clutter=False, **options),
        rng=np.random.default_rng(1),
    )
    return renderer.render(*hand).image_bgr


def test_chroma_subsampling_blurs_chroma_not_luma(open_hand) -> None:
    sharp = _render(open_hand)
    for mode, axes in (("4:2:0", (0, 1)), ("4:2:2", (1,))):
        sub = _render(open_hand, chroma_subsample=mode)
        y0, y1 = (cv2.cvtColor(i, cv2.COLOR_BGR2YCrCb).astype(float) for i in (sharp, sub))
        # luma: only the colour round trip's rounding (and a few clipped saturated pixels)
        assert np.percentile(np.abs(y1[..., 0] - y0[..., 0]), 99.9) <= 2.0
        # chroma: the caps' edges bleed, and chroma detail goes along the halved axes
        assert np.abs(y1[..., 1:] - y0[..., 1:]).max() > 20
        kept = [
            np.abs(np.diff(y1[..., 1:], axis=axis)).sum()
            / np.abs(np.diff(y0[..., 1:], axis=axis)).sum()
            for axis in (0, 1)
        ]
        for axis in axes:
            assert kept[axis] < 0.7, (mode, axis, kept)
        if mode == "4:2:2":  # rows keep their full chroma resolution
            assert kept[0] > kept[1] + 0.1, kept


def test_jpeg_quantises_more_at_lower_quality(open_hand) -> None:
    sharp = _render(open_hand).astype(float)
    errors = [
        np.abs(_render(open_hand, jpeg_quality=q).astype(float) - sharp).mean()
        for q in (95, 60, 20)
    ]
    assert 0 < errors[0] < errors[1] < errors[2]
    np.testing.assert_array_equal(
        _render(open_hand, jpeg_quality=60), _render(open_hand, jpeg_quality=60)
    )


def test_color_temperature_casts_the_background(open_hand) -> None:
    """The plain background's B/R ratio falls under a warm light, rises under a cool one, by
    exactly the white-balance gains applied in linear light."""
    from imageglove.synth.render import white_balance_gains

    def linear(v: np.ndarray) -> np.ndarray:
        v = v / 255.0
        return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)

    corner = (slice(0, 40), slice(0, 40))  # no hand there
    neutral = _render(open_hand)[corner].astype(float)
    ratios = {}
    for kelvin in (3000.0, 6500.0):
        cast = _render(open_hand, color_temperature_k=kelvin)[corner].astype(float)
        ratios[kelvin] = (linear(cast[..., 0]) / linear(cast[..., 2])).mean() / (
            linear(neutral[..., 0]) / linear(neutral[..., 2])
        ).mean()
        g = white_balance_gains(kelvin, 5500.0)
        assert ratios[kelvin] == pytest.approx(g[2] / g[0], rel=0.03)
    assert ratios[3000.0] < 0.3 and 1.1 < ratios[6500.0] < 1.5
    np.testing.assert_array_equal(
        _render(open_hand, color_temperature_k=4000.0, white_balance_k=4000.0), _render(open_hand)
    )


def test_white_balance_gains_keep_white_luminance() -> None:
    from imageglove.synth.render import planck_xy, white_balance_gains

    assert planck_xy(6504.0) == pytest.approx((0.3135, 0.3237), abs=2e-3)  # near D65
    for kelvin in (2000.0, 3000.0, 6500.0, 10000.0):
        g = white_balance_gains(kelvin, 5500.0)
        assert float(np.array([0.2126, 0.7152, 0.0722]) @ g) == pytest.approx(1.0)
    np.testing.assert_allclose(white_balance_gains(5500.0, 5500.0), 1.0)


@pytest.mark.parametrize("motion_px", [(6.0, 0.0), (-2.0, -3.0)])
def test_motion_blur_matches_an_exposure_of_the_moving_hand(open_hand, motion_px) -> None:
    """An 8 px line along the motion (whatever its speed) is what a camera integrating the
    hand over 8 px of travel in front of the static background sees: the oracle averages
    17 sharp frames of the hand shifted along the line (translated parallel to the image at
    the palm's depth). The background stays exactly sharp."""
    options = dict(noise_sigma=0.0, clutter=True)
    plain = GloveRenderer(
        CAMERA, GLOVE, options=SceneOptions(**options), rng=np.random.default_rng(1)
    )
    T, angles = open_hand
    sharp = plain.render(T, angles).image_bgr.astype(float)
    d = np.asarray(motion_px) / np.hypot(*motion_px)
    exposure = np.zeros_like(sharp)
    for s_px in np.linspace(-4.0, 4.0, 17):
        T_s = T.copy()
        T_s[:2, 3] += s_px * d * T[2, 3] / CAMERA.fx
        exposure += plain.render(T_s, angles).image_bgr / 17.0
    renderer = GloveRenderer(
        CAMERA,
        GLOVE,
        options=SceneOptions(motion_blur_px=8.0, **options),
        rng=np.random.default_rng(1),
    )
    blurred = renderer.render(T, angles, motion_px=motion_px).image_bgr.astype(float)
    moved = np.any(np.abs(exposure - sharp) > 1.0, axis=2)
    assert np.abs(blurred - exposure)[moved].mean() < 0.25 * np.abs(sharp - exposure)[moved].mean()
    away = T.copy()
    away[0, 3] += 5000.0  # out of view: the background alone
    hand = np.any(plain.render(away, angles).image_bgr != sharp, axis=2).astype(np.uint8)
    far = ~cv2.dilate(hand, np.ones((11, 11), np.uint8)).astype(bool)  # > 5 px from it
    np.testing.assert_array_equal(blurred[far], sharp[far])
    still = renderer.render(T, angles, motion_px=(0.0, 0.0)).image_bgr
    np.testing.assert_array_equal(still, sharp.astype(np.uint8))  # no motion, no blur
    with pytest.raises(InputError, match="motion_px"):
        renderer.render(T, angles)
