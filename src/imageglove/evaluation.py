"""Scoring an estimated pose stream against its ground truth, in mm and degrees.

One function, :func:`score`, makes every number the bench, ``imageglove score`` and the
demo print, so a recording scored by hand and the bench agree by construction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from imageglove.errors import InputError
from imageglove.hand import DIGITS
from imageglove.io.posestream import PoseStream

#: A cap counts as visible (its fingertip should be tracked) at this visible fraction...
CAP_VISIBLE = 0.5
#: ...and as hidden (it must be flagged predicted/lost) below this one.
CAP_HIDDEN = 0.05
#: The marker counts as visible when this fraction of its area is unoccluded and in view.
MARKER_VISIBLE = 0.999

FINGER_IDX = [DIGITS.index(n) for n in DIGITS[1:]]
THUMB_IDX = DIGITS.index("thumb")


def _stats(values: np.ndarray, prefix: str) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {f"{prefix}_median": math.nan, f"{prefix}_p95": math.nan,
                f"{prefix}_mean": math.nan}
    return {f"{prefix}_median": float(np.median(v)), f"{prefix}_p95": float(np.percentile(v, 95)),
            f"{prefix}_mean": float(np.mean(v))}


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle of ``R_aᵀ R_b`` in degrees, for stacks (N, 3, 3).

    ``atan2(|axis·sin|, cos)`` rather than ``arccos`` of the trace: arccos loses all
    precision near zero, and rounding in a file can push the trace past 3.
    """
    M = np.einsum("nji,njk->nik", R_a, R_b)
    c = (np.trace(M, axis1=1, axis2=2) - 1.0) / 2.0
    v = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]],
                 axis=1)
    return np.degrees(np.arctan2(np.linalg.norm(v, axis=1) / 2.0, c))


def _truth_field(truth: PoseStream, key: str, shape: tuple[int, ...], fill: float
                 ) -> np.ndarray:
    out = np.full((len(truth), *shape), fill)
    for i, t in enumerate(truth.truth):
        if key in t:
            v = t[key]
            out[i] = [v[n] for n in DIGITS] if isinstance(v, dict) else v
    return out


def score(estimate: PoseStream, truth: PoseStream) -> dict[str, Any]:
    """Error summary of ``estimate`` against ``truth`` over the frames both hold.

    Returns a flat dict: fingertip errors (mm) of the four fingers with visible caps, the
    thumb's tip error, joint errors (degrees) of the fingers' flexion joints, abduction and
    thumb separately, palm rotation (degrees) and translation (mm) errors, the tracked
    fraction over frames where the marker is visible, the fraction of hidden caps flagged as
    not seen, and processing times when the estimate carries them.
    """
    common, ie, it = np.intersect1d(estimate.frames, truth.frames, return_indices=True)
    if common.size == 0:
        raise InputError("the estimate and the truth share no frame numbers; score a pose "
                         "stream against the truth of the same recording")
    cap_vis = _truth_field(truth, "cap_visible_fraction", (5,), 1.0)[it]
    marker_vis = _truth_field(truth, "marker_visible_fraction", (), 1.0)[it]
    palm_ok = estimate.palm_status[ie] != "lost"
    measured = estimate.palm_status[ie] == "measured"
    st = estimate.digit_status[ie]
    tracked = st == "tracked"
    out: dict[str, Any] = {"frames": int(common.size)}

    # fingertips (camera frame, mm)
    tip_err = np.linalg.norm(estimate.tips_camera[ie] - truth.tips_camera[it], axis=2)
    fingers_vis = (cap_vis[:, FINGER_IDX] >= CAP_VISIBLE) & tracked[:, FINGER_IDX]
    out.update(_stats(tip_err[:, FINGER_IDX][fingers_vis], "fingertip_error_mm"))
    thumb_ok = palm_ok & (cap_vis[:, THUMB_IDX] >= CAP_VISIBLE)
    out.update(_stats(tip_err[thumb_ok, THUMB_IDX], "thumb_tip_error_mm"))

    # joints (degrees)
    jerr = np.degrees(np.abs(estimate.angles_rad[ie] - truth.angles_rad[it]))
    fl = jerr[:, FINGER_IDX, 1:][tracked[:, FINGER_IDX]]
    out.update(_stats(fl, "joint_error_deg"))
    out.update(_stats(jerr[:, FINGER_IDX, 0][tracked[:, FINGER_IDX]], "abduction_error_deg"))
    out.update(_stats(jerr[palm_ok, THUMB_IDX, :], "thumb_error_deg"))
    all_ok = np.concatenate([jerr[:, FINGER_IDX, :][tracked[:, FINGER_IDX]].reshape(-1),
                             jerr[palm_ok, THUMB_IDX, :].reshape(-1)])
    out.update(_stats(all_ok, "all_joints_error_deg"))

    # palm
    Te, Tt = estimate.T_camera_palm[ie], truth.T_camera_palm[it]
    if np.any(measured):
        rot = rotation_error_deg(Te[measured, :3, :3], Tt[measured, :3, :3])
        trans = np.linalg.norm(Te[measured, :3, 3] - Tt[measured, :3, 3], axis=1)
    else:
        rot = trans = np.array([])
    out.update(_stats(rot, "palm_rotation_error_deg"))
    out.update(_stats(trans, "palm_translation_error_mm"))

    # availability
    visible = marker_vis >= MARKER_VISIBLE
    finger_should = cap_vis[:, FINGER_IDX] >= CAP_VISIBLE
    frame_ok = measured & np.all(~finger_should | tracked[:, FINGER_IDX], axis=1)
    out["marker_visible_frames"] = int(visible.sum())
    out["tracked_fraction"] = float(frame_ok[visible].mean()) if visible.any() else math.nan
    out["palm_measured_fraction"] = float(measured[visible].mean()) if visible.any() else math.nan
    hidden = cap_vis < CAP_HIDDEN
    out["hidden_caps"] = int(hidden.sum())
    out["hidden_flagged_fraction"] = (float((~tracked[hidden]).mean()) if hidden.any()
                                      else math.nan)

    timings = [estimate.timings[i] for i in ie if estimate.timings[i]]
    if timings:
        keys = sorted({k for t in timings for k in t})
        for k in keys:
            vals = np.array([t.get(k, math.nan) for t in timings])
            out[f"{k.removesuffix('_ms')}_ms_median"] = float(np.nanmedian(vals))
        if "total_ms" in keys:
            out["ms_per_frame_median"] = out.pop("total_ms_median")
    return out


