"""Webcams through OpenCV: what was asked for, what the camera granted, timed frames.

A camera is named by an index (``0``) or a device path (``/dev/video0``, or a stable
``/dev/v4l/by-id/...`` link). :func:`open_webcam` requests a format, reads back what the
driver actually granted, and checks that a first colour frame arrives before returning.
:meth:`Webcam.read` times every frame on ``time.perf_counter`` as it is grabbed.
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from imageglove.errors import InputError

#: How long :func:`open_webcam` waits for the first frame of a camera that has opened.
FIRST_FRAME_TIMEOUT_S = 3.0

#: ``(device, api_preference) -> capture``; ``cv2.VideoCapture`` or a test double with its
#: ``isOpened``, ``set``, ``get``, ``read``, ``release`` and ``getBackendName`` methods.
CaptureFactory = Callable[[Any, int], Any]

_DEV_VIDEO = re.compile(r"/dev/video(\d+)")

_WHAT_TO_DO = (
    "check the cable, close other programs using the camera, or pass a video "
    "file or image folder instead"
)


@dataclass(frozen=True)
class WebcamRequest:
    """The capture format to ask a camera for; ``None`` leaves the camera's default.

    Attributes
    ----------
    device : int or str
        A camera index (0, 1, ...) or a device path such as ``/dev/video0``.
    width, height : int or None, px
        Requested frame size; give both or neither.
    fps : float or None, frames/s
        Requested frame rate.
    mjpg : bool
        Ask for Motion-JPEG, which many USB cameras need for high resolutions and rates.
    buffer_size : int
        Frames the driver may queue (``CAP_PROP_BUFFERSIZE``); 1 keeps frames fresh.
    """

    device: int | str
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    mjpg: bool = False
    buffer_size: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.device, int) and self.device < 0:
            raise InputError(f"camera index must be 0 or more, got {self.device}")
        if isinstance(self.device, str) and not self.device.strip():
            raise InputError(
                "camera device is empty; give an index such as 0 or a path such as /dev/video0"
            )
        if (self.width is None) != (self.height is None):
            raise InputError("give both a camera width and height, or neither")
        for label, value in (("width", self.width), ("height", self.height)):
            if value is not None and value <= 0:
                raise InputError(f"camera {label} must be positive, got {value}")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"camera fps must be positive, got {self.fps}")
        if self.buffer_size < 1:
            raise InputError(f"camera buffer size must be 1 or more, got {self.buffer_size}")

    def describe(self) -> str:
        """What was asked, e.g. ``"1280x720 @ 60 fps MJPG"``."""
        size = f"{self.width}x{self.height}" if self.width is not None else "default size"
        rate = f"{self.fps:g} fps" if self.fps is not None else "default fps"
        return f"{size} @ {rate}" + (" MJPG" if self.mjpg else "")


@dataclass(frozen=True)
class GrantedFormat:
    """What the camera actually delivers.

    Attributes
    ----------
    width, height : int, px
        Size of the frames it gives (measured on the first frame).
    fps : float or None, frames/s
        The rate the driver reports; ``None`` when it reports none.
    fourcc : str
        Pixel format such as ``"MJPG"`` or ``"YUYV"``; ``""`` when the driver does not say.
    backend : str
        OpenCV's capture backend, e.g. ``"V4L2"``, ``"MSMF"``, ``"AVFOUNDATION"``.
    """

    width: int
    height: int
    fps: float | None
    fourcc: str
    backend: str

    def describe(self) -> str:
        """E.g. ``"640x480 @ 30 fps YUYV"``."""
        rate = f"{self.fps:g} fps" if self.fps is not None else "unreported fps"
        return f"{self.width}x{self.height} @ {rate}" + (f" {self.fourcc}" if self.fourcc else "")


def parse_device(text: str) -> int | str:
    """A camera index from digits (``"0"`` -> 0), otherwise a device path or URL.

    Raises
    ------
    InputError
        Empty text, or a number that is not an index (``"-3"``, ``"1.5"``).
    """
    s = text.strip()
    if not s:
        raise InputError(
            "camera device is empty; give an index such as 0 or a path such as /dev/video0"
        )
    if s.isdigit():
        return int(s)
    try:
        float(s)
    except ValueError:
        return s
    raise InputError(
        f"camera {text!r} is not an index; give 0, 1, ... or a device path such as /dev/video0"
    )


def camera_name(device: int | str) -> str:
    """``"camera 0"`` or ``"camera /dev/video0"``: how messages name a device."""
    return f"camera {device}"


def decode_fourcc(value: float) -> str:
    """The four characters of OpenCV's ``CAP_PROP_FOURCC`` number; ``""`` if not printable."""
    if not math.isfinite(value):
        return ""
    code = int(value) & 0xFFFFFFFF
    chars = [chr((code >> (8 * k)) & 0xFF) for k in range(4)]
    if not all(c.isprintable() and c.isascii() and c != "\x00" for c in chars):
        return ""
    return "".join(chars).strip()


