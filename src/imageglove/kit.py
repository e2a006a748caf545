"""The printable glove kit: palm marker, scale check, cap swatches, calibration board, guide.

A functional core and two thin back ends. ``build_kit`` turns a glove profile, a calibration
board and a paper size into a ``KitLayout``: pages of plain shapes in millimetres, page
frame (origin at the sheet's top-left corner, x to the right, y down the page). Every shape
knows its bounds, so the layout checks that it fits inside ``MARGIN_MM`` of the sheet before
anything is written. ``kit_pdf`` draws the layout with fpdf2, everything as vectors (the
marker and the board are filled rectangles, one path per colour, so adjacent cells print
without seams); ``rasterize_pdf`` renders that same PDF with pdfium for PNG output, so a
PNG page is the PDF page, pixel for pixel.

Sizes as printed:

- **Palm marker**: ``cv2.aruco.generateImageMarker(..., borderBits=1)``, its black square's
  outer side exactly ``MarkerSpec.size_mm`` (the side ``imageglove.marker`` and ``synth.render``
  use), on a white quiet zone of ``QUIET_ZONE_RATIO`` of the side on every edge (the paper
  the renderer simulates), inside a dashed cut line.
- **Scale check**: a ``RULER_MM`` ruler with mm ticks and a ``CHECK_SQUARE_MM`` square
  whose outline's centre line is that size.
- **Board**: ``CalibrationBoard.size_mm``; squares black where ``(row + col)`` is even,
  as OpenCV draws them; ChArUco markers where ``cv_board()`` puts them.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal, cast

import cv2
import numpy as np
from fpdf import FPDF
from fpdf.drawing import DeviceRGB  # type: ignore[attr-defined,unused-ignore]  # re-exported, not declared
from fpdf.enums import PathPaintRule

from imageglove.calibrate.board import CalibrationBoard
from imageglove.colorspace import hsv_from_rgb, hue_distance_deg
from imageglove.errors import InputError
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS

PaperName = Literal["a4", "letter"]

#: Sheet (width, height) in mm, portrait.
PAPER_SIZES_MM: dict[str, tuple[float, float]] = {
    "a4": (210.0, 297.0),
    "letter": (215.9, 279.4),
}
#: Nothing is drawn closer than this to the sheet's edge (printers cannot print there).
MARGIN_MM = 10.0
#: White border around the palm marker, as a fraction of its side, on every edge (the
#: paper ``synth.render`` simulates: ``QUIET_ZONE_RATIO`` there too).
QUIET_ZONE_RATIO = 0.25
RULER_MM = 100.0
CHECK_SQUARE_MM = 50.0
#: Line width of the check square's outline and the ruler's ticks, mm.
HAIRLINE_MM = 0.25
#: Default resolution of PNG output, dots per inch.
DEFAULT_DPI = 300
#: PNG resolutions accepted (a 1200 dpi A4 page is already 140 megapixels).
DPI_RANGE = (72, 1200)

RGB = tuple[int, int, int]
BLACK: RGB = (0, 0, 0)
WHITE: RGB = (255, 255, 255)
GREY: RGB = (110, 110, 110)
LIGHT: RGB = (222, 222, 222)
WARN: RGB = (200, 30, 30)

_PT_MM = 25.4 / 72.0  # one typographic point, mm
_GAP_MM = 7.0  # between blocks on a page
_FONT = "helvetica"


# --------------------------------------------------------------------------- shapes


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle; ``x_mm, y_mm`` its top-left corner, page frame."""

    x_mm: float
    y_mm: float
    w_mm: float
    h_mm: float
    fill: RGB | None = None
    stroke: RGB | None = BLACK
    line_mm: float = HAIRLINE_MM
    dash_mm: float = 0.0  # dash and gap length; 0 for a solid line
    corner_mm: float = 0.0
    role: str = ""

    def bounds(self) -> tuple[float, float, float, float]:
        e = self.line_mm / 2.0 if self.stroke is not None else 0.0
        return (self.x_mm - e, self.y_mm - e, self.x_mm + self.w_mm + e, self.y_mm + self.h_mm + e)

    def moved(self, dx: float, dy: float) -> Box:
        return replace(self, x_mm=self.x_mm + dx, y_mm=self.y_mm + dy)


@dataclass(frozen=True)
class Cells:
    """Rectangles ``(x, y, w, h)`` mm filled as one path (no seams between neighbours)."""

    rects_mm: tuple[tuple[float, float, float, float], ...]
    fill: RGB = BLACK
    role: str = ""

    def bounds(self) -> tuple[float, float, float, float]:
        r = np.asarray(self.rects_mm, dtype=np.float64).reshape(-1, 4)
        return (
            float(r[:, 0].min()),
            float(r[:, 1].min()),
            float((r[:, 0] + r[:, 2]).max()),
            float((r[:, 1] + r[:, 3]).max()),
        )

    def moved(self, dx: float, dy: float) -> Cells:
        return replace(self, rects_mm=tuple((x + dx, y + dy, w, h) for x, y, w, h in self.rects_mm))


