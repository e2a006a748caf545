"""The soak benchmark: does a long live run hold its memory and its file descriptors?

``imageglove bench-soak`` plays a rendered recording as a 30 fps camera
(``io.realtime.ReplayCamera``, looping) and tracks it live for minutes with the live view
and the WebSocket on, as ``imageglove track --camera 0 --view --ws PORT`` would. A process
of its own reads them the way receivers do: one WebSocket client, one browser's event
stream and one MJPEG stream read all the time, and every ``churn_s`` a short-lived visitor
connects to each (a WebSocket, ``/events``, the page and ``/config.json``), takes a frame
and leaves, and a foreign page's WebSocket is refused. Every ``interval_s`` the tracking
process's resident memory (RSS), open file descriptors and threads are sampled; the report
ends with the least-squares slope of RSS in MB per minute over the samples after the
first (the first interval holds the one-off warm-up: caches, JIT-like first calls, buffers).

Linux only: RSS and descriptors are read from ``/proc/self``.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import math
import multiprocessing
import os
import socket
import threading
import time
import tracemalloc
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection
from typing import Any, TypedDict

import numpy as np

from imageglove.errors import InputError
from imageglove.io.realtime import LatestFrameGrabber, ReplayCamera
from imageglove.io.sources import Frame
from imageglove.latency import replay_setup
from imageglove.live import run_live
from imageglove.pipeline import Method

FORMAT_NAME = "imageglove-soak"
FORMAT_VERSION = 1

#: Seconds a receiver waits on a socket before it takes the run to be broken.
CLIENT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class SoakConfig:
    """``seconds`` of live tracking at ``fps`` of ``motion`` (``recording_frames`` rendered,
    looped), sampled every ``interval_s``; a short-lived visitor every ``churn_s``;
    ``tracemalloc_top`` > 0 traces Python allocations and reports the sites that grew most
    (slower: a diagnosis, not a measurement)."""

    seconds: float = 600.0
    interval_s: float = 60.0
    fps: float = 30.0
    motion: str = "free"
    recording_frames: int = 60
    seed: int = 0
    method: Method = Method.FULL
    churn_s: float = 2.0
    tracemalloc_top: int = 0


@dataclass(frozen=True)
class SoakSample:
    """One look at the tracking process: ``elapsed_s`` since tracking began, ``rss_mb``
    resident memory (MiB), ``fds`` open file descriptors, ``threads``, ``frames`` tracked."""

    elapsed_s: float
    rss_mb: float
    fds: int
    threads: int
    frames: int


@dataclass
class SoakReport:
    """The run: its config, the samples, the RSS slope (MiB per minute, least squares over
    the samples after the first; NaN with fewer than two), what the receivers got, and
    the growth sites when traced."""

    config: SoakConfig
    samples: list[SoakSample] = field(default_factory=list)
    rss_slope_mb_per_min: float = math.nan
    received: dict[str, int] = field(default_factory=dict)
    refused_foreign: int = 0
    growth: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- measuring


def process_rss_mb() -> float:
    """This process's resident memory, MiB (``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        resident_pages = int(f.read().split()[1])
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def open_fds() -> int:
    """How many file descriptors this process has open (``/proc/self/fd``)."""
    return len(os.listdir("/proc/self/fd")) - 1  # less the one listdir itself opened


def slope_per_minute(elapsed_s: np.ndarray, values: np.ndarray) -> float:
    """Least-squares slope of ``values`` against time, per minute; NaN for fewer than two
    points."""
    t = np.asarray(elapsed_s, dtype=np.float64) / 60.0
    v = np.asarray(values, dtype=np.float64)
    if t.size < 2 or np.ptp(t) == 0:
        return math.nan
    return float(np.polyfit(t, v, 1)[0])


# --------------------------------------------------------------------------- the receivers


def _read_stream(
    port: int,
    path: str,
    marker: bytes,
    stop: threading.Event,
    count: list[int],
    sockets: list[socket.socket],
) -> None:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=CLIENT_TIMEOUT_S)
    conn.request("GET", path)
    if conn.sock is not None:
        sockets.append(conn.sock)  # shut down at "stop": a quiet stream ends at once
    resp = conn.getresponse()
    try:
        while not stop.is_set():
            line = resp.fp.readline()
            if not line:
                return
            if marker in line:
                count[0] += 1
    finally:
        resp.close()
        conn.close()


