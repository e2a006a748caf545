"""Recordings replayed as cameras, and the latest-frame grabber (no camera, no display)."""

from __future__ import annotations

import itertools
import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.errors import InputError
from imageglove.io.realtime import GrabberStats, LatestFrameGrabber, ReplayCamera


def numbered(n: int, *, size: tuple[int, int] = (8, 6)) -> list[np.ndarray]:
    """Frames whose every pixel is the frame number."""
    w, h = size
    return [np.full((h, w, 3), k, np.uint8) for k in range(n)]


class FakeClock:
    """A clock that only moves when something sleeps on it (or the test moves it)."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


class ScriptedCamera:
    """A camera that gives ``sessions[k]`` frames after its k-th open, then nothing.

    ``refuse`` opens fail before each successful reopen; ``exhausted`` after the last
    session if ``ends``.
    """

    def __init__(
        self,
        sessions: list[int],
        *,
        refuse: int = 0,
        ends: bool = False,
        period_s: float = 0.0,
        name: str = "camera 0",
    ) -> None:
        self.name = name
        self.sessions = sessions
        self.refuse = refuse
        self.ends = ends
        self.period_s = period_s
        self.session = 0
        self.left = sessions[0]
        self.given = 0
        self.reopen_calls = 0
        self._refused = 0

    @property
    def exhausted(self) -> bool:
        return self.ends and self.session == len(self.sessions) - 1 and self.left == 0

    def read(self) -> tuple[bool, np.ndarray | None, float]:
        if self.period_s:
            time.sleep(self.period_s)
        if self.left == 0:
            return False, None, self.given * 0.01
        self.left -= 1
        self.given += 1
        return True, np.full((2, 2, 3), (self.given - 1) % 256, np.uint8), (self.given - 1) * 0.01

    def reopen(self) -> None:
        self.reopen_calls += 1
        if self._refused < self.refuse or self.session + 1 >= len(self.sessions):
            self._refused += 1
            raise InputError(f"{self.name}: cannot open it")
        self._refused = 0
        self.session += 1
        self.left = self.sessions[self.session]


def grab_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("grab ")]


# -- ReplayCamera ---------------------------------------------------------------------


@pytest.mark.parametrize("speed", [1.0, 2.0, 0.5])
def test_replay_paces_frames_at_its_fps(speed: float) -> None:
    clock = FakeClock()
    cam = ReplayCamera.from_images(
        numbered(10), fps=25.0, speed=speed, clock=clock, sleep=clock.sleep
    )
    start = clock.now
    for k in range(10):
        ok, image, t = cam.read()
        assert ok and image is not None and int(image[0, 0, 0]) == k
        assert t == pytest.approx(k / 25.0, abs=1e-12)  # the recording's timestamps
        assert clock.now - start == pytest.approx(k / 25.0 / speed, abs=1e-9)  # paced
    assert cam.read() == (False, None, pytest.approx(9 / 25.0))
    assert cam.exhausted


def test_replay_keeps_running_when_the_reader_is_late() -> None:
    clock = FakeClock()
    cam = ReplayCamera.from_images(numbered(30), fps=10.0, clock=clock, sleep=clock.sleep)
    cam.read()
    clock.now += 1.0  # the reader is away for ten frame periods
    overdue = [cam.read() for _ in range(10)]
    assert [t for _, _, t in overdue] == pytest.approx([k / 10 for k in range(1, 11)])
    assert clock.sleeps == []  # overdue frames come at once
    cam.read()  # frame 11 is due 1.1 s after the first read, not 0.1 s after the last
    assert clock.sleeps == [pytest.approx(0.1)]


def test_replay_loops_with_timestamps_continuing() -> None:
    clock = FakeClock()
    cam = ReplayCamera.from_images(numbered(3), fps=10.0, loop=True, clock=clock, sleep=clock.sleep)
    reads = [cam.read() for _ in range(7)]
    assert [int(img[0, 0, 0]) for _, img, _ in reads] == [0, 1, 2, 0, 1, 2, 0]
    assert [t for _, _, t in reads] == pytest.approx([k / 10 for k in range(7)])
    assert not cam.exhausted


def test_replay_reopen_plays_again_with_timestamps_continuing() -> None:
    clock = FakeClock()
    cam = ReplayCamera.from_images(numbered(2), fps=10.0, clock=clock, sleep=clock.sleep)
    assert [cam.read()[2] for _ in range(2)] == pytest.approx([0.0, 0.1])
    assert cam.read()[0] is False and cam.exhausted
    cam.reopen()
    assert not cam.exhausted
    assert [cam.read()[2] for _ in range(2)] == pytest.approx([0.2, 0.3])


def test_replay_of_an_image_folder(tmp_path: Path) -> None:
    for k, image in enumerate(numbered(3, size=(16, 12))):
        cv2.imwrite(str(tmp_path / f"{k:04d}.png"), image)
    clock = FakeClock()
    cam = ReplayCamera(tmp_path, fps=5.0, clock=clock, sleep=clock.sleep)
    reads = [cam.read() for _ in range(3)]
    assert [int(img[0, 0, 0]) for _, img, _ in reads] == [0, 1, 2]
    assert [t for _, _, t in reads] == pytest.approx([0.0, 0.2, 0.4])
    assert clock.now - 100.0 == pytest.approx(0.4)
    assert cam.name == f"replay of {tmp_path}"
    cam.close()


def test_replay_of_a_video_uses_its_timestamps(tmp_path: Path) -> None:
    path = tmp_path / "take.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 20.0, (32, 32))
    assert writer.isOpened()
    for image in numbered(6, size=(32, 32)):
        writer.write(image * 40)
    writer.release()
    clock = FakeClock()
    with ReplayCamera(path, clock=clock, sleep=clock.sleep) as cam:
        times = []
        while True:
            ok, _, t = cam.read()
            if not ok:
                break
            times.append(t)
    assert times == pytest.approx([k / 20.0 for k in range(6)], abs=1e-3)
    assert clock.now - 100.0 == pytest.approx(5 / 20.0, abs=1e-3)


def test_replay_refuses_what_it_cannot_play(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such video file or image folder"):
        ReplayCamera(tmp_path / "missing.mp4")
    with pytest.raises(InputError, match="no images"):
        ReplayCamera(tmp_path)
    with pytest.raises(InputError, match="holds no frame"):
        ReplayCamera.from_images([], fps=30.0)
    with pytest.raises(InputError, match="image 1"):
        ReplayCamera.from_images([numbered(1)[0], np.zeros((4, 4), np.uint8)], fps=30.0)
    with pytest.raises(InputError, match="speed"):
        ReplayCamera.from_images(numbered(1), fps=30.0, speed=0.0)


def test_replay_close_interrupts_a_waiting_read() -> None:
    cam = ReplayCamera.from_images(numbered(2), fps=0.1)  # the next frame in 10 s
    assert cam.read()[0]
    result: list[tuple] = []
    reader = threading.Thread(target=lambda: result.append(cam.read()))
    reader.start()
    time.sleep(0.05)
    cam.close()
    reader.join(timeout=5.0)
    assert not reader.is_alive()
    assert result[0][0] is False


# -- LatestFrameGrabber ---------------------------------------------------------------


def test_a_slow_consumer_gets_the_newest_frame_and_stale_ones_are_dropped() -> None:
    cam = ReplayCamera.from_images(numbered(40), fps=100.0)
    delivered = []
    with cam, LatestFrameGrabber(cam) as grabber:
        while True:
            newest_before = grabber.stats().captured - 1
            frame = grabber.next(timeout=5.0)
            if frame is None:
                break
            # never an old frame from a queue: at least the newest one when we asked
            assert frame.index >= newest_before
            assert frame.timestamp_s == pytest.approx(frame.index / 100.0)
            assert int(frame.image_bgr[0, 0, 0]) == frame.index
            delivered.append(frame)
            time.sleep(0.05)  # "processing" takes five frame periods
        stats = grabber.stats()
    indices = [f.index for f in delivered]
    assert indices == sorted(set(indices))  # strictly increasing
    assert stats.captured == 40
    assert stats.dropped > 0
    assert stats.delivered == len(delivered) < 40
    assert stats.delivered + stats.dropped == stats.captured
    assert grabber.ended_reason == "replay of 40 images ended after 40 frames"
    arrivals = [f.arrival_s for f in delivered]
    assert all(math.isfinite(a) for a in arrivals) and arrivals == sorted(arrivals)


def test_a_fast_consumer_gets_nearly_every_frame() -> None:
    cam = ReplayCamera.from_images(numbered(30), fps=50.0)
    with cam, LatestFrameGrabber(cam) as grabber:
        indices = [frame.index for frame in grabber]
        stats = grabber.stats()
    assert indices == sorted(set(indices))
    assert indices[-1] == 29
    assert stats.delivered == len(indices) >= 24
    assert stats.delivered + stats.dropped == 30


def test_an_unplugged_camera_ends_the_run_cleanly_with_every_frame_accounted() -> None:
    cam = ScriptedCamera([12])
    with LatestFrameGrabber(cam, stall_timeout_s=0.1) as grabber:
        indices = [frame.index for frame in grabber]
        stats = grabber.stats()
        assert grabber.ended
    assert indices[-1] == 11  # the last frame before the unplug is not lost
    assert indices == sorted(set(indices))
    assert stats.delivered + stats.dropped == stats.captured == 12
    assert grabber.ended_reason == (
        "camera 0 stopped sending frames after 12 frames "
        "(unplugged?); pass --reconnect to wait for it"
    )
    assert cam.reopen_calls == 0


def test_reconnect_resumes_after_an_unplug_and_the_index_goes_on() -> None:
    cam = ScriptedCamera([5, 5], refuse=2, ends=True, period_s=0.003)
    with LatestFrameGrabber(cam, reconnect=True, stall_timeout_s=0.1) as grabber:
        frames = list(grabber)
        stats = grabber.stats()
    indices = [f.index for f in frames]
    assert indices == sorted(set(indices))
    # the last frame before the unplug waits through the reconnect, so it is delivered
    assert 4 in indices and indices[-1] == 9
    assert stats.reconnects == 1
    assert cam.reopen_calls == 3  # two refused, one that worked
    assert stats.captured == 10
    assert grabber.ended_reason == "camera 0 ended after 10 frames"


def test_reconnect_gives_up_after_its_timeout() -> None:
    cam = ScriptedCamera([3])  # never comes back
    with LatestFrameGrabber(
        cam, reconnect=True, stall_timeout_s=0.05, reconnect_timeout_s=0.3
    ) as grabber:
        assert [f.index for f in grabber][-1] == 2
    assert cam.reopen_calls >= 2
    assert grabber.ended_reason == (
        "camera 0 stopped sending frames after 3 frames "
        "(unplugged?) and did not come back within 0.3 s"
    )


def test_a_camera_that_raises_ends_the_run_with_the_reason() -> None:
    class Broken(ScriptedCamera):
        def read(self) -> tuple[bool, np.ndarray | None, float]:
            if self.given == 2:
                raise cv2.error("driver exploded")
            return super().read()

    with LatestFrameGrabber(Broken([10])) as grabber:
        assert [f.index for f in grabber][-1] == 1
    assert grabber.ended_reason is not None
    assert grabber.ended_reason.startswith("camera 0 failed after 2 frames: ")
    assert "driver exploded" in grabber.ended_reason


def test_capture_fps_is_measured_on_the_grabber_clock() -> None:
    ticks = itertools.count()
    cam = ScriptedCamera([20], ends=True)
    with LatestFrameGrabber(cam, clock=lambda: next(ticks) * 0.01) as grabber:
        list(grabber)
        stats = grabber.stats()
    assert stats.capture_fps == pytest.approx(100.0)


def test_next_times_out_without_ending_and_close_joins_the_thread() -> None:
    cam = ReplayCamera.from_images(numbered(3), fps=1.0, loop=True)
    grabber = LatestFrameGrabber(cam)
    try:
        first = grabber.next(timeout=5.0)
        assert first is not None and first.index == 0
        assert grabber.next(timeout=0.05) is None  # frame 1 is a second away
        assert not grabber.ended
        assert len(grab_threads()) == 1
    finally:
        cam.close()  # wakes the read the thread is waiting in
        grabber.close()
    assert grab_threads() == []
    assert grabber.ended
    grabber.close()  # idempotent
    assert grabber.next(timeout=1.0) is None
    assert list(grabber) == []


def test_close_while_running_is_not_an_ended_reason() -> None:
    cam = ReplayCamera.from_images(numbered(5), fps=200.0, loop=True)
    with cam, LatestFrameGrabber(cam) as grabber:
        assert grabber.next(timeout=5.0) is not None
    assert grab_threads() == []
    assert grabber.ended_reason is None
    stats = grabber.stats()
    assert stats.delivered + stats.dropped == stats.captured


def test_grabber_refuses_impossible_timeouts() -> None:
    cam = ScriptedCamera([1])
    with pytest.raises(InputError, match="stall timeout"):
        LatestFrameGrabber(cam, stall_timeout_s=0.0)
    with pytest.raises(InputError, match="reconnect timeout"):
        LatestFrameGrabber(cam, reconnect_timeout_s=-1.0)
    assert grab_threads() == []


def test_stats_describe() -> None:
    assert GrabberStats(312, 250, 62, 0, 29.94).describe() == (
        "312 frames captured at 29.9 fps, 250 processed, 62 dropped (stale)"
    )
    assert GrabberStats(3, 1, 2, 2, math.nan).describe() == (
        "3 frames captured, 1 processed, 2 dropped (stale), 2 reconnects"
    )
