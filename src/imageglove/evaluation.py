"""Scoring an estimated pose stream against its ground truth, in mm and degrees.

One function, :func:`score`, makes every number the bench, ``imageglove score`` and the
demo print, so a recording scored by hand and the bench agree by construction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from imageglove.errors import InputError
from imageglove.geometry import rotation_angle_rad
from imageglove.hand import DIGITS
from imageglove.io.posestream import PoseStream

#: A cap counts as visible (its fingertip should be tracked) at this visible fraction...
CAP_VISIBLE = 0.5
#: ...and as hidden (it must be flagged predicted/lost) below this one.
CAP_HIDDEN = 0.05
#: The marker counts as visible when this fraction of its area is unoccluded and in view,
#: and as partly covered from the first fraction up to that.
MARKER_VISIBLE = 0.999
MARKER_PARTLY = 0.5
#: A palm pose counts as available when it is within both of these of the truth.
PALM_OK_MM = 5.0
PALM_OK_DEG = 3.0
#: A tip is still when its true position moves less than this from one frame to the next
#: (mm; version-1 pose streams stored positions to 0.001 mm), and a still stretch counts for
#: jitter when the tip is tracked in at least ``MIN_RUN_FRAMES`` of its frames.
STILL_MM = 1e-3
MIN_RUN_FRAMES = 10
#: Lag: shifts searched (frames, either way) and their grid step; a digit's stretch counts
#: when its true tip moves at least ``LAG_MIN_SPEED_MM`` a frame (median) and it is tracked
#: in at least ``MIN_RUN_FRAMES`` frames away from the stretch's ends.
LAG_MAX_FRAMES = 5.0
LAG_STEP_FRAMES = 0.02
LAG_MIN_SPEED_MM = 1.0

FINGER_IDX = [DIGITS.index(n) for n in DIGITS[1:]]
THUMB_IDX = DIGITS.index("thumb")


def _stats(values: np.ndarray, prefix: str) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {f"{prefix}_median": math.nan, f"{prefix}_p95": math.nan, f"{prefix}_mean": math.nan}
    return {
        f"{prefix}_median": float(np.median(v)),
        f"{prefix}_p95": float(np.percentile(v, 95)),
        f"{prefix}_mean": float(np.mean(v)),
    }


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle of ``R_aᵀ R_b`` in degrees, for stacks (N, 3, 3) (``geometry.rotation_angle_rad``)."""
    return np.degrees(rotation_angle_rad(R_a, R_b))


def segments(frames: np.ndarray, timestamps_s: np.ndarray) -> list[slice]:
    """Stretches of one recording in a stream sorted by frame: maximal runs of consecutive
    frame numbers whose timestamps increase (the bench renumbers its sequences one after
    another, each starting again at 0 s)."""
    if len(frames) == 0:
        return []
    cut = (np.diff(frames) != 1) | (np.diff(timestamps_s) <= 0)
    edges = np.r_[0, np.flatnonzero(cut) + 1, len(frames)]
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def jitter_mm_std(
    est_tips: np.ndarray, true_tips: np.ndarray, tracked: np.ndarray, stretches: list[slice]
) -> float:
    """Jitter of estimated tips where the true ones stand still, mm.

    For each digit and each still stretch (consecutive frames, inside one of ``stretches``,
    over which its true tip moves less than ``STILL_MM`` a frame) with at least
    ``MIN_RUN_FRAMES`` tracked frames: the standard deviation of the estimated 3D position
    over those frames, ``sqrt(mean |p - mean p|²)`` (the three axes' variances summed).
    Returns the mean over (digit, stretch) pairs, NaN when there is none.

    Parameters
    ----------
    est_tips, true_tips : (N, D, 3) float, mm, camera frame
    tracked : (N, D) bool; the frames each digit was measured in
    stretches : slices of one recording each (:func:`segments`)
    """
    stds = []
    for seg in stretches:
        e, t, ok = est_tips[seg], true_tips[seg], tracked[seg]
        for d in range(t.shape[1]):
            still = np.linalg.norm(np.diff(t[:, d], axis=0), axis=1) < STILL_MM
            for run in _runs(still):
                # run covers steps a..b-1, i.e. frames a..b
                idx = np.arange(run.start, run.stop + 1)
                p = e[idx, d][ok[idx, d] & np.all(np.isfinite(e[idx, d]), axis=1)]
                if len(p) >= MIN_RUN_FRAMES:
                    stds.append(float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))))
    return float(np.mean(stds)) if stds else math.nan


