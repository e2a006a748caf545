"""The live view's web server: the page, its event stream and the camera's MJPEG stream.

``imageglove track --view`` sends every frame to a :class:`LiveView` (a
:class:`~imageglove.streams.PoseSink`); ``imageglove view poses.jsonl`` feeds the same view
from a recording through :class:`Replay`. The server is the standard library's
``ThreadingHTTPServer`` (one thread per connection) on its own thread:

==================  =========================================================================
``/``               the page (``static/index.html``, ``view.js``, ``view.css``)
``/config.json``    what never changes during a run: the hand's geometry, cap colours,
                    camera size (:func:`scene_config`)
``/events``         Server-Sent Events, one JSON message per frame (:func:`frame_event`)
``/video.mjpg``     the overlay image (or the camera image) as multipart MJPEG
``/control``        POST ``{"action": "play" | "pause" | "seek", "fraction": 0..1}`` (replays),
                    with the run's token (:attr:`LiveView.token`, in the page) in the
                    ``X-Imageglove-Token`` header
==================  =========================================================================

Who may connect (``streams.access``): a request whose ``Host`` is not this server (DNS
rebinding), whose ``Origin`` is another site's, or that a browser marks cross-site
(``Sec-Fetch-Site``; only navigating to the page itself may come from a link elsewhere)
gets 403, and so does a ``/control`` without the token. At most ``max_clients``
connections are served at once (each has a thread); more get 503. A request must arrive
whole within ``access.HANDSHAKE_TIMEOUT_S`` and a connection that moves nothing for
``access.IDLE_TIMEOUT_S`` is closed, so neither idle browsers nor slow clients hold
threads. ``refused`` counts the refusals.

:meth:`LiveView.send`, on the tracking thread, only stores the frame as the newest one and
wakes the connections' threads; each connection sends the newest frame when its previous
one has gone out, so a slow or stuck browser misses frames (counted in ``stats.dropped``)
and never holds up tracking. The event's JSON and the JPEG are made on the connections'
threads, once per frame however many browsers watch.
"""

from __future__ import annotations

import contextlib
import errno
import hmac
import json
import math
import queue
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any, Protocol, TypedDict

import numpy as np

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.glove import GloveProfile
from imageglove.hand import JOINT_NAMES
from imageglove.io.posestream import read_poses
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput, PoseSink, SinkStats
from imageglove.streams.access import (
    HANDSHAKE_TIMEOUT_S,
    IDLE_TIMEOUT_S,
    LISTEN_BACKLOG,
    MAX_CLIENTS,
    AccessPolicy,
)

#: Skin colour of the 3D hand (the renderer's, ``synth.render.SKIN_RGB``).
SKIN_RGB = (222, 172, 140)

#: The forearm stub: radius per palm width (the renderer's), length per hand length.
FOREARM_RADIUS_RATIO = 0.28
FOREARM_LENGTH_RATIO = 0.15

#: Seconds between keep-alive comments on an idle event stream (finds closed browsers).
KEEPALIVE_S = 10.0

#: JPEG quality of the MJPEG stream (OpenCV's 0-100 scale).
JPEG_QUALITY = 80

#: Socket send buffers of the two streams, bytes: what a slow browser can have queued (and
#: so how old the frames it is shown can get) before its connection takes only the newest.
EVENTS_SNDBUF = 64 * 1024
VIDEO_SNDBUF = 256 * 1024

_STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/view.js": ("view.js", "text/javascript; charset=utf-8"),
    "/view.css": ("view.css", "text/css; charset=utf-8"),
}

_BOUNDARY = "imageglove-frame-7c2f9e"

#: Where the page carries the run's token (``static/index.html``), and the header the page
#: sends it back in.
_TOKEN_SLOT = b'<meta name="imageglove-token" content="">'
TOKEN_HEADER = "X-Imageglove-Token"

#: Seconds a refused connection is kept half-closed so that its 503 is read, not reset.
_REFUSED_LINGER_S = 1.0
#: Refused connections kept lingering at most; beyond, they are closed at once.
_REFUSED_LINGER_MAX = 64
#: Seconds between the watchdog's looks at request deadlines.
_WATCHDOG_S = 0.25

_BUSY_TEXT = b"Too many clients; try again later\n"
_BUSY = (
    b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain\r\n"
    b"Content-Length: %d\r\nConnection: close\r\n\r\n%s" % (len(_BUSY_TEXT), _BUSY_TEXT)
)

#: Headers on every answer: no other site may frame the page (its buttons would be
#: clickable through a decoy), guess types or learn where it came from.
_SAFE_HEADERS = (
    ("X-Frame-Options", "DENY"),
    ("Content-Security-Policy", "frame-ancestors 'none'"),
    ("X-Content-Type-Options", "nosniff"),
    ("Referrer-Policy", "no-referrer"),
)


# --------------------------------------------------------------------------- the page's data


class PalmSlab(TypedDict):
    """The palm slab (palm frame, mm): ``|x| <= half_width_mm``, ``y`` in ``y_range_mm``,
    on the plane ``z = -rim_mm``, grown by ``rim_mm`` in every direction."""

    half_width_mm: float
    y_range_mm: list[float]
    rim_mm: float


