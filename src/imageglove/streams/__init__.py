"""Live outputs: every frame's pose leaves the tracker through one or more sinks.

A sink is what ``imageglove track`` streams to (``--osc``, ``--vmc``, ``--ws``, ``--view``):
each gets every frame's :class:`LiveOutput` from the tracking loop and must return at once.
A slow or absent receiver never stalls tracking: a sink that cannot send now keeps only the
newest frame (or drops it) and counts what it dropped.

Every sink records, for each frame it actually sent, the time from the frame's arrival
(``LiveOutput.arrival_s``, ``time.perf_counter()`` seconds when the frame came off the
camera) to the moment its bytes were handed to the operating system. That is the latency
``imageglove bench-latency`` reports per stream.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from imageglove.pose import HandPose


@dataclass(frozen=True)
class LiveOutput:
    """One frame's result as the sinks see it.

    ``pose`` this frame's hand pose: everything a stream sends is made from it, so a
    recorded ``poses.jsonl`` (``io.posestream.read_poses``) replays through the same sinks;
    ``arrival_s`` ``time.perf_counter()`` when the frame arrived
    (NaN for a replayed recording); ``image_bgr`` the camera frame (H, W, 3) uint8 BGR, or
    None when there is no image (a replay); ``overlay_bgr`` the frame with the pose drawn
    on it, when the loop made one, else None.
    """

    pose: HandPose
    arrival_s: float = float("nan")
    image_bgr: np.ndarray | None = None
    overlay_bgr: np.ndarray | None = None


#: Samples a long-running series keeps (latencies, processing times): the newest this
#: many, about a minute of a 30 fps stream. A run of hours then holds its memory flat
#: after its first minute (an unbounded list grew a live run by some 0.2 MB a minute;
#: 16384 samples still did for the first 10 to 20 minutes of ``imageglove bench-soak``).
RECENT_SAMPLES = 2048


class RecentSamples(list[float]):
    """A list of the newest ``capacity`` values of a series: :meth:`add` appends until it
    is full, then overwrites the oldest. Once full its order is not the series' order;
    medians and percentiles do not care."""

    def __init__(self, capacity: int = RECENT_SAMPLES) -> None:
        super().__init__()
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.added = 0  # values ever added

    def add(self, value: float) -> None:
        if len(self) < self.capacity:
            self.append(value)
        else:
            self[self.added % self.capacity] = value
        self.added += 1


@dataclass
class SinkStats:
    """What a sink did: frames ``sent``, frames ``dropped`` (a receiver too slow or gone),
    and ``latency_ms`` per sent frame (arrival to the OS, milliseconds; the newest
    :data:`RECENT_SAMPLES` of them). Thread-safe: sinks that send from their own thread
    call :meth:`sent_one` there."""

    name: str
    sent: int = 0
    dropped: int = 0
    latency_ms: RecentSamples = field(default_factory=RecentSamples)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def sent_one(self, arrival_s: float) -> None:
        now = time.perf_counter()
        with self._lock:
            self.sent += 1
            if arrival_s == arrival_s:  # not NaN
                self.latency_ms.add((now - arrival_s) * 1e3)

    def dropped_one(self, n: int = 1) -> None:
        with self._lock:
            self.dropped += n


class PoseSink(Protocol):
    """The interface every live output implements."""

    stats: SinkStats

    def send(self, out: LiveOutput) -> None:
        """Hand one frame to the sink; never blocks on the receiver."""

    def close(self) -> None:
        """Stop sending and release sockets and threads (idempotent)."""
