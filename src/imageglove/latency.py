"""The latency benchmark: from a frame's arrival to its pose leaving on each stream.

``imageglove bench-latency`` plays a rendered recording as if it were a camera (real time,
``io.realtime.ReplayCamera``), tracks it live with every output on — the pose file, OSC,
VMC, the WebSocket and the live view (its event stream and its MJPEG video) — each with a
real receiver on 127.0.0.1 reading as fast as it can (in a process of its own, as a real
receiver is), and reports per output the median
and 99th percentile of the time from the frame's arrival (when the grabber thread received
it from the camera) to the moment the output handed its bytes to the operating system.

What it does not include: the camera's own exposure, transfer and driver time before the
frame arrives, and the receiver's time after the bytes leave. On loopback the second is a
few tens of microseconds; the first depends on the camera (often 30–60 ms for a USB
webcam) and no software can see it.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import math
import multiprocessing
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import cv2
import numpy as np

from imageglove.camera import CameraModel, default_camera
from imageglove.glove import GloveProfile, default_glove
from imageglove.io.realtime import LatestFrameGrabber, ReplayCamera
from imageglove.live import run_live
from imageglove.pipeline import Method, Tracker, TrackerOptions
from imageglove.streams import SinkStats

if TYPE_CHECKING:
    from imageglove.bench import RenderedSequence

FORMAT_NAME = "imageglove-latency"
FORMAT_VERSION = 1


class ReceiverCounts(TypedDict, total=False):
    """What one output's receiver got: always ``received``; ``receiver_error`` when the
    receiver failed."""

    received: int
    receiver_error: str


class OutputSummary(ReceiverCounts):
    """One output in the report: what it sent and its latency (ms), then its receiver's
    counts (added once the receivers stop)."""

    sent: int
    dropped: int
    latency_ms_median: float | None
    latency_ms_p99: float | None
    latency_ms_max: float | None


class ReportConfig(TypedDict):
    """The run's settings as the report states them."""

    seconds: float
    fps: float
    motion: str
    recording_frames: int
    seed: int
    method: str
    threads: int
    camera: str


class SourceCounts(TypedDict):
    """The camera source's frames: captured, processed, dropped as stale, and its rate."""

    captured: int
    processed: int
    dropped: int
    capture_fps: float | None


class LatencyReport(TypedDict):
    """The latency bench's report (docs/benchmark.md, "Latency"), written as JSON."""

    format: str
    version: int
    config: ReportConfig
    source: SourceCounts
    processing_ms_median: float
    overlay_ms_median: float
    tracked_fps: float
    outputs: dict[str, OutputSummary]


@dataclass(frozen=True)
class LatencyConfig:
    """``seconds`` of live tracking at ``fps``; ``motion`` the rendered motion, looped
    (``recording_frames`` long); ``method`` the tracker's."""

    seconds: float = 10.0
    fps: float = 30.0
    motion: str = "free"
    recording_frames: int = 60
    seed: int = 0
    method: Method = Method.FULL


class _Receiver:
    """A thread reading one output as fast as it can, counting what it receives."""

    def __init__(
        self, name: str, target: Callable[[threading.Event, Callable[[], None]], None]
    ) -> None:
        self.name = name
        self.received = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(target,), daemon=True, name=f"latency-{name}"
        )
        self._thread.start()

    def _count(self) -> None:
        self.received += 1

    def _run(self, target: Callable[[threading.Event, Callable[[], None]], None]) -> None:
        try:
            target(self._stop, self._count)
        except Exception as exc:  # a receiver's failure is reported, not raised
            if not self._stop.is_set():
                self.error = f"{type(exc).__name__}: {exc}"

    def stop(self, close: Callable[[], None] | None = None) -> None:
        self._stop.set()
        if close is not None:
            with contextlib.suppress(OSError):
                close()
        self._thread.join(timeout=5.0)


def _udp_receiver(name: str) -> tuple[_Receiver, int, Callable[[], None]]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)

    def loop(stop: threading.Event, count: Callable[[], None]) -> None:
        while not stop.is_set():
            try:
                sock.recv(65536)
            except TimeoutError:
                continue
            count()

    rec = _Receiver(name, loop)
    return rec, sock.getsockname()[1], sock.close


def _ws_receiver(port: int) -> tuple[_Receiver, Callable[[], None]]:
    from websockets.sync.client import connect

    connected = threading.Event()

    def loop(stop: threading.Event, count: Callable[[], None]) -> None:
        with connect(f"ws://127.0.0.1:{port}/", open_timeout=5.0) as conn:
            connected.set()
            while not stop.is_set():
                try:
                    conn.recv(timeout=0.2)
                except TimeoutError:
                    continue
                count()

    rec = _Receiver("ws", loop)
    connected.wait(timeout=5.0)
    return rec, lambda: None


