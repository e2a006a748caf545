"""The printed calibration board: a ChArUco board (default) or a plain chessboard.

Board frame (mm): x to the right of the printed pattern as read, y down the page,
z = x × y into the paper. ChArUco: origin at the pattern's top-left corner (OpenCV's ChArUco
board frame). Chessboard: origin at the top-left inner corner (OpenCV's calibration samples),
i.e. one square in from the pattern's corner (``origin_mm``); detection may start from any
corner, which for calibration is only a different board pose.

Board markers use ``DICT_5X5_100`` by default, never a 4×4 dictionary: the palm marker is
``DICT_4X4_50``, and its detector must not see the board's markers as palms.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from imageglove.errors import InputError

BoardKind = Literal["charuco", "chessboard"]

#: Accepted ``--board`` forms, quoted in every parse error.
BOARD_FORMS = (
    "charuco:SXxSY:SQUARE_MM:MARKER_MM[:DICT] (squares across x down, e.g. "
    "charuco:6x8:25:18:DICT_5X5_100) or chessboard:CXxCY:SQUARE_MM (inner corners, "
    "OpenCV's patternSize, e.g. chessboard:9x6:25)"
)


@dataclass(frozen=True)
class CalibrationBoard:
    """A planar calibration target, as printed.

    Parameters
    ----------
    kind : "charuco" or "chessboard"
    squares_x, squares_y : int
        Squares across and down the printed pattern (a chessboard of ``squares_x`` ×
        ``squares_y`` squares has ``(squares_x - 1) × (squares_y - 1)`` inner corners).
    square_mm : float, mm
        Side of one square as printed.
    marker_mm : float, mm
        Side of one ArUco marker (ChArUco only; 0 for a chessboard).
    dictionary : str
        ArUco dictionary name of the markers (ChArUco only), e.g. ``"DICT_5X5_100"``.
    """

    kind: BoardKind
    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float = 0.0
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.kind not in ("charuco", "chessboard"):
            raise InputError(f"board kind must be 'charuco' or 'chessboard', got {self.kind!r}")
        for name in ("squares_x", "squares_y"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise InputError(f"board {name} must be a whole number, got {v!r}")
            object.__setattr__(self, name, int(v))
        least = 4 if self.kind == "chessboard" else 3
        if min(self.squares_x, self.squares_y) < least:
            raise InputError(
                f"a {self.kind} board needs at least {least}x{least} squares, got "
                f"{self.squares_x}x{self.squares_y}"
                + (
                    " (a chessboard spec gives INNER corners: 9x6 means 10x7 squares)"
                    if self.kind == "chessboard"
                    else ""
                )
            )
        if self.squares_x * self.squares_y > 10_000:
            raise InputError(f"board of {self.squares_x}x{self.squares_y} squares is too big")
        sq = float(self.square_mm)
        mk = float(self.marker_mm)
        if not (math.isfinite(sq) and sq > 0):
            raise InputError(
                f"board square size must be a positive number of mm, got {self.square_mm}"
            )
        object.__setattr__(self, "square_mm", sq)
        object.__setattr__(self, "marker_mm", mk)
        if self.kind == "chessboard":
            if mk != 0.0:
                raise InputError("a chessboard has no markers: leave marker_mm at 0")
            return
        if not (math.isfinite(mk) and 0 < mk < sq):
            raise InputError(
                f"ChArUco marker size must be between 0 and the square size "
                f"({sq:g} mm), got {self.marker_mm}"
            )
        name = str(self.dictionary)
        if not re.fullmatch(r"DICT_\w+", name) or not isinstance(
            getattr(cv2.aruco, name, None), int
        ):
            raise InputError(f"unknown ArUco dictionary {name!r}; use e.g. DICT_5X5_100")
        if name.startswith("DICT_4X4"):
            raise InputError(
                f"board dictionary {name} would be confused with the palm marker "
                "(DICT_4X4_50); use a 5x5 or larger one, e.g. DICT_5X5_100"
            )
        n_markers = (self.squares_x * self.squares_y) // 2
        size = _dictionary(name).bytesList.shape[0]
        if n_markers > size:
            raise InputError(
                f"a {self.squares_x}x{self.squares_y} ChArUco board needs "
                f"{n_markers} markers but {name} has only {size}; use a bigger "
                "dictionary (e.g. DICT_5X5_250) or fewer squares"
            )

    # ------------------------------------------------------------------ geometry

    @property
    def inner_corners(self) -> tuple[int, int]:
        """Inner corners across and down, ``(squares_x - 1, squares_y - 1)``."""
        return (self.squares_x - 1, self.squares_y - 1)

    @property
    def size_mm(self) -> tuple[float, float]:
        """(width, height) of the printed pattern, mm (without any margin)."""
        return (self.squares_x * self.square_mm, self.squares_y * self.square_mm)

    @property
    def corner_count(self) -> int:
        """Number of inner corners (chessboard corners, or ChArUco corners)."""
        cx, cy = self.inner_corners
        return cx * cy

    @property
    def origin_mm(self) -> tuple[float, float]:
        """Where the board frame's origin lies on the printed pattern, mm from the pattern's
        top-left corner (x right, y down): the first inner corner for a chessboard, the
        pattern's corner for ChArUco."""
        if self.kind == "chessboard":
            return (self.square_mm, self.square_mm)
        return (0.0, 0.0)

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, in the order detection returns them.

        Returns
        -------
        (N, 3) float64, mm, board frame; N = ``corner_count``. Chessboard: OpenCV's
        row-major order from the first detected corner, x fastest, origin at that corner
        (``origin_mm``).
        ChArUco: indexed by ChArUco corner id (origin at the pattern's top-left corner).
        """
        if self.kind == "charuco":
            return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(
                -1, 3
            )
        cx, cy = self.inner_corners
        jj, ii = np.meshgrid(np.arange(cx), np.arange(cy))
        return np.column_stack(
            (jj.ravel() * self.square_mm, ii.ravel() * self.square_mm, np.zeros(cx * cy))
        )

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV ChArUco board (mm); ChArUco boards only."""
        if self.kind != "charuco":
            raise InputError("a chessboard has no ChArUco board object")
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y),
            self.square_mm,
            self.marker_mm,
            _dictionary(self.dictionary),
        )

    # ------------------------------------------------------------------ printing

    def image(self, px_per_mm: float, *, margin_mm: float = 0.0) -> np.ndarray:
        """The printed pattern, sampled at pixel centres at exactly ``px_per_mm``.

        Pixel ``(u, v)`` shows the board point ``((u + 0.5) / px_per_mm - margin_mm,
        (v + 0.5) / px_per_mm - margin_mm)`` mm (pattern frame: origin at the pattern's
        top-left corner, y down), so the image can be printed at ``px_per_mm`` or warped
        into a synthetic view with a known scale. The top-left square is black, as OpenCV
        draws it.

        Parameters
        ----------
        px_per_mm : float, pixels per mm
        margin_mm : float, mm
            White border around the pattern.

        Returns
        -------
        (H, W) uint8 grey; W = ceil((width_mm + 2 margin_mm) * px_per_mm), likewise H.
        """
        ppm = float(px_per_mm)
        margin = float(margin_mm)
        if not (math.isfinite(ppm) and ppm > 0):
            raise InputError(f"px_per_mm must be positive, got {px_per_mm}")
        if not (math.isfinite(margin) and margin >= 0):
            raise InputError(f"margin_mm must be zero or more, got {margin_mm}")
        w_mm, h_mm = self.size_mm
        width = int(math.ceil((w_mm + 2 * margin) * ppm - 1e-9))
        height = int(math.ceil((h_mm + 2 * margin) * ppm - 1e-9))
        if width * height > 400e6:
            raise InputError(f"board image of {width}x{height} pixels is too big; lower px_per_mm")
        x = (np.arange(width) + 0.5) / ppm - margin  # mm, pattern frame
        y = (np.arange(height) + 0.5) / ppm - margin
        col = np.floor(x / self.square_mm).astype(np.int64)
        row = np.floor(y / self.square_mm).astype(np.int64)
        inside_x = (col >= 0) & (col < self.squares_x)
        inside_y = (row >= 0) & (row < self.squares_y)
        black = ((row[:, None] + col[None, :]) % 2 == 0) & inside_y[:, None] & inside_x[None, :]
        img = np.where(black, 0, 255).astype(np.uint8)
        if self.kind == "charuco":
            self._draw_markers(img, x, y, col, row)
        return img

    def _draw_markers(
        self, img: np.ndarray, x: np.ndarray, y: np.ndarray, col: np.ndarray, row: np.ndarray
    ) -> None:
        """Paint each white square's marker, sampling its bit cells at pixel centres."""
        d = _dictionary(self.dictionary)
        bits = int(d.markerSize) + 2  # with the one-cell black border
        cell_mm = self.marker_mm / bits
        inset = (self.square_mm - self.marker_mm) / 2.0
        # Marker ids run over the white squares in row-major order (OpenCV's layout).
        white = [
            (r, c) for r in range(self.squares_y) for c in range(self.squares_x) if (r + c) % 2 == 1
        ]
        for marker_id, (r, c) in enumerate(white):
            x0 = c * self.square_mm + inset
            y0 = r * self.square_mm + inset
            js = np.nonzero((col == c) & (x >= x0) & (x < x0 + self.marker_mm))[0]
            is_ = np.nonzero((row == r) & (y >= y0) & (y < y0 + self.marker_mm))[0]
            if js.size == 0 or is_.size == 0:
                continue
            code = cv2.aruco.generateImageMarker(d, marker_id, bits, borderBits=1)
            bj = np.minimum(((x[js] - x0) / cell_mm).astype(np.int64), bits - 1)
            bi = np.minimum(((y[is_] - y0) / cell_mm).astype(np.int64), bits - 1)
            img[np.ix_(is_, js)] = code[np.ix_(bi, bj)]

    def describe(self) -> str:
        """One line for reports and the printed kit, e.g. ``"ChArUco 6x8 squares of 25 mm,
        18 mm markers (DICT_5X5_100)"``."""
        if self.kind == "charuco":
            return (
                f"ChArUco {self.squares_x}x{self.squares_y} squares of {self.square_mm:g} "
                f"mm, {self.marker_mm:g} mm markers ({self.dictionary})"
            )
        cx, cy = self.inner_corners
        return (
            f"chessboard {self.squares_x}x{self.squares_y} squares of "
            f"{self.square_mm:g} mm ({cx}x{cy} inner corners)"
        )

    def spec(self) -> str:
        """The ``--board`` text that parses back to this board (``parse_board``)."""
        if self.kind == "charuco":
            return (
                f"charuco:{self.squares_x}x{self.squares_y}:{self.square_mm:g}:"
                f"{self.marker_mm:g}:{self.dictionary}"
            )
        cx, cy = self.inner_corners
        return f"chessboard:{cx}x{cy}:{self.square_mm:g}"