@dataclass(frozen=True)
class Segment:
    """A straight line from ``(x0, y0)`` to ``(x1, y1)``, mm, page frame."""

    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float
    stroke: RGB = BLACK
    line_mm: float = HAIRLINE_MM
    dash_mm: float = 0.0
    role: str = ""

    def bounds(self) -> tuple[float, float, float, float]:
        e = self.line_mm / 2.0
        return (
            min(self.x0_mm, self.x1_mm) - e,
            min(self.y0_mm, self.y1_mm) - e,
            max(self.x0_mm, self.x1_mm) + e,
            max(self.y0_mm, self.y1_mm) + e,
        )

    def moved(self, dx: float, dy: float) -> Segment:
        return replace(
            self,
            x0_mm=self.x0_mm + dx,
            y0_mm=self.y0_mm + dy,
            x1_mm=self.x1_mm + dx,
            y1_mm=self.y1_mm + dy,
        )


@dataclass(frozen=True)
class Disc:
    """A circle of ``r_mm`` about ``(cx, cy)``, mm, page frame."""

    cx_mm: float
    cy_mm: float
    r_mm: float
    fill: RGB | None = None
    stroke: RGB | None = BLACK
    line_mm: float = HAIRLINE_MM
    role: str = ""

    def bounds(self) -> tuple[float, float, float, float]:
        r = self.r_mm + (self.line_mm / 2.0 if self.stroke is not None else 0.0)
        return (self.cx_mm - r, self.cy_mm - r, self.cx_mm + r, self.cy_mm + r)

    def moved(self, dx: float, dy: float) -> Disc:
        return replace(self, cx_mm=self.cx_mm + dx, cy_mm=self.cy_mm + dy)


@dataclass(frozen=True)
class Label:
    """One line of Helvetica; ``y_mm`` is its baseline, ``x_mm`` where ``align`` anchors it.

    ``width_mm`` is the measured advance width (set by the layout, used for bounds).
    """

    x_mm: float
    y_mm: float
    text: str
    size_pt: float
    width_mm: float
    bold: bool = False
    align: Literal["left", "center", "right"] = "left"
    color: RGB = BLACK
    role: str = ""

    @property
    def left_mm(self) -> float:
        shift = {"left": 0.0, "center": 0.5, "right": 1.0}[self.align]
        return self.x_mm - shift * self.width_mm

    def bounds(self) -> tuple[float, float, float, float]:
        s = self.size_pt * _PT_MM
        return (
            self.left_mm,
            self.y_mm - 0.75 * s,
            self.left_mm + self.width_mm,
            self.y_mm + 0.25 * s,
        )

    def moved(self, dx: float, dy: float) -> Label:
        return replace(self, x_mm=self.x_mm + dx, y_mm=self.y_mm + dy)


Shape = Box | Cells | Segment | Disc | Label


@dataclass(frozen=True)
class Page:
    """One sheet: its title (for reports) and its shapes in drawing order."""

    title: str
    shapes: tuple[Shape, ...]

    def find(self, role: str) -> list[Shape]:
        """The shapes whose role is ``role`` or starts with ``role + ':'``."""
        return [s for s in self.shapes if s.role == role or s.role.startswith(role + ":")]


@dataclass(frozen=True)
class KitLayout:
    """The whole kit: paper, sheet size (mm) and pages, every shape inside the margin."""

    paper: PaperName
    page_size_mm: tuple[float, float]
    pages: tuple[Page, ...]
    warnings: tuple[str, ...] = ()

    def page_with(self, role: str) -> int:
        """Index of the first page holding a shape of ``role``."""
        for k, page in enumerate(self.pages):
            if page.find(role):
                return k
        raise KeyError(role)


# --------------------------------------------------------------------------- text


class _Typesetter:
    """Measures and wraps Helvetica text with fpdf2's own font metrics."""

    def __init__(self) -> None:
        self._pdf = FPDF(unit="mm")

    def width_mm(self, text: str, size_pt: float, bold: bool = False) -> float:
        self._pdf.set_font(_FONT, "B" if bold else "", size_pt)
        return float(self._pdf.get_string_width(text))

    def label(
        self,
        x: float,
        y: float,
        text: str,
        size_pt: float,
        *,
        bold: bool = False,
        align: Literal["left", "center", "right"] = "left",
        color: RGB = BLACK,
        role: str = "",
    ) -> Label:
        return Label(
            x, y, text, size_pt, self.width_mm(text, size_pt, bold), bold, align, color, role
        )

    def wrap(self, text: str, width_mm: float, size_pt: float, bold: bool = False) -> list[str]:
        lines: list[str] = []
        line = ""
        for word in text.split():
            trial = f"{line} {word}" if line else word
            if line and self.width_mm(trial, size_pt, bold) > width_mm:
                lines.append(line)
                line = word
            else:
                line = trial
        if line:
            lines.append(line)
        return lines

    def paragraph(
        self,
        x: float,
        y: float,
        text: str,
        width_mm: float,
        size_pt: float,
        *,
        bold: bool = False,
        indent: str = "",
        color: RGB = BLACK,
        center: bool = False,
        leading: float = 1.3,
    ) -> tuple[list[Label], float]:
        """Wrapped lines whose first baseline is one line below ``y``; returns the labels
        and the y just under the last line. ``indent`` (e.g. a bullet) hangs; ``center``
        centres each line in ``width_mm``."""
        step = size_pt * _PT_MM * leading
        hang = self.width_mm(indent, size_pt, bold) if indent else 0.0
        out: list[Label] = []
        for k, line in enumerate(self.wrap(text, width_mm - hang, size_pt, bold)):
            y += step
            if k == 0 and indent:
                out.append(self.label(x, y, indent, size_pt, bold=bold, color=color))
            if center:
                out.append(
                    self.label(
                        x + width_mm / 2.0, y, line, size_pt, bold=bold, align="center", color=color
                    )
                )
            else:
                out.append(self.label(x + hang, y, line, size_pt, bold=bold, color=color))
        return out, y + 0.3 * step


