"""Image folders: frames come back exactly as written, in the order their names count."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.errors import InputError
from imageglove.io.sources import first_frame_size, image_files, iter_frames


def test_png_frames_read_back_exactly_as_written(tmp_path: Path, rng) -> None:
    # What 'imageglove render' writes (cv2.imwrite of BGR uint8 to PNG) is what tracking
    # reads: the same channel order and grey levels, bit for bit.
    images = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(4)]
    for k, img in enumerate(images):
        assert cv2.imwrite(str(tmp_path / f"{k:06d}.png"), img)
    frames = list(iter_frames(tmp_path, fps=10.0))
    assert [f.index for f in frames] == [0, 1, 2, 3]
    np.testing.assert_allclose([f.timestamp_s for f in frames], [0.0, 0.1, 0.2, 0.3])
    for f, img in zip(frames, images, strict=True):
        assert f.image_bgr.dtype == np.uint8 and f.image_bgr.shape == (48, 64, 3)
        np.testing.assert_array_equal(f.image_bgr, img)


def test_numbers_in_names_are_counted_not_spelled(tmp_path: Path) -> None:
    # ffmpeg's '%d' writes frame_1 ... frame_10 unpadded: frame_10 comes after frame_9
    names = ["frame_10.png", "frame_2.png", "frame_1.png", "frame_9.png", "Frame_3.jpg"]
    for n in names:
        cv2.imwrite(str(tmp_path / n), np.zeros((4, 4, 3), np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    got = [p.name for p in image_files(tmp_path)]
    assert got == ["Frame_3.jpg", "frame_1.png", "frame_2.png", "frame_9.png", "frame_10.png"]


def test_first_frame_size(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((240, 320, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((480, 640, 3), np.uint8))
    assert first_frame_size(tmp_path) == (320, 240)
    (tmp_path / "a.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="a.png"):
        first_frame_size(tmp_path)
