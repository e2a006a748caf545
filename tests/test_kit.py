"""The printable kit, measured on its own rasterised pages: the marker's printed size and id,
the scale check, the board, the swatches' colours, the sheet sizes, PNG output and errors.

Pages are rendered with pdfium at a known DPI; lengths are measured in pixels (sub-pixel
edge crossings, ArUco corners, ChArUco corners) and converted back to mm. Expected sizes are
the issue's numbers (40 mm marker, 50 mm square, 100 mm ruler, 25 mm squares), not the
module's constants.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pypdfium2 as pdfium
import pytest
from PIL import Image

from imageglove.calibrate.board import default_board, parse_board
from imageglove.cli import main
from imageglove.glove import MarkerSpec, default_glove, save_glove
from imageglove.hand import DIGITS
from imageglove.kit import (
    MARGIN_MM,
    Box,
    KitLayout,
    build_kit,
    cap_color_warnings,
    kit_pdf,
)

DPI = 300
PPM = DPI / 25.4  # pixels per mm
SHEETS_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}


def render(pdf: bytes, dpi: float = DPI) -> list[np.ndarray]:
    """(H, W) uint8 grey and (H, W, 3) RGB pages, via pdfium directly (not the product's
    rasteriser)."""
    doc = pdfium.PdfDocument(pdf)
    pages = []
    for k in range(len(doc)):
        page = doc[k]
        bitmap = page.render(scale=dpi / 72.0, rev_byteorder=True)
        pages.append(np.array(bitmap.to_numpy()[..., :3]))
        bitmap.close()
        page.close()
    doc.close()
    return pages


def grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def detect_markers(gray: np.ndarray, dictionary: str) -> dict[int, np.ndarray]:
    """ArUco markers of ``dictionary``: id → (4, 2) sub-pixel corners (pixel centres)."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params
    )
    corners, ids, _ = det.detectMarkers(gray)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners, strict=True)}


def side_mm(corners: np.ndarray, ppm: float = PPM) -> float:
    edges = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
    return float(edges.mean() / ppm)


def crossings(profile: np.ndarray, level: float = 127.5) -> np.ndarray:
    """Sub-pixel positions (pixel-centre coordinates) where ``profile`` crosses ``level``."""
    p = np.asarray(profile, dtype=np.float64) - level
    i = np.flatnonzero(np.sign(p[:-1]) != np.sign(p[1:]))
    return i + p[i] / (p[i] - p[i + 1])


def dark_line_centres(profile: np.ndarray) -> np.ndarray:
    """Centroids of darkness of each dark run of a 1-D intensity profile (pixel centres)."""
    ink = 255.0 - np.asarray(profile, dtype=np.float64)
    dark = ink > 20
    out = []
    i = 0
    while i < dark.size:
        if not dark[i]:
            i += 1
            continue
        j = i
        while j < dark.size and dark[j]:
            j += 1
        lo, hi = max(i - 1, 0), min(j + 1, dark.size)
        w = ink[lo:hi]
        out.append(float((np.arange(lo, hi) * w).sum() / w.sum()))
        i = j
    return np.array(out)


def px(mm: float) -> int:
    return int(round(mm * PPM))


@pytest.fixture(scope="module", params=["a4", "letter"])
def kit(request) -> tuple[KitLayout, bytes, list[np.ndarray]]:
    layout = build_kit(default_glove(), default_board(), paper=request.param)
    pdf = kit_pdf(layout)
    return layout, pdf, render(pdf)


def test_sheet_size_and_pages(kit) -> None:
    layout, pdf, pages = kit
    w_mm, h_mm = SHEETS_MM[layout.paper]
    doc = pdfium.PdfDocument(pdf)
    assert len(doc) == len(pages) == 3
    for k in range(len(doc)):
        np.testing.assert_allclose(
            doc[k].get_size(), (w_mm * 72 / 25.4, h_mm * 72 / 25.4), atol=0.01
        )
    doc.close()
    for img in pages:
        assert abs(img.shape[1] - w_mm * PPM) <= 1 and abs(img.shape[0] - h_mm * PPM) <= 1


def test_nothing_printed_in_the_margin(kit) -> None:
    layout, _, pages = kit
    m = px(MARGIN_MM) - 1
    for img in pages:
        g = grey(img)
        assert g[:m].min() == 255 and g[-m:].min() == 255
        assert g[:, :m].min() == 255 and g[:, -m:].min() == 255
        assert g.min() == 0  # and something is printed


