"""The pose streams ``test_estimators.py`` pins: both methods on short rendered clips.

The clips are bench conditions that exercise every status: motion blur (the palm marker
partly covered, predicted and lost; digits predicted and lost) and occlusion (caps hidden
by other digits). ``tests/data/pose_regression.npz`` holds what the tracker gave on them
when the methods were split into ``imageglove.estimators`` (commit c1fdb58, before the
split). A change that moves a pose is a change of results: regenerate only on purpose,
with ``python tests/pose_regression.py --write``, and say so in docs/benchmark.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from imageglove.bench import BenchConfig, plan_bench, render_motion
from imageglove.camera import default_camera
from imageglove.glove import default_glove
from imageglove.pipeline import Method, Tracker, TrackerOptions

GOLDEN = Path(__file__).parent / "data" / "pose_regression.npz"
FRAMES = 24
CONDITIONS = ("motion_blur_8px", "occluded")


def track_clips() -> dict[str, np.ndarray]:
    """Every clip tracked by both methods (one tracker per method, reset between clips, as
    the bench does): arrays keyed ``<condition>.<motion>.<method>.<field>``."""
    camera, glove = default_camera(), default_glove()
    config = BenchConfig(
        frames_per_experiment=2,
        frames_per_condition=FRAMES,
        experiments=(),
        conditions=CONDITIONS,
    )
    plan, _ = plan_bench(config, glove)
    trackers = {m: Tracker(camera, glove, options=TrackerOptions(method=m)) for m in Method}
    out: dict[str, np.ndarray] = {}
    for p in plan:
        seq = render_motion(p.motion, camera, p.glove, rng=p.rng, scene=p.scene, name=p.name)
        for m, tracker in trackers.items():
            tracker.reset()
            frames = zip(seq.images, seq.timestamps_s, strict=True)
            poses = [tracker.process(img, float(t)) for img, t in frames]
            key = f"{p.group}.{p.name}.{m.value}"
            nan44 = np.full((4, 4), np.nan)
            out[key + ".angles_rad"] = np.stack([q.angles_rad() for q in poses])
            out[key + ".T_camera_palm"] = np.stack(
                [nan44 if q.T_camera_palm is None else q.T_camera_palm for q in poses]
            )
            out[key + ".tips_camera"] = np.stack([q.tips_camera() for q in poses])
            out[key + ".tips_px"] = np.stack([q.tips_px() for q in poses])
            out[key + ".confidence"] = np.stack([q.confidences() for q in poses])
            out[key + ".status"] = np.array([[s.value for s in q.statuses()] for q in poses])
            out[key + ".palm"] = np.array(
                [
                    (q.palm.status.value, "" if q.palm.source is None else q.palm.source.value)
                    for q in poses
                ]
            )
    return out


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/pose_regression.py --write  (overwrites the pinned poses)")
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **track_clips())
    print(f"wrote {GOLDEN}")