def _visit(ws_port: int, view_port: int, counts: dict[str, int]) -> None:
    """One short-lived visitor of every service: connects, takes a frame, leaves."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    from websockets.typing import Origin

    with connect(f"ws://127.0.0.1:{ws_port}/", open_timeout=CLIENT_TIMEOUT_S) as ws:
        ws.recv(timeout=CLIENT_TIMEOUT_S)
        counts["visits"] += 1
    try:
        with connect(
            f"ws://127.0.0.1:{ws_port}/",
            origin=Origin("http://evil.example"),
            open_timeout=CLIENT_TIMEOUT_S,
        ):
            pass
    except InvalidStatus:
        counts["refused_foreign"] += 1
    for path in ("/", "/config.json"):
        conn = http.client.HTTPConnection("127.0.0.1", view_port, timeout=CLIENT_TIMEOUT_S)
        try:
            conn.request("GET", path)
            conn.getresponse().read()
        finally:
            conn.close()
    conn = http.client.HTTPConnection("127.0.0.1", view_port, timeout=CLIENT_TIMEOUT_S)
    try:
        conn.request("GET", "/events")
        resp = conn.getresponse()
        while not resp.fp.readline().startswith(b"data:"):
            pass
    finally:
        conn.close()


class _ClientsAnswer(TypedDict):
    """What the receivers' process sends back at "stop": messages received per output
    (with ``visits`` and ``refused_foreign``), and any receiver's failure."""

    counts: dict[str, int]
    errors: list[str]