# --------------------------------------------------------------------------- blocks


@dataclass(frozen=True)
class _Block:
    """Shapes in a local frame whose top-left is (0, 0); ``w, h`` mm; ``what`` names it in
    errors."""

    w: float
    h: float
    shapes: tuple[Shape, ...]
    what: str


def _cells_from_bits(white: np.ndarray, x0: float, y0: float, cell: float, role: str) -> Cells:
    """Black cells of a bit image (True = white) as row runs, top-left at (x0, y0) mm."""
    rects = []
    for r, row in enumerate(np.asarray(white, dtype=bool)):
        c = 0
        while c < row.size:
            if row[c]:
                c += 1
                continue
            start = c
            while c < row.size and not row[c]:
                c += 1
            rects.append((x0 + start * cell, y0 + r * cell, (c - start) * cell, cell))
    return Cells(tuple(rects), BLACK, role)


def marker_bits(glove: GloveProfile) -> np.ndarray:
    """The palm marker's cells, black border included: (n, n) bool, True = white paper."""
    spec = glove.marker
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    n = int(d.markerSize) + 2
    return cv2.aruco.generateImageMarker(d, int(spec.marker_id), n, borderBits=1) > 127


def _marker_block(glove: GloveProfile, ts: _Typesetter, width: float) -> _Block:
    spec = glove.marker
    s = spec.size_mm
    q = QUIET_ZONE_RATIO * s
    paper = s + 2 * q
    x0 = (width - paper) / 2.0
    bits = marker_bits(glove)
    shapes: list[Shape] = [
        Box(x0, 0.0, paper, paper, stroke=GREY, line_mm=0.3, dash_mm=2.0, role="cut-line"),
        _cells_from_bits(bits, x0 + q, q, s / bits.shape[0], "marker"),
    ]
    caption = (
        f"Palm marker: {spec.dictionary} id {spec.marker_id}, black square "
        f"{s:.1f} mm. Cut along the dashed line, keep the white border, glue it flat "
        "on thin card."
    )
    labels, bottom = ts.paragraph(0.0, paper + 1.0, caption, width, 9, center=True)
    shapes += labels
    return _Block(
        max(width, paper),
        bottom,
        tuple(shapes),
        f"the palm marker ({s:g} mm, {paper:g} mm with its white border)",
    )


def _scale_block(ts: _Typesetter, width: float) -> _Block:
    sq = CHECK_SQUARE_MM
    shapes: list[Shape] = [Box(HAIRLINE_MM, HAIRLINE_MM, sq, sq, role="check-square")]
    y = HAIRLINE_MM + sq / 2.0 - 6.0
    for text in ("measure me: 50.0 mm;", "if not, print at 100 %", "/ 'actual size'"):
        shapes.append(ts.label(HAIRLINE_MM + sq / 2.0, y, text, 9, align="center"))
        y += 5.0
    # Ruler to the right of the square: a baseline with a tick every mm.
    rx = HAIRLINE_MM + sq + 12.0
    top = 4.0
    shapes.append(Segment(rx, top, rx + RULER_MM, top, role="ruler-line"))
    for mm in range(int(RULER_MM) + 1):
        length = 6.0 if mm % 10 == 0 else 4.0 if mm % 5 == 0 else 2.5
        shapes.append(Segment(rx + mm, top, rx + mm, top + length, role=f"ruler:{mm}"))
        if mm % 10 == 0:
            shapes.append(ts.label(rx + mm, top + 9.5, str(mm), 7, align="center"))
    shapes.append(ts.label(rx + RULER_MM, top + 14.0, "mm", 7, align="right"))
    note = (
        "Check the print before cutting: the square's sides and the ruler must measure "
        "50.0 mm and 100 mm. If they do not, print again at 100 % ('actual size', no "
        "'fit to page'); a marker printed at the wrong size puts the hand at the wrong "
        "distance."
    )
    labels, bottom = ts.paragraph(rx, top + 18.0, note, RULER_MM, 8)
    shapes += labels
    w = max(rx + RULER_MM + 2.0, width)
    return _Block(w, max(sq + 2 * HAIRLINE_MM, bottom), tuple(shapes), "the scale check")


