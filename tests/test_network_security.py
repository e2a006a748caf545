"""Who may talk to the WebSocket and the live view, driven by real clients on 127.0.0.1.

Every case is a real connection: ``websockets`` and ``websocket-client`` handshakes, raw
``http.client`` requests and sockets, and a real browser (Debian's Chromium through
Playwright) on a page of another origin served by a second loopback server.
"""

from __future__ import annotations

import contextlib
import http.client
import http.server
import json
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import websocket  # websocket-client: sets any Host and Origin, never answers pings unread
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

import imageglove.streams.websocket as ws_module
import imageglove.view.server as view_module
from imageglove.camera import CameraModel, default_camera
from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.glove import GloveProfile, default_glove
from imageglove.io.posestream import PoseStreamWriter
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput, access
from imageglove.streams.access import AccessPolicy, exposure_warning
from imageglove.streams.websocket import WebSocketSink
from imageglove.view import LiveView, open_replay
from pose_factory import make_pose

TIMEOUT_S = 20.0
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def glove() -> GloveProfile:
    return default_glove()


@pytest.fixture(scope="module")
def camera() -> CameraModel:
    return default_camera()


def _record(i: int = 0) -> HandPose:
    T = np.eye(4)
    T[2, 3] = 450.0
    return make_pose(
        frame_index=i,
        timestamp_s=i / 30,
        palm_status="measured",
        T_camera_palm=T,
        digit_statuses=["seen"] * 5,
        confidences=[0.9] * 5,
        tips_px=np.full((5, 2), 100.0),
        tips_camera=np.zeros((5, 3)),
        angles_rad=np.zeros((5, 4)),
    )