def test_palm_marker_is_the_profile_marker_at_40_mm(kit) -> None:
    layout, _, pages = kit
    g = grey(pages[0])
    found = detect_markers(g, "DICT_4X4_50")
    assert list(found) == [0]
    assert side_mm(found[0]) == pytest.approx(40.0, abs=0.2)
    # Outer edges along the middle row and column: the black square's side, and a white
    # quiet zone of 10 mm around it inside the cut line.
    c = found[0].mean(axis=0)
    row = g[int(round(c[1])), :].astype(float)
    col = g[:, int(round(c[0]))].astype(float)
    for prof, centre in ((row, c[0]), (col, c[1])):
        x = crossings(prof)
        left = x[x < centre][x[x < centre] > centre - px(21.0)].min()
        right = x[x > centre][x[x > centre] < centre + px(21.0)].max()
        assert (right - left) / PPM == pytest.approx(40.0, abs=0.05)
        quiet = prof[int(left - px(9.5)) : int(left) - 2]
        assert quiet.min() == 255


def test_check_square_and_ruler_measure_50_and_100_mm(kit) -> None:
    layout, _, pages = kit
    g = grey(pages[0]).astype(float)
    (square,) = layout.pages[0].find("check-square")
    assert isinstance(square, Box)
    v = px(square.y_mm + 8.0)  # a row through the square's sides, clear of its text
    lines = dark_line_centres(g[v, px(square.x_mm - 3) : px(square.x_mm + 53)])
    assert len(lines) == 2
    assert (lines[1] - lines[0]) / PPM == pytest.approx(50.0, abs=0.2)
    u = px(square.x_mm + 8.0)
    lines = dark_line_centres(g[px(square.y_mm - 3) : px(square.y_mm + 53), u])
    assert len(lines) == 2
    assert (lines[1] - lines[0]) / PPM == pytest.approx(50.0, abs=0.2)

    (base,) = layout.pages[0].find("ruler-line")
    ticks = dark_line_centres(g[px(base.y0_mm + 1.5), px(base.x0_mm - 3) : px(base.x1_mm + 3)])
    assert len(ticks) == 101
    assert (ticks[-1] - ticks[0]) / PPM == pytest.approx(100.0, abs=0.2)
    np.testing.assert_allclose(np.diff(ticks) / PPM, 1.0, atol=0.05)
    assert "measure me: 50.0 mm;" in [s.text for s in layout.pages[0].shapes if hasattr(s, "text")]


def test_swatches_are_the_profile_colours(kit) -> None:
    layout, _, pages = kit
    glove = default_glove()
    for name, rgb in zip(DIGITS, glove.cap_colors_rgb, strict=True):
        (sw,) = layout.pages[0].find(f"swatch:{name}")
        assert isinstance(sw, Box) and sw.w_mm >= 20 and sw.h_mm >= 15
        patch = pages[0][
            px(sw.y_mm + 2) : px(sw.y_mm + sw.h_mm - 2), px(sw.x_mm + 2) : px(sw.x_mm + sw.w_mm - 2)
        ].reshape(-1, 3)
        assert np.abs(patch.astype(int) - rgb.astype(int)).max() <= 1


def test_charuco_board_detected_with_25_mm_squares(kit) -> None:
    layout, _, pages = kit
    board = default_board()
    k = layout.page_with("board")
    g = grey(pages[k])
    det = cv2.aruco.CharucoDetector(board.cv_board())
    corners, ids, _, _ = det.detectBoard(g)
    assert ids is not None and len(ids) == board.corner_count
    obj = board.object_points()[ids.ravel()][:, :2]
    img = corners.reshape(-1, 2)
    M, _ = cv2.estimateAffinePartial2D(obj.astype(np.float32), img.astype(np.float32))
    scale_px_per_mm = float(np.hypot(M[0, 0], M[1, 0]))
    assert scale_px_per_mm / PPM == pytest.approx(1.0, abs=0.001)
    # Neighbouring corners, one square apart.
    pts = dict(zip(ids.ravel().tolist(), img, strict=True))
    cx = board.inner_corners[0]
    steps = [np.linalg.norm(pts[i + 1] - pts[i]) for i in pts if i + 1 in pts and (i + 1) % cx != 0]
    assert np.mean(steps) / PPM == pytest.approx(25.0, abs=0.05)