def cap_color_warnings(cap_colors_rgb: np.ndarray) -> list[str]:
    """What the kit's advice would flag in a profile's cap colours (``DIGITS`` order).

    Flags colours too grey or dark for the colour gates of ``color.build_lut`` (saturation
    below 0.45 or value below 50), hues among skin, orange and brown (10-45 degrees) and
    pairs of caps less than 30 degrees apart in hue (the LUT's default classes overlap).
    """
    c = np.asarray(cap_colors_rgb)
    hue, sat, val = hsv_from_rgb(c)
    hsv = list(zip(hue.tolist(), sat.tolist(), val.tolist(), strict=True))
    out = []
    for name, (h, s, v) in zip(DIGITS, hsv, strict=True):
        if s < 0.45 or v < 50:
            out.append(
                f"the {name} cap's colour is too grey or dark to be told from the cloth and shadows"
            )
        elif 10.0 <= h <= 45.0:
            out.append(f"the {name} cap's hue ({h:.0f} deg) is among skin, orange and brown")
    for i in range(len(hsv)):
        for j in range(i + 1, len(hsv)):
            d = float(hue_distance_deg(hue[i], hue[j]))
            if d < 30.0 and min(hsv[i][1], hsv[j][1]) >= 0.45:
                out.append(
                    f"the {DIGITS[i]} and {DIGITS[j]} caps are only {d:.0f} deg apart in hue"
                )
    return out


def _swatch_block(
    glove: GloveProfile, ts: _Typesetter, width: float, warnings: Sequence[str]
) -> _Block:
    shapes: list[Shape] = [ts.label(0.0, 5.0, "Cap colours", 12, bold=True)]
    gap = 4.0
    w = (width - gap * (len(DIGITS) - 1)) / len(DIGITS)
    top = 9.0
    h = 20.0
    for k, (name, rgb) in enumerate(zip(DIGITS, glove.cap_colors_rgb, strict=True)):
        x = k * (w + gap)
        color: RGB = (int(rgb[0]), int(rgb[1]), int(rgb[2]))
        shapes.append(Box(x, top, w, h, fill=color, stroke=None, role=f"swatch:{name}"))
        shapes.append(ts.label(x + w / 2, top + h + 5.0, name, 9, bold=True, align="center"))
        shapes.append(
            ts.label(
                x + w / 2, top + h + 9.5, "#{:02x}{:02x}{:02x}".format(*color), 8, align="center"
            )
        )
    y = top + h + 11.0
    advice = [
        "Matte paper, felt or cloth: gloss and tape shine white under a lamp and lose "
        "their colour.",
        "Saturated, distinct hues, one per finger, like the swatches above (the thesis's: "
        "thumb green, index red, middle purple, ring yellow, little light blue). Hold the "
        "printed swatches next to the material when you buy it.",
        "Avoid skin-like hues (orange, brown, beige, pink): the hand and the face are in "
        "view. Do not use red and orange both: they are too close in hue to tell apart.",
        "Caps must differ from the glove and the background too (no white, grey or black "
        "caps). 'imageglove calibrate colors' learns the exact colours of your caps.",
    ]
    for text in advice:
        labels, y = ts.paragraph(0.0, y, text, width, 8.5, indent="-  ")
        shapes += labels
    for text in warnings:
        labels, y = ts.paragraph(
            0.0, y, "Your profile: " + text + ".", width, 8.5, indent="!  ", color=WARN
        )
        shapes += labels
    return _Block(width, y, tuple(shapes), "the cap swatches")


def board_shapes(
    board: CalibrationBoard, x0: float, y0: float, *, turned: bool = False
) -> list[Shape]:
    """The board's squares and (ChArUco) markers as vector cells, top-left at (x0, y0) mm.

    Squares are black where ``(row + col)`` is even (OpenCV's and ``board.image``'s
    layout); each marker's bit cells come from its dictionary, placed on the corners
    ``cv_board().getObjPoints()`` gives (board frame: x right, y down, mm). ``turned``
    prints the board a quarter turn clockwise (its x axis down the page), for boards that
    fit the sheet only that way.
    """
    sq = board.square_mm
    bh = board.size_mm[1]

    def place(
        rects: Iterable[tuple[float, float, float, float]],
    ) -> tuple[tuple[float, float, float, float], ...]:
        if turned:  # board (x, y) → page (x0 + bh - y, y0 + x)
            return tuple((x0 + bh - y - h, y0 + x, h, w) for x, y, w, h in rects)
        return tuple((x0 + x, y0 + y, w, h) for x, y, w, h in rects)

    squares = [
        (c * sq, r * sq, sq, sq)
        for r in range(board.squares_y)
        for c in range(board.squares_x)
        if (r + c) % 2 == 0
    ]
    shapes: list[Shape] = [Cells(place(squares), BLACK, "board")]
    if board.kind == "charuco":
        cvb = board.cv_board()
        d = cvb.getDictionary()
        n = int(d.markerSize) + 2
        rects: list[tuple[float, float, float, float]] = []
        for marker_id, corners in zip(
            np.asarray(cvb.getIds()).ravel(), cvb.getObjPoints(), strict=True
        ):
            p = np.asarray(corners, dtype=np.float64).reshape(4, 3)[:, :2]
            # Corners run top-left, top-right, bottom-right, bottom-left, axis-aligned.
            left, top = p[0]
            cell = (p[1, 0] - p[0, 0]) / n
            bits = cv2.aruco.generateImageMarker(d, int(marker_id), n, borderBits=1) > 127
            rects += _cells_from_bits(bits, float(left), float(top), cell, "").rects_mm
        shapes.append(Cells(place(rects), BLACK, "board-markers"))
    return shapes