class SceneDigit(TypedDict):
    """One digit in ``/config.json`` (see ``scene_config``)."""

    name: str
    joint_names: list[str]
    radius_mm: float
    cap_radius_mm: float
    cap_rgb: str
    anchor_palm_mm: list[float]


class Forearm(TypedDict):
    """The forearm stub: a capsule from ``a_mm`` to ``b_mm`` (palm frame, mm)."""

    a_mm: list[float]
    b_mm: list[float]
    radius_mm: float


class SceneCamera(TypedDict):
    """The camera's image size and intrinsics, pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


class SceneConfig(TypedDict):
    """``/config.json``: what the page needs once (see ``scene_config``)."""

    title: str
    handedness: str
    digits: list[SceneDigit]
    palm: PalmSlab
    forearm: Forearm
    marker_size_mm: float
    wrist_palm_mm: list[float]
    view_target_mm: list[float]
    view_radius_mm: float
    skin_rgb: str
    camera: SceneCamera


class EventPalm(TypedDict):
    status: str
    T_camera_palm: list[list[float]] | None


class EventDigit(TypedDict):
    """One digit in a frame's event (see ``frame_event``)."""

    name: str
    status: str
    confidence: float
    joints_deg: dict[str, float | None]
    radius_mm: float
    cap_radius_mm: float
    joints_palm_mm: list[list[float]] | None


class FrameEvent(TypedDict):
    """One frame as the page's event, a JSON object (see ``frame_event``)."""

    seq: int
    frame: int
    timestamp_s: float
    palm: EventPalm
    wrist_palm_mm: list[float]
    digits: list[EventDigit]
    fps: float | None
    latency_ms: float | None
    image: bool
    replay: ReplayState | None


def _palm_slab(glove: GloveProfile) -> PalmSlab:
    """The palm as the renderer builds it (``synth.render``): the points within ``rim`` of a
    rectangle on the plane ``z = -rim``; flat top at z = 0, palm frame, mm."""
    width, length = glove.palm_size_mm
    depths = [-d.T_palm_base[2, 3] for d in glove.hand.digits[1:]]
    rim = float(np.clip(np.median(depths), 4.0, 20.0))
    wrist_y = float(glove.wrist_palm_mm[1])
    half_width = max(width / 2.0 - rim, 1.0)
    y1 = max(wrist_y + length - rim, wrist_y + 1.0)
    return {"half_width_mm": half_width, "y_range_mm": [wrist_y, y1], "rim_mm": rim}


def scene_config(glove: GloveProfile, camera: CameraModel, *, title: str = "") -> SceneConfig:
    """What the page needs once: ``/config.json``.

    Returns
    -------
    dict with ``title``; ``handedness``; ``digits``: per digit (``DIGITS`` order) ``name``,
    ``joint_names``, ``radius_mm``, ``cap_radius_mm``, ``cap_rgb`` ("#rrggbb") and
    ``anchor_palm_mm`` (where its first link leaves the palm slab, palm frame, mm, equal
    to its first joint when that lies in the slab); ``palm``: the slab (``half_width_mm``,
    ``y_range_mm``, ``rim_mm``: the rectangle ``|x| <= half_width``, ``y`` in the range,
    on the plane ``z = -rim``, grown by ``rim`` in every direction); ``marker_size_mm``;
    ``wrist_palm_mm``; ``forearm``: a capsule (``a_mm``, ``b_mm``, ``radius_mm``) leaving
    the wrist along -y; ``view_target_mm`` and ``view_radius_mm`` (the point on the palm's
    midline the 3D view turns about and a sphere around it holding the open hand);
    ``skin_rgb``; ``camera``: ``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy``
    (pixels).
    """
    palm = _palm_slab(glove)
    hw, (y0, y1), rim = palm["half_width_mm"], palm["y_range_mm"], palm["rim_mm"]
    open_hand = glove.hand.joint_points_palm(np.zeros((5, 4)))
    digits: list[SceneDigit] = []
    for i, d in enumerate(glove.hand.digits):
        j0 = open_hand[i, 0]
        anchor = np.array([np.clip(j0[0], -hw, hw), np.clip(j0[1], y0, y1), -rim])
        if np.linalg.norm(anchor - j0) <= rim:
            anchor = j0  # inside the slab: the link starts at the joint
        rgb = glove.cap_colors_rgb[i]
        digits.append(
            {
                "name": d.name,
                "joint_names": list(JOINT_NAMES[d.name]),
                "radius_mm": round(float(d.radius_mm), 3),
                "cap_radius_mm": round(float(d.cap_radius_mm), 3),
                "cap_rgb": "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb)),
                "anchor_palm_mm": [round(float(v), 3) for v in anchor],
            }
        )
    # a forearm stub leaving the wrist (the renderer's radius, a third of its length)
    fa_radius = FOREARM_RADIUS_RATIO * float(glove.palm_size_mm[0])
    fa_start = np.array([0.0, y0 - rim - fa_radius, -rim])
    fa_end = fa_start - [0.0, FOREARM_LENGTH_RATIO * glove.hand_length_mm, 0.0]
    # the view turns about the palm's midline, halfway from the forearm stub to the tips
    y_lo = float(fa_end[1]) - fa_radius
    y_hi = float(max(open_hand[:, 3, 1].max(), y1 + rim))
    target = np.array([0.0, (y_lo + y_hi) / 2.0, -rim])
    reach = np.concatenate([open_hand.reshape(-1, 3), [[0.0, y_lo, -rim]]]) - target
    caps = max(d.cap_radius_mm for d in glove.hand.digits)
    radius = 1.08 * (float(np.linalg.norm(reach, axis=1).max()) + caps)
    return {
        "title": title,
        "handedness": glove.handedness,
        "digits": digits,
        "palm": palm,
        "forearm": {
            "a_mm": fa_start.round(3).tolist(),
            "b_mm": fa_end.round(3).tolist(),
            "radius_mm": round(fa_radius, 3),
        },
        "marker_size_mm": float(glove.marker.size_mm),
        "wrist_palm_mm": [round(float(v), 3) for v in glove.wrist_palm_mm],
        "view_target_mm": [round(float(v), 3) for v in target],
        "view_radius_mm": round(radius, 3),
        "skin_rgb": "#{:02x}{:02x}{:02x}".format(*SKIN_RGB),
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "fx": camera.fx,
            "fy": camera.fy,
            "cx": camera.cx,
            "cy": camera.cy,
        },
    }


