"""Drawing a hand pose over its frame: caps, marker axes and the skeleton."""

from __future__ import annotations

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.geometry import apply_transform, rotvec_from_matrix
from imageglove.glove import GloveProfile
from imageglove.hand import DIGITS
from imageglove.pose import HandPose

_GREY = (150, 150, 150)


def annotate(
    frame_bgr: np.ndarray,
    pose: HandPose,
    camera: CameraModel,
    glove: GloveProfile,
    *,
    label: str = "",
) -> np.ndarray:
    """A copy of the frame with the pose drawn on it.

    Caps: a ring at each centroid in the cap's colour. Palm: the marker's axes (x red,
    y green, z blue, one marker side long). Skeleton: each digit from the wrist through the
    pose's joints (``DigitPose.joints_camera``) to the tip, in the cap's colour when seen,
    grey otherwise, thin when fixed; none where the joints are unknown.
    """
    out = frame_bgr.copy()
    colors = [tuple(int(c) for c in bgr) for bgr in glove.cap_colors_bgr]
    for i, d in enumerate(pose.digits):
        if np.all(np.isfinite(d.tip_px)):
            cv2.circle(out, _pt(d.tip_px), 7, colors[i], 2, cv2.LINE_AA)
    T = pose.T_camera_palm
    if T is not None:
        rvec = rotvec_from_matrix(T[:3, :3])
        if camera.is_fisheye:  # drawFrameAxes projects with the pinhole model only
            axes = np.vstack([np.zeros(3), np.eye(3) * glove.marker.size_mm])
            a = camera.project(apply_transform(T, axes))
            for k, bgr in enumerate([(0, 0, 255), (0, 255, 0), (255, 0, 0)]):
                cv2.line(out, _pt(a[0]), _pt(a[k + 1]), bgr, 2, cv2.LINE_AA)
        else:
            cv2.drawFrameAxes(
                out,
                camera.camera_matrix,
                camera.dist_coeffs,
                rvec,
                T[:3, 3],
                glove.marker.size_mm,
                2,
            )
        wrist = apply_transform(T, glove.wrist_palm_mm)
        cam = np.concatenate([pose.joints_camera().reshape(-1, 3), wrist[None]])
        if np.all(cam[:, 2] > 1.0):  # False for NaN joints too
            px = camera.project(cam)
            w = px[-1]
            px = px[:-1].reshape(5, 4, 2)
            for i, d in enumerate(pose.digits):
                status = d.status.value
                color = colors[i] if status == "seen" else _GREY
                thick = 1 if status == "fixed" else 2
                chain = [w, *px[i]]
                for a, b in zip(chain[:-1], chain[1:], strict=True):
                    cv2.line(out, _pt(a), _pt(b), color, thick, cv2.LINE_AA)
                for p in px[i][:3]:
                    cv2.circle(out, _pt(p), 3, (255, 255, 255), -1, cv2.LINE_AA)
    y = 18
    palm = f"palm: {pose.palm_status.value}"
    text = f"{label}  {palm}" if label else palm
    _text(out, text, (8, y), 0.5, (255, 255, 255))
    for i, d in enumerate(pose.digits):
        y += 16
        _text(out, f"{DIGITS[i]}: {d.status.value} {d.confidence:.2f}", (8, y), 0.42, colors[i])
    return out


def _text(
    img: np.ndarray, text: str, org: tuple[int, int], scale: float, color: tuple[int, ...]
) -> None:
    """Text on a solid dark box, legible on any background and crisp in a video.

    Not a thick dark copy of the text under a thin one: OpenCV advances each glyph by
    more at a greater thickness, so the outline drifts right of the text (a ghost), and
    thin coloured strokes on a busy background smear under the video codec's halved
    chroma resolution. On a uniform box they stay sharp."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    (w, h), baseline = cv2.getTextSize(text, font, scale, 1)
    x, y = org
    pad = 2
    cv2.rectangle(img, (x - pad, y - h - pad), (x + w + pad, y + baseline + 1), (0, 0, 0), -1)
    cv2.putText(img, text, org, font, scale, color, 1, cv2.LINE_AA)


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))
