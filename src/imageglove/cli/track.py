"""``imageglove track``: a camera, or a recording, to a pose per frame and live streams."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from imageglove.cli.common import (
    add_calibration_arg,
    camera_device,
    method_choices,
    port_number,
    positive_float,
    positive_int,
)
from imageglove.errors import InputError
from imageglove.streams.access import MAX_CLIENTS

#: ``--vmc`` with no address: VSeeFace's (and most VMC receivers') default.
VMC_DEFAULT = "127.0.0.1:39539"
#: ``--view`` with no port.
VIEW_DEFAULT_PORT = 8000


def register(sub: Any) -> None:
    p = sub.add_parser(
        "track",
        help="track a camera, a video file or a folder of images",
        description="Track the gloved hand: each frame's palm pose and joint angles go to "
        "the pose stream (--out) and to any live streams. A camera (--camera) or a "
        "recording played as one (--realtime) is tracked live: only the newest frame is "
        "processed, stale ones are dropped and counted. Stop a live run with Ctrl-C.",
    )
    p.add_argument("input", type=Path, nargs="?", help="video file or image folder")
    p.add_argument(
        "--camera",
        type=camera_device,
        metavar="N|DEVICE",
        help="track this live camera (index such as 0, or a device such as "
        "/dev/video0) instead of INPUT",
    )
    add_calibration_arg(p, live_camera=True)
    p.add_argument(
        "--glove", type=Path, help="glove profile TOML (default: a right hand of 185 mm)"
    )
    p.add_argument("--method", choices=method_choices(), default=method_choices()[-1])
    f = p.add_argument_group("files")
    f.add_argument("--out", type=Path, help="pose stream (JSON Lines), written frame by frame")
    f.add_argument("--video", type=Path, help="also write an annotated video here")
    s = p.add_argument_group("source")
    s.add_argument(
        "--fps",
        type=positive_float,
        default=None,
        help="camera: the frame rate to ask for; image folder: its frame rate (default 30)",
    )
    s.add_argument("--width", type=positive_int, help="camera: the width to ask for")
    s.add_argument("--height", type=positive_int, help="camera: the height to ask for")
    s.add_argument(
        "--mjpg",
        action="store_true",
        help="camera: ask for MJPG (most USB webcams give their full frame rate only in MJPG)",
    )
    s.add_argument(
        "--reconnect",
        action="store_true",
        help="camera: when it stops sending frames, wait for it and go on "
        "(default: end the run, keeping everything written)",
    )
    s.add_argument(
        "--realtime",
        action="store_true",
        help="INPUT: play it as if it were a camera, in real time, dropping "
        "the frames tracking has no time for",
    )
    s.add_argument("--frames", type=positive_int, metavar="N", help="stop after N frames")
    o = p.add_argument_group("live streams (docs/streams.md, docs/live-view.md)")
    o.add_argument("--osc", metavar="HOST:PORT", help="send OSC bundles here")
    o.add_argument(
        "--vmc",
        metavar="HOST:PORT",
        nargs="?",
        const=VMC_DEFAULT,
        help=f"send the VMC protocol (avatar fingers) here (default {VMC_DEFAULT})",
    )
    o.add_argument(
        "--ws",
        type=port_number,
        metavar="PORT",
        help="serve a WebSocket on this port: one pose-stream JSON per frame",
    )
    o.add_argument(
        "--view",
        type=port_number,
        metavar="PORT",
        nargs="?",
        const=VIEW_DEFAULT_PORT,
        help=f"serve the live view web page on this port (default {VIEW_DEFAULT_PORT})",
    )
    o.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the WebSocket and the live view listen on (default "
        "127.0.0.1: this computer only; 0.0.0.0 opens them to the network)",
    )
    o.add_argument(
        "--max-clients",
        type=positive_int,
        default=MAX_CLIENTS,
        metavar="N",
        help=f"most connections the WebSocket and the live view each serve at once "
        f"(default {MAX_CLIENTS})",
    )
    o.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="a web page origin that may read the WebSocket besides its own, e.g. "
        "http://localhost:3000, or null for a page opened from a file (repeatable; "
        "docs/streams.md)",
    )
    p.set_defaults(handler=run)


def _check(a: argparse.Namespace) -> None:
    live = a.camera is not None
    if live and a.input is not None:
        raise InputError("give either INPUT or --camera N, not both")
    if not live and a.input is None:
        raise InputError(
            "give a video file or image folder (INPUT), or --camera N for a live camera"
        )
    if not any((a.out, a.video, a.osc, a.vmc)) and a.ws is None and a.view is None:
        raise InputError(
            "nothing to write: give --out poses.jsonl, and/or a live stream "
            "(--view, --osc, --vmc, --ws)"
        )
    if not live:
        for flag, value in (
            ("--width", a.width),
            ("--height", a.height),
            ("--mjpg", a.mjpg or None),
            ("--reconnect", a.reconnect or None),
        ):
            if value is not None:
                raise InputError(f"{flag} applies to a live camera (--camera N) only")
    elif a.realtime:
        raise InputError("--realtime plays INPUT as a camera; a live camera is real time already")
    if not live and not a.input.exists():
        raise InputError(f"{a.input}: no such video file or image folder")
    from imageglove.io.outputs import refuse_overwriting_inputs

    refuse_overwriting_inputs(
        [("--out", a.out), ("--video", a.video)], [a.input, a.calibration, a.glove]
    )


@contextlib.contextmanager
def open_frames(
    a: argparse.Namespace, damaged: list[int] | None = None
) -> Iterator[tuple[Any, str, Any]]:
    """(frames, a one-line description, the grabber or None) for the parsed arguments;
    the numbers of a video's frames that cannot be decoded go to ``damaged``."""
    from imageglove.io.sources import iter_frames

    if a.camera is None and not a.realtime:
        yield iter_frames(a.input, fps=a.fps or 30.0, damaged=damaged), str(a.input), None
        return
    from imageglove.io.realtime import Camera, LatestFrameGrabber, ReplayCamera

    with contextlib.ExitStack() as stack:
        cam: Camera
        if a.camera is not None:
            from imageglove.io.webcam import WebcamRequest, open_webcam

            webcam = stack.enter_context(
                open_webcam(
                    WebcamRequest(
                        device=a.camera, width=a.width, height=a.height, fps=a.fps, mjpg=a.mjpg
                    )
                )
            )
            cam, description = webcam, webcam.describe()
        else:
            cam = stack.enter_context(ReplayCamera(a.input, fps=a.fps or 30.0))
            description = f"{a.input} played as a camera"
        # entered last, so closed first: the thread stops before the camera is released
        grabber = stack.enter_context(LatestFrameGrabber(cam, reconnect=a.reconnect))
        yield grabber, description, grabber


