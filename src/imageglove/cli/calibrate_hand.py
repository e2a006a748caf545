"""``imageglove calibrate hand``: fit link lengths, digit bases and couplings to a recording."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from imageglove.cli.common import add_calibration_arg, positive_float


def register(sub: Any) -> None:
    p = sub.add_parser(
        "hand",
        help="fit link lengths, digit bases and couplings to a recording "
        "of the calibration motion (docs/calibration-hand.md)",
    )
    p.add_argument("recording", type=Path, help="video file or image folder")
    p.add_argument("--glove", type=Path, required=True, help="the start profile (TOML)")
    add_calibration_arg(p)
    p.add_argument("--out", type=Path, required=True, help="the fitted profile (TOML)")
    p.add_argument(
        "--fps",
        type=positive_float,
        default=30.0,
        help="frame rate of an image folder (for timestamps)",
    )
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(handler=run)


def run(a: argparse.Namespace) -> int:
    from imageglove.calibrate.hand import calibrate_hand, observe
    from imageglove.camera import default_camera, load_camera
    from imageglove.glove import load_glove, save_glove
    from imageglove.io.outputs import atomic_output, refuse_overwriting_inputs
    from imageglove.io.sources import iter_frames

    # --out may be the --glove profile itself (it is read first, then replaced whole)
    refuse_overwriting_inputs([("--out", a.out)], [a.recording, a.calibration])
    camera = load_camera(a.calibration) if a.calibration else default_camera()
    glove = load_glove(a.glove)
    obs = observe(iter_frames(a.recording, fps=a.fps), camera, glove, where=str(a.recording))
    result = calibrate_hand(obs, camera, glove)
    with atomic_output(a.out, what="glove profile") as tmp:
        save_glove(result.glove, tmp)
    report = result.report()
    report["recording"] = str(a.recording)
    report["out"] = str(a.out)
    report["frames_read"] = obs.frames_read
    report["marker_frames"] = obs.marker_frames
    if a.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"{a.recording}: {obs.frames_read} frames, marker in {obs.marker_frames}, "
        f"{result.holds} held stretches used; size {result.scale:.3f} x the start profile"
    )
    print(
        f"fit: {result.rms_px:.2f} px RMS, {result.iterations} evaluations, "
        f"condition {result.condition:.3g}"
    )
    print(f"{'digit':<7} {'rms px':>6}  {'L1 L2 L3 mm (start)':<34} {'total mm':>14}")
    for d in result.digits:
        lengths = " ".join(f"{v:5.1f}" for v in d.lengths_mm)
        start = " ".join(f"{v:.1f}" for v in d.start[3:6])
        print(
            f"{d.name:<7} {d.rms_px:6.2f}  {lengths} ({start}){'':<3} "
            f"{d.total_mm:6.1f} ± {d.total_std_mm:.1f}"
        )
    for note in result.notes:
        print(f"note: {note}")
    print(f"wrote {a.out} (hand length {result.glove.hand_length_mm:.1f} mm)")
    return 0
