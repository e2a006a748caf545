"""The files a live run writes, as sinks: the pose stream and the annotated video.

Both write on the tracking thread (a local file does not stall like a network peer) and
count each frame as sent when it is in the operating system's hands: the pose stream line
is flushed, so a run killed at any moment leaves a valid file up to its last whole frame.
"""

from __future__ import annotations

from pathlib import Path

from imageglove.io.posestream import PoseStreamWriter
from imageglove.io.video import VideoSink
from imageglove.streams import LiveOutput, SinkStats


class PoseFileSink:
    """``--out poses.jsonl``: one flushed JSON line per frame (docs/formats.md)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer = PoseStreamWriter(self.path)
        self.stats = SinkStats(f"file {self.path}")

    def send(self, out: LiveOutput) -> None:
        self._writer.write(out.pose)
        self.stats.sent_one(out.arrival_s)

    def close(self) -> None:
        self._writer.close()


class VideoFileSink:
    """``--video annotated.mp4``: the frames with the pose drawn on them.

    The writer opens on the first frame, at that frame's size; frames without an image (a
    replayed recording) are skipped and counted as dropped.
    """

    def __init__(self, path: str | Path, *, fps: float) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self._sink: VideoSink | None = None
        self.stats = SinkStats(f"video {self.path}")

    def send(self, out: LiveOutput) -> None:
        image = out.overlay_bgr if out.overlay_bgr is not None else out.image_bgr
        if image is None:
            self.stats.dropped_one()
            return
        if self._sink is None:
            h, w = image.shape[:2]
            self._sink = VideoSink(self.path, fps=self.fps, size=(w, h))
        self._sink.write(image)
        self.stats.sent_one(out.arrival_s)

    def close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None