def lag_frames(
    est_tips: np.ndarray, true_tips: np.ndarray, tracked: np.ndarray, stretches: list[slice]
) -> float:
    """How many frames the estimated tip trajectories trail the true ones.

    The shift ``τ`` (frames, sub-frame) minimising the mean of ``|p_est(k) - p_true(k - τ)|²``
    over every tracked (frame, digit) of the moving stretches, the truth interpolated
    linearly between frames: positive when the estimate lags, negative when it leads.
    ``τ`` is searched over ±``LAG_MAX_FRAMES`` in steps of ``LAG_STEP_FRAMES`` and refined
    by a parabola through the best step and its neighbours; frames nearer than
    ``LAG_MAX_FRAMES`` to a stretch's ends are left out so that every shift is scored on the
    same samples. A digit's stretch counts when its true tip moves at least
    ``LAG_MIN_SPEED_MM`` a frame (median) and it has ``MIN_RUN_FRAMES`` such samples; NaN
    when none does (a still hand has no lag).

    Parameters
    ----------
    est_tips, true_tips : (N, D, 3) float, mm, camera frame
    tracked : (N, D) bool
    stretches : slices of one recording each (:func:`segments`)
    """
    margin = int(math.ceil(LAG_MAX_FRAMES))
    ks, ests, tracks, lasts = [], [], [], []
    offset = 0
    for seg in stretches:
        e, t, ok = est_tips[seg], true_tips[seg], tracked[seg]
        n = len(t)
        if n < 2 * margin + MIN_RUN_FRAMES:
            continue
        for d in range(t.shape[1]):
            if np.median(np.linalg.norm(np.diff(t[:, d], axis=0), axis=1)) < LAG_MIN_SPEED_MM:
                continue
            k = np.arange(margin, n - margin)
            k = k[ok[k, d] & np.all(np.isfinite(e[k, d]), axis=1)]
            if len(k) >= MIN_RUN_FRAMES:
                ks.append(offset + k)
                ests.append(e[k, d])
                tracks.append(t[:, d])
                lasts.append(np.full(len(k), offset + n - 1))
                offset += n
    if not ks:
        return math.nan
    k_all, p_all, last = np.concatenate(ks), np.concatenate(ests), np.concatenate(lasts)
    truth_all = np.concatenate(tracks)

    def cost(tau: float) -> float:
        x = k_all - tau
        i0 = np.floor(x).astype(np.int64)
        f = (x - i0)[:, None]
        shifted = truth_all[i0] * (1.0 - f) + truth_all[np.minimum(i0 + 1, last)] * f
        return float(np.mean(np.sum((p_all - shifted) ** 2, axis=1)))

    grid = np.arange(-LAG_MAX_FRAMES, LAG_MAX_FRAMES + LAG_STEP_FRAMES / 2, LAG_STEP_FRAMES)
    costs = np.array([cost(float(tau)) for tau in grid])
    i = int(np.argmin(costs))
    if 0 < i < len(grid) - 1:
        c0, c1, c2 = costs[i - 1 : i + 2]
        curvature = c0 - 2.0 * c1 + c2
        if curvature > 0:
            return float(grid[i] + 0.5 * LAG_STEP_FRAMES * (c0 - c2) / curvature)
    return float(grid[i])


def _runs(mask: np.ndarray) -> list[slice]:
    """Maximal runs of True in a 1-D bool array, as slices."""
    m = np.r_[False, mask, False].astype(np.int8)
    d = np.diff(m)
    return [
        slice(int(a), int(b))
        for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True)
    ]


