"""The live view: its event stream over raw HTTP, its replay, and the page in Chromium.

The browser tests drive the Debian ``chromium`` through Playwright and are skipped, with the
reason, when either is missing; the HTTP and replay tests always run.
"""

from __future__ import annotations

import dataclasses
import http.client
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imageglove.camera import CameraModel, default_camera
from imageglove.errors import InputError
from imageglove.glove import GloveProfile, default_glove
from imageglove.hand import DIGITS
from imageglove.io.posestream import PoseStreamWriter, pose_to_record
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput
from imageglove.view import LiveView, Replay, frame_event, load_poses, open_replay
from imageglove.view.server import _frame_intervals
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
STATUSES = ["fixed", "seen", "predicted", "lost", "seen"]
HAND = default_glove().hand


@pytest.fixture(scope="module")
def glove() -> GloveProfile:
    return default_glove()


@pytest.fixture(scope="module")
def camera() -> CameraModel:
    return default_camera()


def _record(
    i: int = 0,
    *,
    index_pip_deg: float | None = None,
    angles_deg: np.ndarray | None = None,
    statuses: list[str] | None = None,
    timestamp_s: float | None = None,
) -> HandPose:
    """A pose of the default glove, its joints the hand model's at the angles."""
    angles = np.zeros((5, 4)) if angles_deg is None else np.array(angles_deg, dtype=float)
    if index_pip_deg is not None:
        angles[1, 2] = index_pip_deg
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # palm toward the camera, fingers up the image
    T[2, 3] = 450.0
    return make_pose(
        frame_index=i,
        timestamp_s=i / 30 if timestamp_s is None else timestamp_s,
        palm_status="measured",
        T_camera_palm=T,
        digit_statuses=statuses or STATUSES,
        confidences=[0.0, 0.9, 0.0, 0.0, 0.75],
        tips_px=np.full((5, 2), 100.0),
        angles_rad=np.radians(angles),
        hand=HAND,
    )


