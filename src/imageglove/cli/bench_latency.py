"""``imageglove bench-latency``: arrival-to-output latency of every stream, all on at once."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from imageglove.cli.common import positive_float, positive_int


def register(sub: Any) -> None:
    from imageglove.pipeline import Method

    p = sub.add_parser(
        "bench-latency",
        help="latency from a frame's arrival to its pose leaving on each "
        "stream, every stream on (docs/benchmark.md)",
        description="Play a rendered recording as a live camera and track it with the pose "
        "file, OSC, VMC, the WebSocket and the live view all on, each read by a receiver on "
        "127.0.0.1; print each output's latency (median, p99) from the frame's arrival to "
        "its bytes leaving.",
    )
    p.add_argument(
        "--seconds", type=positive_float, default=10.0, help="how long to track (default 10)"
    )
    p.add_argument(
        "--fps", type=positive_float, default=30.0, help="the camera's frame rate (default 30)"
    )
    p.add_argument(
        "--recording-frames",
        type=positive_int,
        default=60,
        help="frames rendered and looped (default 60)",
    )
    p.add_argument("--method", choices=[m.value for m in Method], default=Method.FULL.value)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def run(a: argparse.Namespace) -> int:
    from imageglove.latency import LatencyConfig, format_report, report_json, run_latency_bench
    from imageglove.pipeline import Method

    config = LatencyConfig(
        seconds=a.seconds,
        fps=a.fps,
        recording_frames=a.recording_frames,
        seed=a.seed,
        method=Method(a.method),
    )
    report = run_latency_bench(
        config, progress=None if a.json else (lambda m: print(m, file=sys.stderr))
    )
    print(report_json(report) if a.json else format_report(report))
    return 0