def score(estimate: PoseStream, truth: PoseStream) -> dict[str, float]:
    """Error summary of ``estimate`` against ``truth`` over the frames both hold.

    Returns a flat dict: fingertip errors (mm) of the four fingers with visible caps, the
    thumb's tip error, joint errors (degrees) of the fingers' flexion joints, abduction and
    thumb separately, palm rotation (degrees) and translation (mm) errors, the tracked
    fraction over frames where the marker is visible, the fraction of hidden caps flagged as
    not seen, the palm's availability and errors where the marker is partly covered, the
    tips' jitter where the hand stands still (:func:`jitter_mm_std`) and their lag where it
    moves (:func:`lag_frames`), and processing times when the estimate carries them
    (docs/benchmark.md defines each).
    """
    common, ie, it = np.intersect1d(estimate.frames, truth.frames, return_indices=True)
    if common.size == 0:
        raise InputError(
            "the estimate and the truth share no frame numbers; score a pose "
            "stream against the truth of the same recording"
        )
    cap_vis = truth.cap_visible_fraction[it]
    marker_vis = truth.marker_visible_fraction[it]
    palm_ok = estimate.palm_status[ie] != "lost"
    measured = estimate.palm_status[ie] == "measured"
    st = estimate.digit_status[ie]
    tracked = st == "seen"
    out: dict[str, float] = {"frames": int(common.size)}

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
    all_ok = np.concatenate(
        [
            jerr[:, FINGER_IDX, :][tracked[:, FINGER_IDX]].reshape(-1),
            jerr[palm_ok, THUMB_IDX, :].reshape(-1),
        ]
    )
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
    out["hidden_flagged_fraction"] = float((~tracked[hidden]).mean()) if hidden.any() else math.nan

    # the palm where the marker is partly covered: any pose it reports (measured or
    # carried over), and whether that pose is good enough to use
    partly = (marker_vis >= MARKER_PARTLY) & (marker_vis < MARKER_VISIBLE)
    posed = partly & palm_ok & np.all(np.isfinite(Te[:, :3, :]), axis=(1, 2))
    if np.any(posed):
        rot_p = rotation_error_deg(Te[posed, :3, :3], Tt[posed, :3, :3])
        trans_p = np.linalg.norm(Te[posed, :3, 3] - Tt[posed, :3, 3], axis=1)
    else:
        rot_p = trans_p = np.array([])
    out["partly_covered_frames"] = int(partly.sum())
    out["palm_available_fraction_partly_covered"] = (
        float(np.sum((trans_p <= PALM_OK_MM) & (rot_p <= PALM_OK_DEG)) / partly.sum())
        if partly.any()
        else math.nan
    )
    out.update(_stats(rot_p, "palm_rotation_error_deg_partly_covered"))
    out.update(_stats(trans_p, "palm_translation_error_mm_partly_covered"))

    # temporal: jitter where the hand stands still, lag where it moves
    stretches = segments(common, truth.timestamps_s[it])  # common is sorted
    est_tips, true_tips = estimate.tips_camera[ie], truth.tips_camera[it]
    out["jitter_mm_std"] = jitter_mm_std(est_tips, true_tips, tracked, stretches)
    out["lag_frames"] = lag_frames(est_tips, true_tips, tracked, stretches)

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
    ("palm_available_fraction_partly_covered", "palm within 5 mm/3 deg, marker partly covered", ""),
    (
        "palm_translation_error_mm_partly_covered_median",
        "palm translation error, partly covered, median",
        "mm",
    ),
    ("jitter_mm_std", "tip jitter, still hand (3D std)", "mm"),
    ("lag_frames", "tip lag, moving hand", "frames"),
    ("caps_ms_median", "caps (LUT, erosion, centroids)", "ms"),
    ("marker_ms_median", "palm marker", "ms"),
    ("fingertip_ms_median", "fingertip 3D", "ms"),
    ("ik_ms_median", "inverse kinematics", "ms"),
    ("ms_per_frame_median", "processing per frame, median", "ms"),
)


def format_table(columns: Mapping[str, Mapping[str, Any]]) -> str:
    """A text table: one row per metric, one column per named summary."""
    names = list(columns)
    width = max(len(r[1]) + len(r[2]) for r in TABLE_ROWS) + 4
    cell = {n: max(12, len(n) + 2) for n in names}
    head = "metric".ljust(width) + "".join(n.rjust(cell[n]) for n in names)
    lines = [head, "-" * len(head)]
    for key, label, unit in TABLE_ROWS:
        if not any(key in columns[n] for n in names):
            continue
        cells = []
        for n in names:
            v = columns[n].get(key, math.nan)
            cells.append(("-" if v is None or not math.isfinite(v) else f"{v:.3f}").rjust(cell[n]))
        lines.append(f"{label} ({unit})".ljust(width) if unit else label.ljust(width))
        lines[-1] += "".join(cells)
    return "\n".join(lines)


#: The columns of the conditions table: (key, heading, decimals).
CONDITION_COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("fingertip_error_mm_median", "tip med", 2),
    ("fingertip_error_mm_p95", "tip p95", 2),
    ("all_joints_error_deg_median", "jnt med", 2),
    ("all_joints_error_deg_p95", "jnt p95", 2),
    ("tracked_fraction", "tracked", 3),
    ("hidden_flagged_fraction", "hid flag", 3),
    ("palm_available_fraction_partly_covered", "palm part", 3),
    ("jitter_mm_std", "jitter", 3),
    ("lag_frames", "lag", 2),
    ("ms_per_frame_median", "ms/frm", 2),
)


def format_conditions_table(conditions: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """A text table: one row per (condition, method), one column per key metric.

    ``conditions`` maps a condition's name to ``{method: metrics}``. Tip errors are mm,
    joint errors degrees, jitter mm, lag frames, times ms; ``-`` where a metric does not
    apply (no hidden cap, no partly covered marker, no still or moving stretch).
    """
    name_w = max([len("condition")] + [len(n) for n in conditions]) + 2
    method_w = max([len("method")] + [len(m) for c in conditions.values() for m in c]) + 2
    head = (
        "condition".ljust(name_w)
        + "method".ljust(method_w)
        + "".join(h.rjust(10) for _, h, _ in CONDITION_COLUMNS)
    )
    lines = [head, "-" * len(head)]
    for name, by_method in conditions.items():
        for j, (method, metrics) in enumerate(by_method.items()):
            cells = []
            for key, _, decimals in CONDITION_COLUMNS:
                v = metrics.get(key, math.nan)
                cells.append(
                    ("-" if v is None or not math.isfinite(v) else f"{v:.{decimals}f}").rjust(10)
                )
            lines.append(
                (name if j == 0 else "").ljust(name_w) + method.ljust(method_w) + "".join(cells)
            )
    return "\n".join(lines)


def json_ready(obj: Any) -> Any:
    """A summary made strict JSON: NaN and infinities become None, NumPy scalars Python
    numbers, recursively through dicts and lists."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
