"""The benchmark: render the thesis's four experiments, track them, score against truth.

Everything the demo and ``imageglove bench`` report comes from here. Rendering is done
first and kept out of the timings; processing runs on one core (``cv2.setNumThreads(1)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from imageglove.camera import CameraModel, default_camera
from imageglove.evaluation import score
from imageglove.glove import GloveProfile, default_glove
from imageglove.hand import DIGITS
from imageglove.io.posestream import hand_pose_record, pose_record, stream_from_records
from imageglove.pipeline import HandPose, Method, Tracker, TrackerOptions
from imageglove.synth.motions import MotionName, make_motion
from imageglove.synth.render import FrameTruth, GloveRenderer, SceneOptions

EXPERIMENTS: tuple[str, ...] = tuple(m.value for m in MotionName)


def truth_record(frame_index: int, timestamp_s: float, truth: FrameTruth) -> dict[str, Any]:
    """The ground truth of one rendered frame in the pose-stream format (docs/formats.md)."""
    return pose_record(
        frame_index=frame_index, timestamp_s=timestamp_s, palm_status="measured",
        T_camera_palm=truth.T_camera_palm, digit_statuses=["tracked"] * 5,
        confidences=[1.0] * 5, tips_px=truth.tips_px, tips_camera=truth.tips_camera,
        angles_rad=truth.angles_rad,
        truth={
            "cap_visible_fraction": dict(zip(
                DIGITS, (round(float(v), 4) for v in truth.cap_visible_fraction), strict=True)),
            "marker_visible_fraction": round(float(truth.marker_visible_fraction), 4),
        })


@dataclass(frozen=True)
class RenderedSequence:
    """``images`` (N,) BGR frames, ``timestamps_s`` (N,), ``truth`` pose-stream records."""

    name: str
    images: tuple[np.ndarray, ...]
    timestamps_s: np.ndarray
    truth: tuple[dict[str, Any], ...]


def render_sequence(name: str, camera: CameraModel, glove: GloveProfile, *, frames: int,
                    seed: int, distance_mm: float = 450.0,
                    scene: SceneOptions | None = None, fps: float = 30.0,
                    first_index: int = 0,
                    on_frame: Callable[[], None] | None = None) -> RenderedSequence:
    """Render one scripted motion with its truth; frame numbers start at ``first_index``."""
    rng = np.random.default_rng(seed)
    motion = make_motion(MotionName(name), glove, n_frames=frames, fps=fps,
                         distance_mm=distance_mm, rng=rng)
    renderer = GloveRenderer(camera, glove, options=scene or SceneOptions(), rng=rng)
    images, truth = [], []
    for k in range(frames):
        r = renderer.render(motion.T_camera_palm[k], motion.angles_rad[k])
        images.append(r.image_bgr)
        truth.append(truth_record(first_index + k, float(motion.timestamps_s[k]), r.truth))
        if on_frame is not None:
            on_frame()
    return RenderedSequence(name, tuple(images), motion.timestamps_s, tuple(truth))


def track_sequence(seq: RenderedSequence, camera: CameraModel, glove: GloveProfile,
                   method: Method, *, first_index: int = 0,
                   on_pose: Callable[[HandPose, np.ndarray], None] | None = None
                   ) -> list[dict[str, Any]]:
    """Track a rendered sequence from a fresh tracker; returns pose-stream records."""
    tracker = Tracker(camera, glove, options=TrackerOptions(method=method))
    records = []
    for k, (img, ts) in enumerate(zip(seq.images, seq.timestamps_s, strict=True)):
        pose = tracker.process(img, float(ts))
        pose = _renumber(pose, first_index + k)
        records.append(hand_pose_record(pose))
        if on_pose is not None:
            on_pose(pose, img)
    return records


def _renumber(pose: HandPose, index: int) -> HandPose:
    from dataclasses import replace

    return replace(pose, frame_index=index)


@dataclass(frozen=True)
class BenchConfig:
    frames_per_experiment: int = 90
    seed: int = 0
    distance_mm: float = 450.0
    methods: tuple[Method, ...] = field(default_factory=lambda: tuple(Method))
    experiments: tuple[str, ...] = EXPERIMENTS


def run_bench(config: BenchConfig = BenchConfig(), *, camera: CameraModel | None = None,
              glove: GloveProfile | None = None,
              progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """Render, track and score; returns the JSON-ready report (docs/formats.md#bench)."""
    camera = camera or default_camera()
    glove = glove or default_glove()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        seqs = []
        first = 0
        for i, name in enumerate(config.experiments):
            seqs.append(render_sequence(name, camera, glove,
                                        frames=config.frames_per_experiment,
                                        seed=config.seed + i, distance_mm=config.distance_mm,
                                        first_index=first, on_frame=progress))
            first += config.frames_per_experiment
        truth_all = [r for s in seqs for r in s.truth]
        per_exp: dict[str, dict[str, Any]] = {s.name: {} for s in seqs}
        summary: dict[str, Any] = {}
        for method in config.methods:
            est_all = []
            first = 0
            for s in seqs:
                est = track_sequence(s, camera, glove, method, first_index=first)
                first += len(s.images)
                per_exp[s.name][method.value] = score(stream_from_records(est),
                                                      stream_from_records(list(s.truth)))
                est_all += est
            summary[method.value] = score(stream_from_records(est_all),
                                          stream_from_records(truth_all))
    finally:
        cv2.setNumThreads(threads)
    return {
        "format": "imageglove-bench", "version": 1,
        "config": {"frames_per_experiment": config.frames_per_experiment,
                   "seed": config.seed, "distance_mm": config.distance_mm,
                   "experiments": list(config.experiments),
                   "camera": f"{camera.width}x{camera.height} f={camera.fx:.0f}px",
                   "hand_length_mm": glove.hand_length_mm, "threads": 1},
        "summary": _clean(summary),
        "experiments": _clean(per_exp),
    }


def _clean(obj: Any) -> Any:
    """NaN → None so the report is strict JSON."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def summary_columns(report: dict[str, Any], methods: Sequence[str]) -> dict[str, dict]:
    """Table columns: each method overall, then per experiment."""
    cols = {f"{m}": report["summary"][m] for m in methods}
    for name, by_method in report["experiments"].items():
        for m in methods:
            cols[f"{m}:{name}"] = by_method[m]
    return cols
