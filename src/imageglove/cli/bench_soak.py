"""``imageglove bench-soak``: memory and file descriptors over a long live run."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from imageglove.cli.common import positive_float, positive_int


def register(sub: Any) -> None:
    from imageglove.pipeline import Method

    p = sub.add_parser(
        "bench-soak",
        help="resident memory and open files over a long live run with the view and the "
        "WebSocket read (docs/benchmark.md, 'Soak')",
        description="Play a rendered recording as a live camera and track it for minutes "
        "with --view and --ws on, read by receivers on 127.0.0.1 (three steady ones and a "
        "visitor that comes and goes); print the process's RSS, open file descriptors and "
        "threads at every interval and the RSS slope in MB per minute.",
    )
    length = p.add_mutually_exclusive_group()
    length.add_argument(
        "--minutes", type=positive_float, default=None, help="how long to track (default 10)"
    )
    length.add_argument("--seconds", type=positive_float, default=None, help="the same, in s")
    p.add_argument(
        "--interval",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help="seconds between samples (default 60, or a tenth of a run under 10 minutes)",
    )
    p.add_argument(
        "--fps", type=positive_float, default=30.0, help="the camera's frame rate (default 30)"
    )
    p.add_argument(
        "--churn",
        type=positive_float,
        default=2.0,
        metavar="SECONDS",
        help="a short-lived visitor connects to every service this often (default 2)",
    )
    p.add_argument(
        "--recording-frames",
        type=positive_int,
        default=60,
        help="frames rendered and looped (default 60)",
    )
    p.add_argument("--method", choices=[m.value for m in Method], default=Method.FULL.value)
    p.add_argument(
        "--tracemalloc",
        type=positive_int,
        metavar="N",
        default=0,
        help="trace Python allocations and list the N sites that grew most (slower: for "
        "finding a leak, not for the figure)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    p.set_defaults(handler=run)


def run(a: argparse.Namespace) -> int:
    from imageglove.pipeline import Method
    from imageglove.soak import (
        SoakConfig,
        format_header,
        format_sample,
        format_summary,
        report_json,
        run_soak,
    )

    seconds = a.seconds if a.seconds is not None else 60.0 * (a.minutes or 10.0)
    interval = a.interval if a.interval is not None else min(60.0, seconds / 10.0)
    config = SoakConfig(
        seconds=seconds,
        interval_s=interval,
        fps=a.fps,
        churn_s=a.churn,
        recording_frames=a.recording_frames,
        method=Method(a.method),
        tracemalloc_top=a.tracemalloc,
    )
    if not a.json:
        print(format_header(config), flush=True)
    report = run_soak(
        config,
        on_sample=None if a.json else (lambda s: print(format_sample(s), flush=True)),
        progress=None if a.json else (lambda m: print(m, file=sys.stderr, flush=True)),
    )
    print(report_json(report) if a.json else format_summary(report))
    return 0
