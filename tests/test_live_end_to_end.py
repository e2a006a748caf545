"""``imageglove track`` end to end: a rendered recording played as a camera (``--realtime``)
with every stream on, each read by a real, independent receiver on 127.0.0.1 — python-osc
for OSC and VMC, websocket-client for the WebSocket, Chromium for the live view — and the
pose file they must all agree with."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from imageglove.camera import default_camera
from imageglove.cli import main
from imageglove.glove import default_glove
from imageglove.io.posestream import read_poses
from pose_factory import read_stream

pytestmark = pytest.mark.slow  # a rendered clip tracked in real time, every stream on

pythonosc = pytest.importorskip("pythonosc")
websocket = pytest.importorskip("websocket")
from pythonosc.dispatcher import Dispatcher  # noqa: E402
from pythonosc.osc_bundle import OscBundle  # noqa: E402
from pythonosc.osc_server import ThreadingOSCUDPServer  # noqa: E402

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
FRAMES = 24
FPS = 8.0
#: How long a receiver may take to get ready (Chromium starting on a loaded machine): a
#: bound on waiting for a condition, never a pause.
READY_S = 90.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    from imageglove.bench import render_sequence

    folder = tmp_path_factory.mktemp("live") / "frames"
    folder.mkdir()
    seq = render_sequence("fist", default_camera(), default_glove(), frames=FRAMES, seed=2, fps=FPS)
    for k, image in enumerate(seq.images):
        cv2.imwrite(str(folder / f"{k:04d}.png"), image)
    return folder


class OscReceiver:
    """python-osc's server: every /imageglove message, by frame."""

    def __init__(self) -> None:
        self.frames: list[int] = []
        self.index: list[tuple[Any, ...]] = []
        d = Dispatcher()
        d.map("/imageglove/frame", lambda _a, frame, _t: self.frames.append(frame))
        d.map("/imageglove/index", lambda _a, *args: self.index.append(args))
        self.server = ThreadingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class VmcReceiver:
    """A raw UDP socket; every datagram parsed by python-osc's bundle parser."""

    def __init__(self) -> None:
        self.bundles: list[list[tuple[str, list[Any]]]] = []
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            bundle = OscBundle(data)
            self.bundles.append([(m.address, list(m.params)) for m in bundle])

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.sock.close()