#: The rows of the human-readable table: (key, label, unit).
TABLE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("fingertip_error_mm_median", "fingertip error, 4 fingers, median", "mm"),
    ("fingertip_error_mm_p95", "fingertip error, 4 fingers, p95", "mm"),
    ("thumb_tip_error_mm_median", "thumb tip error, median", "mm"),
    ("joint_error_deg_median", "finger flexion error, median", "deg"),
    ("joint_error_deg_p95", "finger flexion error, p95", "deg"),
    ("abduction_error_deg_median", "abduction error, median", "deg"),
    ("thumb_error_deg_median", "thumb joint error, median", "deg"),
    ("all_joints_error_deg_median", "all 20 joints error, median", "deg"),
    ("palm_rotation_error_deg_median", "palm rotation error, median", "deg"),
    ("palm_translation_error_mm_median", "palm translation error, median", "mm"),
    ("tracked_fraction", "tracked fraction (marker visible)", ""),
    ("hidden_flagged_fraction", "hidden caps flagged not seen", ""),
    ("caps_ms_median", "caps (LUT, erosion, centroids)", "ms"),
    ("marker_ms_median", "palm marker", "ms"),
    ("fingertip_ms_median", "fingertip 3D", "ms"),
    ("ik_ms_median", "inverse kinematics", "ms"),
    ("ms_per_frame_median", "processing per frame, median", "ms"),
)


def format_table(columns: dict[str, dict[str, Any]]) -> str:
    """A text table: one row per metric, one column per named summary."""
    names = list(columns)
    width = max(len(r[1]) for r in TABLE_ROWS) + 6
    head = "metric".ljust(width) + "".join(n.rjust(12) for n in names)
    lines = [head, "-" * len(head)]
    for key, label, unit in TABLE_ROWS:
        if not any(key in columns[n] for n in names):
            continue
        cells = []
        for n in names:
            v = columns[n].get(key, math.nan)
            cells.append(("-" if v is None or not math.isfinite(v) else f"{v:.3f}").rjust(12))
        lines.append(f"{label} ({unit})".ljust(width) if unit else label.ljust(width))
        lines[-1] += "".join(cells)
    return "\n".join(lines)
