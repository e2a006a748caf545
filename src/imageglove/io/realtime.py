"""Live frames without a backlog: recordings replayed as cameras, and a latest-frame grabber.

A camera keeps producing frames whether or not anyone keeps up. :class:`LatestFrameGrabber`
reads one on a background thread and holds only the newest frame, so a slow consumer
always gets the most recent frame and the ones it missed are counted as dropped, never
queued. :class:`ReplayCamera` plays a video, an image folder or in-memory images at their
recorded pace, so the same live code path can be exercised and benchmarked without a camera.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from imageglove.errors import InputError
from imageglove.io.sources import Frame, iter_frames

#: A camera that fails for this long is taken to have stopped (unplugged, or hung).
STALL_TIMEOUT_S = 1.0
#: With ``reconnect``, how long to keep trying to reopen a camera that stopped.
RECONNECT_TIMEOUT_S = 60.0
#: First and longest wait between reopen attempts; the wait doubles in between.
RECONNECT_BACKOFF_S = (0.1, 2.0)
#: Pause between reads of a camera that returned no frame (avoids spinning on a dead one).
RETRY_INTERVAL_S = 0.01
#: Frames over which :attr:`GrabberStats.capture_fps` is measured.
FPS_WINDOW = 60


class Camera(Protocol):
    """What :class:`LatestFrameGrabber` needs: :class:`~imageglove.io.webcam.Webcam` and
    :class:`ReplayCamera` both have it."""

    @property
    def name(self) -> str:
        """How messages name the camera, e.g. ``"camera 0"``."""
        ...

    @property
    def exhausted(self) -> bool:
        """True once no frame will ever come again (a recording that has ended)."""
        ...

    def read(self) -> tuple[bool, np.ndarray | None, float]:
        """``(ok, image_bgr, t)``: blocks until the next frame; ``t`` in seconds."""
        ...

    def reopen(self) -> None:
        """Open the device again; raises when it cannot yet."""
        ...


class ReplayCamera:
    """A recording played as if it were a camera.

    :meth:`read` blocks until the next frame is due at the recording's own pace (its
    timestamps divided by ``speed``), counted on the wall clock from the first read, so
    the recording runs on whether or not the reader keeps up. A reader that comes late
    gets the overdue frame at once; :class:`LatestFrameGrabber` then drops the stale ones.

    Parameters
    ----------
    source : str or Path
        A video file (its own timestamps) or an image folder (``index / fps``).
    fps : float, frames/s
        An image folder's frame rate (and a video's when its container has none).
    speed : float
        Playback speed factor (2.0 plays twice as fast); timestamps stay the recording's.
    loop : bool
        Start again after the last frame, timestamps continuing.
    clock, sleep : callable, optional
        Time source and sleep, for tests; by default ``time.perf_counter`` and a wait that
        :meth:`close` interrupts.

    Raises
    ------
    InputError
        The recording is missing, unreadable or holds no frame; an option is out of range.
    """

    def __init__(
        self,
        source: str | Path,
        *,
        fps: float = 30.0,
        speed: float = 1.0,
        loop: bool = False,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], object] | None = None,
    ) -> None:
        path = Path(source)
        self._setup(
            lambda: iter_frames(path, fps=fps),
            name=f"replay of {path}",
            fps=fps,
            speed=speed,
            loop=loop,
            clock=clock,
            sleep=sleep,
        )

    @classmethod
    def from_images(
        cls,
        images: Sequence[np.ndarray],
        *,
        fps: float,
        speed: float = 1.0,
        loop: bool = False,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], object] | None = None,
    ) -> ReplayCamera:
        """Replay in-memory BGR images, ``(H, W, 3) uint8`` each, with timestamps
        ``index / fps`` (for tests and benchmarks)."""
        for k, image in enumerate(images):
            if not (
                isinstance(image, np.ndarray)
                and image.dtype == np.uint8
                and image.ndim == 3
                and image.shape[2] == 3
            ):
                raise InputError(f"image {k} is not a BGR (H, W, 3) uint8 array")
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(f"--fps must be positive, got {fps}")
        frames = [Frame(k, k / fps, image) for k, image in enumerate(images)]
        camera = cls.__new__(cls)
        camera._setup(
            lambda: frames,
            name=f"replay of {len(frames)} images",
            fps=fps,
            speed=speed,
            loop=loop,
            clock=clock,
            sleep=sleep,
        )
        return camera

    def _setup(
        self,
        open_frames: Callable[[], Iterable[Frame]],
        *,
        name: str,
        fps: float,
        speed: float,
        loop: bool,
        clock: Callable[[], float],
        sleep: Callable[[float], object] | None,
    ) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise InputError(f"replay speed must be positive, got {speed}")
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(f"--fps must be positive, got {fps}")
        self.name = name
        self._open_frames = open_frames
        self._fps = fps
        self._speed = speed
        self._loop = loop
        self._clock = clock
        self._wake = threading.Event()
        self._sleep: Callable[[float], object] = sleep if sleep is not None else self._wake.wait
        self._lock = threading.Lock()
        self._closed = False
        self._exhausted = False
        self._last_t = math.nan
        self._origin: tuple[float, float] | None = None  # (clock at first read, its media t)
        self._timeline = self._play(None)
        # the first frame is read now, so a bad recording fails here and not in a thread
        self._ahead = next(self._timeline, None)
        if self._ahead is None:
            self._timeline.close()
            raise InputError(f"{name}: the recording holds no frame")

    @property
    def exhausted(self) -> bool:
        """True after the last frame of a recording that does not loop, or after
        :meth:`close`."""
        return self._exhausted

    def _play(self, start_s: float | None) -> Generator[tuple[float, np.ndarray], None, None]:
        """``(media t, image)`` for the recording, looped if asked; ``start_s`` shifts the
        first frame to that time (None keeps the recording's own timestamps)."""
        offset = 0.0
        while True:
            first = last = math.nan
            n = 0
            frames = iter(self._open_frames())
            try:
                for frame in frames:
                    if n == 0:
                        first = frame.timestamp_s
                        if start_s is not None:
                            offset, start_s = start_s - first, None
                    last = frame.timestamp_s
                    n += 1
                    yield offset + frame.timestamp_s, frame.image_bgr
            finally:
                if isinstance(frames, Generator):
                    frames.close()  # releases a video file now, not when collected
            if n == 0 or not self._loop:
                return
            gap = (last - first) / (n - 1) if n > 1 else 1.0 / self._fps
            offset += last - first + gap

    def read(self) -> tuple[bool, np.ndarray | None, float]:
        """The next frame, when it is due.

        Returns
        -------
        ok : bool
            False once the recording has ended (see :attr:`exhausted`) or after :meth:`close`.
        image_bgr : (H, W, 3) uint8 or None
        t : float, s
            The frame's timestamp in the recording (continuing across loops).
        """
        with self._lock:
            if self._closed or self._ahead is None:
                self._exhausted = True
                return False, None, self._last_t
            media_t, image = self._ahead
            if self._origin is None:
                self._origin = (self._clock(), media_t)
            clock0, media0 = self._origin
            # decode the next frame while this one is not yet due
            self._ahead = next(self._timeline, None)
            delay = clock0 + (media_t - media0) / self._speed - self._clock()
            if delay > 0:
                self._sleep(delay)
            if self._closed:
                return False, None, self._last_t
            self._last_t = media_t
            return True, image, media_t

    def reopen(self) -> None:
        """Play the recording again from its start, timestamps continuing."""
        with self._lock:
            self._timeline.close()
            start = self._last_t + 1.0 / self._fps if math.isfinite(self._last_t) else None
            self._timeline = self._play(start)
            self._ahead = next(self._timeline, None)
            self._origin = None
            self._exhausted = False
            self._closed = False
            self._wake.clear()

    def close(self) -> None:
        """Stop: a :meth:`read` waiting for its frame returns at once (idempotent)."""
        self._closed = True
        self._exhausted = True
        self._wake.set()
        with self._lock:
            self._timeline.close()

    def __enter__(self) -> ReplayCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class GrabberStats:
    """Counts of a :class:`LatestFrameGrabber` run.

    Attributes
    ----------
    captured : int
        Frames received from the camera.
    delivered : int
        Frames handed to the consumer.
    dropped : int
        Frames overwritten by a newer one before the consumer took them.
    reconnects : int
        Times the camera was reopened after it stopped.
    capture_fps : float, frames/s
        Rate frames arrived from the camera over the last frames; NaN before two frames.
    """

    captured: int
    delivered: int
    dropped: int
    reconnects: int
    capture_fps: float

    def describe(self) -> str:
        """One line, e.g. ``"312 frames captured at 30.0 fps, 250 processed, 62 dropped"``."""
        rate = f" at {self.capture_fps:.1f} fps" if math.isfinite(self.capture_fps) else ""
        text = (
            f"{self.captured} frames captured{rate}, {self.delivered} processed, "
            f"{self.dropped} dropped (stale)"
        )
        if self.reconnects:
            text += f", {self.reconnects} reconnect{'s' if self.reconnects > 1 else ''}"
        return text


class LatestFrameGrabber:
    """Read a camera on a background thread and keep only its newest frame.

    :meth:`next` (or iterating) returns the newest frame not returned yet; frames that a
    newer one overwrote before they were taken are counted as dropped. Frames carry
    ``index`` (the count of frames received, continuing across reconnects),
    ``timestamp_s`` from the camera and ``arrival_s`` = ``clock()`` when the thread got it.

    When the camera fails for ``stall_timeout_s`` (or a recording ends) the iteration ends
    after the last frame, and :attr:`ended_reason` says why. With ``reconnect`` the camera
    is reopened instead, with a growing wait between attempts, for up to
    ``reconnect_timeout_s``.

    Parameters
    ----------
    camera : Camera
        Used only by the grabber's thread while it runs; close it after the grabber.
    reconnect : bool
    reconnect_timeout_s : float, s
        ``math.inf`` waits for ever.
    stall_timeout_s : float, s
    clock : callable
        ``time.perf_counter`` unless testing.
    """

    def __init__(
        self,
        camera: Camera,
        *,
        reconnect: bool = False,
        reconnect_timeout_s: float = RECONNECT_TIMEOUT_S,
        stall_timeout_s: float = STALL_TIMEOUT_S,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not reconnect_timeout_s > 0:
            raise InputError(f"reconnect timeout must be positive, got {reconnect_timeout_s}")
        if not stall_timeout_s > 0:
            raise InputError(f"stall timeout must be positive, got {stall_timeout_s}")
        self.camera = camera
        self.reconnect = reconnect
        self.reconnect_timeout_s = reconnect_timeout_s
        self.stall_timeout_s = stall_timeout_s
        self.ended_reason: str | None = None
        self._clock = clock
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._latest: Frame | None = None
        self._ended = False
        self._captured = 0
        self._delivered = 0
        self._dropped = 0
        self._reconnects = 0
        self._arrivals: deque[float] = deque(maxlen=FPS_WINDOW)
        self._thread = threading.Thread(target=self._run, name=f"grab {camera.name}", daemon=True)
        self._thread.start()

    # -- the grab thread -------------------------------------------------------------
    def _run(self) -> None:
        reason: str | None = None
        try:
            reason = self._grab()
        except Exception as exc:  # the consumer gets a reason rather than a hang
            reason = f"{self.camera.name} failed after {self._captured} frames: {exc}"
        finally:
            with self._cond:
                if not self._stop.is_set():
                    self.ended_reason = reason
                self._ended = True
                self._cond.notify_all()

    def _grab(self) -> str | None:
        """Read until stopped; the reason the frames ended, or None when closed."""
        cam = self.camera
        last_ok = self._clock()
        while not self._stop.is_set():
            ok, image, t = cam.read()
            now = self._clock()
            if self._stop.is_set():
                return None
            if ok and image is not None:
                last_ok = now
                with self._cond:
                    if self._latest is not None:
                        self._dropped += 1
                    self._latest = Frame(self._captured, float(t), image, arrival_s=now)
                    self._captured += 1
                    self._arrivals.append(now)
                    self._cond.notify_all()
                continue
            if cam.exhausted:
                return f"{cam.name} ended after {self._captured} frames"
            if now - last_ok < self.stall_timeout_s:
                self._stop.wait(RETRY_INTERVAL_S)
                continue
            stopped = (
                f"{cam.name} stopped sending frames after {self._captured} frames (unplugged?)"
            )
            if not self.reconnect:
                return f"{stopped}; pass --reconnect to wait for it"
            if not self._reopen():
                if self._stop.is_set():
                    return None
                return f"{stopped} and did not come back within {self.reconnect_timeout_s:g} s"
            last_ok = self._clock()
        return None

    def _reopen(self) -> bool:
        """Try to reopen the camera until it works, the timeout passes or we are closed."""
        deadline = self._clock() + self.reconnect_timeout_s
        wait, longest = RECONNECT_BACKOFF_S
        while not self._stop.is_set():
            try:
                self.camera.reopen()
            except (InputError, cv2.error, OSError):
                pass
            else:
                with self._cond:
                    self._reconnects += 1
                    self._arrivals.clear()
                return True
            remaining = deadline - self._clock()
            if remaining <= 0:
                return False
            self._stop.wait(min(wait, remaining))
            wait = min(2 * wait, longest)
        return False

    # -- the consumer side -----------------------------------------------------------
    @property
    def ended(self) -> bool:
        """True once no frame will come: the camera ended, failed, or :meth:`close`."""
        return self._ended

    def next(self, timeout: float | None = None) -> Frame | None:
        """The newest frame not yet returned, waiting up to ``timeout`` seconds for one.

        Returns
        -------
        Frame or None
            None when the timeout passed, or the frames have ended (see :attr:`ended`).
        """
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not None or self._ended, timeout)
            frame, self._latest = self._latest, None
            if frame is not None:
                self._delivered += 1
            return frame

    def __iter__(self) -> Iterator[Frame]:
        while True:
            frame = self.next()
            if frame is None:
                return
            yield frame

    def stats(self) -> GrabberStats:
        """The counts so far."""
        with self._cond:
            a = self._arrivals
            span = a[-1] - a[0] if len(a) > 1 else 0.0
            fps = (len(a) - 1) / span if span > 0 else math.nan
            return GrabberStats(
                self._captured, self._delivered, self._dropped, self._reconnects, fps
            )

    def close(self, *, join_timeout_s: float = 5.0) -> None:
        """Stop the thread and wait for it (idempotent).

        The thread finishes the camera read in progress first (one frame period); a
        frame still waiting to be taken counts as dropped.
        """
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(join_timeout_s)
        with self._cond:
            self._ended = True
            if self._latest is not None:
                self._latest = None
                self._dropped += 1
            self._cond.notify_all()

    def __enter__(self) -> LatestFrameGrabber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