def _http_receiver(
    name: str, port: int, path: str, *, is_unit: Callable[[bytes], bool]
) -> tuple[_Receiver, Callable[[], None]]:
    """Reads a streaming HTTP response line by line; counts the lines ``is_unit`` marks
    (one per message received whole)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5.0)
    conn.request("GET", path)
    sock = conn.sock  # the response keeps reading it after the connection lets go of it
    resp = conn.getresponse()
    if sock is not None:
        sock.settimeout(None)  # quiet streams are normal; close() unblocks the read

    def loop(stop: threading.Event, count: Callable[[], None]) -> None:
        while not stop.is_set():
            line = resp.fp.readline()
            if not line:
                return
            if is_unit(line):
                count()

    def close() -> None:
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
        resp.close()
        conn.close()

    rec = _Receiver(name, loop)
    return rec, close


def _is_event(line: bytes) -> bool:
    return line.startswith(b"data:")


def _is_jpeg_end(line: bytes) -> bool:
    return line.endswith(b"\xff\xd9\r\n")  # a JPEG's EOI marker, then the part's CRLF


def _receivers_main(conn: Connection) -> None:
    """The receivers' process: UDP sockets for OSC and VMC, then (once the parent says
    where) a WebSocket client and the two HTTP streams; on "stop", every count back.

    A process of its own, as real receivers are: in the tracker's process their reading
    would compete with tracking for the interpreter lock and slow it.

    Ctrl-C reaches the whole process group; here it is ignored: the parent stops and
    ends this process (``_end``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    receivers: list[tuple[_Receiver, Callable[[], None]]] = []
    osc_rx, osc_port, osc_close = _udp_receiver("osc")
    vmc_rx, vmc_port, vmc_close = _udp_receiver("vmc")
    receivers += [(osc_rx, osc_close), (vmc_rx, vmc_close)]
    conn.send((osc_port, vmc_port))
    ws_port, view_port = conn.recv()
    receivers.append(_ws_receiver(ws_port))
    receivers.append(_http_receiver("view", view_port, "/events", is_unit=_is_event))
    receivers.append(_http_receiver("view-video", view_port, "/video.mjpg", is_unit=_is_jpeg_end))
    conn.send("connected")
    conn.recv()  # "stop"
    counts: dict[str, ReceiverCounts] = {}
    for rx, close in receivers:
        rx.stop(close)
        counts[rx.name] = {"received": rx.received}
        if rx.error:
            counts[rx.name]["receiver_error"] = rx.error
    conn.send(counts)
    conn.close()


def _end(child: Any, conn: Connection, interrupted: list[bool]) -> None:
    """Wait for the receivers' process (it ends after "stop"); end it if it hangs, or at
    once after Ctrl-C."""
    child.join(0.0 if any(interrupted) else 10.0)
    if child.is_alive():
        child.terminate()
        child.join(5.0)
    conn.close()


def _summary(stats: SinkStats) -> OutputSummary:
    lat = np.array(stats.latency_ms, dtype=np.float64)
    return {
        "sent": stats.sent,
        "dropped": stats.dropped,
        "latency_ms_median": round(float(np.median(lat)), 3) if lat.size else None,
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 3) if lat.size else None,
        "latency_ms_max": round(float(lat.max()), 3) if lat.size else None,
    }


def replay_setup(
    motion: str,
    recording_frames: int,
    seed: int,
    fps: float,
    method: Method,
    progress: Callable[[str], None] | None = None,
) -> tuple[CameraModel, GloveProfile, RenderedSequence, Tracker]:
    """What the live benchmarks (latency, soak) play and track: the default camera and
    glove, ``recording_frames`` rendered frames of ``motion`` at ``fps``, and a tracker for
    ``method``; OpenCV set to one thread, as the timed tracking runs."""
    from imageglove.bench import render_sequence

    camera, glove = default_camera(), default_glove()
    cv2.setNumThreads(1)
    if progress:
        progress(f"rendering {recording_frames} frames of '{motion}'")
    seq = render_sequence(motion, camera, glove, frames=recording_frames, seed=seed, fps=fps)
    tracker = Tracker(camera, glove, options=TrackerOptions(method=method))
    return camera, glove, seq, tracker