def _wait_for(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --------------------------------------------------------------------------- the rules


@pytest.mark.parametrize(
    ("header", "ok"),
    [
        ("127.0.0.1:8000", True),
        ("localhost:8000", True),
        ("LOCALHOST:8000", True),
        ("[::1]:8000", True),
        ("127.0.0.1:8001", False),  # another port
        ("127.0.0.1", False),  # port 80 implied
        ("evil.example:8000", False),  # DNS rebinding
        ("192.168.1.5:8000", False),  # not what we bound
        ("127.0.0.1:8000:1", False),
        ("[::1:8000", False),
        ("::1:8000", False),
        ("", False),
        (None, False),
    ],
)
def test_host_rule_on_loopback(header: str | None, ok: bool) -> None:
    assert AccessPolicy("127.0.0.1", 8000).host_ok(header) is ok


def test_host_rule_on_a_wildcard_binding_takes_address_literals_only() -> None:
    policy = AccessPolicy("0.0.0.0", 8000)
    assert policy.host_ok("192.168.1.5:8000") and policy.host_ok("[fe80::1]:8000")
    assert policy.host_ok(f"{socket.gethostname()}:8000")
    assert not policy.host_ok("evil.example:8000")  # a name could be rebound; no literal can
    bound = AccessPolicy("192.168.1.5", 8000)
    assert bound.host_ok("192.168.1.5:8000") and not bound.host_ok("192.168.1.6:8000")


@pytest.mark.parametrize(
    ("origin", "ok"),
    [
        (None, True),  # not a browser
        ("http://127.0.0.1:8000", True),
        ("http://localhost:8000", True),
        ("http://127.0.0.1:8000/", True),
        ("https://127.0.0.1:8000", True),
        ("http://127.0.0.1:3000", False),  # another local server's page
        ("http://evil.example", False),
        ("http://evil.example:8000", False),
        ("null", False),  # a sandboxed frame, which any site can make
        ("file://", False),
        ("ws://127.0.0.1:8000", False),
        ("http://127.0.0.1:8000/path", False),
        ("garbage", False),
        ("http://127.0.0.1:99999", False),
    ],
)
def test_origin_rule(origin: str | None, ok: bool) -> None:
    assert AccessPolicy("127.0.0.1", 8000).origin_ok(origin) is ok


def test_named_origins_are_allowed() -> None:
    policy = AccessPolicy("127.0.0.1", 8000, allow_origins=["http://localhost:3000", "null"])
    assert policy.origin_ok("http://localhost:3000") and policy.origin_ok("null")
    assert not policy.origin_ok("http://localhost:3001")


def test_exposure_warning_is_one_line_saying_who() -> None:
    for host in ("127.0.0.1", "::1", "localhost", "127.0.0.2"):
        assert exposure_warning(host, {"WebSocket": 8765}) is None
    line = exposure_warning("0.0.0.0", {"WebSocket": 8765, "live view": 8000})
    assert line is not None and "\n" not in line
    assert "anyone on any network this computer is on can now read the pose stream" in line
    assert "WebSocket on port 8765" in line and "live view on port 8000" in line
    line = exposure_warning("192.168.1.5", {"WebSocket": 8765})
    assert line is not None and "anyone who can reach 192.168.1.5 can now read the pose" in line


# --------------------------------------------------------------------------- WebSocket


def _ws_status(url: str, **kwargs: Any) -> int:
    """The HTTP status a ``websocket-client`` handshake gets (101 when it opens)."""
    try:
        conn = websocket.create_connection(url, timeout=TIMEOUT_S, **kwargs)
    except websocket.WebSocketBadStatusException as exc:
        return int(exc.status_code)
    conn.close()
    return 101


def test_websocket_admits_programs_and_its_own_origin_only() -> None:
    with WebSocketSink(0) as sink:
        own = f"http://127.0.0.1:{sink.port}"
        with connect(sink.url) as client:  # a program: no Origin at all
            _wait_for(lambda: sink.clients == 1, "the client to register")
            sink.send(LiveOutput(_record(3)))
            assert json.loads(client.recv(timeout=TIMEOUT_S))["frame"] == 3
        assert _ws_status(sink.url, origin=own) == 101
        assert _ws_status(sink.url, origin=f"http://localhost:{sink.port}") == 101
        assert _ws_status(sink.url, suppress_origin=True) == 101
        refused = sink.refused
        for origin in ("http://evil.example", f"http://127.0.0.1:{_free_port()}", "null"):
            assert _ws_status(sink.url, origin=origin) == 403, origin
        with pytest.raises(InvalidStatus) as info:
            with connect(sink.url, origin="https://evil.example"):  # type: ignore[arg-type]
                pass
        assert info.value.response.status_code == 403
        # a rebinding page: the right address, someone else's name
        assert _ws_status(sink.url, host=f"evil.example:{sink.port}") == 403
        assert _ws_status(sink.url, host=f"127.0.0.1:{sink.port + 1}") == 403
        assert sink.refused == refused + 6
        assert sink.clients == 0


def test_websocket_named_origins_get_in() -> None:
    with WebSocketSink(0, allow_origins=["http://localhost:3000", "null"]) as sink:
        assert _ws_status(sink.url, origin="http://localhost:3000") == 101
        assert _ws_status(sink.url, origin="null") == 101
        assert _ws_status(sink.url, origin="http://localhost:3001") == 403


def test_websocket_caps_its_connections() -> None:
    with WebSocketSink(0, max_clients=3) as sink, contextlib.ExitStack() as stack:
        for _ in range(2):
            stack.enter_context(connect(sink.url))
        with connect(sink.url):
            _wait_for(lambda: sink.clients == 3, "three clients")
            with pytest.raises(InvalidStatus) as info:
                with connect(sink.url):
                    pass
            assert info.value.response.status_code == 503
        _wait_for(lambda: sink._open == 2, "the closed client to be gone")
        stack.enter_context(connect(sink.url))  # a free slot is taken again
        _wait_for(lambda: sink.clients == 3, "the new client")
    with pytest.raises(InputError, match="--max-clients must be at least 1"):
        WebSocketSink(0, max_clients=0)


def test_websocket_cuts_a_silent_handshake_and_a_client_that_answers_no_ping(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(ws_module, "HANDSHAKE_TIMEOUT_S", 0.5)
    monkeypatch.setattr(ws_module, "IDLE_TIMEOUT_S", 1.0)
    with WebSocketSink(0) as sink:
        silent = socket.create_connection(("127.0.0.1", sink.port), timeout=TIMEOUT_S)
        deaf = websocket.create_connection(sink.url, timeout=TIMEOUT_S)  # never reads: no pongs
        try:
            _wait_for(lambda: sink.clients == 1, "the deaf client to register")
            assert silent.recv(1024) == b""  # the server hung up on the silent one
            _wait_for(lambda: sink.clients == 0, "the deaf client to be cut")
        finally:
            silent.close()
            deaf.shutdown()


def _listen_backlog(port: int) -> int | None:
    """The backlog of the socket listening on ``port`` (``ss`` prints it as Send-Q)."""
    ss = shutil.which("ss")
    if ss is None:
        return None
    out = subprocess.run(
        [ss, "-ltnH", f"sport = :{port}"], capture_output=True, text=True, check=False
    ).stdout.split()
    return int(out[2]) if len(out) > 2 else None


def test_both_servers_listen_with_a_backlog_of_at_least_64(
    glove: GloveProfile, camera: CameraModel
) -> None:
    with WebSocketSink(0) as sink, LiveView(glove=glove, camera=camera) as view:
        backlogs = [_listen_backlog(sink.port), _listen_backlog(view.port)]
    if None in backlogs:
        pytest.skip("needs ss (iproute2) to read a socket's backlog")
    assert min(b for b in backlogs if b is not None) >= 64


# --------------------------------------------------------------------------- the view


def _get(port: int, path: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=TIMEOUT_S)
    try:
        conn.request("GET", path, headers=headers or {})
        resp = conn.getresponse()
        # a stream answers and goes on: read its first bytes only
        body = resp.read() if path not in ("/events", "/video.mjpg") else resp.read(8)
        return resp.status, body
    finally:
        conn.close()


def _post(port: int, body: bytes, headers: dict[str, str]) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=TIMEOUT_S)
    try:
        conn.request("POST", "/control", body=body, headers=headers)
        resp = conn.getresponse()
        resp.read()
        return resp.status
    finally:
        conn.close()


def test_view_refuses_other_origins_hosts_and_cross_site_requests(
    glove: GloveProfile, camera: CameraModel
) -> None:
    with LiveView(glove=glove, camera=camera) as view:
        view.send(LiveOutput(_record()))
        own = f"http://127.0.0.1:{view.port}"
        other = f"http://127.0.0.1:{_free_port()}"
        assert _get(view.port, "/events")[0] == 200
        assert (
            _get(view.port, "/events", {"Origin": own, "Sec-Fetch-Site": "same-origin"})[0] == 200
        )
        assert _get(view.port, "/config.json", {"Host": f"localhost:{view.port}"})[0] == 200
        refused = view.refused
        for path, headers in [
            ("/events", {"Origin": other}),
            ("/events", {"Origin": "http://evil.example"}),
            ("/events", {"Origin": "null"}),
            ("/config.json", {"Sec-Fetch-Site": "cross-site"}),
            ("/video.mjpg", {"Sec-Fetch-Site": "same-site"}),  # another port, same site
            ("/events", {"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "navigate"}),
            ("/", {"Host": f"evil.example:{view.port}"}),
            ("/", {"Host": f"127.0.0.1:{view.port + 1}"}),
            ("/", {"Origin": other}),
        ]:
            assert _get(view.port, path, headers)[0] == 403, (path, headers)
        assert view.refused == refused + 9
        # a link on another site may open the page (it cannot read it) ...
        status, page = _get(
            view.port, "/", {"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "navigate"}
        )
        assert status == 200 and view.token.encode() in page
    # ... and no request without a Host at all
    with LiveView(glove=glove, camera=camera) as view, socket.socket() as raw:
        raw.settimeout(TIMEOUT_S)
        raw.connect(("127.0.0.1", view.port))
        raw.sendall(b"GET / HTTP/1.0\r\n\r\n")
        assert raw.recv(64).startswith(b"HTTP/1.0 403")


def test_view_pages_cannot_be_framed(glove: GloveProfile, camera: CameraModel) -> None:
    with LiveView(glove=glove, camera=camera) as view:
        conn = http.client.HTTPConnection("127.0.0.1", view.port, timeout=TIMEOUT_S)
        conn.request("GET", "/")
        resp = conn.getresponse()
        resp.read()
        conn.close()
    assert resp.getheader("X-Frame-Options") == "DENY"
    assert "frame-ancestors 'none'" in resp.getheader("Content-Security-Policy", "")


def _replay(tmp_path: Path, glove: GloveProfile, camera: CameraModel, **kw: Any) -> Any:
    path = tmp_path / "poses.jsonl"
    with PoseStreamWriter(path) as w:
        for i in range(20):
            w.write(_record(i))
    return open_replay(path, glove=glove, camera=camera, **kw)


def test_control_needs_the_runs_token_from_the_page(
    glove: GloveProfile, camera: CameraModel, tmp_path: Path
) -> None:
    view, player = _replay(tmp_path, glove, camera)
    try:
        status, page = _get(view.port, "/")
        assert status == 200
        assert f'<meta name="imageglove-token" content="{view.token}">'.encode() in page
        json_ct = {"Content-Type": "application/json"}
        pause = b'{"action": "pause"}'
        for headers in [
            json_ct,  # no token
            {**json_ct, "X-Imageglove-Token": "guess"},
            {**json_ct, "X-Imageglove-Token": view.token, "Origin": "http://evil.example"},
            {**json_ct, "X-Imageglove-Token": view.token, "Sec-Fetch-Site": "cross-site"},
            {**json_ct, "X-Imageglove-Token": view.token, "Host": f"evil.example:{view.port}"},
        ]:
            assert _post(view.port, pause, headers) == 403, headers
            assert player.state()["playing"] is True
        # a form post (text/plain, no preflight) with the token still is not JSON
        assert _post(view.port, pause, {"X-Imageglove-Token": view.token}) == 400
        assert _post(view.port, pause, {**json_ct, "X-Imageglove-Token": view.token}) == 200
        assert player.state()["playing"] is False
    finally:
        player.close()
        view.close()
    other, player2 = _replay(tmp_path, glove, camera)
    try:
        assert other.token != view.token and len(other.token) >= 32  # per run
    finally:
        player2.close()
        other.close()


def test_view_caps_its_connections_and_their_threads(
    glove: GloveProfile, camera: CameraModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(view_module, "HANDSHAKE_TIMEOUT_S", 60.0)  # idle ones stay for now
    before = threading.active_count()
    idle: list[socket.socket] = []
    with LiveView(glove=glove, camera=camera) as view:
        try:
            for _ in range(200):  # the finding: 200 idle connections held 206 threads
                s = socket.create_connection(("127.0.0.1", view.port), timeout=TIMEOUT_S)
                idle.append(s)
            _wait_for(lambda: view._active == 32 and view.refused == 168, "the cap")
            assert threading.active_count() - before <= 32 + 3  # server, watchdog, margin
            # the refused ones got a clear answer, not a reset
            assert idle[-1].recv(64).startswith(b"HTTP/1.1 503 Service Unavailable")
            assert _get(view.port, "/")[0] == 503
            for s in idle[:32]:
                s.close()
            _wait_for(lambda: view._active == 0, "the idle connections' threads to end")
            assert _get(view.port, "/")[0] == 200
        finally:
            for s in idle:
                s.close()
    small = LiveView(glove=glove, camera=camera, max_clients=2)
    try:
        a = socket.create_connection(("127.0.0.1", small.port), timeout=TIMEOUT_S)
        b = socket.create_connection(("127.0.0.1", small.port), timeout=TIMEOUT_S)
        _wait_for(lambda: small._active == 2, "two connections")
        assert _get(small.port, "/")[0] == 503
        a.close()
        b.close()
    finally:
        small.close()


def test_view_cuts_an_idle_connection_and_a_slow_request(
    glove: GloveProfile, camera: CameraModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(view_module, "HANDSHAKE_TIMEOUT_S", 0.5)
    with LiveView(glove=glove, camera=camera) as view:
        silent = socket.create_connection(("127.0.0.1", view.port), timeout=TIMEOUT_S)
        assert silent.recv(64) == b""  # never sent a request: hung up on
        silent.close()
        drip = socket.create_connection(("127.0.0.1", view.port), timeout=TIMEOUT_S)
        request = f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{view.port}\r\nX-Pad: {'a' * 400}"
        sent = 0
        try:  # a byte at a time, each well inside any per-read timeout: cut all the same
            for ch in request.encode():
                drip.sendall(bytes([ch]))
                sent += 1
                time.sleep(0.05)
            raise AssertionError("a request dripped for 20 s was never cut")
        except OSError:
            pass
        finally:
            drip.close()
        assert sent < len(request)
        _wait_for(lambda: view._active == 0, "both connections to end")


# --------------------------------------------------------------------------- the CLI


def test_track_warns_once_when_listening_beyond_this_computer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "000000.png"), np.zeros((480, 640, 3), np.uint8))
    args = ["track", str(frames), "--ws", "0", "--view", "0", "--out", str(tmp_path / "p.jsonl")]
    assert main(args) == 0
    assert "warning" not in capsys.readouterr().err  # loopback: nothing to say
    # Pretend 127.0.0.1 is a network address (a test binds nothing beyond loopback).
    monkeypatch.setattr(access, "is_loopback", lambda host: False)
    assert main([*args, "--max-clients", "4"]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1
    assert "anyone who can reach 127.0.0.1 can now read the pose stream" in warnings[0]
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--max-clients", "0"])
    assert exit_info.value.code == 2


# --------------------------------------------------------------------------- a browser


ATTACKER_PAGE = """<!doctype html><html><body><script>
window.results = {};
const note = (k, v) => { window.results[k] = v; };
const ws = new WebSocket("ws://127.0.0.1:WS_PORT/");
ws.onopen = () => note("ws_open", true);
ws.onmessage = (m) => note("ws_data", m.data);
ws.onerror = () => note("ws_error", true);
ws.onclose = () => note("ws_closed", true);
fetch("http://127.0.0.1:VIEW_PORT/control", {method: "POST", mode: "no-cors",
      headers: {"Content-Type": "text/plain"}, body: '{"action": "pause"}'})
  .then(() => note("post_sent", true), () => note("post_sent", false));
fetch("http://127.0.0.1:VIEW_PORT/config.json")
  .then((r) => r.text()).then((t) => note("config", t), () => note("config_error", true));
const es = new EventSource("http://127.0.0.1:VIEW_PORT/events");
es.onmessage = (m) => note("events_data", m.data);
es.onerror = () => { note("events_error", true); es.close(); };
const f = document.createElement("iframe");
f.sandbox = "allow-scripts";  // its Origin is "null"
f.srcdoc = `<script>const s = new WebSocket("ws://127.0.0.1:WS_PORT/");
  s.onopen = () => parent.postMessage("open", "*");
  s.onerror = () => parent.postMessage("error", "*");<\\/script>`;
window.addEventListener("message", (e) => note("sandboxed_ws", e.data));
document.body.appendChild(f);
</script></body></html>"""


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not CHROMIUM.is_file():
        pytest.skip("the browser tests need Chromium at /usr/bin/chromium (apt install chromium)")
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="the browser tests need Playwright (pip install playwright)"
    )
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


class _AttackerSite:
    """A second loopback HTTP server, on another port: the page of "another site"."""

    def __init__(self, html: str) -> None:
        body = html.encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: Any) -> None:
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join()


def test_a_page_of_another_origin_can_neither_read_nor_control(
    browser: Any, glove: GloveProfile, camera: CameraModel, tmp_path: Path
) -> None:
    view, player = _replay(tmp_path, glove, camera)
    sink = WebSocketSink(0)
    site = _AttackerSite(
        ATTACKER_PAGE.replace("WS_PORT", str(sink.port)).replace("VIEW_PORT", str(view.port))
    )
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_S * 1000)
    try:
        page_ws, page_view = sink.refused, view.refused
        page.goto(site.url)
        page.wait_for_function(  # every attempt has come out, one way or the other
            "[['ws_open', 'ws_closed'], ['post_sent'], ['events_data', 'events_error'], "
            "['sandboxed_ws'], ['config', 'config_error']]"
            ".every((ks) => ks.some((k) => k in window.results))"
        )
        results = page.evaluate("window.results")
        assert "ws_open" not in results and "ws_data" not in results
        assert results["sandboxed_ws"] == "error"  # Origin null: refused too
        assert "events_data" not in results and "config" not in results
        assert results["post_sent"] is True  # the browser did send it (no-cors) ...
        _wait_for(lambda: view.refused >= page_view + 3, "the view's refusals")
        assert player.state()["playing"] is True  # ... and the server refused it
        assert sink.refused == page_ws + 2  # the page's and its sandboxed frame's
    finally:
        page.close()
        site.close()
        sink.close()
        player.close()
        view.close()


def test_the_views_own_page_still_plays_and_pauses(
    browser: Any, glove: GloveProfile, camera: CameraModel, tmp_path: Path
) -> None:
    view, player = _replay(tmp_path, glove, camera)
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_S * 1000)
    try:
        page.goto(view.url)
        page.wait_for_function("window.imageglove && window.imageglove.frames >= 2")
        page.click("#play")
        _wait_for(lambda: not player.state()["playing"], "the page's pause")
        page.click("#play")
        _wait_for(lambda: player.state()["playing"], "the page's play")
        assert view.refused == 0
    finally:
        page.close()
        player.close()
        view.close()