def _dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def default_board() -> CalibrationBoard:
    """ChArUco, 6 × 8 squares of 25 mm, 18 mm markers, DICT_5X5_100: 150 × 200 mm, which fits
    A4 and US Letter portrait with margins."""
    return CalibrationBoard("charuco", 6, 8, 25.0, 18.0, "DICT_5X5_100")


def parse_board(text: str) -> CalibrationBoard:
    """A board from its ``--board`` text.

    ``charuco:6x8:25:18[:DICT_5X5_100]`` gives squares across x down, square and marker mm
    and the dictionary; ``chessboard:9x6:25`` gives INNER corners (OpenCV's patternSize) and
    the square mm.

    Raises
    ------
    InputError
        The text is not one of the accepted forms, or describes an impossible board.
    """
    raw = str(text).strip()
    parts = raw.split(":")
    kind = parts[0].lower()

    def bad(why: str) -> InputError:
        return InputError(f"--board {raw!r}: {why}; accepted forms: {BOARD_FORMS}")

    def grid(s: str) -> tuple[int, int]:
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", s)
        if not m:
            raise bad(f"expected a size like 6x8, got {s!r}")
        return int(m.group(1)), int(m.group(2))

    def mm(s: str, what: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise bad(f"{what} must be a number of mm, got {s!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise bad(f"{what} must be a positive number of mm, got {s!r}")
        return v

    if kind == "charuco":
        if len(parts) not in (4, 5):
            raise bad("a ChArUco spec has 4 or 5 fields")
        sx, sy = grid(parts[1])
        dictionary = parts[4].strip().upper() if len(parts) == 5 else "DICT_5X5_100"
        return CalibrationBoard(
            "charuco", sx, sy, mm(parts[2], "square size"), mm(parts[3], "marker size"), dictionary
        )
    if kind == "chessboard":
        if len(parts) != 3:
            raise bad("a chessboard spec has 3 fields")
        cx, cy = grid(parts[1])
        if min(cx, cy) < 3:
            raise bad(f"a chessboard needs at least 3x3 inner corners, got {cx}x{cy}")
        return CalibrationBoard("chessboard", cx + 1, cy + 1, mm(parts[2], "square size"))
    raise bad(f"unknown board kind {parts[0]!r}")
