"""Camera calibration: the board, the synthetic board renderer, view selection, coverage,
the calibration itself against a known camera and against OpenCV's reference, and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from imageglove.calibrate.board import CalibrationBoard, default_board, parse_board
from imageglove.calibrate.camera import (
    BoardView,
    CalibFlag,
    Detection,
    ViewCriteria,
    calibrate_images,
    collect_views,
    detect_board,
    edge_width_px,
    image_coverage,
    image_files,
    iter_image_files,
    measure_view,
    select_views,
)
from imageglove.camera import CameraModel, load_camera
from imageglove.cli import calibrate_camera as cli_calibrate
from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.synth.board import board_poses, render_board_view

TRUE_K = np.array([[602.0, 0.0, 324.5], [0.0, 598.0, 236.0], [0.0, 0.0, 1.0]])
TRUE_DIST = np.array([-0.15, 0.08, 0.0008, -0.0005, 0.0])
TRUE_CAMERA = CameraModel(TRUE_K, TRUE_DIST, 640, 480)


@pytest.fixture(scope="module")
def views() -> list[tuple[str, np.ndarray]]:
    """Ten rendered views of the default board seen by ``TRUE_CAMERA``."""
    rng = np.random.default_rng(4)
    board = default_board()
    poses = board_poses(board, TRUE_CAMERA, rng, count=10)
    return [
        (
            f"view{i:02d}.png",
            render_board_view(board, TRUE_CAMERA, T, rng=rng, blur_px=0.6, noise_sigma=2.0),
        )
        for i, T in enumerate(poses)
    ]


def write_views(folder: Path, images: list[tuple[str, np.ndarray]]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, img in images:
        assert cv2.imwrite(str(folder / name), img)
    return folder


# ----------------------------------------------------------------------------- board


def test_board_image_is_opencvs_pattern() -> None:
    # 17.5 mm markers of 7 cells: every edge on a whole pixel at 4 px/mm, so OpenCV's own
    # drawing is exact and must match the pixel-centre sampling exactly.
    board = CalibrationBoard("charuco", 6, 8, 25.0, 17.5)
    ours = board.image(4.0)
    theirs = board.cv_board().generateImage((600, 800), marginSize=0, borderBits=1)
    assert ours.shape == (800, 600)
    assert np.array_equal(ours, theirs)


@pytest.mark.parametrize("spec", ["charuco:6x8:25:18", "chessboard:9x6:20"])
def test_object_points_are_where_detection_finds_the_corners(spec: str) -> None:
    board = parse_board(spec)
    ppm, margin = 4.0, 10.0
    img = board.image(ppm, margin_mm=margin)
    det = detect_board(img, board)
    assert det is not None and len(det.ids) == board.corner_count
    ox, oy = board.origin_mm
    expected = (board.object_points()[det.ids, :2] + (ox + margin, oy + margin)) * ppm - 0.5
    np.testing.assert_allclose(det.corners_px, expected, atol=0.05)


def test_board_geometry() -> None:
    b = default_board()
    assert b.inner_corners == (5, 7)
    assert b.size_mm == (150.0, 200.0)
    assert b.object_points().shape == (35, 3)
    assert b.describe() == "ChArUco 6x8 squares of 25 mm, 18 mm markers (DICT_5X5_100)"
    c = parse_board("chessboard:9x6:25")
    assert (c.squares_x, c.squares_y, c.inner_corners) == (10, 7, (9, 6))
    assert c.size_mm == (250.0, 175.0)
    np.testing.assert_allclose(c.object_points()[[0, 1, 9]], [[0, 0, 0], [25, 0, 0], [0, 25, 0]])
    img = b.image(2.0, margin_mm=5.0)
    assert img.shape == (420, 320) and img.dtype == np.uint8


@pytest.mark.parametrize(
    "spec",
    [
        "charuco:6x8:25:18",
        "charuco:5x7:30:22:DICT_6X6_250",
        "chessboard:9x6:25",
        "chessboard:7x5:22.5",
    ],
)
def test_parse_board_round_trips(spec: str) -> None:
    board = parse_board(spec)
    assert parse_board(board.spec()) == board


def test_parse_board_default_dictionary() -> None:
    assert parse_board("charuco:6x8:25:18") == default_board()
    assert parse_board(default_board().spec()) == default_board()


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("", "unknown board kind"),
        ("hexagon:3x3:1", "unknown board kind"),
        ("charuco:6x8:25", "4 or 5 fields"),
        ("charuco:6by8:25:18", "size like 6x8"),
        ("charuco:6x8:-25:18", "positive"),
        ("charuco:6x8:25:abc", "number of mm"),
        ("charuco:6x8:25:30", "marker size"),
        ("charuco:6x8:25:18:DICT_4X4_50", "palm marker"),
        ("charuco:6x8:25:18:DICT_NOPE", "unknown ArUco dictionary"),
        ("charuco:20x20:10:7:DICT_5X5_100", "has only 100"),
        ("charuco:2x8:25:18", "at least 3x3"),
        ("chessboard:2x6:25", "at least 3x3 inner corners"),
        ("chessboard:9x6", "3 fields"),
    ],
)
def test_parse_board_errors(spec: str, says: str) -> None:
    with pytest.raises(InputError, match=says) as err:
        parse_board(spec)
    assert "\n" not in str(err.value)


def test_parse_errors_name_the_accepted_forms() -> None:
    with pytest.raises(InputError, match="accepted forms: charuco:SXxSY"):
        parse_board("charuco:6x8")


# ----------------------------------------------------------------------------- renderer


def test_rendered_corners_are_where_the_camera_projects_them(rng: np.random.Generator) -> None:
    board = parse_board("chessboard:9x6:20")
    for T in board_poses(board, TRUE_CAMERA, rng, count=3):
        img = render_board_view(board, TRUE_CAMERA, T, rng=rng, blur_px=0.6, noise_sigma=0.0)
        det = detect_board(img, board)
        assert det is not None
        truth = TRUE_CAMERA.project(board.object_points() @ T[:3, :3].T + T[:3, 3])
        # OpenCV may number the corners from any end of the board: match by position.
        found = det.corners_px[cKDTree(det.corners_px).query(truth)[1]]
        err = np.linalg.norm(found - truth, axis=1)
        assert np.median(err) < 0.08 and err.max() < 0.25


def test_board_found_on_a_textured_background(rng: np.random.Generator) -> None:
    board = default_board()
    T = board_poses(board, TRUE_CAMERA, rng, count=1)[0]
    clutter = cv2.resize(
        rng.integers(0, 256, (12, 16), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_NEAREST
    )  # blocks: strong false edges
    img = render_board_view(board, TRUE_CAMERA, T, rng=rng, background=clutter)
    plain = render_board_view(board, TRUE_CAMERA, T, rng=rng)
    det = detect_board(img, board)
    assert det is not None and len(det.ids) >= 20
    assert np.abs(img.astype(int) - plain).max() > 100  # the background shows


def test_board_poses_are_in_view_and_spread(rng: np.random.Generator) -> None:
    board = default_board()
    poses = board_poses(board, TRUE_CAMERA, rng, count=9)
    w, h = board.size_mm
    centres = []
    for T in poses:
        outline = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], float)
        uv = TRUE_CAMERA.project(outline @ T[:3, :3].T + T[:3, 3])
        assert np.all((uv >= 0) & (uv < [640, 480]))
        centres.append(uv.mean(axis=0))
    spread = np.ptp(np.array(centres), axis=0)
    assert spread[0] > 150 and spread[1] > 100


# ----------------------------------------------------------------------------- calibration


def test_synthetic_board_recovers_the_camera(views: list[tuple[str, np.ndarray]]) -> None:
    result = calibrate_images(views, default_board())
    cam = result.camera
    assert abs(cam.fx / TRUE_CAMERA.fx - 1) < 0.01
    assert abs(cam.fy / TRUE_CAMERA.fy - 1) < 0.01
    assert abs(cam.cx - TRUE_CAMERA.cx) < 3.0 and abs(cam.cy - TRUE_CAMERA.cy) < 3.0
    assert cam.dist_coeffs[0] == pytest.approx(TRUE_DIST[0], abs=0.015)
    # Distortion judged by what it does: where each model puts the same rays, over the
    # central 3/4 of the image (the true distortion moves them by up to 11 px there).
    u, v = np.meshgrid(np.linspace(80, 560, 13), np.linspace(60, 420, 9))
    rays = TRUE_CAMERA.pixel_to_ray(np.column_stack((u.ravel(), v.ravel())))
    moved = np.linalg.norm(cam.project(rays) - TRUE_CAMERA.project(rays), axis=1)
    assert moved.max() < 2.0
    assert result.rms_px < 0.4
    assert len(result.views) == len(views) and not result.rejected
    assert all(v.error_px < 0.6 for v in result.views)
    assert result.coverage.verdict in ("good", "fair")


@pytest.fixture(scope="module")
def chessboard_views() -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(7)
    board = parse_board("chessboard:9x6:20")
    return [
        (f"chess{i}.png", render_board_view(board, TRUE_CAMERA, T, rng=rng))
        for i, T in enumerate(board_poses(board, TRUE_CAMERA, rng, count=2))
    ]


def test_blurred_views_are_rejected(chessboard_views: list[tuple[str, np.ndarray]]) -> None:
    board = parse_board("chessboard:9x6:20")
    (n0, sharp), (_, other) = chessboard_views
    measured = [
        (n0, measure_view(n0, sharp, board)),
        ("blurred.png", measure_view("blurred.png", cv2.GaussianBlur(other, (0, 0), 2.5), board)),
    ]
    kept, rejected = select_views(measured, board, ViewCriteria())
    assert [v.name for v in kept] == [n0]
    assert [r.name for r in rejected] == ["blurred.png"]
    assert rejected[0].reason.startswith("blurred: edges 6.")
    loose, _ = select_views(measured, board, ViewCriteria(max_edge_px=8.0))
    assert len(loose) == 2


def test_duplicate_views_are_rejected(
    views: list[tuple[str, np.ndarray]], rng: np.random.Generator
) -> None:
    board = default_board()
    name, img = views[3]
    noisy = img.astype(float) + rng.normal(0, 1.0, img.shape)
    duplicate = ("again.png", np.clip(noisy, 0, 255).astype(np.uint8))
    too_blurred = ("soft.png", cv2.GaussianBlur(views[5][1], (0, 0), 2.0))
    result = calibrate_images([*views, duplicate, too_blurred], board)
    reasons = {r.name: r.reason for r in result.rejected}
    # Of two copies of one view, one is used and the other is the near-duplicate.
    dup = [n for n in (name, "again.png") if n in reasons]
    assert len(dup) == 1 and reasons[dup[0]].startswith("near-duplicate of")
    assert reasons["soft.png"].startswith("no ChArUco board found")
    assert len(result.views) == len(views)


def test_edge_width_grows_with_blur(chessboard_views: list[tuple[str, np.ndarray]]) -> None:
    _, img = chessboard_views[0]
    det = detect_board(img, parse_board("chessboard:9x6:20"))
    assert det is not None
    widths = [
        edge_width_px(cv2.GaussianBlur(img, (0, 0), s) if s else img, det.corners_px)
        for s in (0, 1.0, 2.0, 3.0)
    ]
    assert widths[0] < 3.0
    assert all(a < b for a, b in zip(widths, widths[1:], strict=False))
    # A Gaussian step edge of sigma s measures about 2.5 s.
    assert widths[3] == pytest.approx(2.5 * 3.0, rel=0.15)
    assert widths[2] > ViewCriteria().max_edge_px


def _fake_view(name: str, corners_px: np.ndarray) -> BoardView:
    return BoardView(name, Detection(corners_px, np.arange(len(corners_px))), 2.5)


def test_coverage_poor_when_the_board_stays_central() -> None:
    g = np.stack(np.meshgrid(np.linspace(250, 390, 6), np.linspace(190, 290, 5)), -1)
    central = [_fake_view(f"c{i}", g.reshape(-1, 2) + i) for i in range(5)]
    cov = image_coverage(central, (640, 480))
    assert cov.verdict == "poor"
    assert "too poor" in cov.message
    assert set(cov.missing_zones) == {
        "top-left",
        "top",
        "top-right",
        "left",
        "right",
        "bottom-left",
        "bottom",
        "bottom-right",
    }
    everywhere = np.stack(np.meshgrid(np.linspace(5, 635, 20), np.linspace(5, 475, 15)), -1)
    full = image_coverage([_fake_view("all", everywhere.reshape(-1, 2))], (640, 480))
    assert full.verdict == "good" and full.fraction == 1.0 and not full.missing_zones


def test_too_few_views_says_why(views: list[tuple[str, np.ndarray]]) -> None:
    blank = ("blank.png", np.full((480, 640), 128, np.uint8))
    with pytest.raises(InputError, match=r"only 2 usable board views \(need 4\).*no ChArUco"):
        calibrate_images([views[0], views[1], blank], default_board())


def test_select_views_keeps_input_order_and_the_sharper_duplicate(
    views: list[tuple[str, np.ndarray]],
) -> None:
    board = default_board()
    _, img = views[0]
    soft = cv2.GaussianBlur(img, (0, 0), 1.0)
    measured = [
        (n, measure_view(n, g, board))
        for n, g in [("soft.png", soft), views[1], ("sharp.png", img)]
    ]
    kept, rejected = select_views(measured, board, ViewCriteria())
    assert [v.name for v in kept] == [views[1][0], "sharp.png"]
    assert [r.name for r in rejected] == ["soft.png"]
    assert "near-duplicate of sharp.png" in rejected[0].reason


def test_live_selection_keeps_sharp_new_frames(views: list[tuple[str, np.ndarray]]) -> None:
    board = default_board()
    blank = np.full((480, 640), 100, np.uint8)
    stream = []
    for i, (_, img) in enumerate(views[:6]):
        stream += [
            (f"f{i}a", blank),
            (f"f{i}b", cv2.GaussianBlur(img, (0, 0), 3.0)),
            (f"f{i}c", img),
            (f"f{i}d", img),
        ]
    consumed: list[str] = []

    def frames():
        for label, g in stream:
            consumed.append(label)
            yield label, g

    kept = collect_views(frames(), board, views=4)
    assert [v.name for v in kept] == ["f0c", "f1c", "f2c", "f3c"]
    assert consumed[-1] == "f3c"  # stops as soon as enough views are kept


@pytest.mark.parametrize("flag", list(CalibFlag))
def test_flags_reach_opencv(views: list[tuple[str, np.ndarray]], flag: CalibFlag) -> None:
    result = calibrate_images(views[:6], default_board(), flags=[flag])
    cam = result.camera
    assert result.flags == (flag,)
    if flag is CalibFlag.FIX_ASPECT_RATIO:
        assert cam.fx == pytest.approx(cam.fy)
    elif flag is CalibFlag.FIX_PRINCIPAL_POINT:
        assert (cam.cx, cam.cy) == (pytest.approx(319.5), pytest.approx(239.5))
    elif flag is CalibFlag.ZERO_TANGENT_DIST:
        assert cam.dist_coeffs[2] == 0 and cam.dist_coeffs[3] == 0
    elif flag is CalibFlag.FIX_K3:
        assert cam.dist_coeffs[4] == 0
    else:
        assert len(cam.dist_coeffs) == 8


# ----------------------------------------------------------------------------- bad input


def test_no_board_found() -> None:
    rng = np.random.default_rng(1)
    noise = [(f"n{i}.png", rng.integers(0, 256, (480, 640), dtype=np.uint8)) for i in range(3)]
    with pytest.raises(InputError, match="no ChArUco 6x8 squares.*found in any of the 3"):
        calibrate_images(noise, default_board())


def test_wrong_charuco_size_is_named(views: list[tuple[str, np.ndarray]]) -> None:
    with pytest.raises(InputError, match=r"marker id 2\d seen but a 5x7 board has ids 0-16"):
        calibrate_images(views[:3], parse_board("charuco:5x7:25:18"))


def test_wrong_chessboard_size_is_named() -> None:
    board = parse_board("chessboard:9x6:20")
    img = board.image(3.0, margin_mm=15.0)
    with pytest.raises(InputError, match="no chessboard with 10x7 inner corners.*INNER"):
        calibrate_images([("a.png", img)], parse_board("chessboard:10x7:20"))


def test_mixed_image_sizes(views: list[tuple[str, np.ndarray]]) -> None:
    small = ("small.png", cv2.resize(views[1][1], (320, 240)))
    with pytest.raises(InputError, match="small.png is 320x240 but view00.png is 640x480"):
        calibrate_images([views[0], small], default_board())


def test_image_files_and_corrupt_images(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "b.png").write_bytes(b"\x89PNG but truncated")
    assert cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 4), np.uint8))
    files = image_files([tmp_path])
    assert [p.name for p in files] == ["a.png", "b.png"]
    with pytest.raises(InputError, match="b.png: not a readable image"):
        list(iter_image_files(files))
    with pytest.raises(InputError, match="no such file or folder"):
        image_files([tmp_path / "missing.jpg"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        image_files([tmp_path / "empty"])


# ----------------------------------------------------------------------------- CLI


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_writes_a_camera_file_the_tracker_loads(
    views: list[tuple[str, np.ndarray]], tmp_path: Path, capsys
) -> None:
    folder = write_views(tmp_path / "photos", views)
    out = tmp_path / "camera.yaml"
    code, text, _ = run_cli(["calibrate", "camera", str(folder), "--out", str(out)], capsys)
    assert code == 0
    assert "RMS reprojection error" in text and "coverage" in text and "fx " in text
    cam = load_camera(out)
    assert (cam.width, cam.height) == (640, 480)
    assert abs(cam.fx / TRUE_CAMERA.fx - 1) < 0.01

    code, text, _ = run_cli(
        ["calibrate", "camera", str(folder), "--out", str(out), "--json"], capsys
    )
    report = json.loads(text)
    assert code == 0
    assert len(report["views"]) == len(views) and report["rejected"] == []
    np.testing.assert_allclose(report["camera_matrix"], load_camera(out).camera_matrix)
    np.testing.assert_allclose(report["distortion_coefficients"], load_camera(out).dist_coeffs)


def test_cli_reports_rejected_views(
    views: list[tuple[str, np.ndarray]], tmp_path: Path, capsys
) -> None:
    folder = write_views(tmp_path / "photos", [*views[:6], ("zz_again.png", views[2][1])])
    code, text, _ = run_cli(
        ["calibrate", "camera", str(folder), "--out", str(tmp_path / "c.yaml")], capsys
    )
    assert code == 0
    assert "views: 6 used, 1 rejected (of 7)" in text
    assert ": near-duplicate of " in text


@pytest.mark.parametrize(
    ("make", "args", "says"),
    [
        ("noise", [], "no ChArUco 6x8"),
        ("views", ["--board", "charuco:7x9:25:18"], "do not match the printed board"),
        ("corrupt", [], "not a readable image"),
        ("views", ["--board", "charuco:6x8"], "accepted forms"),
        ("views", ["--views", "5"], "live capture"),
        ("none", [], "give photos of the board"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(
    make: str,
    args: list[str],
    says: str,
    views: list[tuple[str, np.ndarray]],
    tmp_path: Path,
    capsys,
) -> None:
    folder = tmp_path / "photos"
    if make == "views":
        write_views(folder, views[:3])
    elif make == "noise":
        rng = np.random.default_rng(2)
        write_views(folder, [("n.png", rng.integers(0, 256, (480, 640), dtype=np.uint8))])
    elif make == "corrupt":
        write_views(folder, views[:2])
        (folder / "broken.jpg").write_bytes(b"\xff\xd8\xff garbage")
    paths = [] if make == "none" else [str(folder)]
    out = tmp_path / "camera.yaml"
    code, text, err = run_cli(["calibrate", "camera", *paths, "--out", str(out), *args], capsys)
    assert code == 2
    assert says in err
    assert err.count("\n") == 1 and text == ""
    assert not out.exists()


class _NoCamera:
    def __init__(self, index: int | str, api: int = 0) -> None:
        self.index = index

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return False

    def release(self) -> None:
        pass


def test_cli_without_a_camera(monkeypatch, tmp_path: Path, capsys) -> None:
    # No test opens a real device: the capture class is replaced by one that finds none.
    monkeypatch.setattr(cv2, "VideoCapture", _NoCamera)
    code, text, err = run_cli(
        ["calibrate", "camera", "--camera", "0", "--out", str(tmp_path / "c.yaml")], capsys
    )
    assert code == 2
    assert err == (
        "imageglove: error: camera 0 could not be opened; check it is connected "
        "and not in use, or calibrate from photos (IMAGES...)\n"
    )


def test_cli_live_capture_on_synthetic_frames(
    views: list[tuple[str, np.ndarray]], monkeypatch, tmp_path: Path, capsys
) -> None:
    frames = []
    for _, img in views:
        frames += [cv2.GaussianBlur(img, (0, 0), 3.0), img, img]  # blurred, new, duplicate

    class FakeCamera:
        def __init__(self, index: int | str, api: int = 0) -> None:
            self.left = list(frames)

        def isOpened(self) -> bool:  # noqa: N802
            return True

        def read(self):
            if not self.left:
                return False, None
            return True, cv2.cvtColor(self.left.pop(0), cv2.COLOR_GRAY2BGR)

        def release(self) -> None:
            pass

    monkeypatch.setattr(cv2, "VideoCapture", FakeCamera)
    out = tmp_path / "c.yaml"
    code, text, err = run_cli(
        ["calibrate", "camera", "--camera", "1", "--views", "8", "--out", str(out), "--json"],
        capsys,
    )
    assert code == 0, err
    report = json.loads(text)
    assert [v["name"] for v in report["views"]] == [f"frame {3 * i + 1}" for i in range(8)]
    assert abs(load_camera(out).fx / TRUE_CAMERA.fx - 1) < 0.02


def test_format_report_lists_outliers(views: list[tuple[str, np.ndarray]]) -> None:
    board = default_board()
    measured = [(n, measure_view(n, g, board)) for n, g in views[:6]]
    kept, _ = select_views(measured, board, ViewCriteria())
    # Corrupt one view's corners by 3 px: its error must stand out.
    bad = kept[2]
    shifted = Detection(
        bad.detection.corners_px
        + np.where(np.arange(len(bad.detection.ids))[:, None] % 2 == 0, 3.0, -3.0),
        bad.detection.ids,
    )
    kept[2] = BoardView(bad.name, shifted, bad.edge_width_px)
    from imageglove.calibrate.camera import calibrate_views

    result = calibrate_views(kept, board, (640, 480))
    assert [v.name for v in result.outliers] == [bad.name]
    assert "<- outlier" in cli_calibrate.format_report(result)
    again = calibrate_views(kept, board, (640, 480), drop_outliers=True)
    assert bad.name not in [v.name for v in again.views]
    assert any(r.name == bad.name and r.reason.startswith("outlier") for r in again.rejected)


# ----------------------------------------------------------------------------- OpenCV reference


@pytest.mark.realdata
def test_opencv_reference_photos(shared_data: Path, tmp_path: Path, capsys) -> None:
    folder = shared_data / "calibration" / "opencv_left"
    if not (folder / "reference.json").is_file():
        pytest.skip(f"{folder} is not present")
    ref = json.loads((folder / "reference.json").read_text())
    tol = ref["tolerances_used_by_opencv"]
    out = tmp_path / "camera.yaml"
    cx, cy = ref["pattern_inner_corners"]
    code, text, err = run_cli(
        [
            "calibrate",
            "camera",
            str(folder),
            "--board",
            f"chessboard:{cx}x{cy}:25",
            "--out",
            str(out),
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    report = json.loads(text)
    n_photos = len(image_files([folder]))
    assert n_photos == 13
    assert report["rejected"] == [] and len(report["views"]) == n_photos
    assert report["image_size"] == ref["image_size"]
    assert abs(report["rms_px"] - ref["rms_px"]) <= tol["rms_abs"]
    cam = load_camera(out)
    assert (
        np.abs(cam.camera_matrix - np.array(ref["camera_matrix"])).sum() <= tol["camera_matrix_L1"]
    )
    assert (
        np.abs(cam.dist_coeffs - np.array(ref["distortion_coefficients"])).sum()
        <= tol["distortion_L1"]
    )
