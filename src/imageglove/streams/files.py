"""The files a live run writes, as sinks: the pose stream and the annotated video.

Both write on the tracking thread (a local file does not stall like a network peer) and
count each frame as sent when it is in the operating system's hands.

- The pose stream is streamed to its final path, one flushed line per frame, so a run
  killed at any moment leaves a valid file up to its last whole frame. The path is opened
  (and an existing file replaced) only when the first frame has been read and tracked: a
  source that is not a video, an empty folder or a wrong calibration leaves it untouched.
- The annotated video is written beside its target under a temporary name and renamed
  into place by :meth:`VideoFileSink.close` once the file has been checked; a failed run
  (:meth:`VideoFileSink.abort`) leaves an existing file as it was.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from imageglove.errors import InputError
from imageglove.io.posestream import PoseStreamWriter
from imageglove.io.video import VideoSink
from imageglove.streams import LiveOutput, SinkStats


class PoseFileSink:
    """``--out poses.jsonl``: one flushed JSON line per frame (docs/formats.md), the file
    opened at the first frame."""

    def __init__(self, path: str | Path) -> None:
        from imageglove.io.outputs import check_folder

        self.path = Path(path)
        check_folder(self.path, "pose stream")  # now, not at the first frame
        self._writer: PoseStreamWriter | None = None
        self.stats = SinkStats(f"file {self.path}")

    def send(self, out: LiveOutput) -> None:
        if self._writer is None:
            self._writer = PoseStreamWriter(self.path)
        self._writer.write(out.pose)
        self.stats.sent_one(out.arrival_s)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def abort(self) -> None:
        """The run failed: the frames written so far stay (a valid stream)."""
        self.close()


class VideoFileSink:
    """``--video annotated.mp4``: the frames with the pose drawn on them.

    The writer opens on the first frame, at that frame's size; frames without an image (a
    replayed recording) are skipped and counted as dropped.
    """

    def __init__(self, path: str | Path, *, fps: float) -> None:
        from imageglove.io.outputs import atomic_output

        self.path = Path(path)
        self.fps = float(fps)
        self._sink: VideoSink | None = None
        # the hidden folder is made now, so that a folder that cannot be written is
        # found before the first frame is read
        self._partial: Any = atomic_output(self.path, what="annotated video")
        self._tmp: Path | None = self._partial.__enter__()
        self.stats = SinkStats(f"video {self.path}")

    def send(self, out: LiveOutput) -> None:
        image = out.overlay_bgr if out.overlay_bgr is not None else out.image_bgr
        if image is None:
            self.stats.dropped_one()
            return
        try:
            if self._sink is None:
                if self._tmp is None:
                    raise RuntimeError("send after close")
                h, w = image.shape[:2]
                self._sink = VideoSink(self._tmp, fps=self.fps, size=(w, h))
            self._sink.write(image)
        except InputError as exc:
            raise self._named(exc) from None
        self.stats.sent_one(out.arrival_s)

    def _named(self, exc: InputError) -> InputError:
        """The error with the user's file name in place of the temporary one."""
        tmp = str(self._tmp) if self._tmp is not None else None
        return InputError(str(exc).replace(tmp, str(self.path)) if tmp else str(exc))

    def close(self) -> None:
        """Finish and check the video, then put it in place (no frame: no file)."""
        if self._partial is None:
            return
        if self._sink is None:
            self.abort()
            return
        try:
            self._sink.close()
        except InputError as exc:
            named = self._named(exc)
            self.abort()
            raise named from None
        except BaseException:
            self.abort()
            raise
        self._sink = None
        partial, self._partial, self._tmp = self._partial, None, None
        partial.__exit__(None, None, None)  # renames it into place

    def abort(self) -> None:
        """Discard what was written; an existing file of this name stays as it was."""
        if self._sink is not None:
            self._sink.abort()
            self._sink = None
        partial, self._partial, self._tmp = self._partial, None, None
        if partial is not None:
            partial.__exit__(_Aborted, _Aborted(), None)


class _Aborted(Exception):
    """Passed to the partial file's context so that it discards instead of renaming."""


def closer(sink: Any) -> Any:
    """An ``ExitStack.push`` callback: ``sink.close()`` after success, ``sink.abort()``
    (when it has one) after a failure."""

    def exit_(exc_type: object, *_: object) -> bool:
        abort = getattr(sink, "abort", None)
        if exc_type is not None and abort is not None:
            abort()
        else:
            sink.close()
        return False

    return exit_