@pytest.mark.parametrize(
    ("spec", "turns"),
    [
        ("charuco:6x8:25:18:DICT_5X5_100", 0),  # the default board
        ("charuco:8x6:24:17:DICT_5X5_50", 1),  # 192 x 144 mm: printed a quarter turn clockwise
        ("charuco:5x5:30:22:DICT_6X6_50", 0),
    ],
)
def test_board_page_matches_board_image(spec: str, turns: int) -> None:
    """The vector board against ``CalibrationBoard.image``, pixel for pixel."""
    board = parse_board(spec)
    layout = build_kit(default_glove(), board, paper="a4")
    k = layout.page_with("board")
    pages = render(kit_pdf(layout))
    (cells,) = layout.pages[k].find("board")
    x0, y0, _, _ = cells.bounds()
    ref = np.rot90(board.image(PPM), k=-turns)
    det = cv2.aruco.CharucoDetector(board.cv_board())
    _, ids, _, _ = det.detectBoard(grey(pages[k]))
    assert ids is not None and len(ids) == board.corner_count
    u0, v0 = x0 * PPM, y0 * PPM
    g = grey(pages[k]).astype(float)
    # Resample the page at the reference's pixel centres.
    h, w = ref.shape
    mapx = (np.arange(w) + u0).astype(np.float32)[None, :].repeat(h, axis=0)
    mapy = (np.arange(h) + v0).astype(np.float32)[:, None].repeat(w, axis=1)
    page = cv2.remap(g.astype(np.float32), mapx, mapy, cv2.INTER_LINEAR)
    wrong = np.abs(page - ref) > 128
    assert wrong.mean() < 0.005


def test_chessboard_spec(tmp_path: Path) -> None:
    board = parse_board("chessboard:9x6:20")
    layout = build_kit(default_glove(), board, paper="letter")
    pages = render(kit_pdf(layout))
    g = grey(pages[layout.page_with("board")])
    ok, corners = cv2.findChessboardCorners(g, board.inner_corners)
    assert ok
    corners = cv2.cornerSubPix(
        g,
        corners,
        (11, 11),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.01),
    )
    grid = corners.reshape(board.inner_corners[1], board.inner_corners[0], 2)
    step = np.linalg.norm(np.diff(grid, axis=1), axis=-1).mean() / PPM
    assert step == pytest.approx(20.0, abs=0.05)


def test_other_profile_prints_its_marker_and_colours(tmp_path: Path, capsys) -> None:
    glove = default_glove("left", 170.0, marker=MarkerSpec("DICT_6X6_250", 17, 55.0))
    colors = np.array(
        [[0, 160, 60], [230, 0, 90], [90, 40, 200], [240, 220, 0], [0, 190, 230]], dtype=np.uint8
    )
    glove = type(glove)(
        glove.hand,
        glove.marker,
        colors,
        glove.hand_length_mm,
        glove.palm_size_mm,
        glove.wrist_palm_mm,
    )
    path = tmp_path / "glove.toml"
    save_glove(glove, path)
    out = tmp_path / "kit.pdf"
    assert main(["kit", "--glove", str(path), "--paper", "letter", "--out", str(out)]) == 0
    assert "DICT_6X6_250 id 17" in capsys.readouterr().out
    pages = render(out.read_bytes())
    g = grey(pages[0])
    found = detect_markers(g, "DICT_6X6_250")
    assert list(found) == [17]
    assert side_mm(found[17]) == pytest.approx(55.0, abs=0.2)
    assert detect_markers(g, "DICT_4X4_50") == {}
    layout = build_kit(glove, default_board(), paper="letter")
    for name, rgb in zip(DIGITS, colors, strict=True):
        (sw,) = layout.pages[0].find(f"swatch:{name}")
        centre = pages[0][px(sw.y_mm + sw.h_mm / 2), px(sw.x_mm + sw.w_mm / 2)]
        np.testing.assert_array_equal(centre, rgb)