def _finite_or_none(x: float, digits: int) -> float | None:
    return round(float(x), digits) if math.isfinite(x) else None


def _rounded_or_none(a: np.ndarray, digits: int) -> list[list[float]] | None:
    """A (N, M) array rounded, as lists; None when any value is not finite."""
    return np.round(a, digits).tolist() if np.all(np.isfinite(a)) else None


def frame_event(
    pose: HandPose,
    glove: GloveProfile,
    *,
    seq: int,
    fps: float = math.nan,
    latency_ms: float = math.nan,
    image: bool = False,
    replay: ReplayState | None = None,
) -> FrameEvent:
    """One frame as the page's event (a JSON object): what it draws and lists.

    Parameters
    ----------
    pose : the frame's hand pose; its joints (``DigitPose.joints_palm``) are drawn as they
        are, not recomputed
    glove : the glove (the digits' radii and the wrist)
    seq : this view's frame counter (1, 2, ...)
    fps : frames per second the view received over the last second
    latency_ms : recent arrival-to-sent latency of this view, milliseconds
    image : whether this frame has a camera image on ``/video.mjpg``
    replay : the replay's state, when the view plays a recording

    Returns
    -------
    dict with ``seq``, ``frame``, ``timestamp_s``; ``palm``: ``status``,
    ``T_camera_palm`` (4x4 mm or None); ``wrist_palm_mm``; ``digits``: per digit
    (``DIGITS`` order) ``name``, ``status``, ``confidence``, ``joints_deg`` (by name, None
    where not a number), ``radius_mm``, ``cap_radius_mm`` and ``joints_palm_mm`` ((4, 3)
    palm frame, mm: joint 1, joint 2, joint 3, tip; None when the pose does not know
    them); ``fps``, ``latency_ms`` (None when unknown), ``image``, ``replay``.
    """
    digits: list[EventDigit] = []
    for d, model in zip(pose.digits, glove.hand.digits, strict=True):
        deg = np.degrees(d.angles_rad)
        digits.append(
            {
                "name": d.name,
                "status": d.status.value,
                "confidence": d.confidence,
                "joints_deg": {
                    j: _finite_or_none(float(v), 3)
                    for j, v in zip(JOINT_NAMES[d.name], deg, strict=True)
                },
                "radius_mm": round(float(model.radius_mm), 3),
                "cap_radius_mm": round(float(model.cap_radius_mm), 3),
                "joints_palm_mm": _rounded_or_none(d.joints_palm, 3),
            }
        )
    T = pose.T_camera_palm
    return {
        "seq": int(seq),
        "frame": pose.frame_index,
        "timestamp_s": pose.timestamp_s,
        "palm": {
            "status": pose.palm.status.value,
            "T_camera_palm": None if T is None else _rounded_or_none(T, 7),
        },
        "wrist_palm_mm": [round(float(v), 3) for v in glove.wrist_palm_mm],
        "digits": digits,
        "fps": _finite_or_none(fps, 2),
        "latency_ms": _finite_or_none(latency_ms, 3),
        "image": bool(image),
        "replay": replay,
    }


# --------------------------------------------------------------------------- the sink


class ReplayState(TypedDict):
    """Where a replay is: ``position`` the index of the frame last sent, ``frames`` how
    many the recording has, ``playing`` whether it plays."""

    position: int
    frames: int
    playing: bool


class ViewControls(Protocol):
    """What the page's play/pause/seek buttons drive (a :class:`Replay`)."""

    def play(self) -> None: ...

    def pause(self) -> None: ...

    def seek(self, fraction: float) -> None: ...

    def state(self) -> ReplayState: ...


@dataclass(frozen=True)
class _Frame:
    seq: int
    pose: HandPose
    arrival_s: float
    image_bgr: np.ndarray | None
    fps: float


class _Subscriber:
    """One streaming connection: the last frame it took."""

    __slots__ = ("taken", "video")

    def __init__(self, taken: int, *, video: bool) -> None:
        self.taken = taken
        self.video = video