def _board_page(board: CalibrationBoard, ts: _Typesetter, size: tuple[float, float]) -> Page:
    W, H = size
    inner_w, inner_h = W - 2 * MARGIN_MM, H - 2 * MARGIN_MM
    title = ts.label(MARGIN_MM, MARGIN_MM + 5.0, "Camera calibration board", 14, bold=True)
    bw, bh = board.size_mm
    top = MARGIN_MM + 10.0

    def caption(turned: bool) -> tuple[str, float]:
        text = (
            f"{board.describe()}: {bw:g} x {bh:g} mm"
            + (", printed turned a quarter turn to fit the sheet" if turned else "")
            + f". Glue it flat on stiff card or foam board; check that "
            f"{board.squares_x} squares measure {bw:g} mm. Then photograph it from many "
            "angles and distances with the webcam: imageglove calibrate camera --board "
            f"{board.spec()}"
        )
        lines = ts.wrap(text, inner_w, 9)
        return text, len(lines) * 9 * _PT_MM * 1.3 + 3.0

    def fits(w: float, h: float, turned: bool) -> bool:
        return w <= inner_w + 1e-9 and h <= inner_h - 10.0 - caption(turned)[1] + 1e-9

    turned = not fits(bw, bh, False) and fits(bh, bw, True)
    if not (turned or fits(bw, bh, False)):
        room = inner_h - 10.0 - caption(False)[1]
        raise InputError(
            f"the calibration board ({board.describe()}) is {bw:g} x {bh:g} mm; on "
            f"{_paper_name(size)} paper it must fit {inner_w:g} x {room:.0f} mm (either "
            "way round): use smaller squares or fewer of them (--board)"
        )
    pw, ph = (bh, bw) if turned else (bw, bh)
    x0 = MARGIN_MM + (inner_w - pw) / 2.0
    shapes: list[Shape] = [title, *board_shapes(board, x0, top, turned=turned)]
    labels, _ = ts.paragraph(MARGIN_MM, top + ph + 1.0, caption(turned)[0], inner_w, 9)
    shapes += labels
    return Page("calibration board", tuple(shapes))


def _paper_name(size: tuple[float, float]) -> str:
    for name, s in PAPER_SIZES_MM.items():
        if s == size:
            return {"a4": "A4", "letter": "Letter"}[name]
    return f"{size[0]:g} x {size[1]:g} mm"


# --------------------------------------------------------------------------- guide


