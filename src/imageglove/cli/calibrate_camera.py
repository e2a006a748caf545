"""``imageglove calibrate camera``: camera intrinsics from photos of the calibration board."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from imageglove.calibrate.board import BOARD_FORMS, CalibrationBoard, default_board, parse_board
from imageglove.calibrate.camera import (
    CalibFlag,
    CameraCalibration,
    ViewCriteria,
    calibrate_images,
    calibrate_views,
    collect_views,
    image_files,
    iter_image_files,
    write_camera_file,
)
from imageglove.camera import CAMERA_FILE_FORMATS
from imageglove.cli.common import (
    camera_device,
    check_camera_file,
    nonneg_float,
    positive_float,
    positive_int,
)
from imageglove.errors import InputError

#: Live capture defaults: views to keep, and the most time to spend collecting them.
LIVE_VIEWS = 15
LIVE_TIME_LIMIT_S = 120.0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "camera",
        help="camera intrinsics from photos of the calibration board",
        description="Calibrate the camera from photos (or live frames) of the printed board "
        "and write an OpenCV camera file for 'imageglove track --calibration'.",
    )
    p.add_argument(
        "images",
        nargs="*",
        type=Path,
        metavar="IMAGES",
        help="photos of the board, or folders of them",
    )
    p.add_argument(
        "--camera",
        type=camera_device,
        metavar="N|DEVICE",
        dest="camera_index",
        help="capture views live from this camera (index or device path) instead of IMAGES",
    )
    p.add_argument(
        "--board",
        default=None,
        metavar="SPEC",
        help=f"the printed board: {BOARD_FORMS} (default: the kit's board, "
        f"{default_board().spec()})",
    )
    p.add_argument("--out", type=Path, required=True, help="camera file to write (YAML)")
    p.add_argument(
        "--format",
        choices=CAMERA_FILE_FORMATS,
        default="opencv",
        help="camera file layout: OpenCV FileStorage YAML (default) or ROS camera_info YAML",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--views",
        type=positive_int,
        default=None,
        help=f"live: views to collect (default {LIVE_VIEWS})",
    )
    p.add_argument(
        "--time-limit",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help=f"live: stop collecting after this long (default {LIVE_TIME_LIMIT_S:g})",
    )
    p.add_argument(
        "--flag",
        action="append",
        default=[],
        metavar="NAME",
        choices=[f.value for f in CalibFlag],
        help="calibrateCamera option, repeatable: "
        + ", ".join(f.value for f in CalibFlag)
        + " (default: none)",
    )
    d = ViewCriteria()
    p.add_argument(
        "--max-edge-px",
        type=positive_float,
        default=d.max_edge_px,
        help=f"reject views whose edges are wider (blurred); default {d.max_edge_px:g}",
    )
    p.add_argument(
        "--duplicate-px",
        type=nonneg_float,
        default=d.duplicate_px,
        help=f"reject views within this RMS corner shift of a kept one; default {d.duplicate_px:g}",
    )
    p.add_argument(
        "--min-views",
        type=positive_int,
        default=d.min_views,
        help=f"fewest usable views to calibrate from; default {d.min_views}",
    )
    p.add_argument(
        "--drop-outliers",
        action="store_true",
        help="calibrate again without views whose error stands out",
    )
    p.set_defaults(handler=run)


def run(a: argparse.Namespace) -> int:
    board: CalibrationBoard = default_board() if a.board is None else parse_board(a.board)
    criteria = ViewCriteria(
        max_edge_px=a.max_edge_px, duplicate_px=a.duplicate_px, min_views=a.min_views
    )
    flags = [CalibFlag(f) for f in a.flag]
    live = a.camera_index is not None
    if live and a.images:
        raise InputError("give either IMAGES or --camera N, not both")
    if not live and not a.images:
        raise InputError("give photos of the board (IMAGES...) or --camera N for live capture")
    if not live and (a.views is not None or a.time_limit is not None):
        raise InputError("--views and --time-limit apply to live capture (--camera N) only")
    from imageglove.io.outputs import atomic_output, refuse_overwriting_inputs

    refuse_overwriting_inputs([("--out", a.out)], list(a.images))
    if live:
        result = _calibrate_live(
            a.camera_index,
            board,
            criteria,
            flags,
            views=a.views or LIVE_VIEWS,
            time_limit_s=a.time_limit or LIVE_TIME_LIMIT_S,
            drop_outliers=a.drop_outliers,
            quiet=a.json,
        )
    else:
        files = image_files(a.images)
        result = calibrate_images(
            iter_image_files(files),
            board,
            flags=flags,
            criteria=criteria,
            drop_outliers=a.drop_outliers,
        )
    with atomic_output(a.out, what="camera file") as tmp:
        write_camera_file(result, tmp, format=a.format)
        check_camera_file(tmp, result.camera)  # FileStorage reports no full disk
    if a.json:
        print(json.dumps(report_dict(result, a.out), indent=2))
    else:
        print(format_report(result, a.out))
    return 0


# --------------------------------------------------------------------------- live capture


def camera_frames(index: int | str, *, time_limit_s: float) -> Iterator[tuple[str, np.ndarray]]:
    """Grey frames from camera ``index`` until ``time_limit_s`` has passed.

    Raises
    ------
    InputError
        The camera cannot be opened or stops delivering frames.
    """
    import cv2

    from imageglove.io.webcam import capture_target

    # OpenCV logs its own lines when a device is absent; the error below says it in one.
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        target, api = capture_target(index)
        cap = cv2.VideoCapture(target, api)
    finally:
        cv2.utils.logging.setLogLevel(level)
    try:
        if not cap.isOpened():
            raise InputError(
                f"camera {index} could not be opened; check it is connected and "
                "not in use, or calibrate from photos (IMAGES...)"
            )
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < time_limit_s:
            ok, frame = cap.read()
            if not ok or frame is None:
                raise InputError(f"camera {index} stopped delivering frames after {k}")
            gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            yield f"frame {k}", gray
            k += 1
    finally:
        cap.release()


def _calibrate_live(
    index: int | str,
    board: CalibrationBoard,
    criteria: ViewCriteria,
    flags: list[CalibFlag],
    *,
    views: int,
    time_limit_s: float,
    drop_outliers: bool,
    quiet: bool,
) -> CameraCalibration:
    sizes: list[tuple[int, int]] = []

    def frames() -> Iterator[tuple[str, np.ndarray]]:
        for label, gray in camera_frames(index, time_limit_s=time_limit_s):
            if not sizes:
                sizes.append((gray.shape[1], gray.shape[0]))
                if not quiet:
                    print(
                        f"show the board ({board.describe()}) to camera {index}: hold it "
                        "still in different places and tilts",
                        file=sys.stderr,
                    )
            yield label, gray

    def on_view(view: Any, n: int) -> None:
        if not quiet:
            print(
                f"kept view {n}/{views} ({view.name}, {len(view.detection.ids)} corners); "
                "move or tilt the board",
                file=sys.stderr,
            )

    kept = collect_views(frames(), board, views=views, criteria=criteria, on_view=on_view)
    if not sizes:
        raise InputError(f"camera {index} delivered no frames")
    if len(kept) < views and not quiet:
        print(f"time limit reached with {len(kept)} of {views} views", file=sys.stderr)
    return calibrate_views(
        kept, board, sizes[0], flags=flags, criteria=criteria, drop_outliers=drop_outliers
    )


# --------------------------------------------------------------------------- report


class ViewReport(TypedDict):
    """One used view: its board corners found, its reprojection error and edge width
    (pixels), and whether it was dropped as an outlier."""

    name: str
    corners: int
    error_px: float
    edge_width_px: float
    outlier: bool


class RejectedReport(TypedDict):
    name: str
    reason: str


class CoverageReport(TypedDict):
    """How much of the image the board's views covered, and which zones they missed."""

    fraction: float
    verdict: str
    missing_zones: list[str]
    message: str