def _clients_main(conn: Connection, ws_port: int, view_port: int, churn_s: float) -> None:
    """The receivers' process (a process of its own, as real receivers are, so that their
    reading neither competes for the tracker's interpreter lock nor counts in its RSS)."""
    from websockets.sync.client import connect

    stop = threading.Event()
    counts = {"ws": 0, "view": 0, "view-video": 0, "visits": 0, "refused_foreign": 0}
    errors: list[str] = []
    events, video = [0], [0]
    sockets: list[socket.socket] = []

    def guarded(fn: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                fn()
            except Exception as exc:
                if not stop.is_set():
                    errors.append(f"{fn.__name__}: {type(exc).__name__}: {exc}")

        return run

    def ws_reader() -> None:
        with connect(f"ws://127.0.0.1:{ws_port}/", open_timeout=CLIENT_TIMEOUT_S) as ws:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    ws.recv(timeout=0.5)
                    counts["ws"] += 1

    def events_reader() -> None:
        _read_stream(view_port, "/events", b"data:", stop, events, sockets)

    def video_reader() -> None:
        _read_stream(view_port, "/video.mjpg", b"\xff\xd9", stop, video, sockets)

    def visitor() -> None:
        while not stop.wait(churn_s):
            _visit(ws_port, view_port, counts)

    threads = [
        threading.Thread(target=guarded(f), daemon=True)
        for f in (ws_reader, events_reader, video_reader, visitor)
    ]
    for t in threads:
        t.start()
    conn.send("connected")
    conn.recv()  # "stop"
    stop.set()
    for sock in sockets:
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
    for t in threads:
        t.join(CLIENT_TIMEOUT_S)
    counts["view"], counts["view-video"] = events[0], video[0]
    answer: _ClientsAnswer = {"counts": counts, "errors": errors}
    conn.send(answer)
    conn.close()


# --------------------------------------------------------------------------- the run


def _until(grabber: LatestFrameGrabber, deadline: float) -> Iterator[Frame]:
    for frame in grabber:
        yield frame
        if time.perf_counter() >= deadline:
            return


def _sample(t0: float, frames: int) -> SoakSample:
    return SoakSample(
        elapsed_s=round(time.perf_counter() - t0, 3),
        rss_mb=round(process_rss_mb(), 3),
        fds=open_fds(),
        threads=threading.active_count(),
        frames=frames,
    )


def run_soak(
    config: SoakConfig = SoakConfig(),
    *,
    on_sample: Callable[[SoakSample], None] | None = None,
    progress: Callable[[str], None] | None = None,
) -> SoakReport:
    """Track ``config.seconds`` live with the view and the WebSocket read by receivers,
    sampling memory and descriptors every ``config.interval_s`` (``on_sample`` gets each
    sample as it is taken).

    Raises
    ------
    InputError
        Not on Linux (no ``/proc/self``), or a duration that is not positive.
    """
    from imageglove.streams.websocket import WebSocketSink
    from imageglove.view.server import LiveView

    if not os.path.isdir("/proc/self/fd"):
        raise InputError("bench-soak reads /proc/self: it runs on Linux only")
    for name in ("seconds", "interval_s", "fps", "churn_s"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"bench-soak: {name} must be a positive number, got {value}")
    camera, glove, seq, tracker = replay_setup(
        config.motion, config.recording_frames, config.seed, config.fps, config.method, progress
    )
    report = SoakReport(config=config)
    frames = [0]
    ctx = multiprocessing.get_context("spawn")
    conn, child_conn = ctx.Pipe()
    with contextlib.ExitStack() as stack:
        ws = WebSocketSink(0)
        stack.callback(ws.close)
        view = LiveView(glove=glove, camera=camera, port=0, title="imageglove soak")
        stack.callback(view.close)
        child = ctx.Process(
            target=_clients_main,
            args=(child_conn, ws.port, view.port, config.churn_s),
            daemon=True,
            name="imageglove-soak-clients",
        )
        child.start()
        stack.callback(_end, child, conn)
        if not conn.poll(60.0) or conn.recv() != "connected":
            raise RuntimeError("the soak's receivers did not start")
        cam = stack.enter_context(
            ReplayCamera.from_images(list(seq.images), fps=config.fps, loop=True)
        )
        grabber = stack.enter_context(LatestFrameGrabber(cam))
        if config.tracemalloc_top > 0:
            tracemalloc.start(1)
            stack.callback(tracemalloc.stop)
        done = threading.Event()
        snapshots: list[tracemalloc.Snapshot] = []
        t0 = time.perf_counter()

        def sampler() -> None:
            k = 0
            while True:
                sample = _sample(t0, frames[0])
                report.samples.append(sample)
                if on_sample is not None:
                    on_sample(sample)
                if config.tracemalloc_top > 0:
                    traced = tracemalloc.get_traced_memory()[0] / 2**20
                    if progress:
                        progress(f"python objects (tracemalloc): {traced:.2f} MB")
                    if k == 1:
                        snapshots.append(tracemalloc.take_snapshot())
                k += 1
                if done.wait(max(t0 + k * config.interval_s - time.perf_counter(), 0.0)):
                    return

        sampling = threading.Thread(target=sampler, name="imageglove-soak-sampler", daemon=True)
        sampling.start()
        try:
            run_live(
                _until(grabber, t0 + config.seconds),
                tracker,
                sinks=[ws, view],
                camera=camera,
                glove=glove,
                draw_overlay=True,
                on_pose=lambda _p, _f: frames.__setitem__(0, frames[0] + 1),
            )
        finally:
            done.set()
            sampling.join()
        last = _sample(t0, frames[0])
        if last.elapsed_s > report.samples[-1].elapsed_s + 0.5:
            report.samples.append(last)
            if on_sample is not None:
                on_sample(last)
        if snapshots:
            growth = tracemalloc.take_snapshot().compare_to(snapshots[0], "lineno")
            for stat in growth[: config.tracemalloc_top]:
                frame = stat.traceback[0]
                where = f"{frame.filename}:{frame.lineno}"
                report.growth.append(
                    f"{stat.size_diff / 1024:+.1f} KiB in {stat.count_diff:+d} blocks: {where}"
                )
        conn.send("stop")
        got: _ClientsAnswer = (
            conn.recv() if conn.poll(30.0) else {"counts": {}, "errors": ["no answer"]}
        )
        counts = got["counts"]
        report.refused_foreign = int(counts.pop("refused_foreign", 0))
        report.received = {k: int(v) for k, v in counts.items()}
        if got["errors"]:
            raise RuntimeError("a soak receiver failed: " + "; ".join(got["errors"]))
    later = report.samples[1:]
    report.rss_slope_mb_per_min = slope_per_minute(
        np.array([s.elapsed_s for s in later]), np.array([s.rss_mb for s in later])
    )
    return report


def _end(child: Any, conn: Connection) -> None:
    child.join(CLIENT_TIMEOUT_S + 5.0)
    if child.is_alive():
        child.terminate()
        child.join(5.0)
    conn.close()


# --------------------------------------------------------------------------- output


def format_header(config: SoakConfig) -> str:
    return (
        f"soak: {config.seconds / 60:g} min of '{config.motion}' played as a {config.fps:g} fps "
        f"camera, --view and --ws on: 3 receivers reading, a visitor every "
        f"{config.churn_s:g} s\n"
        f"{'minute':>7} {'rss MB':>9} {'fds':>5} {'threads':>8} {'frames':>8}"
    )


def format_sample(s: SoakSample) -> str:
    return f"{s.elapsed_s / 60:7.2f} {s.rss_mb:9.2f} {s.fds:5d} {s.threads:8d} {s.frames:8d}"


def format_summary(report: SoakReport) -> str:
    s = report.samples
    fds = [x.fds for x in s]
    slope = report.rss_slope_mb_per_min
    lines = [
        f"rss slope: {slope:+.4f} MB/min (least squares over minutes "
        f"{s[1].elapsed_s / 60:.2f}-{s[-1].elapsed_s / 60:.2f})"
        if math.isfinite(slope)
        else "rss slope: — (too short: needs two samples after the first)",
        f"fds: {fds[0]} at the start, {fds[-1]} at the end (min {min(fds)}, max {max(fds)}); "
        f"rss {s[0].rss_mb:.2f} -> {s[-1].rss_mb:.2f} MB",
        "received: "
        + ", ".join(f"{k} {v}" for k, v in report.received.items())
        + f"; foreign-origin WebSockets refused: {report.refused_foreign}",
    ]
    if report.growth:
        lines.append("grew most (tracemalloc, after the first sample):")
        lines += [f"  {g}" for g in report.growth]
    return "\n".join(lines)


def report_json(report: SoakReport) -> str:
    out = asdict(report)
    out["config"]["method"] = report.config.method.value
    slope = report.rss_slope_mb_per_min
    out["rss_slope_mb_per_min"] = round(slope, 5) if math.isfinite(slope) else None
    return json.dumps({"format": FORMAT_NAME, "version": FORMAT_VERSION, **out}, indent=2)
