"""Video output (annotated runs, rendered sequences)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from imageglove.errors import InputError


class VideoSink:
    """MPEG-4 writer; ``with`` closes it so the file is playable however the run ends.

    OpenCV's writer reports no error when a frame does not reach the disk (a full disk, a
    file-size limit), so :meth:`close` reads the finished file's frame count back and
    raises when it is not the number of frames written.
    """

    def __init__(self, path: str | Path, *, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        self._writer: cv2.VideoWriter | None = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), size
        )
        if not self._writer.isOpened():
            raise InputError(f"{self.path}: cannot write a video here (check the folder)")
        self.size = size
        self.frames_written = 0

    def write(self, image_bgr: np.ndarray) -> None:
        if self._writer is None:
            raise InputError(f"{self.path}: the video is already closed")
        h, w = image_bgr.shape[:2]
        if (w, h) != tuple(self.size):
            # OpenCV would drop the frame without a word
            raise InputError(
                f"{self.path}: a {w}x{h} frame in a {self.size[0]}x{self.size[1]} video"
            )
        self._writer.write(image_bgr)
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file and check every frame reached it (idempotent).

        Raises
        ------
        InputError
            The file holds fewer frames than were written (the disk is full, or the
            file size is limited).
        """
        if self._writer is None:
            return
        self._writer.release()
        self._writer = None
        self.verify()

    def verify(self) -> None:
        """Raise InputError unless the file on disk holds every frame written."""
        cap = cv2.VideoCapture(str(self.path))
        try:
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
        finally:
            cap.release()
        if n != self.frames_written:
            raise InputError(
                f"{self.path}: the video is incomplete ({max(n, 0)} of "
                f"{self.frames_written} frames reached the file): is the disk full?"
            )

    def abort(self) -> None:
        """Release the writer without checking (the run failed; the file is discarded)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> VideoSink:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
