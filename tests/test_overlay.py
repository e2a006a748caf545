"""``overlay.annotate``: the palm's axes and the skeleton land where the camera projects them
(pixels, mm; no display needed)."""

from __future__ import annotations

import numpy as np

from imageglove.camera import default_camera
from imageglove.geometry import apply_transform, transform_from_rotvec
from imageglove.glove import default_glove
from imageglove.overlay import annotate
from pose_factory import make_pose

CAMERA = default_camera()
GLOVE = default_glove()


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.any(a != b, axis=2)


def _drawn_along(img: np.ndarray, a: np.ndarray, b: np.ndarray, *, channel: int) -> float:
    """Fraction of points from 30 % to 90 % of the way a→b (px) with a pure ``channel``
    (BGR index) pixel within one pixel."""
    hits = []
    for f in np.linspace(0.3, 0.9, 13):
        u, v = np.round(a + f * (b - a)).astype(int)
        near = img[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3).astype(int)
        others = np.delete(near, channel, axis=1)
        hits.append(np.any((near[:, channel] > 200) & np.all(others < 60, axis=1)))
    return float(np.mean(hits))


def test_axes_and_skeleton_where_the_camera_projects_them() -> None:
    T = transform_from_rotvec(np.array([2.4, 0.5, 0.9]), np.array([10.0, -5.0, 450.0]))
    pose = make_pose(frame_index=0, timestamp_s=0.0, T_camera_palm=T, hand=GLOVE.hand)
    frame = np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8)
    out = annotate(frame, pose, CAMERA, GLOVE)
    assert out.shape == frame.shape and np.all(frame == 90)  # a copy; the input untouched
    changed = _changed(out, frame)
    s = GLOVE.marker.size_mm
    ends = CAMERA.project(apply_transform(T, np.array([[0, 0, 0], [s, 0, 0], [0, s, 0]])))
    for u, v in np.round(ends).astype(int):
        assert changed[v - 2 : v + 3, u - 2 : u + 3].any()
    # the x axis is drawn red (BGR), the y axis green, along their length
    assert _drawn_along(out, ends[0], ends[1], channel=2) > 0.6
    assert _drawn_along(out, ends[0], ends[2], channel=1) > 0.6
    # every joint of the skeleton is drawn where it projects
    joints = CAMERA.project(pose.joints_camera().reshape(-1, 3))
    for u, v in np.round(joints).astype(int):
        if 0 <= u < CAMERA.width and 0 <= v < CAMERA.height:
            assert changed[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3].any()


def test_lost_palm_draws_no_axes() -> None:
    pose = make_pose(frame_index=0, timestamp_s=0.0, palm_status="lost")
    frame = np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8)
    changed = _changed(annotate(frame, pose, CAMERA, GLOVE), frame)
    assert not changed[110:, :].any()  # only the status lines at the top