def capture_target(device: int | str) -> tuple[int | str, int]:
    """What to hand ``cv2.VideoCapture``: V4L2 device paths (and links to them, such as
    ``/dev/v4l/by-id/...``) become indices, because OpenCV's V4L2 backend opens by index."""
    if isinstance(device, int):
        return device, cv2.CAP_ANY
    match = _DEV_VIDEO.fullmatch(os.path.realpath(device))
    if match is not None and sys.platform.startswith("linux"):
        return int(match.group(1)), cv2.CAP_V4L2
    return device, cv2.CAP_ANY


@contextmanager
def _quiet_opencv() -> Iterator[None]:
    # OpenCV logs several lines of its own when a device is absent; our error says it in one.
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


def _is_colour(image: Any) -> bool:
    return (
        isinstance(image, np.ndarray)
        and image.dtype == np.uint8
        and image.ndim == 3
        and image.shape[2] == 3
        and image.shape[0] > 0
        and image.shape[1] > 0
    )


class Webcam:
    """An open camera; frames come from :meth:`read`. Make one with :func:`open_webcam`.

    Attributes
    ----------
    request : WebcamRequest
    granted : GrantedFormat
        What the camera delivers (refreshed by :meth:`reopen`).
    name : str
        ``"camera 0"``: how messages name it.
    origin_s : float, s
        The ``time.perf_counter()`` that :meth:`read` timestamps count from.
    bad_frames : int
        Frames refused for a wrong shape or dtype (a driver hiccup).
    """

    def __init__(
        self,
        request: WebcamRequest,
        *,
        capture_factory: CaptureFactory,
        first_frame_timeout_s: float,
    ) -> None:
        self.request = request
        self.name = camera_name(request.device)
        self.bad_frames = 0
        self._factory = capture_factory
        self._first_frame_timeout_s = first_frame_timeout_s
        self._cap: Any = None
        self._pending: tuple[np.ndarray, float] | None = None
        self.origin_s = time.perf_counter()
        self.granted = self._open()

    @property
    def exhausted(self) -> bool:
        """Always False: a camera that stops may come back (see :meth:`reopen`)."""
        return False

    def _open(self) -> GrantedFormat:
        """Open the device, apply the request, check a first frame; the granted format."""
        r = self.request
        target, api = capture_target(r.device)
        with _quiet_opencv():
            cap = self._factory(target, api)
            if not cap.isOpened():
                cap.release()
                raise InputError(self._cannot_open())
            try:
                # V4L2 only offers the larger sizes and rates in MJPG, so the pixel format
                # has to be chosen before the size and rate are.
                if r.mjpg:
                    cap.set(cv2.CAP_PROP_FOURCC, float(cv2.VideoWriter.fourcc(*"MJPG")))
                cap.set(cv2.CAP_PROP_BUFFERSIZE, float(r.buffer_size))
                if r.width is not None and r.height is not None:
                    cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(r.width))
                    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(r.height))
                if r.fps is not None:
                    cap.set(cv2.CAP_PROP_FPS, float(r.fps))
                image, t = self._first_frame(cap)
                fps = float(cap.get(cv2.CAP_PROP_FPS))
                granted = GrantedFormat(
                    width=int(image.shape[1]),
                    height=int(image.shape[0]),
                    fps=fps if math.isfinite(fps) and fps > 0 else None,
                    fourcc=decode_fourcc(float(cap.get(cv2.CAP_PROP_FOURCC))),
                    backend=str(cap.getBackendName()),
                )
            except BaseException:
                cap.release()
                raise
        self._cap = cap
        self._pending = (image, t)
        return granted

    def _cannot_open(self) -> str:
        device = self.request.device
        if isinstance(device, str) and device.startswith("/dev/") and not os.path.exists(device):
            return f"{self.name}: no such device (ls /dev/video* lists the cameras); {_WHAT_TO_DO}"
        return f"{self.name}: cannot open it; {_WHAT_TO_DO}"

    def _first_frame(self, cap: Any) -> tuple[np.ndarray, float]:
        deadline = time.perf_counter() + self._first_frame_timeout_s
        image: Any = None
        while True:
            ok, image = cap.read()
            t = time.perf_counter() - self.origin_s
            if ok and image is not None:
                break
            if time.perf_counter() >= deadline:
                raise InputError(
                    f"{self.name} opens but gives no frame within "
                    f"{self._first_frame_timeout_s:g} s; close other programs using it, "
                    f"try another camera, or pass a video file or image folder instead"
                )
            time.sleep(0.01)
        if not _is_colour(image):
            got = (
                f"shape {tuple(image.shape)} {image.dtype}"
                if isinstance(image, np.ndarray)
                else type(image).__name__
            )
            raise InputError(
                f"{self.name} gives frames of {got}, not colour (H, W, 3) uint8; "
                f"pick another camera or pass a video file instead"
            )
        return image, t

    def read(self) -> tuple[bool, np.ndarray | None, float]:
        """The next frame.

        Returns
        -------
        ok : bool
            False when no good frame came (camera gone, closed, or a bad frame).
        image_bgr : (H, W, 3) uint8 or None
        t : float, s
            ``time.perf_counter()`` when the frame was grabbed, minus :attr:`origin_s`.
        """
        if self._pending is not None:
            image, t = self._pending
            self._pending = None
            return True, image, t
        if self._cap is None:
            return False, None, time.perf_counter() - self.origin_s
        ok, image = self._cap.read()
        t = time.perf_counter() - self.origin_s
        if not ok or image is None:
            return False, None, t
        if not (_is_colour(image) and image.shape[:2] == (self.granted.height, self.granted.width)):
            self.bad_frames += 1
            return False, None, t
        return True, image, t

    def reopen(self) -> None:
        """Release the device and open it again with the same request (after an unplug).

        Timestamps keep counting from the same :attr:`origin_s`.

        Raises
        ------
        InputError
            It cannot be opened yet, or gives no frame.
        """
        self.close()
        self.granted = self._open()

    def describe(self) -> str:
        """One line: ``"camera 0 (V4L2): asked 1280x720 @ 60 fps MJPG, got 640x480 @ 30 fps
        YUYV"``."""
        return (
            f"{self.name} ({self.granted.backend}): asked {self.request.describe()}, "
            f"got {self.granted.describe()}"
        )

    def close(self) -> None:
        """Release the device (idempotent)."""
        self._pending = None
        if self._cap is not None:
            cap, self._cap = self._cap, None
            cap.release()

    def __enter__(self) -> Webcam:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_webcam(
    request: WebcamRequest,
    *,
    capture_factory: CaptureFactory = cv2.VideoCapture,
    first_frame_timeout_s: float = FIRST_FRAME_TIMEOUT_S,
) -> Webcam:
    """Open a camera, request its format and check that it delivers a colour frame.

    The pixel format (MJPG) is set before the size and rate, then the buffer size; what the
    camera granted is read back into :attr:`Webcam.granted` (see :meth:`Webcam.describe`).

    Parameters
    ----------
    request : WebcamRequest
    capture_factory : callable, optional
        ``(device, api_preference) -> capture``; ``cv2.VideoCapture`` unless testing.
    first_frame_timeout_s : float, s
        How long to wait for the first frame.

    Raises
    ------
    InputError
        The camera cannot be opened, gives no frame, or gives frames that are not colour.
    """
    return Webcam(
        request, capture_factory=capture_factory, first_frame_timeout_s=first_frame_timeout_s
    )