def _hand_diagram(glove: GloveProfile, ts: _Typesetter, box_w: float, box_h: float) -> _Block:
    """The palm as the camera sees it (marker readable), to scale: palm outline, digits
    straight, caps in their colours and the marker where the profile puts it."""
    zero = np.zeros(4)
    chains = [d.joint_points_palm(zero)[:, :2] for d in glove.hand.digits]
    pw, pl = (float(v) for v in glove.palm_size_mm)
    wrist_y = float(glove.wrist_palm_mm[1])
    r_max = max(d.cap_radius_mm for d in glove.hand.digits)
    s = glove.marker.size_mm
    q = QUIET_ZONE_RATIO * s
    arrow = 0.3 * s  # the "top" arrow above the marker
    corners = np.array(
        [
            [-pw / 2, wrist_y - 15.0],
            [pw / 2, wrist_y + pl],
            [-s / 2 - q, -s / 2 - q],
            [s / 2 + q, s / 2 + q + arrow],
        ]
    )
    pts = np.vstack([*chains, corners])
    lo = pts.min(axis=0) - r_max
    hi = pts.max(axis=0) + r_max
    label_h = 18.0
    scale = min(box_w / (hi[0] - lo[0]), (box_h - label_h) / (hi[1] - lo[1]))

    def at(p: np.ndarray) -> tuple[float, float]:  # palm frame (y up) → block (y down)
        return (float((p[0] - lo[0]) * scale), float((hi[1] - p[1]) * scale))

    cloth: RGB = (205, 205, 205)
    shapes: list[Shape] = []
    x, y = at(np.array([-pw / 2, wrist_y + pl]))
    shapes.append(
        Box(
            x,
            y,
            pw * scale,
            pl * scale,
            fill=cloth,
            stroke=None,
            corner_mm=0.25 * pw * scale,
            role="diagram-palm",
        )
    )
    x, y = at(np.array([-0.4 * pw, wrist_y]))
    shapes.append(Box(x, y, 0.8 * pw * scale, 15.0 * scale, fill=cloth, stroke=None))
    for d, chain in zip(glove.hand.digits, chains, strict=True):
        width = 2 * d.radius_mm * scale
        # Butt-ended strokes with a disc at every joint; the last stroke stops a radius
        # short of the tip so that its corners stay under the cap.
        ends = chain.copy()
        last = ends[-1] - ends[-2]
        ends[-1] = ends[-2] + last * max(0.0, 1.0 - d.radius_mm / np.linalg.norm(last))
        for a, b in zip(ends[:-1], ends[1:], strict=True):
            (xa, ya), (xb, yb) = at(a), at(b)
            shapes.append(Segment(xa, ya, xb, yb, stroke=cloth, line_mm=width))
        for p in ends:
            cx, cy = at(p)
            shapes.append(Disc(cx, cy, width / 2, fill=cloth, stroke=None))
    for k, (d, chain) in enumerate(zip(glove.hand.digits, chains, strict=True)):
        cx, cy = at(chain[-1])
        c = glove.cap_colors_rgb[k]
        shapes.append(
            Disc(
                cx,
                cy,
                d.cap_radius_mm * scale,
                fill=(int(c[0]), int(c[1]), int(c[2])),
                stroke=None,
                role=f"diagram-cap:{d.name}",
            )
        )
    # The marker: white paper, a black square with a white centre (not a real code, so a
    # detector reading this page finds only the real marker).
    x, y = at(np.array([-s / 2 - q, s / 2 + q]))
    shapes.append(
        Box(x, y, (s + 2 * q) * scale, (s + 2 * q) * scale, fill=WHITE, stroke=GREY, line_mm=0.2)
    )
    x, y = at(np.array([-s / 2, s / 2]))
    shapes.append(Box(x, y, s * scale, s * scale, fill=BLACK, stroke=None, role="diagram-marker"))
    x, y = at(np.array([-s / 4, s / 4]))
    shapes.append(Box(x, y, s / 2 * scale, s / 2 * scale, fill=WHITE, stroke=None))
    # Where the marker goes and which way up.
    xa, ya = at(np.array([0.0, s / 2 + q]))
    _, yb = at(np.array([0.0, s / 2 + q + arrow]))
    shapes.append(Segment(xa, ya, xa, yb, line_mm=0.3))
    shapes.append(Segment(xa - 1.2, yb + 2.0, xa, yb, line_mm=0.3))
    shapes.append(Segment(xa + 1.2, yb + 2.0, xa, yb, line_mm=0.3))
    shapes.append(ts.label(xa + 1.5, yb + 2.5, "top", 7))
    # The wrist crease.
    xa, ya = at(np.array([-pw / 2, wrist_y]))
    xb, _ = at(np.array([pw / 2, wrist_y]))
    shapes.append(Segment(xa, ya, xb, ya, stroke=GREY, line_mm=0.3, dash_mm=1.5))
    side = "right" if glove.handedness == "right" else "left"
    bottom = (hi[1] - lo[1]) * scale
    caption = (
        f"Your {side} palm as the camera sees it, to scale: the marker low on the "
        "palm, its top toward the fingers; dashed: the wrist crease."
    )
    labels, end = ts.paragraph(0.0, bottom + 1.0, caption, box_w, 8, center=True)
    shapes += labels
    return _Block(box_w, end, tuple(shapes), "the hand diagram")


def _guide_page(glove: GloveProfile, ts: _Typesetter, size: tuple[float, float]) -> Page:
    W, H = size
    inner_w = W - 2 * MARGIN_MM
    spec = glove.marker
    q = QUIET_ZONE_RATIO * spec.size_mm
    shapes: list[Shape] = [ts.label(MARGIN_MM, MARGIN_MM + 5.0, "Making the glove", 14, bold=True)]
    diagram_w = 64.0
    text_w = inner_w - diagram_w - 6.0
    diagram = _hand_diagram(glove, ts, diagram_w, 125.0)
    dx = MARGIN_MM + inner_w - diagram_w
    shapes += [s.moved(dx, MARGIN_MM + 10.0) for s in diagram.shapes]
    caps = ", ".join(
        f"{n} {'#{:02x}{:02x}{:02x}'.format(*(int(v) for v in c))}"
        for n, c in zip(DIGITS, glove.cap_colors_rgb, strict=True)
    )
    sections: list[tuple[str, list[str]]] = [
        (
            "What you need",
            [
                "A thin, close-fitting cloth glove in a plain, matte, light colour (white or "
                "light grey cotton), no pattern or print.",
                "Five caps' worth of matte coloured paper, felt or cloth, one colour per "
                f"finger: {caps} (the swatches in this kit).",
                "This kit printed at 100 %, thin card (a cereal box), a glue stick, scissors, "
                "and thread or fabric glue.",
            ],
        ),
        (
            "Steps",
            [
                "1. Measure the 50 mm square and the ruler. If they are off, print again at "
                "100 % ('actual size').",
                f"2. Cut out the marker along the dashed line, keeping its {q:g} mm white border. "
                "Glue it flat on thin card, then cut the card to the same outline.",
                "3. Put the glove on. Fix the marker card on the palm, low and centred, "
                "between the base of the thumb and the little finger's side, the way up in the "
                "drawing: its printed top toward the fingers (thesis fig. 4.3). Low on the palm, "
                "bending fingers cover it least and it does not hinder them.",
                "4. Make the caps: a strip of each colour rolled into a tube over the fingertip, "
                "covering the tip and the last segment up to its crease, closed over the end. "
                "Glue or sew it to the glove so it cannot slip or turn.",
                f"5. Write the marker into your profile if it differs: {spec.dictionary} id "
                f"{spec.marker_id}, size_mm = {spec.size_mm:g} (imageglove glove init).",
                "6. Print the calibration board, glue it flat on stiff card and calibrate the "
                "camera; then let imageglove calibrate colors learn your caps under your light.",
            ],
        ),
        (
            "Avoid",
            [
                "Glossy tape, shiny paper or satin for the caps: highlights read as white.",
                "Caps the colour of skin, of the glove or of the background behind the hand.",
                "Covering the marker: no sleeve, strap, fingers or hair over it or its white "
                "border.",
                "Wrinkles, curls or bubbles in the marker paper: glue it on card; a bent marker "
                "gives a wrong pose.",
                f"A resized print: the marker's black square must measure {spec.size_mm:g} mm.",
            ],
        ),
    ]
    y = MARGIN_MM + 10.0
    x = MARGIN_MM
    for heading, items in sections:
        width = text_w if y < MARGIN_MM + 10.0 + diagram.h else inner_w
        shapes.append(ts.label(x, y + 5.0, heading, 11, bold=True))
        y += 6.5
        for item in items:
            width = text_w if y < MARGIN_MM + 10.0 + diagram.h else inner_w
            indent = "" if item[:2].rstrip(".").isdigit() else "-  "
            labels, y = ts.paragraph(x, y, item, width, 9, indent=indent)
            shapes += labels
        y += 2.0
    return Page("guide", tuple(shapes))