def _sinks(
    a: argparse.Namespace, camera: Any, glove: Any, stack: contextlib.ExitStack, *, files: bool
) -> list[Any]:
    """Open the streams (``files=False``) or the files (``files=True``) the arguments ask
    for; each is closed by ``stack``."""
    from imageglove.streams.files import closer

    sinks: list[Any] = []

    def opened(sink: Any) -> Any:
        stack.push(closer(sink))
        sinks.append(sink)
        return sink

    if files:
        if a.out:
            from imageglove.streams.files import PoseFileSink

            opened(PoseFileSink(a.out))
        if a.video:
            from imageglove.streams.files import VideoFileSink

            opened(VideoFileSink(a.video, fps=a.fps or 30.0))
        return sinks
    if a.osc:
        from imageglove.streams.osc import OscSink, parse_host_port

        opened(OscSink(*parse_host_port(a.osc, flag="--osc")))
    if a.vmc:
        from imageglove.streams.osc import parse_host_port
        from imageglove.streams.vmc import VMC_PORT, VmcSink

        host, port = parse_host_port(a.vmc, flag="--vmc", default_port=VMC_PORT)
        opened(VmcSink(host, port, glove=glove))
    if a.ws is not None:
        from imageglove.streams.websocket import WebSocketSink

        ws = opened(
            WebSocketSink(
                a.ws, host=a.host, max_clients=a.max_clients, allow_origins=a.allow_origin
            )
        )
        print(f"websocket: ws://{a.host}:{ws.port}/", file=sys.stderr)
    if a.view is not None:
        from imageglove.view.server import LiveView

        view = opened(
            LiveView(
                glove=glove,
                camera=camera,
                host=a.host,
                port=a.view,
                port_option="--view PORT",
                max_clients=a.max_clients,
            )
        )
        print(f"live view: {view.url}", file=sys.stderr)
    _warn_exposure(a.host, sinks)
    return sinks