class _ReportOut(TypedDict, total=False):
    out: str  # the camera file written, when there is one


class CameraReport(_ReportOut):
    """``imageglove calibrate-camera --json`` (pixels; distortion in OpenCV's order)."""

    board: str
    board_spec: str
    image_size: list[int]
    rms_px: float
    camera_matrix: list[list[float]]
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_coefficients: list[float]
    std_intrinsics: list[float]
    flags: list[str]
    views: list[ViewReport]
    rejected: list[RejectedReport]
    coverage: CoverageReport


def report_dict(r: CameraCalibration, out: Path | None = None) -> CameraReport:
    """The report as JSON-ready data (pixels; distortion in OpenCV's order)."""
    cam = r.camera
    d: CameraReport = {
        "board": r.board.describe(),
        "board_spec": r.board.spec(),
        "image_size": [cam.width, cam.height],
        "rms_px": r.rms_px,
        "camera_matrix": cam.camera_matrix.tolist(),
        "fx": cam.fx,
        "fy": cam.fy,
        "cx": cam.cx,
        "cy": cam.cy,
        "distortion_coefficients": cam.dist_coeffs.tolist(),
        "std_intrinsics": r.std_intrinsics.tolist(),
        "flags": [f.value for f in r.flags],
        "views": [
            {
                "name": v.name,
                "corners": v.corners,
                "error_px": v.error_px,
                "edge_width_px": v.edge_width_px,
                "outlier": v.outlier,
            }
            for v in r.views
        ],
        "rejected": [{"name": x.name, "reason": x.reason} for x in r.rejected],
        "coverage": {
            "fraction": r.coverage.fraction,
            "verdict": r.coverage.verdict,
            "missing_zones": list(r.coverage.missing_zones),
            "message": r.coverage.message,
        },
    }
    if out is not None:
        d["out"] = str(out)
    return d


