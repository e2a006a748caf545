"""``imageglove calibrate colors``: learn the cap colours from frames of the gloved hand."""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from imageglove.cli.common import add_calibration_arg, positive_int
from imageglove.errors import InputError

if TYPE_CHECKING:
    from imageglove.calibrate.colors import ColorCalibration

#: Frames used by default: enough for two folds of held-out testing, quick to process.
DEFAULT_FRAMES = 8


def register(sub: Any) -> None:
    p = sub.add_parser(
        "colors",
        help="learn the cap colours from frames of the gloved hand",
        description="Learn each cap's colour through this camera under this light from a "
        "few frames of the open, moving gloved hand (palm marker in view), write the "
        "colour model into the glove profile's [colors] table and report how well the "
        "caps separate (docs/calibration-colors.md).",
    )
    p.add_argument(
        "inputs",
        type=Path,
        nargs="+",
        metavar="VIDEO_OR_IMAGES",
        help="a video file, an image folder, or image files",
    )
    p.add_argument("--glove", type=Path, required=True, help="the glove profile to learn for")
    add_calibration_arg(p)
    p.add_argument(
        "--out",
        type=Path,
        help="where to write the updated profile (default: "
        "the --glove file, its previous version kept as FILE.bak)",
    )
    p.add_argument(
        "--frames",
        type=positive_int,
        default=DEFAULT_FRAMES,
        help=f"frames with the marker to learn from (default {DEFAULT_FRAMES}; "
        "a video is sampled evenly)",
    )
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(handler=run)


