"""The live loop: frames in, a pose per frame out to the file and to every stream.

``run_live`` is the one loop behind ``imageglove track``, for a camera, a recording played
as a camera, or a recording read frame by frame. It is the thin stateful shell around the
tracker and the sinks (``imageglove.streams``):

- it takes frames as the source gives them; a live source (``io.realtime``) hands over only
  the newest frame, so processing never falls behind the camera;
- each pose goes to every sink at once; sinks never block (a slow receiver drops frames
  and counts them), so one bad receiver cannot stall tracking or the others;
- it stops at the end of the source, after ``max_frames``, or at Ctrl-C, and closes nothing
  itself: the caller owns the sinks and closes them, so every file written so far is whole.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from imageglove.camera import CameraModel
from imageglove.errors import InputError
from imageglove.glove import GloveProfile
from imageglove.io.sources import Frame
from imageglove.overlay import annotate
from imageglove.pipeline import Tracker
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput, PoseSink, RecentSamples


@dataclass(frozen=True)
class LiveSummary:
    """What a run did: ``frames`` tracked; ``stopped`` why it ended ("end of input",
    "frame limit", "interrupted"); ``processing_ms_median`` tracking alone (over the newest
    ``streams.RECENT_SAMPLES`` frames of a longer run);
    ``overlay_ms_median`` drawing the overlay (NaN when none was drawn); ``wall_s`` from
    the first frame to the last."""

    frames: int
    stopped: str
    processing_ms_median: float
    overlay_ms_median: float
    wall_s: float

    @property
    def fps(self) -> float:
        return (self.frames - 1) / self.wall_s if self.frames > 1 and self.wall_s > 0 else 0.0


def run_live(
    frames: Iterable[Frame],
    tracker: Tracker,
    *,
    sinks: Sequence[PoseSink],
    camera: CameraModel,
    glove: GloveProfile,
    draw_overlay: bool = False,
    max_frames: int | None = None,
    on_pose: Callable[[HandPose, Frame], None] | None = None,
) -> LiveSummary:
    """Track every frame the source hands over and send each pose to every sink.

    Parameters
    ----------
    frames : the source; each ``Frame.index`` becomes the pose's frame number (so frames a
        live source dropped show as gaps) and ``Frame.arrival_s`` the start of its latency
    tracker : the tracker, for this camera and glove
    sinks : where each pose goes (``LiveOutput`` with the pose, the image, the overlay)
    draw_overlay : draw the pose over the frame for the sinks that show it (the live
        view, the annotated video)
    max_frames : stop after this many frames
    on_pose : called after each frame's sinks (progress lines)

    Raises
    ------
    InputError
        A frame the tracker cannot read (the message names it); poses sent before it stay.
    """
    # the newest frames' times only: a live run may last for hours
    processing = RecentSamples()
    drawing = RecentSamples()
    n = 0
    stopped = "end of input"
    t_first = t_last = math.nan
    try:
        for frame in frames:
            t0 = time.perf_counter()
            try:
                pose = tracker.process(frame.image_bgr, frame.timestamp_s)
            except InputError as exc:
                raise InputError(f"frame {frame.index}: {exc}") from None
            pose = replace(pose, frame_index=frame.index)
            t1 = time.perf_counter()
            processing.add((t1 - t0) * 1e3)
            overlay = None
            if draw_overlay:
                overlay = annotate(frame.image_bgr, pose, camera, glove)
                drawing.add((time.perf_counter() - t1) * 1e3)
            # a file's frames "arrive" when the loop takes them
            arrival = frame.arrival_s if math.isfinite(frame.arrival_s) else t0
            out = LiveOutput(
                pose=pose,
                arrival_s=arrival,
                image_bgr=frame.image_bgr,
                overlay_bgr=overlay,
            )
            for sink in sinks:
                sink.send(out)
            if on_pose is not None:
                on_pose(pose, frame)
            n += 1
            t_last = time.perf_counter()
            if n == 1:
                t_first = t_last
            if max_frames is not None and n >= max_frames:
                stopped = "frame limit"
                break
    except KeyboardInterrupt:
        stopped = "interrupted"
    return LiveSummary(
        frames=n,
        stopped=stopped,
        processing_ms_median=float(np.median(processing)) if processing else math.nan,
        overlay_ms_median=float(np.median(drawing)) if drawing else math.nan,
        wall_s=(t_last - t_first) if n > 1 else 0.0,
    )