class _Workers:
    """The threads that serve the connections: made when every one is busy, up to
    ``limit``, and then kept, each serving one connection after another.

    A thread per connection, started and ended (``ThreadingMixIn``), costs memory that the
    C library does not all give back: a view that browsers keep reconnecting to (a page
    reloaded, a program polling) grew by a fraction of a megabyte a minute.
    """

    def __init__(
        self, serve: Callable[[Any, Any], None], limit: int, *, done: Callable[[], None]
    ) -> None:
        self._serve = serve
        self._done = done
        self._limit = limit
        self._queue: queue.SimpleQueue[tuple[Any, Any] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._idle = 0  # waiting for a connection and not yet promised one
        self._threads: list[threading.Thread] = []

    def submit(self, request: Any, client_address: Any) -> None:
        """Serve a connection on an idle thread, or a new one. The caller admits at most
        ``limit`` connections at once, so one of the two is always there."""
        with self._lock:
            if self._idle > 0:
                self._idle -= 1
                self._queue.put((request, client_address))
                return
            if len(self._threads) >= self._limit:
                raise RuntimeError("more connections than threads")
            t = threading.Thread(
                target=self._run,
                args=((request, client_address),),
                name=f"imageglove-view-{len(self._threads)}",
                daemon=True,
            )
            self._threads.append(t)
        t.start()

    def _run(self, item: tuple[Any, Any] | None) -> None:
        while item is not None:
            try:
                self._serve(*item)
            finally:
                with self._lock:
                    self._idle += 1
                self._done()  # only now: the next connection admitted finds this thread idle
            item = self._queue.get()

    def close(self, timeout_s: float) -> None:
        """End the threads (their connections must be ending) and join them."""
        with self._lock:
            threads = list(self._threads)
        for _ in threads:
            self._queue.put(None)
        deadline = time.monotonic() + timeout_s
        for t in threads:
            t.join(max(deadline - time.monotonic(), 0.0))


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = LISTEN_BACKLOG
    view: LiveView
    workers: _Workers

    def process_request(self, request: Any, client_address: Any) -> None:
        # On the accepting thread: a connection beyond the cap gets no thread at all.
        if not self.view._admit():
            self.view._refuse_busy(request)
            return
        try:
            self.workers.submit(request, client_address)
        except BaseException:
            self.view._release()
            self.shutdown_request(request)
            raise

    def server_bind(self) -> None:
        # HTTPServer.server_bind looks up the host's FQDN, which may wait for DNS.
        import socketserver

        socketserver.TCPServer.server_bind(self)
        host, port = self.server_address[:2]
        self.server_name = str(host)
        self.server_port = int(port)


class _Server6(_Server):
    address_family = socket.AF_INET6


class LiveView:
    """A :class:`~imageglove.streams.PoseSink` serving the live view page.

    Parameters
    ----------
    glove : the glove profile (its hand model draws the 3D hand)
    camera : the camera (its image size shapes the page)
    host : interface to bind; ``"127.0.0.1"`` (the default) serves this computer only,
        ``"0.0.0.0"`` every network the computer is on
    port : TCP port; 0 picks a free one (read it back from :attr:`port`)
    title : shown in the page's header
    port_option : the command-line option that sets the port, named in the error message
    max_clients : most connections served at once; more are refused with 503

    Raises
    ------
    InputError
        The port is in use or the host cannot be bound.

    Notes
    -----
    ``stats`` counts the event stream: one ``sent`` and one latency sample per browser per
    frame it received (the frame's arrival to its event's bytes written to the socket),
    one ``dropped`` per browser per frame it missed. ``video_stats`` counts the MJPEG
    stream the same way. The sink keeps a reference to the newest frame's image; the caller
    must not write into an image after sending it.
    """

    def __init__(
        self,
        *,
        glove: GloveProfile,
        camera: CameraModel,
        host: str = "127.0.0.1",
        port: int = 0,
        title: str = "imageglove live view",
        port_option: str = "--view PORT",
        max_clients: int = MAX_CLIENTS,
    ) -> None:
        if max_clients < 1:
            raise InputError(f"--max-clients must be at least 1, got {max_clients}")
        self.glove = glove
        self.camera = camera
        self.host = host
        self.stats = SinkStats("view")
        self.video_stats = SinkStats("view-video")
        self._config = json.dumps(scene_config(glove, camera, title=title)).encode()
        self._cond = threading.Condition()
        self._seq = 0
        self._latest: _Frame | None = None
        self._latest_video: _Frame | None = None
        self._subscribers: set[_Subscriber] = set()
        self._arrivals: deque[float] = deque()
        self._latencies: deque[float] = deque(maxlen=30)
        self._event_cache: tuple[int, bytes] = (0, b"")
        self._jpeg_cache: tuple[int, bytes] = (0, b"")
        self._event_lock = threading.Lock()
        self._jpeg_lock = threading.Lock()
        self._latency_lock = threading.Lock()
        self._connections: set[socket.socket] = set()
        self._connections_lock = threading.Lock()
        self.max_clients = int(max_clients)
        self.refused = 0
        #: This run's secret: the page carries it, ``/control`` requires it.
        self.token = secrets.token_urlsafe(24)
        page = (resources.files("imageglove.view") / "static" / "index.html").read_bytes()
        slot = _TOKEN_SLOT.replace(b'content=""', f'content="{self.token}"'.encode())
        self._page = page.replace(_TOKEN_SLOT, slot)
        self._active = 0  # connections with a thread (under _connections_lock)
        self._deadlines: dict[socket.socket, float] = {}  # request must be read by then
        self._lingering: list[tuple[float, socket.socket]] = []
        self._controls: ViewControls | None = None
        self._closing = False
        self._closed = False
        try:
            server_type = _Server6 if ":" in host else _Server
            self._server = server_type((host, int(port)), _Handler)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise InputError(
                    f"port {port} is in use; pick another with {port_option}"
                ) from None
            raise InputError(
                f"cannot serve the live view on {host}:{port} ({exc.strerror or exc}); check --host"
            ) from None
        self._server.view = self
        self._server.workers = _Workers(
            self._server.process_request_thread, self.max_clients, done=self._release
        )
        self.port: int = int(self._server.server_address[1])
        self._policy = AccessPolicy(host, self.port)
        self._thread = threading.Thread(
            target=self._server.serve_forever,
            kwargs={"poll_interval": 0.1},
            name="imageglove-view",
            daemon=True,
        )
        self._watchdog_stop = threading.Event()
        self._watchdog = threading.Thread(
            target=self._watch, name="imageglove-view-watchdog", daemon=True
        )
        self._thread.start()
        self._watchdog.start()

    @property
    def url(self) -> str:
        host = {"": "127.0.0.1", "0.0.0.0": "127.0.0.1", "::": "::1"}.get(self.host, self.host)
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/"

    def attach_controls(self, controls: ViewControls | None) -> None:
        """Let the page play, pause and seek ``controls`` (a :class:`Replay`)."""
        self._controls = controls

    # ----------------------------------------------------------- tracking thread

    def send(self, out: LiveOutput) -> None:
        """Make ``out`` the newest frame and wake the connections; returns at once."""
        if self._closing:
            return
        now = time.perf_counter()
        image = out.overlay_bgr if out.overlay_bgr is not None else out.image_bgr
        with self._cond:
            arrivals = self._arrivals
            arrivals.append(now)
            while now - arrivals[0] > 1.0:
                arrivals.popleft()
            span = arrivals[-1] - arrivals[0]
            fps = (len(arrivals) - 1) / span if span > 0 else math.nan
            self._seq += 1
            seq = self._seq
            for sub in self._subscribers:
                if sub.video:
                    if (
                        image is not None
                        and self._latest_video is not None
                        and sub.taken < self._latest_video.seq
                    ):
                        self.video_stats.dropped_one()
                elif sub.taken < seq - 1:
                    self.stats.dropped_one()
            frame = _Frame(seq, out.pose, out.arrival_s, image, fps)
            self._latest = frame
            if image is not None:
                self._latest_video = frame
            self._cond.notify_all()

    def _republish(self) -> None:
        """Send the newest frame again, as a new event (its replay state has changed)."""
        with self._cond:
            if self._latest is None or self._closing:
                return
            self._seq += 1
            self._latest = replace(self._latest, seq=self._seq)
            self._cond.notify_all()

    def close(self) -> None:
        """Stop the server, end every connection and join the threads (idempotent)."""
        if self._closed:
            return
        self._closed = True
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._server.shutdown()
        with self._connections_lock:
            connections = list(self._connections)
        for sock in connections:
            try:  # unblocks a thread stuck writing to a browser that stopped reading
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._server.server_close()
        self._thread.join()
        self._server.workers.close(timeout_s=2 * IDLE_TIMEOUT_S)
        self._watchdog_stop.set()
        self._watchdog.join()
        with self._connections_lock:
            lingering, self._lingering = self._lingering, []
        for _, sock in lingering:
            sock.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------- connection threads

    def _subscribe(self, *, video: bool) -> _Subscriber:
        with self._cond:
            latest = self._latest_video if video else self._latest
            # a new browser gets the newest frame at once
            sub = _Subscriber(latest.seq - 1 if latest is not None else 0, video=video)
            self._subscribers.add(sub)
            return sub

    def _unsubscribe(self, sub: _Subscriber) -> None:
        with self._cond:
            self._subscribers.discard(sub)

    def _next(self, sub: _Subscriber, timeout_s: float) -> _Frame | None:
        """The newest frame ``sub`` has not taken, waiting up to ``timeout_s``; None on
        timeout or when the view closes."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._closing:
                frame = self._latest_video if sub.video else self._latest
                if frame is not None and frame.seq > sub.taken:
                    sub.taken = frame.seq
                    return frame
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            return None

    def _event_bytes(self, frame: _Frame) -> bytes:
        with self._event_lock:
            seq, data = self._event_cache
            if seq == frame.seq:
                return data
            with self._latency_lock:
                recent = list(self._latencies)
            latency = float(np.median(recent)) if recent else math.nan
            controls = self._controls
            event = frame_event(
                frame.pose,
                self.glove,
                seq=frame.seq,
                fps=frame.fps,
                latency_ms=latency,
                image=frame.image_bgr is not None,
                replay=controls.state() if controls is not None else None,
            )
            data = json.dumps(event, separators=(",", ":")).encode()
            self._event_cache = (frame.seq, data)
            return data

    def _jpeg_bytes(self, frame: _Frame) -> bytes | None:
        import cv2

        with self._jpeg_lock:
            seq, data = self._jpeg_cache
            if seq == frame.seq:
                return data
            if frame.image_bgr is None:
                return None
            ok, buf = cv2.imencode(
                ".jpg", frame.image_bgr, [int(cv2.IMWRITE_JPEG_QUALITY), JPEG_QUALITY]
            )
            if not ok:
                return None
            data = buf.tobytes()
            self._jpeg_cache = (frame.seq, data)
            return data

    def _sent(self, frame: _Frame, stats: SinkStats) -> None:
        stats.sent_one(frame.arrival_s)
        if stats is self.stats and frame.arrival_s == frame.arrival_s:
            with self._latency_lock:
                self._latencies.append((time.perf_counter() - frame.arrival_s) * 1e3)

    def _register(self, sock: socket.socket) -> None:
        with self._connections_lock:
            self._connections.add(sock)

    def _unregister(self, sock: socket.socket) -> None:
        with self._connections_lock:
            self._connections.discard(sock)
            self._deadlines.pop(sock, None)

    # ----------------------------------------------------------- admission and timeouts

    def _admit(self) -> bool:
        """Take a connection slot (accepting thread); False when all are taken."""
        with self._connections_lock:
            if self._active >= self.max_clients:
                return False
            self._active += 1
            return True

    def _release(self) -> None:
        with self._connections_lock:
            self._active -= 1

    def _refuse_busy(self, sock: socket.socket) -> None:
        """Answer 503 without blocking the accepting thread, then let the watchdog close
        the socket once the client has had time to read it (closing a socket with its
        request unread would reset the connection and lose the answer)."""
        self.refused += 1
        try:
            sock.setblocking(False)
            with contextlib.suppress(BlockingIOError):
                sock.recv(65536)
            sock.send(_BUSY)
            sock.shutdown(socket.SHUT_WR)
        except OSError:
            sock.close()
            return
        with self._connections_lock:
            if len(self._lingering) < _REFUSED_LINGER_MAX and not self._closing:
                self._lingering.append((time.monotonic() + _REFUSED_LINGER_S, sock))
                return
        sock.close()

    def _request_deadline(self, sock: socket.socket, seconds: float | None) -> None:
        """From now the request on ``sock`` must be read within ``seconds`` (None: it has
        been; the connection may now stream for as long as the browser reads)."""
        with self._connections_lock:
            if seconds is None:
                self._deadlines.pop(sock, None)
            else:
                self._deadlines[sock] = time.monotonic() + seconds

    def _watch(self) -> None:
        """Cut the connections whose request is late (a client sending its headers a byte
        at a time holds a thread as surely as an idle one) and close refused ones."""
        while not self._watchdog_stop.wait(_WATCHDOG_S):
            now = time.monotonic()
            with self._connections_lock:
                late = [s for s, t in self._deadlines.items() if t <= now]
                for s in late:
                    del self._deadlines[s]
                done = [s for t, s in self._lingering if t <= now]
                self._lingering = [(t, s) for t, s in self._lingering if t > now]
            for s in late:
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)  # the handler's read returns: it ends
            for s in done:
                with contextlib.suppress(OSError):
                    s.recv(65536)
                s.close()


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "imageglove"
    sys_version = ""
    #: socket timeout: a browser that reads nothing for this long is cut
    timeout = IDLE_TIMEOUT_S

    def setup(self) -> None:
        super().setup()
        self.server.view._register(self.connection)

    def finish(self) -> None:
        try:
            super().finish()
        finally:
            self.server.view._unregister(self.connection)

    def handle_one_request(self) -> None:
        view = self.server.view
        view._request_deadline(self.connection, HANDSHAKE_TIMEOUT_S)
        try:
            super().handle_one_request()
        finally:
            view._request_deadline(self.connection, None)

    def log_message(self, format: str, *args: Any) -> None:
        pass  # a request log on stderr would bury the tracker's own output

    def end_headers(self) -> None:
        for name, value in _SAFE_HEADERS:
            self.send_header(name, value)
        super().end_headers()

    def _refuse(self, status: int, why: str) -> bool:
        self.server.view.refused += 1
        self.close_connection = True
        self.send_error(status, why)
        return False

    def _allowed(self, *, page: bool = False, control: bool = False) -> bool:
        """The request's Host, Origin and Sec-Fetch-Site (``streams.access``) and, for
        ``/control``, the run's token; refuses (403) and returns False when one fails."""
        view = self.server.view
        policy = view._policy
        hosts = self.headers.get_all("Host") or []
        if len(hosts) != 1 or not policy.host_ok(hosts[0]):
            return self._refuse(403, f"Forbidden: unknown Host; open the view at {view.url}")
        origins = self.headers.get_all("Origin") or []
        if len(origins) > 1 or not policy.origin_ok(origins[0] if origins else None):
            return self._refuse(403, "Forbidden: a page of another origin may not use the view")
        site = (self.headers.get("Sec-Fetch-Site") or "").strip().lower()
        # A link on another site may open the page (it cannot read it); nothing else that
        # a browser marks cross-site or same-site (another port) is served.
        navigating = page and (self.headers.get("Sec-Fetch-Mode") or "").lower() == "navigate"
        if site not in ("", "same-origin", "none") and not navigating:
            return self._refuse(403, "Forbidden: a cross-site request")
        if control:
            token = (self.headers.get(TOKEN_HEADER) or "").strip()
            if not hmac.compare_digest(token.encode(), view.token.encode()):
                return self._refuse(403, f"Forbidden: {TOKEN_HEADER} missing or wrong")
        return True

    def _reply(self, body: bytes, content_type: str, status: int = 200) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:
        view = self.server.view
        view._request_deadline(self.connection, None)  # the request is in
        path = self.path.split("?", 1)[0]
        if not self._allowed(page=path in ("/", "/index.html")):
            return
        try:
            if path in ("/", "/index.html"):
                self._reply(view._page, "text/html; charset=utf-8")
            elif path in _STATIC:
                name, ctype = _STATIC[path]
                body = (resources.files("imageglove.view") / "static" / name).read_bytes()
                self._reply(body, ctype)
            elif path == "/config.json":
                self._reply(view._config, "application/json")
            elif path == "/events":
                self._events()
            elif path == "/video.mjpg":
                self._video()
            else:
                self.send_error(404, "Not Found")
        except OSError:  # the browser went away (or close() cut the connection)
            self.close_connection = True

    def do_POST(self) -> None:
        view = self.server.view
        if not self._allowed(control=self.path == "/control"):
            return
        if self.path != "/control":
            self.send_error(404, "Not Found")
            return
        try:
            length = int(self.headers.get("Content-Length") or 0)
            if not 0 < length <= 4096:
                raise ValueError("body length")
            ctype = (self.headers.get("Content-Type") or "").split(";", 1)[0].strip().lower()
            if ctype != "application/json":
                raise ValueError("not JSON")
            msg = json.loads(self.rfile.read(length))
            view._request_deadline(self.connection, None)  # the request is in
            controls = view._controls
            if controls is None:
                self.send_error(409, "Nothing to control: this is a live view")
                return
            action = msg.get("action")
            if action == "play":
                controls.play()
            elif action == "pause":
                controls.pause()
            elif action == "seek":
                controls.seek(float(msg["fraction"]))
            else:
                raise ValueError(f"unknown action {action!r}")
            view._republish()  # a paused replay sends no frames: tell the pages now
            self._reply(json.dumps(controls.state()).encode(), "application/json")
        except (ValueError, KeyError, TypeError, AttributeError):
            self.send_error(400, "Bad control message")
        except OSError:
            self.close_connection = True

    def _other_method(self) -> None:
        if self._allowed():
            self.send_error(405, "Method Not Allowed")

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _other_method

    def _stream_headers(self, content_type: str, sndbuf: int) -> None:
        self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
        self.send_response(200)
        self.send_header("Content-Type", content_type)
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True

    def _events(self) -> None:
        view = self.server.view
        self._stream_headers("text/event-stream", EVENTS_SNDBUF)
        self.wfile.write(b"retry: 1000\n\n")
        sub = view._subscribe(video=False)
        try:
            while not view._closing:
                frame = view._next(sub, KEEPALIVE_S)
                if frame is None:
                    self.wfile.write(b": keep-alive\n\n")
                    continue
                self.wfile.write(b"data: " + view._event_bytes(frame) + b"\n\n")
                view._sent(frame, view.stats)
        finally:
            view._unsubscribe(sub)

    def _video(self) -> None:
        view = self.server.view
        self._stream_headers(f"multipart/x-mixed-replace; boundary={_BOUNDARY}", VIDEO_SNDBUF)
        part_head = b"--" + _BOUNDARY.encode() + b"\r\nContent-Type: image/jpeg\r\n\r\n"
        self.wfile.write(part_head)
        sub = view._subscribe(video=True)
        try:
            while not view._closing:
                frame = view._next(sub, KEEPALIVE_S)
                if frame is None:
                    continue
                jpeg = view._jpeg_bytes(frame)
                if jpeg is None:
                    continue
                # A browser shows a part when the next one begins, so the next part's
                # head follows each image at once (its length is not needed: the boundary
                # delimits it).
                self.wfile.write(jpeg + b"\r\n" + part_head)
                view._sent(frame, view.video_stats)
        finally:
            view._unsubscribe(sub)


# --------------------------------------------------------------------------- replay


def load_poses(path: str | Path, glove: GloveProfile) -> list[HandPose]:
    """A recorded pose stream's poses (``InputError`` says which line is bad); a version-1
    file's joints are recomputed with the glove's hand model."""
    return list(read_poses(path, hand=glove.hand))


def _frame_intervals(timestamps_s: np.ndarray) -> np.ndarray:
    """Seconds to wait before each frame: the recording's own steps, with gaps that are not
    a frame step (a reset clock, a jump of more than a second) replaced by the median step.
    Element 0 is the pause between the last frame and the first when looping."""
    t = np.asarray(timestamps_s, dtype=np.float64)
    steps = np.diff(t) if t.size > 1 else np.zeros(0)
    good = np.isfinite(steps) & (steps > 0) & (steps <= 1.0)
    typical = float(np.median(steps[good])) if np.any(good) else 1.0 / 30.0
    out = np.full(t.size, typical)
    out[1:] = np.where(good, steps, typical)
    return out


class Replay:
    """Plays recorded poses into a sink at their timestamps, on a thread.

    Parameters
    ----------
    poses : the poses in order (``load_poses``)
    sink : where each frame goes (a :class:`LiveView`, or any ``PoseSink``)
    loop : start again from the first frame after the last
    speed : playback rate (2.0 plays twice as fast)

    The frames are sent as ``LiveOutput(pose)``: no arrival time, no image. ``play``,
    ``pause`` and ``seek`` may be called from any thread (the page calls them through
    ``/control`` when :meth:`LiveView.attach_controls` was given this replay).
    """

    def __init__(
        self,
        poses: Sequence[HandPose],
        sink: PoseSink,
        *,
        loop: bool = True,
        speed: float = 1.0,
    ) -> None:
        if not poses:
            raise InputError("nothing to replay: no frames")
        if not (math.isfinite(speed) and speed > 0):
            raise InputError(f"replay speed must be a positive number, got {speed}")
        self.poses = list(poses)
        self.sink = sink
        self.loop = loop
        self.speed = float(speed)
        self.frames_sent = 0
        self._intervals = _frame_intervals(np.array([p.timestamp_s for p in self.poses]))
        self._cond = threading.Condition()
        self._position = 0  # the next frame to send
        self._shown = 0  # the last frame sent
        self._playing = True
        self._seeked = False
        self._stopped = False
        self._finished = threading.Event()
        self._thread = threading.Thread(target=self._run, name="imageglove-replay", daemon=True)

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        sink: PoseSink,
        *,
        glove: GloveProfile,
        loop: bool = True,
        speed: float = 1.0,
    ) -> Replay:
        return cls(load_poses(path, glove), sink, loop=loop, speed=speed)

    def start(self) -> Replay:
        self._thread.start()
        return self

    def play(self) -> None:
        with self._cond:
            self._playing = True
            self._cond.notify_all()

    def pause(self) -> None:
        with self._cond:
            self._playing = False
            self._cond.notify_all()

    def seek(self, fraction: float) -> None:
        """Jump to a point of the recording, 0 (first frame) to 1 (last)."""
        if not math.isfinite(fraction):
            raise ValueError("seek fraction must be a number")
        n = len(self.poses)
        with self._cond:
            self._position = self._shown = int(round(min(max(fraction, 0.0), 1.0) * (n - 1)))
            self._seeked = True
            self._cond.notify_all()

    def state(self) -> ReplayState:
        """``position`` (index of the frame last sent), ``frames``, ``playing``."""
        with self._cond:
            return {"position": self._shown, "frames": len(self.poses), "playing": self._playing}

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the replay ends (never, when looping, until :meth:`close`); True when
        it ended."""
        return self._finished.wait(timeout)

    def close(self) -> None:
        """Stop playing and join the thread (idempotent; the sink stays open)."""
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join()
        self._finished.set()

    def __enter__(self) -> Replay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        n = len(self.poses)
        due = time.monotonic()
        try:
            while True:
                with self._cond:
                    while not self._stopped and not self._playing and not self._seeked:
                        self._cond.wait()
                    if self._stopped:
                        return
                    seeked, self._seeked = self._seeked, False
                    playing = self._playing
                    i = self._shown = self._position
                    pose = self.poses[i]
                    self._position = i + 1
                    if self._position == n and self.loop:
                        self._position = 0
                self.sink.send(LiveOutput(pose))
                self.frames_sent += 1
                if self._position == n:  # not looping: done
                    return
                if not playing:
                    continue  # a seek while paused shows that one frame
                now = time.monotonic()
                if seeked or now - due > 0.1:  # after a seek, a pause or a stall: no catching up
                    due = now
                due += self._intervals[self._position] / self.speed
                with self._cond:
                    while not self._stopped and not self._seeked and self._playing:
                        remaining = due - time.monotonic()
                        if remaining <= 0:
                            break
                        self._cond.wait(remaining)
        finally:
            self._finished.set()


def open_replay(
    path: str | Path,
    *,
    glove: GloveProfile,
    camera: CameraModel,
    host: str = "127.0.0.1",
    port: int = 0,
    loop: bool = True,
    speed: float = 1.0,
    port_option: str = "--port PORT",
    max_clients: int = MAX_CLIENTS,
) -> tuple[LiveView, Replay]:
    """``imageglove view poses.jsonl``: a :class:`LiveView` and a started :class:`Replay` of
    the recording into it, with the page's play/pause/seek wired to the replay. Close the
    replay, then the view."""
    poses = load_poses(path, glove)
    view = LiveView(
        glove=glove,
        camera=camera,
        host=host,
        port=port,
        title=f"imageglove view: {Path(path).name}",
        port_option=port_option,
        max_clients=max_clients,
    )
    try:
        player = Replay(poses, view, loop=loop, speed=speed)
    except BaseException:
        view.close()
        raise
    view.attach_controls(player)
    return view, player.start()