def format_report(r: CameraCalibration, out: Path | None = None) -> str:
    cam = r.camera
    total = len(r.views) + len(r.rejected)
    width = max([len(v.name) for v in r.views] + [4])
    lines = [
        f"board: {r.board.describe()}",
        f"views: {len(r.views)} used, {len(r.rejected)} rejected (of {total})",
        f"  {'view':<{width}}  corners  error px  edges px",
    ]
    for v in r.views:
        mark = "  <- outlier: retake or --drop-outliers" if v.outlier else ""
        lines.append(
            f"  {v.name:<{width}}  {v.corners:7d}  {v.error_px:8.3f}  {v.edge_width_px:8.1f}{mark}"
        )
    if r.rejected:
        lines.append("rejected:")
        lines += [f"  {x.name}: {x.reason}" for x in r.rejected]
    lines.append(f"RMS reprojection error: {r.rms_px:.3f} px")
    lines.append(r.coverage.message)
    std = r.std_intrinsics

    def pm(i: int) -> str:
        return f" ± {std[i]:.2f}" if len(std) >= 4 else ""

    lines.append(
        f"camera {cam.width}x{cam.height}: fx {cam.fx:.2f}{pm(0)}, fy {cam.fy:.2f}"
        f"{pm(1)}, cx {cam.cx:.2f}{pm(2)}, cy {cam.cy:.2f}{pm(3)} px"
    )
    names = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"][: len(cam.dist_coeffs)]
    lines.append(
        "distortion: "
        + ", ".join(f"{n} {c:.5f}" for n, c in zip(names, cam.dist_coeffs, strict=True))
    )
    if r.flags:
        lines.append("flags: " + ", ".join(f.value for f in r.flags))
    if out is not None:
        lines.append(f"wrote {out} (use it with: imageglove track --calibration {out})")
    return "\n".join(lines)