def _frames(inputs: list[Path], want: int) -> Iterator[np.ndarray]:
    """Frames of one video (evenly spaced, about ``3 * want`` of them), one image folder,
    or image files in the order given."""
    import cv2

    from imageglove.io.sources import IMAGE_SUFFIXES, iter_frames, read_image

    if len(inputs) == 1 and (inputs[0].is_dir() or inputs[0].suffix.lower() not in IMAGE_SUFFIXES):
        path = inputs[0]
        stride = 1
        if path.is_file():
            cap = cv2.VideoCapture(str(path))
            total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
            cap.release()
            stride = max(1, total // (3 * want))
        for f in iter_frames(path):
            if f.index % stride == 0:
                yield f.image_bgr
        return
    for p in inputs:
        if p.is_dir():
            raise InputError(f"{p}: give one image folder, or image files, not both")
        yield read_image(p)


class CapReport(TypedDict):
    """One cap in the report: its training pixels, held-out recall and background false
    positives, and the cap it is nearest to (and confused with)."""

    pixels: int
    recall: float
    background_fp: float
    nearest_cap: str
    bhattacharyya_nearest: float
    confused_with: dict[str, float]


class SpaceReport(TypedDict):
    """One candidate colour space's held-out score (``error`` None when infinite)."""

    error: float | None
    recall_min: float
    background_fp: float


class ColorReport(TypedDict):
    """``imageglove calibrate-colors --json``: the chosen space, the frames, the paper's
    white-balance gains, every space's score and every cap's."""

    out: str
    space: str
    frames_used: list[int]
    frames_skipped: list[int]
    white_balance_gains_rgb: list[float]
    spaces: dict[str, SpaceReport]
    caps: dict[str, CapReport]
    warnings: list[str]


def _report(cal: ColorCalibration, out: Path) -> ColorReport:
    from imageglove.hand import DIGITS

    chosen = cal.chosen
    caps: dict[str, CapReport] = {}
    for k, name in enumerate(DIGITS):
        others = [j for j in range(len(DIGITS)) if j != k]
        nearest = min(others, key=lambda j: cal.bhattacharyya[k, j])
        caps[name] = {
            "pixels": int(cal.pixel_counts[k]),
            "recall": round(float(chosen.recall[k]), 4),
            "background_fp": round(float(chosen.background_fp[k]), 6),
            "nearest_cap": DIGITS[nearest],
            "bhattacharyya_nearest": round(float(cal.bhattacharyya[k, nearest]), 2),
            "confused_with": {
                DIGITS[j]: round(float(chosen.confusion[k, j]), 4)
                for j in others
                if chosen.confusion[k, j] > 0
            },
        }
    return {
        "out": str(out),
        "space": chosen.space,
        "frames_used": list(cal.frames_used),
        "frames_skipped": list(cal.frames_skipped),
        "white_balance_gains_rgb": [round(float(g), 3) for g in cal.gains_rgb],
        "spaces": {
            s.space: {
                "error": None if not math.isfinite(s.error) else round(s.error, 5),
                "recall_min": round(float(s.recall.min()), 4),
                "background_fp": round(float(s.background_fp.sum()), 6),
            }
            for s in cal.scores
        },
        "caps": caps,
        "warnings": list(cal.warnings),
    }


def _print_text(rep: ColorReport) -> None:
    used, skipped = rep["frames_used"], rep["frames_skipped"]
    print(
        f"calibrate colors: {len(used)} frame(s) used, {len(skipped)} skipped (no palm "
        f"marker); paper white-balance gains (R, G, B) {rep['white_balance_gains_rgb']}"
    )
    print(
        "space   error     worst recall  background taken for caps   (held-out frames, "
        "under exposure x0.7/x1.3 and a warmer/cooler light)"
    )
    for name, s in rep["spaces"].items():
        err = "inf" if s["error"] is None else f"{s['error']:.5f}"
        mark = "  <- chosen: smallest error" if name == rep["space"] else ""
        print(f"{name:<7} {err:<9} {s['recall_min']:<13.4f} {100 * s['background_fp']:.4f} %{mark}")
    print("cap     pixels  recall   background fp  nearest cap (Bhattacharyya distance)")
    for name, c in rep["caps"].items():
        print(
            f"{name:<7} {c['pixels']:<7} {c['recall']:<8.4f} {100 * c['background_fp']:.4f} %"
            f"       {c['nearest_cap']} ({c['bhattacharyya_nearest']:.1f})"
        )
    print(f"wrote {rep['out']} ([colors], space '{rep['space']}')")


def run(a: argparse.Namespace) -> int:
    from imageglove.calibrate.colors import calibrate_colors, with_colors
    from imageglove.camera import default_camera, load_camera
    from imageglove.glove import load_glove, save_glove

    glove = load_glove(a.glove)
    camera = load_camera(a.calibration) if a.calibration is not None else default_camera()
    from imageglove.io.outputs import atomic_output, refuse_overwriting_inputs, same_file

    for p in a.inputs:
        if not p.exists():
            raise InputError(f"{p}: no such video file, image folder or image")
    out: Path = a.out if a.out is not None else a.glove
    in_place = same_file(out, a.glove)  # the profile updated, its old version kept as .bak
    backup = a.glove.with_name(a.glove.name + ".bak")
    refuse_overwriting_inputs(
        [("--out", out), ("the backup", backup if in_place else None)],
        [*a.inputs, a.calibration] + ([] if in_place else [a.glove]),
    )
    cal = calibrate_colors(_frames(list(a.inputs), a.frames), camera, glove, max_frames=a.frames)
    if in_place:
        with atomic_output(backup, what="copy of the profile") as tmp:
            try:
                shutil.copyfile(a.glove, tmp)
            except OSError as exc:
                raise InputError(
                    f"{backup}: cannot keep a copy of the profile "
                    f"({exc.strerror}); pass --out to write elsewhere"
                ) from None
    with atomic_output(out, what="glove profile") as tmp:
        save_glove(with_colors(glove, cal.model), tmp)
    rep = _report(cal, out)
    if a.json:
        print(json.dumps(rep, indent=2))
    else:
        _print_text(rep)
    for w in cal.warnings:
        print(f"imageglove: warning: {w}", file=sys.stderr)
    return 0
