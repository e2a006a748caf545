"""Hand poses made up for tests, from arrays (the way a tracker would fill them)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from imageglove.hand import DIGITS, HandModel
from imageglove.io.posestream import PoseStream, read_poses
from imageglove.pose import DigitPose, HandPose, PalmPose, TruthFrame


def make_pose(
    *,
    frame_index: int,
    timestamp_s: float,
    palm_status: str = "measured",
    T_camera_palm: np.ndarray | None = None,
    digit_statuses: Sequence[str] = ("seen",) * 5,
    confidences: Sequence[float] = (1.0,) * 5,
    tips_px: np.ndarray | None = None,
    tips_camera: np.ndarray | None = None,
    angles_rad: np.ndarray | None = None,
    marker_error_px: float = math.nan,
    palm_source: str | None = None,
    timings_ms: Mapping[str, float] | None = None,
    hand: HandModel | None = None,
    method: str = "full",
) -> HandPose:
    """A pose from stacked arrays: ``tips_px`` (5, 2), ``tips_camera`` (5, 3) mm, camera
    frame, ``angles_rad`` (5, 4). With ``hand`` every joint is the hand model's at the angles
    (``tips_camera`` must then be None); without it only the tips are known."""
    angles = np.zeros((5, 4)) if angles_rad is None else np.asarray(angles_rad, dtype=float)
    px = np.full((5, 2), np.nan) if tips_px is None else np.asarray(tips_px, dtype=float)
    T = None if T_camera_palm is None else np.asarray(T_camera_palm, dtype=float)
    if palm_status == "lost":
        T = None
    elif T is None:
        T = np.eye(4)
    if hand is not None:
        assert tips_camera is None, "with a hand model the tips are its own"
        joints_palm = hand.joint_points_palm(angles)
        joints_camera = (
            np.full((5, 4, 3), np.nan) if T is None else joints_palm @ T[:3, :3].T + T[:3, 3]
        )
    else:
        joints_palm = np.full((5, 4, 3), np.nan)
        joints_camera = np.full((5, 4, 3), np.nan)
        if tips_camera is not None:
            tips = np.asarray(tips_camera, dtype=float)
            joints_camera[:, 3] = tips
            if T is not None:
                joints_palm[:, 3] = (tips - T[:3, 3]) @ T[:3, :3]
    digits = tuple(
        DigitPose(
            name,
            digit_statuses[i],
            confidences[i],
            angles[i],
            joints_palm[i],
            joints_camera[i],
            px[i],
        )
        for i, name in enumerate(DIGITS)
    )
    palm = PalmPose(palm_status, T, marker_error_px, palm_source)  # type: ignore[arg-type]
    return HandPose(frame_index, timestamp_s, palm, digits, method, timings_ms or {})


def make_truth(
    *,
    cap_visible_fraction: Sequence[float] | Mapping[str, float] = (1.0,) * 5,
    marker_visible_fraction: float = 1.0,
    **pose: Any,
) -> TruthFrame:
    """A ground-truth frame: :func:`make_pose` (``method`` "truth") and visible fractions
    (``cap_visible_fraction`` in ``DIGITS`` order or by name)."""
    pose.setdefault("method", "truth")
    caps = cap_visible_fraction
    if isinstance(caps, Mapping):
        caps = [caps[n] for n in DIGITS]
    return TruthFrame(make_pose(**pose), np.asarray(caps, dtype=float), marker_visible_fraction)


def as_stream(items: Sequence[HandPose] | Sequence[TruthFrame]) -> PoseStream:
    """The arrays of poses, or of ground-truth frames."""
    if items and isinstance(items[0], TruthFrame):
        return PoseStream.from_truth(items)  # type: ignore[arg-type]
    return PoseStream.from_poses(items)  # type: ignore[arg-type]


def read_stream(path: str | Path) -> PoseStream:
    """A pose-stream file's arrays (``read_poses``, every frame)."""
    return PoseStream.from_poses(read_poses(path))