def _wait_for(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


# --------------------------------------------------------------------------- the event


def test_frame_event_carries_the_poses_joints(glove: GloveProfile, rng) -> None:
    angles_deg = rng.uniform(0, 60, (5, 4))
    pose = _record(3, angles_deg=angles_deg)
    event = frame_event(pose, glove, seq=7, fps=29.5, latency_ms=4.25, image=True)
    assert event["seq"] == 7 and event["frame"] == 3 and event["image"] is True
    assert event["fps"] == 29.5 and event["latency_ms"] == 4.25 and event["replay"] is None
    assert [d["name"] for d in event["digits"]] == list(DIGITS)
    assert [d["status"] for d in event["digits"]] == STATUSES
    # the pose's own joints, to the event's 0.001 mm
    got = np.array([d["joints_palm_mm"] for d in event["digits"]])
    np.testing.assert_allclose(got, pose.joints_palm(), rtol=0, atol=5e-4)
    np.testing.assert_allclose(
        got, glove.hand.joint_points_palm(np.radians(angles_deg)), rtol=0, atol=5e-4
    )
    assert event["digits"][2]["radius_mm"] == pytest.approx(
        glove.hand.digits[2].radius_mm, abs=1e-3
    )
    np.testing.assert_allclose(
        list(event["digits"][4]["joints_deg"].values()), np.round(angles_deg[4], 3), atol=1e-6
    )
    np.testing.assert_allclose(event["wrist_palm_mm"], glove.wrist_palm_mm, atol=1e-3)
    np.testing.assert_allclose(event["palm"]["T_camera_palm"][2][3], 450.0)
    json.dumps(event, allow_nan=False)  # valid JSON for the browser


def test_frame_event_without_joints_draws_no_digit(glove: GloveProfile) -> None:
    pose = _record()
    ring = pose.digit("ring")
    angles = ring.angles_rad.copy()
    angles[2] = np.nan
    ring = dataclasses.replace(ring, angles_rad=angles, joints_palm=np.full((4, 3), np.nan))
    pose = dataclasses.replace(pose, digits=(*pose.digits[:3], ring, pose.digits[4]))
    event = frame_event(pose, glove, seq=1)
    assert event["digits"][3]["joints_palm_mm"] is None
    assert event["digits"][3]["joints_deg"]["pip"] is None
    assert event["digits"][2]["joints_palm_mm"] is not None
    assert event["fps"] is None and event["latency_ms"] is None


# --------------------------------------------------------------------------- raw HTTP


def _sse_messages(resp: http.client.HTTPResponse) -> Iterator[dict[str, Any]]:
    for raw in iter(resp.readline, b""):
        line = raw.decode().rstrip("\n")
        if line.startswith("data: "):
            yield json.loads(line[len("data: ") :])


def test_events_stream_one_json_message_per_frame(glove: GloveProfile, camera: CameraModel) -> None:
    with LiveView(glove=glove, camera=camera) as view:
        assert view.url == f"http://127.0.0.1:{view.port}/"
        view.send(LiveOutput(_record(0, index_pip_deg=10.0), arrival_s=time.perf_counter()))
        conn = http.client.HTTPConnection("127.0.0.1", view.port, timeout=TIMEOUT_S)
        try:
            conn.request("GET", "/events")
            resp = conn.getresponse()
            assert resp.status == 200
            assert resp.getheader("Content-Type") == "text/event-stream"
            messages = _sse_messages(resp)
            first = next(messages)  # a new browser gets the newest frame at once
            view.send(LiveOutput(_record(1, index_pip_deg=50.0), arrival_s=time.perf_counter()))
            second = next(messages)
        finally:
            conn.close()
    assert (first["frame"], second["frame"]) == (0, 1)
    assert second["seq"] == first["seq"] + 1
    assert second["digits"][1]["joints_deg"]["pip"] == 50.0
    assert first["image"] is False and second["latency_ms"] is not None
    tip0, tip1 = (np.array(m["digits"][1]["joints_palm_mm"][3]) for m in (first, second))
    assert np.linalg.norm(tip1 - tip0) > 10.0  # the index tip moved with its PIP
    assert view.stats.sent == 2 and len(view.stats.latency_ms) == 2


def test_page_config_and_static_files_are_served(glove: GloveProfile, camera: CameraModel) -> None:
    with LiveView(glove=glove, camera=camera, title="test view") as view:
        conn = http.client.HTTPConnection("127.0.0.1", view.port, timeout=TIMEOUT_S)
        try:
            for path, ctype, needle in [
                ("/", "text/html", b'<canvas id="hand"'),
                ("/view.js", "text/javascript", b"jointScreen"),
                ("/view.css", "text/css", b"--tracked"),
            ]:
                conn.request("GET", path)
                resp = conn.getresponse()
                body = resp.read()
                assert resp.status == 200 and resp.getheader("Content-Type").startswith(ctype)
                assert needle in body
                conn.close()
            conn.request("GET", "/config.json")
            config = json.loads(conn.getresponse().read())
            conn.close()
            conn.request("GET", "/nothing-here")
            assert conn.getresponse().status == 404
            conn.close()
            # a page from another site (DNS rebinding) may not read the stream
            conn.request("GET", "/events", headers={"Host": f"evil.example:{view.port}"})
            assert conn.getresponse().status == 403
            conn.close()
            conn.request(
                "POST",
                "/control",
                body=b'{"action": "pause"}',
                headers={"Content-Type": "application/json", "X-Imageglove-Token": view.token},
            )
            assert conn.getresponse().status == 409  # a live view has nothing to pause
        finally:
            conn.close()
    assert config["title"] == "test view" and config["handedness"] == "right"
    assert [d["name"] for d in config["digits"]] == list(DIGITS)
    assert config["camera"]["width"] == camera.width
    assert config["digits"][1]["cap_rgb"] == "#{:02x}{:02x}{:02x}".format(*glove.cap_colors_rgb[1])


def test_a_browser_that_never_reads_does_not_stall_send(
    glove: GloveProfile, camera: CameraModel
) -> None:
    frames = 3000  # some 5 MB of events: far more than the sockets' buffers hold
    view = LiveView(glove=glove, camera=camera)
    stuck = socket.socket()
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stuck.settimeout(TIMEOUT_S)
    stuck.connect(("127.0.0.1", view.port))
    stuck.sendall(f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{view.port}\r\n\r\n".encode())
    reader = http.client.HTTPConnection("127.0.0.1", view.port, timeout=TIMEOUT_S)
    reader.request("GET", "/events")
    resp = reader.getresponse()
    received: list[int] = []
    try:

        def read() -> None:
            for msg in _sse_messages(resp):
                received.append(msg["frame"])
                if msg["frame"] == frames - 1:
                    return

        view.send(LiveOutput(_record(0)))
        reading = threading.Thread(target=read)
        reading.start()

        poses = [_record(i) for i in range(1, frames)]  # made before: only send() is timed

        def track() -> None:
            for i, pose in enumerate(poses, start=1):
                view.send(LiveOutput(pose, arrival_s=time.perf_counter()))
                if i % 5 == 0:
                    time.sleep(0.0005)  # let the connections' threads run between bursts

        tracking = threading.Thread(target=track)
        tracking.start()
        tracking.join(TIMEOUT_S)
        assert not tracking.is_alive(), "send() blocked on a browser that does not read"
        reading.join(TIMEOUT_S)
        assert not reading.is_alive() and received[-1] == frames - 1
        assert view.stats.dropped > 0
        # the stuck connection took frames until its socket filled, then no more
        stuck_sent = view.stats.sent - len(received)
        assert 0 < stuck_sent < len(received) / 2, (stuck_sent, len(received))
        closing = threading.Thread(target=view.close)
        closing.start()
        closing.join(TIMEOUT_S)
        assert not closing.is_alive(), "close() waited for a browser that does not read"
    finally:
        view.close()
        reader.close()
        stuck.close()


def test_a_port_in_use_is_one_line_input_error(glove: GloveProfile, camera: CameraModel) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(
            InputError,
            match=rf"^port {port} is in use; pick another with "
            r"--view PORT$",
        ):
            LiveView(glove=glove, camera=camera, port=port)


# --------------------------------------------------------------------------- replay


class _Collect:
    """A sink that keeps what it is sent."""

    def __init__(self) -> None:
        from imageglove.streams import SinkStats

        self.stats = SinkStats("collect")
        self.frames: list[int] = []

    def send(self, out: LiveOutput) -> None:
        assert math.isnan(out.arrival_s) and out.image_bgr is None
        self.frames.append(out.pose.frame_index)

    def close(self) -> None:
        pass


def _write(path: Path, records: list[HandPose]) -> Path:
    with PoseStreamWriter(path) as w:
        for r in records:
            w.write(r)
    return path


def test_replay_plays_every_frame_in_order_then_stops(tmp_path: Path) -> None:
    path = _write(tmp_path / "p.jsonl", [_record(i, timestamp_s=i / 200) for i in range(8)])
    sink = _Collect()
    with Replay.from_file(
        path, sink, glove=default_glove(), loop=False, speed=4.0
    ).start() as player:
        assert player.wait(TIMEOUT_S)
    assert sink.frames == list(range(8)) and player.frames_sent == 8


def test_replay_loops_and_pauses_and_seeks(tmp_path: Path) -> None:
    sink = _Collect()
    records = [_record(i, timestamp_s=i / 100) for i in range(5)]
    with Replay(records, sink, loop=True, speed=2.0).start() as player:
        _wait_for(lambda: len(sink.frames) >= 12, "the replay to loop")
        assert sink.frames[:12] == [0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1]
        player.pause()
        assert player.state()["playing"] is False
        # a frame taken just before the pause may still be on its way to the sink
        _wait_for(
            lambda: (
                player.frames_sent == len(sink.frames)
                and sink.frames[-1] == player.state()["position"]
            ),
            "the last frame before the pause",
        )
        n = len(sink.frames)
        player.seek(0.75)  # while paused: shows that one frame
        _wait_for(lambda: len(sink.frames) > n, "the frame seeked to")
        assert sink.frames[-1] == 3 and player.state()["position"] == 3
        player.play()
        _wait_for(lambda: len(sink.frames) > n + 3, "playing again")
        assert sink.frames[n : n + 3] == [3, 4, 0]
    assert player.wait(0)  # closed: its thread has ended


def test_replay_intervals_follow_the_timestamps() -> None:
    t = np.array([0.0, 0.1, 0.2, 5.0, 5.1, 0.0, 0.1])  # a 4.8 s gap and a clock reset
    np.testing.assert_allclose(_frame_intervals(t), [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(_frame_intervals(np.array([2.0])), [1 / 30])


def test_load_poses_says_which_line_is_bad(tmp_path: Path, glove: GloveProfile) -> None:
    good = pose_to_record(_record(0))
    bad = pose_to_record(_record(1))
    bad["digits"]["index"]["status"] = "waving"
    path = tmp_path / "p.jsonl"
    path.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(
        InputError, match=r"p\.jsonl:2: digits\.index\.status: unknown value 'waving'"
    ):
        load_poses(path, glove)
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    with pytest.raises(InputError, match="no frames"):
        load_poses(empty, glove)


def test_a_version_1_recording_replays_with_the_gloves_joints(glove: GloveProfile) -> None:
    """A file of main f392012 has no joints; the view draws the glove's at its angles."""
    poses = load_poses(Path(__file__).parent / "data/posestream-v1/poses-full.jsonl", glove)
    for pose in poses:
        event = frame_event(pose, glove, seq=1)
        got = np.array([d["joints_palm_mm"] for d in event["digits"]])
        want = glove.hand.joint_points_palm(pose.angles_rad())
        np.testing.assert_allclose(got, want, rtol=0, atol=5e-4)
        assert {d["status"] for d in event["digits"]} <= {"seen", "predicted"}


# --------------------------------------------------------------------------- the page


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not CHROMIUM.is_file():
        pytest.skip(
            "the page tests need Chromium at /usr/bin/chromium (Debian: apt install chromium)"
        )
    sync_api = pytest.importorskip(
        "playwright.sync_api",
        reason="the page tests need Playwright (pip install "
        "playwright); no browser download is needed",
    )
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def view(glove: GloveProfile, camera: CameraModel) -> Iterator[LiveView]:
    with LiveView(glove=glove, camera=camera) as v:
        yield v


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    p = browser.new_page(viewport={"width": 1100, "height": 760})
    p.set_default_timeout(TIMEOUT_S * 1000)
    try:
        yield p
    finally:
        p.close()


class _Page:
    """The page with a view behind it: send a frame, wait until the page has drawn it."""

    def __init__(self, page: Any, view: LiveView) -> None:
        self.page, self.view, self.sent = page, view, 0
        page.goto(view.url)
        page.wait_for_function("window.imageglove && window.imageglove.config")

    def show(self, pose: HandPose, **images: np.ndarray) -> None:
        self.view.send(LiveOutput(pose, arrival_s=time.perf_counter(), **images))
        self.sent += 1
        self.page.wait_for_function(f"window.imageglove.drawnSeq >= {self.sent}")

    def joint(self, digit: str, k: int) -> np.ndarray:
        return np.array(self.page.evaluate(f"window.imageglove.jointScreen('{digit}', {k})"))

    def pixel(self, xy: np.ndarray) -> np.ndarray:
        x, y = (int(round(v)) for v in xy)
        return np.array(
            self.page.evaluate(
                f"Array.from(document.getElementById('hand').getContext('2d')"
                f".getImageData({x}, {y}, 1, 1).data.slice(0, 3))"
            ),
            dtype=float,
        )

    def drawn_fraction(self) -> float:
        """Share of the 3D canvas's pixels that are not the background."""
        return float(
            self.page.evaluate("""() => {
            const c = document.getElementById('hand');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            const bg = [d[0], d[1], d[2]];  // the top-left corner is background
            let n = 0;
            for (let i = 0; i < d.length; i += 4) {
                if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1])
                    + Math.abs(d[i + 2] - bg[2]) > 30) n++;
            }
            return n / (d.length / 4);
        }""")
        )


def test_the_page_shows_a_hand_and_its_statuses(
    page: Any, view: LiveView, glove: GloveProfile
) -> None:
    ui = _Page(page, view)
    assert ui.drawn_fraction() < 0.01  # nothing drawn before the first frame
    ui.show(_record(0))
    assert ui.drawn_fraction() > 0.04
    background = ui.pixel(np.array([2.0, 2.0]))
    for digit in DIGITS:  # every phalanx is drawn where the page says its joints are
        for k in (1, 3):
            assert np.abs(ui.pixel(ui.joint(digit, k)) - background).sum() > 60, (digit, k)
    # the index tip is its cap: red dominant
    r, g, b = ui.pixel(ui.joint("index", 3))
    assert r > g + 40 and r > b + 40
    rows = page.eval_on_selector_all(
        "#digits tbody tr",
        "rows => rows.map(r => [r.dataset.digit, r.dataset.status, "
        "r.querySelector('.status').textContent])",
    )
    assert rows == [[d, s, s] for d, s in zip(DIGITS, STATUSES, strict=True)]
    assert page.get_attribute("body", "data-frames") == "1"
    assert page.get_attribute("body", "data-connection") == "live"
    assert page.inner_text("#palm-status") == "measured"
    assert page.evaluate("document.body.classList.contains('no-video')")  # no image sent


def test_a_joint_on_the_page_moves_with_its_angle(page: Any, view: LiveView) -> None:
    ui = _Page(page, view)
    ui.show(_record(0, index_pip_deg=0.0))
    tip_straight = ui.joint("index", 3)
    middle_tip = ui.joint("middle", 3)
    before = ui.pixel(tip_straight)
    ui.show(_record(1, index_pip_deg=80.0))
    tip_bent = ui.joint("index", 3)
    assert np.linalg.norm(tip_bent - tip_straight) > 25.0
    assert np.abs(ui.pixel(tip_straight) - before).sum() > 60  # the cap left that spot
    r, g, b = ui.pixel(tip_bent)
    assert r > g + 40 and r > b + 40  # and is drawn where it went
    np.testing.assert_allclose(ui.joint("middle", 3), middle_tip, atol=0.01)  # others stay
    ui.show(_record(2, index_pip_deg=80.0))  # the same angle, the same place
    np.testing.assert_allclose(ui.joint("index", 3), tip_bent, atol=0.01)


def test_dragging_orbits_the_hand(page: Any, view: LiveView) -> None:
    ui = _Page(page, view)
    ui.show(_record(0))
    joints = [ui.joint(d, 3) for d in DIGITS]
    draws = page.evaluate("window.imageglove.draws")
    box = page.locator("#hand").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 120, y + 40, steps=6)
    page.mouse.up()
    page.wait_for_function(f"window.imageglove.draws > {draws} && !window.imageglove.pending()")
    moved = [np.linalg.norm(ui.joint(d, 3) - j) for d, j in zip(DIGITS, joints, strict=True)]
    assert min(moved) > 5.0 and max(moved) > 30.0
    # the wheel zooms: the hand gets bigger on the page
    spread = np.ptp([ui.joint(d, 3) for d in DIGITS], axis=0).sum()
    draws = page.evaluate("window.imageglove.draws")
    page.mouse.wheel(0, -400)
    page.wait_for_function(f"window.imageglove.draws > {draws} && !window.imageglove.pending()")
    assert np.ptp([ui.joint(d, 3) for d in DIGITS], axis=0).sum() > 1.2 * spread


def test_the_camera_image_loads_as_mjpeg(page: Any, view: LiveView) -> None:
    ui = _Page(page, view)
    image = np.zeros((480, 640, 3), np.uint8)
    image[:, :, 1] = np.linspace(0, 255, 640, dtype=np.uint8)
    overlay = np.full((240, 320, 3), 200, np.uint8)
    ui.show(_record(0), image_bgr=image)
    page.wait_for_function("document.getElementById('video').naturalWidth > 0")
    assert page.evaluate("document.getElementById('video').naturalWidth") == 640
    assert not page.evaluate("document.body.classList.contains('no-video')")
    ui.show(_record(1), image_bgr=image, overlay_bgr=overlay)  # the overlay wins
    page.wait_for_function("document.getElementById('video').naturalWidth === 320")
    assert view.video_stats.sent >= 2


def test_a_replay_drives_the_same_page(
    page: Any, glove: GloveProfile, camera: CameraModel, tmp_path: Path
) -> None:
    records = [_record(i, index_pip_deg=8.0 * i) for i in range(12)]
    path = _write(tmp_path / "poses.jsonl", records)
    view, player = open_replay(path, glove=glove, camera=camera)
    try:
        page.goto(view.url)
        page.wait_for_function("window.imageglove && window.imageglove.frames >= 3")
        first = page.evaluate("window.imageglove.frames")
        page.wait_for_function(f"window.imageglove.frames >= {first + 15}")  # it loops
        assert page.is_visible("#replay")
        assert page.evaluate("document.body.classList.contains('no-video')")
        assert page.inner_text("#title") == "imageglove view: poses.jsonl"
        page.click("#play")  # pause
        _wait_for(lambda: not player.state()["playing"], "the page's pause")
        page.wait_for_function("document.getElementById('play').textContent === 'play'")
        page.click("#play")
        _wait_for(lambda: player.state()["playing"], "the page's play")
    finally:
        player.close()
        view.close()