def test_png_pages_carry_their_dpi(tmp_path: Path, capsys) -> None:
    out = tmp_path / "kit.png"
    assert main(["kit", "--out", str(out), "--dpi", "150", "--paper", "a4"]) == 0
    capsys.readouterr()
    files = sorted(tmp_path.glob("kit-*.png"))
    assert [f.name for f in files] == ["kit-1.png", "kit-2.png", "kit-3.png"]
    with Image.open(files[0]) as im:
        # PNG stores whole pixels per metre: 150 dpi is 5906 px/m, 150.012 dpi.
        np.testing.assert_allclose(im.info["dpi"], (150, 150), atol=0.0254 / 2 + 1e-9)
        rgb = np.asarray(im.convert("RGB"))
    ppm = 150 / 25.4
    assert abs(rgb.shape[1] - 210 * ppm) <= 1 and abs(rgb.shape[0] - 297 * ppm) <= 1
    found = detect_markers(grey(rgb), "DICT_4X4_50")
    assert list(found) == [0]
    assert side_mm(found[0], ppm) == pytest.approx(40.0, abs=0.2)


@pytest.mark.parametrize(
    ("paper", "size_mm", "fits"),
    [("a4", 126.0, True), ("a4", 128.0, False), ("letter", 128.0, True), ("letter", 132.0, False)],
)
def test_largest_marker_that_fits(paper: str, size_mm: float, fits: bool) -> None:
    glove = default_glove(marker=MarkerSpec(size_mm=size_mm))
    if fits:
        layout = build_kit(glove, default_board(), paper=paper)
        W, H = SHEETS_MM[paper]
        for page in layout.pages:
            for s in page.shapes:
                x0, y0, x1, y1 = s.bounds()
                assert x0 >= MARGIN_MM - 1e-6 and y0 >= MARGIN_MM - 1e-6
                assert x1 <= W - MARGIN_MM + 1e-6 and y1 <= H - MARGIN_MM + 1e-6
    else:
        with pytest.raises(Exception, match="palm marker") as exc:
            build_kit(glove, default_board(), paper=paper)
        assert type(exc.value).__name__ == "InputError"


def test_cap_colour_warnings() -> None:
    assert cap_color_warnings(default_glove().cap_colors_rgb) == []
    c = default_glove().cap_colors_rgb.copy()
    c[1] = (235, 120, 30)  # orange index
    c[3] = (120, 120, 118)  # grey ring
    w = cap_color_warnings(c)
    assert any("index" in x and "orange" in x for x in w)
    assert any("ring" in x and "grey" in x for x in w)
    c = default_glove().cap_colors_rgb.copy()
    c[4] = (40, 200, 90)  # a second green
    assert any("thumb and little" in x for x in cap_color_warnings(c))


def _write_big_marker_glove(tmp_path: Path) -> Path:
    p = tmp_path / "big.toml"
    save_glove(default_glove(marker=MarkerSpec(size_mm=150.0)), p)
    return p


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--paper", "a4", "--out", "{tmp}/no/such/dir/kit.pdf"], "cannot write"),
        (["--glove", "{big}", "--out", "{tmp}/kit.pdf"], "palm marker"),
        (["--board", "charuco:10x14:25:18", "--out", "{tmp}/kit.pdf"], "calibration board"),
        (["--board", "charuco:6x8", "--out", "{tmp}/kit.pdf"], "--board"),
        (["--out", "{tmp}/kit.jpg"], ".pdf or .png"),
        (["--out", "{tmp}/kit.png", "--dpi", "5000"], "--dpi"),
        (["--glove", "{tmp}/missing.toml", "--out", "{tmp}/kit.pdf"], "missing.toml"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys, args: list[str], needle: str
) -> None:
    big = _write_big_marker_glove(tmp_path)
    argv = ["kit"] + [a.format(tmp=tmp_path, big=big) for a in args]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("imageglove: error:")
    assert needle in err
    assert not list(tmp_path.glob("kit*"))


def test_cli_choices_match_the_kit() -> None:
    from imageglove.cli import kit as cli_kit
    from imageglove.kit import DEFAULT_DPI, PAPER_SIZES_MM

    assert set(cli_kit.PAPERS) == set(PAPER_SIZES_MM) == set(SHEETS_MM)
    assert cli_kit.DEFAULT_DPI == DEFAULT_DPI
    for name, size in SHEETS_MM.items():
        assert PAPER_SIZES_MM[name] == size


@pytest.mark.parametrize(
    "argv", [["kit", "--paper", "a3", "--out", "k.pdf"], ["kit", "--paper", "letter"]]
)
def test_bad_arguments_exit_2(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