def run_latency_bench(
    config: LatencyConfig = LatencyConfig(), *, progress: Callable[[str], None] | None = None
) -> LatencyReport:
    """Track ``config.seconds`` of a recording played as a camera with every output on.

    Returns the report (docs/benchmark.md, "Latency"): per output ``sent``, ``dropped``,
    ``latency_ms_median``, ``latency_ms_p99``, ``latency_ms_max``, and what its receiver
    got; the source's captured, processed and dropped frames; processing and overlay
    times.
    """
    from imageglove.streams.files import PoseFileSink
    from imageglove.streams.osc import OscSink
    from imageglove.streams.vmc import VmcSink
    from imageglove.streams.websocket import WebSocketSink
    from imageglove.view.server import LiveView

    if not (math.isfinite(config.seconds) and config.seconds > 0):
        raise ValueError(f"seconds must be positive, got {config.seconds}")
    camera, glove, seq, tracker = replay_setup(
        config.motion, config.recording_frames, config.seed, config.fps, config.method, progress
    )
    frames = int(round(config.seconds * config.fps))
    ctx = multiprocessing.get_context("spawn")
    conn, child_conn = ctx.Pipe()
    child = ctx.Process(
        target=_receivers_main, args=(child_conn,), daemon=True, name="imageglove-latency-receivers"
    )
    # Ctrl-C goes to the whole process group: the child ignores it from its first
    # instruction (a disposition it inherits; Python then installs no handler of its own)
    # and this process ends it
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT)
    if main_thread:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        child.start()
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous or signal.default_int_handler)
    with (
        tempfile.TemporaryDirectory(prefix="imageglove-latency-") as tmp,
        contextlib.ExitStack() as stack,
    ):
        interrupted: list[bool] = []
        stack.callback(_end, child, conn, interrupted)

        def failed(exc_type: object, *_: object) -> bool:
            interrupted.append(exc_type is not None)  # then end the receivers at once
            return False

        stack.push(failed)
        if not conn.poll(30.0):
            raise RuntimeError("the receivers' process did not start")
        osc_port, vmc_port = conn.recv()
        sinks: list[Any] = []
        for sink in (
            OscSink("127.0.0.1", osc_port),
            VmcSink("127.0.0.1", vmc_port, glove=glove),
            WebSocketSink(0),
            LiveView(glove=glove, camera=camera, port=0),
            PoseFileSink(Path(tmp) / "poses.jsonl"),
        ):
            stack.callback(sink.close)
            sinks.append(sink)
        ws, view = sinks[2], sinks[3]
        conn.send((ws.port, view.port))
        if not conn.poll(30.0) or conn.recv() != "connected":
            raise RuntimeError("the receivers did not connect")
        cam = stack.enter_context(
            ReplayCamera.from_images(list(seq.images), fps=config.fps, loop=True)
        )
        grabber = stack.enter_context(LatestFrameGrabber(cam))
        if progress:
            progress(f"tracking {frames} frames live at {config.fps:g} fps with every output on")
        summary = run_live(
            grabber,
            tracker,
            sinks=sinks,
            camera=camera,
            glove=glove,
            draw_overlay=True,
            max_frames=frames,
        )
        if summary.stopped == "interrupted":
            raise KeyboardInterrupt  # run_live ends quietly at Ctrl-C; the bench stops
        source = grabber.stats()  # now: the camera goes on capturing while we wait
        time.sleep(0.3)  # the last frames reach the receivers
        outputs: dict[str, OutputSummary] = {
            "file": _summary(sinks[4].stats),
            "osc": _summary(sinks[0].stats),
            "vmc": _summary(sinks[1].stats),
            "ws": _summary(ws.stats),
            "view": _summary(view.stats),
            "view-video": _summary(view.video_stats),
        }
        conn.send("stop")
        counts: dict[str, ReceiverCounts] = conn.recv() if conn.poll(30.0) else {}
        for name, got in counts.items():
            if name in outputs:  # in the receiver's order: received, then any error
                if "received" in got:
                    outputs[name]["received"] = got["received"]
                if "receiver_error" in got:
                    outputs[name]["receiver_error"] = got["receiver_error"]
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": {
            "seconds": config.seconds,
            "fps": config.fps,
            "motion": config.motion,
            "recording_frames": config.recording_frames,
            "seed": config.seed,
            "method": config.method.value,
            "threads": 1,
            "camera": f"{camera.width}x{camera.height}",
        },
        "source": {
            "captured": source.captured,
            "processed": source.delivered,
            "dropped": source.dropped,
            "capture_fps": round(source.capture_fps, 2)
            if math.isfinite(source.capture_fps)
            else None,
        },
        "processing_ms_median": round(summary.processing_ms_median, 3),
        "overlay_ms_median": round(summary.overlay_ms_median, 3),
        "tracked_fps": round(summary.fps, 2),
        "outputs": outputs,
    }


def format_report(report: LatencyReport) -> str:
    """The report as a table."""
    src = report["source"]
    lines = [
        f"latency: {report['config']['seconds']:g} s of '{report['config']['motion']}' "
        f"played as a {report['config']['camera']} camera at {report['config']['fps']:g} "
        f"fps, every output on",
        f"source: {src['captured']} frames captured, {src['processed']} processed, "
        f"{src['dropped']} dropped as stale; processing {report['processing_ms_median']:.2f}"
        f" ms, overlay {report['overlay_ms_median']:.2f} ms (medians)",
        "",
        "| output | sent | dropped | received | median ms | p99 ms | max ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, o in report["outputs"].items():

        def ms(v: float | None) -> str:
            return "—" if v is None else f"{v:.2f}"

        lines.append(
            f"| {name} | {o['sent']} | {o['dropped']} | {o.get('received', '—')} | "
            f"{ms(o['latency_ms_median'])} | {ms(o['latency_ms_p99'])} | "
            f"{ms(o['latency_ms_max'])} |"
        )
    lines.append("")
    lines.append(
        "latency = a frame's arrival from the camera to its bytes handed to the OS "
        "(docs/benchmark.md, 'Latency')"
    )
    return "\n".join(lines)


def report_json(report: LatencyReport) -> str:
    return json.dumps(report, indent=2)