# --------------------------------------------------------------------------- layout


def _flow(
    blocks: Iterable[_Block], title: str, ts: _Typesetter, size: tuple[float, float]
) -> list[Page]:
    """Blocks top to bottom, centred, onto as many pages as they need."""
    W, H = size
    inner_w, inner_h = W - 2 * MARGIN_MM, H - 2 * MARGIN_MM
    pages: list[Page] = []
    head = 10.0
    shapes: list[Shape] = []
    y = MARGIN_MM + head

    def start() -> list[Shape]:
        text = title if not pages else f"{title} (continued)"
        return [ts.label(MARGIN_MM, MARGIN_MM + 5.0, text, 14, bold=True)]

    shapes = start()
    placed = 0
    for b in blocks:
        if b.w > inner_w + 1e-9 or b.h > inner_h - head + 1e-9:
            raise InputError(
                f"{b.what} is {b.w:g} x {b.h:.0f} mm but {_paper_name(size)} paper leaves "
                f"{inner_w:g} x {inner_h - head:g} mm inside its {MARGIN_MM:g} mm margins"
                + (
                    " (with the white border the marker needs 1.5 times its side: make "
                    "size_mm smaller in the glove profile)"
                    if "marker" in b.what
                    else ""
                )
            )
        if placed and y + b.h > H - MARGIN_MM + 1e-9:
            pages.append(Page(title, tuple(shapes)))
            shapes, y, placed = start(), MARGIN_MM + head, 0
        dx = MARGIN_MM + (inner_w - b.w) / 2.0
        shapes += [s.moved(dx, y) for s in b.shapes]
        y += b.h + _GAP_MM
        placed += 1
    pages.append(Page(title, tuple(shapes)))
    return pages


def _check_inside(pages: Sequence[Page], size: tuple[float, float]) -> None:
    W, H = size
    for k, page in enumerate(pages):
        for s in page.shapes:
            x0, y0, x1, y1 = s.bounds()
            if (
                x0 < MARGIN_MM - 1e-6
                or y0 < MARGIN_MM - 1e-6
                or x1 > W - MARGIN_MM + 1e-6
                or y1 > H - MARGIN_MM + 1e-6
            ):
                what = s.role or type(s).__name__.lower()
                raise InputError(
                    f"page {k + 1} ({page.title}): {what} reaches beyond the "
                    f"{MARGIN_MM:g} mm margin of {_paper_name(size)} paper; use a smaller "
                    "marker or board"
                )


def build_kit(glove: GloveProfile, board: CalibrationBoard, *, paper: str = "a4") -> KitLayout:
    """The kit's pages for ``glove``'s marker and caps and ``board``, on ``paper``.

    Pages: palm marker and scale check, cap swatches (one page or more, as they fit), the
    calibration board, the guide.

    Parameters
    ----------
    glove : GloveProfile
        Its marker (dictionary, id, size_mm) and cap colours are printed.
    board : CalibrationBoard
    paper : "a4" or "letter"

    Returns
    -------
    KitLayout
        Every shape inside ``MARGIN_MM`` of the sheet's edges.

    Raises
    ------
    InputError
        An unknown paper, or a marker or board that does not fit the sheet.
    """
    key = str(paper).lower()
    if key not in PAPER_SIZES_MM:
        raise InputError(f"unknown paper {paper!r}; use one of: {', '.join(PAPER_SIZES_MM)}")
    size = PAPER_SIZES_MM[key]
    ts = _Typesetter()
    inner_w = size[0] - 2 * MARGIN_MM
    warnings = cap_color_warnings(glove.cap_colors_rgb)
    blocks = [
        _marker_block(glove, ts, inner_w),
        _scale_block(ts, inner_w),
        _swatch_block(glove, ts, inner_w, warnings),
    ]
    pages = _flow(blocks, "imageglove kit: palm marker, scale check, cap colours", ts, size)
    pages.append(_board_page(board, ts, size))
    pages.append(_guide_page(glove, ts, size))
    _check_inside(pages, size)
    return KitLayout(cast(PaperName, key), size, tuple(pages), tuple(warnings))


