"""Video output (annotated runs, rendered sequences)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from imageglove.errors import InputError


class VideoSink:
    """MPEG-4 writer; ``with`` closes it so the file is playable however the run ends."""

    def __init__(self, path: str | Path, *, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        self._writer = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), size
        )
        if not self._writer.isOpened():
            raise InputError(f"{self.path}: cannot write a video here (check the folder)")
        self.size = size

    def write(self, image_bgr: np.ndarray) -> None:
        self._writer.write(image_bgr)

    def close(self) -> None:
        self._writer.release()

    def __enter__(self) -> VideoSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