def _camera(a: argparse.Namespace) -> Any:
    """The camera model: the calibration (or an uncalibrated webcam) for a recording's
    frame size, decided as ``doctor`` decides it (``camera_for_frames``)."""
    from imageglove.camera import camera_for_frames, default_camera, load_camera
    from imageglove.io.sources import first_frame_size

    camera = load_camera(a.calibration) if a.calibration else None
    if a.camera is not None:  # a live camera: its frames must have the calibration's size
        return camera if camera is not None else default_camera()
    width, height = first_frame_size(a.input, fps=a.fps or 30.0)
    if camera is None:
        return default_camera(width, height)
    camera, note = camera_for_frames(camera, width, height, source=str(a.calibration))
    if note:
        print(note, file=sys.stderr)
    return camera


def _warn_exposure(host: str, sinks: list[Any]) -> None:
    """One line when the WebSocket or the view listens beyond this computer."""
    from imageglove.streams.access import exposure_warning
    from imageglove.streams.websocket import WebSocketSink
    from imageglove.view.server import LiveView

    services = {}
    for sink in sinks:
        if isinstance(sink, WebSocketSink):
            services["WebSocket"] = sink.port
        elif isinstance(sink, LiveView):
            services["live view"] = sink.port
    line = exposure_warning(host, services)
    if line:
        print(line, file=sys.stderr)


def run(a: argparse.Namespace) -> int:
    import cv2

    from imageglove.glove import default_glove, load_glove
    from imageglove.live import run_live
    from imageglove.pipeline import Tracker, TrackerOptions

    _check(a)
    camera = _camera(a)
    glove = load_glove(a.glove) if a.glove else default_glove()
    tracker = Tracker(camera, glove, options=TrackerOptions(method=a.method))
    cv2.setNumThreads(1)  # tracking is timed and tuned on one core
    # Streams first (servers take a moment to start, and a live camera's frames would go
    # stale meanwhile), then the source, then the files: a port in use or a missing camera
    # must not truncate an existing pose stream.
    damaged: list[int] = []
    with contextlib.ExitStack() as streams:
        sinks = _sinks(a, camera, glove, streams, files=False)
        with (
            open_frames(a, damaged) as (frames, description, grabber),
            contextlib.ExitStack() as files,
        ):
            sinks += _sinks(a, camera, glove, files, files=True)
            if grabber is not None:
                print(f"tracking {description}; Ctrl-C stops", file=sys.stderr)
            summary = run_live(
                frames,
                tracker,
                sinks=sinks,
                camera=camera,
                glove=glove,
                draw_overlay=bool(a.video) or a.view is not None,
                max_frames=a.frames,
            )
            if damaged:
                # a failed run: the annotated video is discarded, the pose stream keeps
                # the frames that were read (it is streamed)
                from imageglove.io.sources import damage_message

                total = summary.frames + len(damaged) if summary.stopped == "end of input" else 0
                kept = f"; --out holds the {summary.frames} frames read" if a.out else ""
                raise InputError(damage_message(a.input, damaged, total) + kept)
            source = None if grabber is None else grabber.stats()
            ended = None if grabber is None else grabber.ended_reason
            if a.realtime and ended and " failed after " in ended:
                # the recording could not be read to its end (a damaged video): the
                # grabber says so instead of raising; a failed run all the same
                raise InputError(ended)
    lines = [
        f"tracked {summary.frames} frames from {description} "
        f"({summary.processing_ms_median:.1f} ms each, median)"
    ]
    if source is not None:
        lines.append(f"  source: {source.describe()}")
    for sink in sinks:
        st = sink.stats
        line = f"  {st.name}: {st.sent} sent, {st.dropped} dropped"
        if st.dropped and st.name.startswith(("osc", "vmc")):
            line += " (a receiver absent or too slow: UDP never waits for it)"
        lines.append(line)
    print("\n".join(lines))
    if ended and summary.stopped == "end of input" and a.camera is not None:
        # the camera went away: everything up to its last frame is written, but the run
        # did not end the way the user asked
        print(f"imageglove: {ended}", file=sys.stderr)
        return 1
    return 0