# --------------------------------------------------------------------------- back ends


def kit_pdf(layout: KitLayout) -> bytes:
    """The kit as a PDF document (one page per ``layout`` page, sheet size exact)."""
    pdf = FPDF(unit="mm", format=layout.page_size_mm)
    pdf.set_margin(0)
    pdf.set_auto_page_break(False)
    pdf.set_title("imageglove kit")
    pdf.set_creator("imageglove")
    for page in layout.pages:
        pdf.add_page()
        for s in page.shapes:
            if isinstance(s, Cells):
                with pdf.new_path(paint_rule=PathPaintRule.FILL_NONZERO) as path:
                    path.style.fill_color = DeviceRGB(*(c / 255.0 for c in s.fill))
                    path.style.stroke_color = None
                    for x, y, w, h in s.rects_mm:
                        path.rectangle(x, y, w, h)
            elif isinstance(s, Box):
                style = _style(pdf, s.fill, s.stroke, s.line_mm, s.dash_mm)
                pdf.rect(
                    s.x_mm,
                    s.y_mm,
                    s.w_mm,
                    s.h_mm,
                    style=style,
                    round_corners=bool(s.corner_mm > 0),
                    corner_radius=float(s.corner_mm),
                )
            elif isinstance(s, Disc):
                style = _style(pdf, s.fill, s.stroke, s.line_mm, 0.0)
                pdf.circle(s.cx_mm, s.cy_mm, s.r_mm, style=style)
            elif isinstance(s, Segment):
                _style(pdf, None, s.stroke, s.line_mm, s.dash_mm)
                pdf.line(s.x0_mm, s.y0_mm, s.x1_mm, s.y1_mm)
            else:
                pdf.set_font(_FONT, "B" if s.bold else "", s.size_pt)
                pdf.set_text_color(*s.color)
                pdf.text(s.left_mm, s.y_mm, s.text)
        pdf.set_dash_pattern()
    return bytes(pdf.output())


def _style(pdf: FPDF, fill: RGB | None, stroke: RGB | None, line_mm: float, dash_mm: float) -> str:
    """Set fill and stroke; the fpdf2 style string that paints what was set."""
    if fill is not None:
        pdf.set_fill_color(*fill)
    if stroke is not None:
        pdf.set_draw_color(*stroke)
        pdf.set_line_width(line_mm)
        pdf.set_dash_pattern(dash_mm, dash_mm)
    return ("F" if stroke is None else "DF") if fill is not None else "D"


def rasterize_pdf(pdf: bytes, *, dpi: float) -> list[np.ndarray]:
    """Every page of ``pdf`` rendered by pdfium at ``dpi``: (H, W, 3) uint8 RGB each.

    Page point ``(x, y)`` mm lands at pixel-edge coordinate ``(x, y) · dpi / 25.4``.
    """
    try:
        import pypdfium2 as pdfium
    except ImportError:  # pragma: no cover - pypdfium2 is a dependency
        raise InputError("PNG output needs pypdfium2: pip install pypdfium2") from None
    doc = pdfium.PdfDocument(pdf)
    try:
        out = []
        for k in range(len(doc)):
            page = doc[k]
            bitmap = page.render(scale=dpi / 72.0, rev_byteorder=True)
            out.append(np.array(bitmap.to_numpy()[..., :3], dtype=np.uint8, copy=True))
            bitmap.close()
            page.close()
        return out
    finally:
        doc.close()


def png_paths(out: Path, n_pages: int) -> list[Path]:
    """Where ``write_kit`` puts PNG pages: ``kit.png`` → ``kit-1.png``, ``kit-2.png``, …"""
    return [out.with_name(f"{out.stem}-{k + 1}{out.suffix}") for k in range(n_pages)]


def write_kit(layout: KitLayout, out: str | Path, *, dpi: int = DEFAULT_DPI) -> list[Path]:
    """Write the kit as one PDF (``out`` ends in .pdf) or one PNG per page (.png).

    PNG pages are the PDF rendered at ``dpi``, which is stored in each file (pHYs).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    InputError
        Another suffix, a ``dpi`` outside ``DPI_RANGE``, or a file that cannot be written.
    """
    path = Path(out)
    suffix = path.suffix.lower()
    if suffix not in (".pdf", ".png"):
        raise InputError(f"{path}: the kit is written as .pdf or .png, not {path.suffix!r}")
    pdf = kit_pdf(layout)
    if suffix == ".pdf":
        _write(path, pdf)
        return [path]
    if not (DPI_RANGE[0] <= dpi <= DPI_RANGE[1]):
        raise InputError(f"--dpi must be between {DPI_RANGE[0]} and {DPI_RANGE[1]}, got {dpi}")
    from PIL import Image

    paths = png_paths(path, len(layout.pages))
    for target, rgb in zip(paths, rasterize_pdf(pdf, dpi=dpi), strict=True):
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format="PNG", dpi=(dpi, dpi), optimize=False)
        _write(target, buf.getvalue())
    return paths


def _write(path: Path, data: bytes) -> None:
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise InputError(f"{path}: cannot write the kit ({exc.strerror or exc})") from None
