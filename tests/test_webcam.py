"""Webcams through OpenCV, tested on a fake ``cv2.VideoCapture`` (never a real camera)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.errors import InputError
from imageglove.io.realtime import LatestFrameGrabber
from imageglove.io.webcam import (
    GrantedFormat,
    WebcamRequest,
    decode_fourcc,
    open_webcam,
    parse_device,
)

MJPG = float(cv2.VideoWriter.fourcc(*"MJPG"))
YUYV = float(cv2.VideoWriter.fourcc(*"YUYV"))


class FakeDevice:
    """A camera that can be unplugged and plugged back in; call it like cv2.VideoCapture.

    It grants its native size and rate whatever is asked, MJPG only if ``mjpg_capable``,
    gives frames whose every pixel is the frame number (mod 256), and unplugs itself after
    ``unplug_after`` frames.
    """

    def __init__(
        self,
        *,
        size: tuple[int, int] = (640, 480),
        fps: float = 30.0,
        mjpg_capable: bool = False,
        unplug_after: int | None = None,
        frame_period_s: float = 0.0,
    ) -> None:
        self.size = size
        self.fps = fps
        self.mjpg_capable = mjpg_capable
        self.unplug_after = unplug_after
        self.frame_period_s = frame_period_s
        self.plugged = True
        self.frames_given = 0
        self.refuse_opens = 0  # this many opens fail (plugged back in only after them)
        self.opened_with: list[tuple[object, int]] = []
        self.sets: list[tuple[int, float]] = []
        self.script: list[np.ndarray | None] = []  # frames to give before the normal ones

    def __call__(self, target: object, api: int) -> FakeCapture:
        self.opened_with.append((target, api))
        if self.refuse_opens > 0:
            self.refuse_opens -= 1
            return FakeCapture(self, opened=False)
        return FakeCapture(self, opened=self.plugged)

    def plug_in(self) -> None:
        self.plugged = True
        self.unplug_after = None


class FakeCapture:
    """The parts of cv2.VideoCapture that open_webcam uses."""

    def __init__(self, device: FakeDevice, *, opened: bool) -> None:
        self.device = device
        self.opened = opened
        self.fourcc = YUYV

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self.opened

    def set(self, prop: int, value: float) -> bool:
        self.device.sets.append((prop, value))
        if prop == cv2.CAP_PROP_FOURCC and value == MJPG and self.device.mjpg_capable:
            self.fourcc = MJPG
        return True

    def get(self, prop: int) -> float:
        w, h = self.device.size
        return {
            cv2.CAP_PROP_FRAME_WIDTH: float(w),
            cv2.CAP_PROP_FRAME_HEIGHT: float(h),
            cv2.CAP_PROP_FPS: self.device.fps,
            cv2.CAP_PROP_FOURCC: self.fourcc,
        }.get(prop, 0.0)

    def read(self) -> tuple[bool, np.ndarray | None]:
        d = self.device
        if not self.opened:
            return False, None
        if d.unplug_after is not None and d.frames_given >= d.unplug_after:
            d.plugged = False
        if not d.plugged:
            self.opened = False  # a capture whose device went away stays dead
            return False, None
        if d.frame_period_s:
            time.sleep(d.frame_period_s)
        if d.script:
            return True, d.script.pop(0)
        w, h = d.size
        image = np.full((h, w, 3), d.frames_given % 256, np.uint8)
        d.frames_given += 1
        return True, image

    def release(self) -> None:
        self.opened = False

    def getBackendName(self) -> str:  # noqa: N802 - OpenCV's name
        return "FAKE"


def test_granted_format_is_read_back_and_described() -> None:
    device = FakeDevice(size=(640, 480), fps=30.0)
    request = WebcamRequest(0, width=1280, height=720, fps=60, mjpg=True)
    with open_webcam(request, capture_factory=device) as cam:
        assert cam.granted == GrantedFormat(640, 480, 30.0, "YUYV", "FAKE")
        assert cam.describe() == (
            "camera 0 (FAKE): asked 1280x720 @ 60 fps MJPG, got 640x480 @ 30 fps YUYV"
        )


def test_mjpg_is_granted_when_the_camera_offers_it() -> None:
    device = FakeDevice(size=(320, 240), fps=0.0, mjpg_capable=True)
    with open_webcam(WebcamRequest("/dev/video2", mjpg=True), capture_factory=device) as cam:
        assert cam.granted.fourcc == "MJPG"
        assert cam.granted.fps is None  # a driver reporting 0 fps reports none
        assert cam.describe() == (
            "camera /dev/video2 (FAKE): asked default size @ default "
            "fps MJPG, got 320x240 @ unreported fps MJPG"
        )


def test_mjpg_is_requested_before_size_and_rate() -> None:
    device = FakeDevice()
    open_webcam(
        WebcamRequest(0, width=1280, height=720, fps=60, mjpg=True), capture_factory=device
    ).close()
    props = [p for p, _ in device.sets]
    assert props[0] == cv2.CAP_PROP_FOURCC and device.sets[0][1] == MJPG
    assert props.index(cv2.CAP_PROP_FOURCC) < props.index(cv2.CAP_PROP_FRAME_WIDTH)
    assert props.index(cv2.CAP_PROP_FOURCC) < props.index(cv2.CAP_PROP_FRAME_HEIGHT)
    assert props.index(cv2.CAP_PROP_FOURCC) < props.index(cv2.CAP_PROP_FPS)
    assert (cv2.CAP_PROP_BUFFERSIZE, 1.0) in device.sets
    assert (cv2.CAP_PROP_FRAME_WIDTH, 1280.0) in device.sets
    assert (cv2.CAP_PROP_FRAME_HEIGHT, 720.0) in device.sets
    assert (cv2.CAP_PROP_FPS, 60.0) in device.sets


def test_nothing_asked_sets_only_the_buffer() -> None:
    device = FakeDevice()
    open_webcam(WebcamRequest(0), capture_factory=device).close()
    assert device.sets == [(cv2.CAP_PROP_BUFFERSIZE, 1.0)]


def test_no_camera_is_a_one_line_input_error() -> None:
    device = FakeDevice()
    device.plugged = False
    with pytest.raises(InputError) as err:
        open_webcam(WebcamRequest(3), capture_factory=device)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("camera 3: cannot open it")
    assert "cable" in message and "video file" in message


def test_missing_device_path_says_so() -> None:
    device = FakeDevice()
    device.plugged = False
    with pytest.raises(InputError, match="no such device"):
        open_webcam(WebcamRequest("/dev/imageglove-no-such-camera"), capture_factory=device)


def test_a_camera_that_gives_no_frame_is_an_error() -> None:
    device = FakeDevice(unplug_after=0)
    with pytest.raises(InputError, match="opens but gives no frame") as err:
        open_webcam(WebcamRequest(0), capture_factory=device, first_frame_timeout_s=0.05)
    assert "\n" not in str(err.value)


def test_a_camera_that_gives_grey_frames_is_an_error() -> None:
    device = FakeDevice()
    device.script = [np.zeros((480, 640), np.uint8)]
    with pytest.raises(InputError, match=r"shape \(480, 640\) uint8, not colour"):
        open_webcam(WebcamRequest(0), capture_factory=device)


def test_read_gives_the_first_frame_then_timed_frames_and_refuses_bad_ones() -> None:
    device = FakeDevice(size=(32, 24))
    with open_webcam(WebcamRequest(0), capture_factory=device) as cam:
        results = [cam.read() for _ in range(3)]
        assert [int(img[0, 0, 0]) for _, img, _ in results] == [0, 1, 2]
        times = [t for _, _, t in results]
        assert all(ok for ok, _, _ in results)
        assert 0 <= times[0] <= times[1] <= times[2]
        device.script = [np.zeros((24, 32, 3), np.float32), np.zeros((10, 10, 3), np.uint8)]
        assert cam.read()[0] is False and cam.read()[0] is False
        assert cam.bad_frames == 2
        ok, image, _ = cam.read()
        assert ok and image is not None and int(image[0, 0, 0]) == 3
    assert cam.read()[0] is False  # closed


def test_reopen_after_an_unplug() -> None:
    device = FakeDevice(size=(32, 24), unplug_after=2)
    with open_webcam(WebcamRequest(0), capture_factory=device) as cam:
        assert cam.read()[0] and cam.read()[0]
        assert cam.read()[0] is False
        with pytest.raises(InputError, match="cannot open"):
            cam.reopen()
        device.plug_in()
        device.size = (64, 48)  # it comes back in another format
        cam.reopen()
        ok, image, _ = cam.read()
        assert ok and image is not None and image.shape == (48, 64, 3)
        assert cam.granted.width == 64


@pytest.mark.parametrize(
    ("text", "device"),
    [
        ("0", 0),
        (" 2 ", 2),
        ("10", 10),
        ("/dev/video0", "/dev/video0"),
        ("/dev/v4l/by-id/usb-cam-video-index0", "/dev/v4l/by-id/usb-cam-video-index0"),
        ("rtsp://192.168.1.5/stream", "rtsp://192.168.1.5/stream"),
    ],
)
def test_parse_device(text: str, device: int | str) -> None:
    assert parse_device(text) == device


@pytest.mark.parametrize("text", ["", "   ", "-3", "1.5", "-0"])
def test_parse_device_refuses_nonsense(text: str) -> None:
    with pytest.raises(InputError, match="camera"):
        parse_device(text)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"device": -1},
        {"device": ""},
        {"device": 0, "width": 640},
        {"device": 0, "width": 0, "height": 480},
        {"device": 0, "fps": 0.0},
        {"device": 0, "buffer_size": 0},
    ],
)
def test_request_refuses_impossible_values(kwargs: dict) -> None:
    with pytest.raises(InputError):
        WebcamRequest(**kwargs)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="V4L2 device paths")
def test_device_paths_and_links_open_by_v4l2_index(tmp_path: Path) -> None:
    device = FakeDevice()
    open_webcam(WebcamRequest("/dev/video3"), capture_factory=device).close()
    link = tmp_path / "usb-cam-video-index0"
    os.symlink("/dev/video5", link)
    open_webcam(WebcamRequest(str(link)), capture_factory=device).close()
    open_webcam(WebcamRequest(1), capture_factory=device).close()
    assert device.opened_with == [(3, cv2.CAP_V4L2), (5, cv2.CAP_V4L2), (1, cv2.CAP_ANY)]


@pytest.mark.parametrize(
    ("value", "text"), [(MJPG, "MJPG"), (YUYV, "YUYV"), (0.0, ""), (float("nan"), "")]
)
def test_decode_fourcc(value: float, text: str) -> None:
    assert decode_fourcc(value) == text


def test_grabber_reconnects_an_unplugged_webcam() -> None:
    device = FakeDevice(size=(16, 12), unplug_after=5, frame_period_s=0.002)
    cam = open_webcam(WebcamRequest(0), capture_factory=device)
    with (
        cam,
        LatestFrameGrabber(
            cam, reconnect=True, stall_timeout_s=0.1, reconnect_timeout_s=10.0
        ) as grabber,
    ):
        first = grabber.next(timeout=5.0)
        assert first is not None
        device.refuse_opens = 2  # it stays away for two attempts, then comes back
        deadline = time.monotonic() + 5.0
        while device.plugged and time.monotonic() < deadline:
            time.sleep(0.005)
        assert not device.plugged
        device.plug_in()
        seen = [first.index]
        while len(seen) < 100:
            frame = grabber.next(timeout=5.0)
            assert frame is not None, grabber.ended_reason
            seen.append(frame.index)
            if frame.index >= 10:
                break
        stats = grabber.stats()
    assert seen == sorted(set(seen))
    assert seen[-1] >= 10  # the index went on counting after the reconnect
    assert stats.reconnects == 1
    assert grabber.ended_reason is None