class WsReceiver:
    """websocket-client, connecting as soon as the server is up."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.messages: list[dict[str, Any]] = []
        self.connected = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        deadline = time.monotonic() + READY_S
        ws = None
        while ws is None and time.monotonic() < deadline and not self.stop.is_set():
            # wait for the port to listen (websocket-client leaks the socket of a refused
            # attempt), then connect once
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    pass
            except OSError:
                time.sleep(0.02)
                continue
            ws = websocket.create_connection(f"ws://127.0.0.1:{self.port}/", timeout=READY_S)
        if ws is None:
            return
        ws.settimeout(0.2)  # recv polls, so that close() is seen
        self.connected.set()
        try:
            while not self.stop.is_set():
                try:
                    text = ws.recv()
                except websocket.WebSocketTimeoutException:
                    continue
                except (websocket.WebSocketConnectionClosedException, OSError):
                    return
                if not text:  # the server closed the connection
                    return
                self.messages.append(json.loads(text))
        finally:
            with contextlib.suppress(Exception):  # the server may be gone already
                ws.close(timeout=1)
            ws.shutdown()

    def close(self) -> None:
        self.stop.set()
        self.thread.join()


def browse_view(port: int, seen: dict[str, Any], ready: threading.Event) -> None:
    """Open the live view; set ``ready`` once the page is up (or at once without a
    browser), then note what the page showed."""
    try:
        from playwright import sync_api
    except ImportError:
        ready.set()
        return
    if not CHROMIUM.exists():
        ready.set()
        return
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            try:
                _browse(sync_api, browser.new_page(), port, seen, ready)
            finally:
                browser.close()
    finally:
        ready.set()


def _browse(sync_api: Any, page: Any, port: int, seen: dict[str, Any], ready: threading.Event):
    page.set_default_timeout(READY_S * 1000)
    deadline = time.monotonic() + READY_S
    while True:  # until the view's server listens
        try:
            page.goto(f"http://127.0.0.1:{port}/")
            break
        except sync_api.Error:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    page.wait_for_function("window.imageglove && window.imageglove.config")
    ready.set()
    page.wait_for_function(
        "window.imageglove && window.imageglove.frames >= 3 && window.imageglove.drawnSeq > 0"
    )
    widest = "Math.max(...[...document.images].map(i => i.naturalWidth))"
    page.wait_for_function(f"{widest} > 0")  # the camera image has loaded
    seen["frames"] = page.evaluate("window.imageglove.frames")
    seen["tip"] = page.evaluate("window.imageglove.jointScreen('index', 3)")
    seen["image_width"] = page.evaluate(widest)
    seen["last_frame"] = page.evaluate("window.imageglove.last.frame")


def _wait_until(cond: Any, what: str) -> None:
    deadline = time.monotonic() + READY_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_every_stream_delivers_what_the_pose_file_holds(
    recording: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    from imageglove.io import realtime

    osc, vmc = OscReceiver(), VmcReceiver()
    ws_port, view_port = free_port(), free_port()
    ws = WsReceiver(ws_port)
    seen: dict[str, Any] = {}
    page_ready = threading.Event()
    go = threading.Event()  # set by the test only to release a run that failed

    class ReplayWhenReady(realtime.ReplayCamera):
        """The recording starts playing once the WebSocket client and the page are
        connected (the servers start inside 'track'), however long that takes."""

        def read(self) -> Any:
            _wait_until(
                lambda: go.is_set() or (ws.connected.is_set() and page_ready.is_set()),
                "the WebSocket client and the page",
            )
            go.set()
            return super().read()

    monkeypatch.setattr(realtime, "ReplayCamera", ReplayWhenReady)
    browser = threading.Thread(target=browse_view, args=(view_port, seen, page_ready))
    browser.start()
    poses = tmp_path / "poses.jsonl"
    try:
        code = main(
            [
                "track",
                str(recording),
                "--realtime",
                "--fps",
                str(FPS),
                "--out",
                str(poses),
                "--osc",
                f"127.0.0.1:{osc.port}",
                "--vmc",
                f"127.0.0.1:{vmc.port}",
                "--ws",
                str(ws_port),
                "--view",
                str(view_port),
            ]
        )
        out, err = capsys.readouterr()
        browser.join(READY_S)
        assert code == 0, err
        stream = read_stream(poses)
        # the datagrams are sent; their receivers' threads may still be reading them
        _wait_until(lambda: len(osc.frames) >= len(stream), "the OSC receiver")
        _wait_until(lambda: len(vmc.bundles) >= len(stream), "the VMC receiver")
    finally:
        go.set()  # nothing may wait for the receivers any more
        ws.close()
        osc.close()
        vmc.close()
    records = {rec["frame"]: rec for rec in map(json.loads, poses.read_text().splitlines())}
    poses_by_frame = {p.frame_index: p for p in read_poses(poses)}
    assert len(stream) >= FRAMES // 2 and stream.frames[-1] == FRAMES - 1
    assert f"osc 127.0.0.1:{osc.port}: {len(stream)} sent, 0 dropped" in out

    # OSC: one /imageglove/frame per tracked frame, the index finger's values as written
    assert osc.frames == list(stream.frames)
    for frame, args in zip(osc.frames, osc.index, strict=True):
        index = poses_by_frame[frame].digit("index")
        assert args[0] == index.status.value
        pip_deg = np.degrees(index.angles_rad[2])
        assert args[7] == pytest.approx(pip_deg, abs=1e-3)  # float32

    # VMC: a bundle per frame of the 15 finger bones, ending /VMC/Ext/OK
    assert len(vmc.bundles) == len(stream)
    for bundle in vmc.bundles:
        names = [args[0] for addr, args in bundle if addr == "/VMC/Ext/Bone/Pos"]
        assert len(names) == 15 and names[0] == "RightThumbProximal"
        assert bundle[-1] == ("/VMC/Ext/OK", [1])

    # WebSocket: each message is exactly the pose file's line for its frame
    assert ws.connected.is_set() and len(ws.messages) >= 3
    for message in ws.messages:
        assert message == records[message["frame"]]

    # the live view showed the camera image and drew the hand from the live loop
    if CHROMIUM.exists():
        assert seen.get("frames", 0) >= 3, seen
        assert seen["tip"] is not None and seen["image_width"] == 640
        assert seen["last_frame"] in records
    pip = np.degrees(stream.angles_rad[:, 1:, 2])  # the fingers' PIP: the fist closed
    assert np.all(pip.max(axis=0) > 40)
