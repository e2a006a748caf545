"""``imageglove kit``: the printable glove kit: marker, scale check, board, guide."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from imageglove.cli.common import positive_int

# imageglove.kit's PAPER_SIZES_MM and DEFAULT_DPI (tests/test_kit.py checks they agree),
# spelled out so that building the parser does not import fpdf2 on every command.
PAPERS = ("a4", "letter")
DEFAULT_DPI = 300


def register(sub: Any) -> None:
    p = sub.add_parser(
        "kit",
        help="the printable glove kit: marker, scale check, board, guide",
        description="Write the glove kit: the palm marker at its exact printed size, a ruler "
        "and a check square for the printer's scale, cap colour swatches, the "
        "calibration board and a guide to making the glove (docs/kit.md).",
    )
    p.add_argument("--paper", choices=PAPERS, default="a4", help="sheet size (default: a4)")
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="kit.pdf, or kit.png for one PNG per page (kit-1.png, kit-2.png, ...)",
    )
    p.add_argument(
        "--glove",
        type=Path,
        help="glove profile TOML whose marker and cap colours to print (default: "
        "the default profile: DICT_4X4_50 id 0, 40 mm, the thesis's colours)",
    )
    p.add_argument(
        "--board",
        metavar="SPEC",
        help="calibration board, e.g. charuco:6x8:25:18:DICT_5X5_100 or "
        "chessboard:9x6:25 (default: charuco:6x8:25:18:DICT_5X5_100)",
    )
    p.add_argument(
        "--dpi",
        type=positive_int,
        default=DEFAULT_DPI,
        help=f"resolution of PNG output (default: {DEFAULT_DPI}); stored in the files",
    )
    p.set_defaults(handler=run)


def run(a: argparse.Namespace) -> int:
    from imageglove.calibrate.board import default_board, parse_board
    from imageglove.glove import default_glove, load_glove
    from imageglove.io.outputs import atomic_outputs, refuse_overwriting_inputs
    from imageglove.kit import build_kit, png_paths, write_kit

    glove = load_glove(a.glove) if a.glove else default_glove()
    board = parse_board(a.board) if a.board else default_board()
    layout = build_kit(glove, board, paper=a.paper)
    pdf = a.out.suffix.lower() != ".png"
    targets = [a.out] if pdf else png_paths(a.out, len(layout.pages))
    refuse_overwriting_inputs([("--out", t) for t in targets], [a.glove])
    with atomic_outputs(targets, what="kit") as tmp:
        # write_kit names PNG pages after the path it is given: the same names, here
        write_kit(layout, tmp[0] if pdf else tmp[0].parent / a.out.name, dpi=a.dpi)
    paths = targets
    for w in layout.warnings:
        print(f"imageglove: warning: {w}", file=sys.stderr)
    m = glove.marker
    where = str(paths[0]) if len(paths) == 1 else f"{paths[0]} ... {paths[-1].name}"
    print(
        f"wrote {where}: {len(layout.pages)} {a.paper} pages; marker {m.dictionary} id "
        f"{m.marker_id} at {m.size_mm:g} mm, {board.describe()}. Print at 100 % and "
        "measure the 50 mm square."
    )
    return 0
