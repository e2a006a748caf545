"""The population bench: many synthetic wearers, each tracked with a ``glove init`` profile.

The single-model bench (``bench.run_bench``) renders the very hand the tracker models, so
its figures are model figures. Here every wearer is a different hand
(``synth.population``): the renderer draws the wearer's true hand with the marker where it
was stuck; the tracker gets only what the wearer typed into ``glove init``. Each wearer
performs one session: the bench's experiment motions and, when the recordings are present,
the recorded motions (``bench.load_mocap_motions``), one after another on one clock. Every
figure is scored per wearer (``evaluation.score``) and then summarised as its median and
95th percentile over wearers, for all wearers, right hands and left hands, over the whole
session and over its frames after the first ``after_s`` seconds. A reliability table pools
every reported tip of every wearer by its confidence. docs/benchmark.md, "Population",
describes the distributions, the frames and every figure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from imageglove.bench import (
    EXPERIMENTS,
    FPS,
    load_mocap_motions,
    truth_frame,
)
from imageglove.camera import CameraModel, default_camera
from imageglove.errors import InputError
from imageglove.evaluation import json_ready, score
from imageglove.io.posestream import PoseStream
from imageglove.pipeline import Method, Tracker, TrackerOptions
from imageglove.pose import HandPose, TruthFrame
from imageglove.synth.motions import Motion, MotionName, make_motion
from imageglove.synth.population import PopulationSpec, Wearer, draw_population
from imageglove.synth.render import GloveRenderer, SceneOptions

POPULATION_LABEL = (
    "population figure: synthetic wearers whose hands are not the tracker's model, each "
    "tracked with its 'glove init' profile; median and p95 over wearers"
)

#: A tip reported with at least this confidence and farther than ``WRONG_MM`` from the
#: truth is confident-wrong (issue 12).
CONFIDENT = 0.5
WRONG_MM = 15.0
#: The reliability table's confidence bins: [lo, hi), the last one closed.
CONFIDENCE_BINS: tuple[tuple[float, float], ...] = (
    (0.0, 0.25),
    (0.25, 0.5),
    (0.5, 0.75),
    (0.75, 1.0),
)

#: The per-wearer figures summarised over wearers: ``score`` keys, then the bench's own.
SCORE_FIGURES: tuple[str, ...] = (
    "fingertip_error_mm_median",
    "fingertip_error_mm_p95",
    "thumb_tip_error_mm_median",
    "joint_error_deg_median",
    "joint_error_deg_p95",
    "abduction_error_deg_median",
    "all_joints_error_deg_median",
    "all_joints_error_deg_p95",
    "palm_rotation_error_deg_median",
    "palm_translation_error_mm_median",
    "tracked_fraction",
)
FIGURES: tuple[str, ...] = (
    *SCORE_FIGURES,
    "palm_measured_fraction_all",
    "confident_wrong_fraction",
)
GROUPS: tuple[str, ...] = ("all", "right", "left")
WINDOWS: tuple[str, ...] = ("all_frames", "after_10s")


@dataclass(frozen=True)
class PopulationConfig:
    """What ``run_population`` runs.

    Parameters
    ----------
    wearers : how many wearers (``synth.population.draw_population``)
    frames_per_motion : frames of each motion of a wearer's session
    seed : the population's seed; wearer ``i`` is ``draw_wearer(i, seed=seed)`` and its
        motions and rendering draw from ``[seed, i, ...]``
    distance_mm : the marker's distance, as in the bench
    methods : the tracking methods
    motions : the scripted motions of each session, in order
    mocap : append the recorded motions when their data is present
    after_s : the session time from which the ``after_10s`` window counts, s
    reset_between_clips : ``Tracker.reset()`` at the start of every motion of a session
        (the session clock runs on); the hand jumps between motions, which no wearer does
    spec : the distributions
    """

    wearers: int = 30
    frames_per_motion: int = 90
    seed: int = 0
    distance_mm: float = 450.0
    methods: tuple[Method, ...] = field(default_factory=lambda: tuple(Method))
    motions: tuple[str, ...] = EXPERIMENTS
    mocap: bool = True
    after_s: float = 10.0
    reset_between_clips: bool = True
    spec: PopulationSpec = field(default_factory=PopulationSpec)

    def __post_init__(self) -> None:
        if not isinstance(self.wearers, int) or self.wearers < 1:
            raise InputError(f"the population needs at least 1 wearer, got {self.wearers!r}")
        if not isinstance(self.frames_per_motion, int) or self.frames_per_motion < 2:
            raise InputError(
                f"frames_per_motion must be a whole number >= 2, got {self.frames_per_motion!r}"
            )
        bad = [m for m in self.motions if m not in {v.value for v in MotionName}]
        if bad:
            raise InputError(f"unknown motion(s) {', '.join(bad)}")
        if not self.motions and not self.mocap:
            raise InputError("the population session needs at least one motion")
        if not (math.isfinite(self.after_s) and self.after_s >= 0):
            raise InputError(f"after_s must be a finite number >= 0, got {self.after_s}")


def wearer_motions(wearer: Wearer, config: PopulationConfig) -> list[Motion]:
    """The wearer's session, clip by clip: motions of the wearer's true hand, their
    ``T_camera_palm`` the anatomy frame's pose (``synth.population``)."""
    clips = []
    for k, name in enumerate(config.motions):
        rng = np.random.default_rng([config.seed, wearer.index, 1, k])
        clips.append(
            make_motion(
                MotionName(name),
                wearer.hand,
                n_frames=config.frames_per_motion,
                fps=FPS,
                distance_mm=config.distance_mm,
                rng=rng,
            )
        )
    if config.mocap:
        clips += load_mocap_motions(wearer.hand, frames=config.frames_per_motion, fps=FPS)
    return clips


@dataclass(frozen=True)
class WearerRun:
    """One wearer's session: each frame's truth and, per method, each frame's pose."""

    wearer: Wearer
    clips: tuple[str, ...]
    duration_s: float
    truth: tuple[TruthFrame, ...]
    estimates: dict[str, tuple[HandPose, ...]]


def run_wearer(
    wearer: Wearer,
    config: PopulationConfig,
    *,
    camera: CameraModel,
    on_frame: Callable[[], None] | None = None,
) -> WearerRun:
    """Render the wearer's session frame by frame and track each frame with every method
    (no frame is kept: memory holds one frame, whatever the session's length)."""
    clips = wearer_motions(wearer, config)
    rendered = wearer.rendered_glove()
    renderer = GloveRenderer(
        camera,
        rendered,
        options=SceneOptions(),
        rng=np.random.default_rng([config.seed, wearer.index, 2]),
    )
    profile = wearer.profile()
    trackers = {
        m: Tracker(camera, profile, options=TrackerOptions(method=m)) for m in config.methods
    }
    truth: list[TruthFrame] = []
    est: dict[str, list[HandPose]] = {m.value: [] for m in config.methods}
    clock = 0.0
    frame = 0
    for clip in clips:
        if config.reset_between_clips:
            for t in trackers.values():
                t.reset()
        T_marker = wearer.T_camera_marker(clip.T_camera_palm)
        for k in range(len(clip)):
            ts = clock + float(clip.timestamps_s[k])
            r = renderer.render(T_marker[k], clip.angles_rad[k])
            truth.append(truth_frame(frame, ts, r.truth, rendered.hand))
            for m, tracker in trackers.items():
                pose = tracker.process(r.image_bgr, ts)
                est[m.value].append(replace(pose, frame_index=frame))
            frame += 1
            if on_frame is not None:
                on_frame()
        clock += float(clip.timestamps_s[-1]) + 1.0 / FPS
    return WearerRun(
        wearer=wearer,
        clips=tuple(str(getattr(c.name, "value", c.name)) for c in clips),
        duration_s=clock,
        truth=tuple(truth),
        estimates={m: tuple(v) for m, v in est.items()},
    )


# --------------------------------------------------------------------------- scoring


def tip_errors(estimate: PoseStream, truth: PoseStream) -> tuple[np.ndarray, np.ndarray]:
    """Every reported tip: (confidence (K,), 3D error (K,) mm), over frames both streams
    hold and all five digits whose estimate has a 3D position (whatever its status)."""
    _, ie, it = np.intersect1d(estimate.frames, truth.frames, return_indices=True)
    err = np.linalg.norm(estimate.tips_camera[ie] - truth.tips_camera[it], axis=2)
    conf = estimate.confidence[ie]
    ok = np.isfinite(err) & np.isfinite(conf)
    return conf[ok], err[ok]


def confident_wrong_fraction(confidence: np.ndarray, error_mm: np.ndarray) -> float:
    """Share of the tips reported with confidence >= ``CONFIDENT`` that are more than
    ``WRONG_MM`` off (NaN when none is that confident)."""
    sure = confidence >= CONFIDENT
    return float(np.mean(error_mm[sure] > WRONG_MM)) if sure.any() else math.nan


def _window(items: Sequence[Any], keep: np.ndarray) -> list[Any]:
    return [r for r, k in zip(items, keep, strict=True) if k]


def score_wearer(run: WearerRun, config: PopulationConfig) -> dict[str, Any]:
    """Per method and window: the ``FIGURES`` of one wearer (None where a window is empty)
    and the raw (confidence, error) pairs for the reliability table (``_tips``)."""
    times = np.array([t.pose.timestamp_s for t in run.truth])
    windows = {"all_frames": np.ones(len(times), dtype=bool), "after_10s": times >= config.after_s}
    out: dict[str, Any] = {}
    for m, poses in run.estimates.items():
        per: dict[str, Any] = {}
        for w, keep in windows.items():
            if not keep.any():
                per[w] = {k: math.nan for k in FIGURES} | {"frames": 0}
                continue
            est = PoseStream.from_poses(_window(poses, keep))
            tru = PoseStream.from_truth(_window(run.truth, keep))
            s = score(est, tru)
            conf, err = tip_errors(est, tru)
            figures = {k: s.get(k, math.nan) for k in SCORE_FIGURES}
            # over every frame of the window: ``tracked_fraction`` counts only frames with
            # the whole marker in view, which a wearer whose thumb covers part of the
            # marker in every frame never has
            figures["palm_measured_fraction_all"] = float(np.mean(est.palm_status == "measured"))
            figures["confident_wrong_fraction"] = confident_wrong_fraction(conf, err)
            figures["confident_tips"] = int(np.sum(conf >= CONFIDENT))
            figures["frames"] = int(keep.sum())
            per[w] = figures
            if w == "all_frames":
                per["_tips"] = (conf, err)
        out[m] = per
    return out


def over_wearers(values: Sequence[float]) -> dict[str, Any]:
    """Median and 95th percentile of one figure over wearers (NaN values left out)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"median": math.nan, "p95": math.nan, "wearers": 0}
    return {
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "wearers": int(v.size),
    }


def reliability_table(confidence: np.ndarray, error_mm: np.ndarray) -> list[dict[str, Any]]:
    """Confidence bins vs observed tip error: per bin the number of tips, their error's
    median and p95 (mm) and the share more than ``WRONG_MM`` off."""
    rows = []
    for i, (lo, hi) in enumerate(CONFIDENCE_BINS):
        last = i == len(CONFIDENCE_BINS) - 1
        inside = (confidence >= lo) & ((confidence <= hi) if last else (confidence < hi))
        e = error_mm[inside]
        rows.append(
            {
                "confidence": [lo, hi],
                "tips": int(e.size),
                "error_mm_median": float(np.median(e)) if e.size else math.nan,
                "error_mm_p95": float(np.percentile(e, 95)) if e.size else math.nan,
                "over_15mm_fraction": float(np.mean(e > WRONG_MM)) if e.size else math.nan,
            }
        )
    return rows


def run_population(
    config: PopulationConfig = PopulationConfig(),
    *,
    camera: CameraModel | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Draw the wearers, run and score each session; returns the JSON-ready ``population``
    section of the bench report (docs/benchmark.md, "Population").

    ``progress(done, total)`` is called after every rendered-and-tracked frame; ``total``
    counts the first wearer's session for every wearer (all sessions have the same clips).
    """
    camera = camera or default_camera()
    wearers = draw_population(config.wearers, seed=config.seed, spec=config.spec)
    done, total = 0, 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, max(total, done))

    per_wearer: list[dict[str, Any]] = []
    tips: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {m.value: [] for m in config.methods}
    durations: list[float] = []
    clips: tuple[str, ...] = ()
    for w in wearers:
        if total == 0:
            n_clips = len(config.motions) + (
                len(load_mocap_motions(w.hand, frames=2, fps=FPS)) if config.mocap else 0
            )
            total = n_clips * config.frames_per_motion * len(wearers)
        run = run_wearer(w, config, camera=camera, on_frame=tick)
        clips, durations = run.clips, [*durations, run.duration_s]
        scores = score_wearer(run, config)
        for m in tips:
            tips[m].append(scores[m].pop("_tips", (np.zeros(0), np.zeros(0))))
        per_wearer.append({**w.summary(), "session_s": round(run.duration_s, 3), "scores": scores})

    summary: dict[str, Any] = {}
    for m in (mm.value for mm in config.methods):
        summary[m] = {}
        for g in GROUPS:
            members = [p for p in per_wearer if g == "all" or p["hand"] == g]
            summary[m][g] = {
                win: {k: over_wearers([p["scores"][m][win][k] for p in members]) for k in FIGURES}
                for win in WINDOWS
            }
    reliability = {
        m: reliability_table(
            np.concatenate([c for c, _ in t]) if t else np.zeros(0),
            np.concatenate([e for _, e in t]) if t else np.zeros(0),
        )
        for m, t in tips.items()
    }
    session_s = float(np.min(durations)) if durations else 0.0
    after_note = (
        f"frames whose session time is at least {config.after_s:g} s"
        if session_s > config.after_s
        else f"none: every session lasts {session_s:.1f} s, less than {config.after_s:g} s "
        "(the window is empty and its figures are null)"
    )
    return json_ready(
        {
            "label": POPULATION_LABEL,
            "config": {
                "wearers": config.wearers,
                "right": sum(w.handedness == "right" for w in wearers),
                "left": sum(w.handedness == "left" for w in wearers),
                "frames_per_motion": config.frames_per_motion,
                "fps": FPS,
                "seed": config.seed,
                "distance_mm": config.distance_mm,
                "methods": [m.value for m in config.methods],
                "session": list(clips),
                "session_s": round(session_s, 3),
                "after_10s": after_note,
                "reset_between_clips": config.reset_between_clips,
                "profile": "glove init: default_glove(hand, told hand length), default marker",
                "palm_truth": "the printed marker's pose (the tracker's palm frame)",
                "confident": CONFIDENT,
                "wrong_mm": WRONG_MM,
                "spec": config.spec.as_dict(),
            },
            "summary": summary,
            "reliability": reliability,
            "wearers": per_wearer,
        }
    )


# --------------------------------------------------------------------------- text


#: Rows of the text table: (figure, label, unit, decimals).
TEXT_ROWS: tuple[tuple[str, str, str, int], ...] = (
    ("fingertip_error_mm_median", "fingertip error, 4 fingers, median", "mm", 1),
    ("fingertip_error_mm_p95", "fingertip error, 4 fingers, p95", "mm", 1),
    ("thumb_tip_error_mm_median", "thumb tip error, median", "mm", 1),
    ("joint_error_deg_median", "finger flexion error, median", "deg", 1),
    ("joint_error_deg_p95", "finger flexion error, p95", "deg", 1),
    ("all_joints_error_deg_median", "all 20 joints error, median", "deg", 1),
    ("palm_rotation_error_deg_median", "palm (marker) rotation, median", "deg", 2),
    ("palm_translation_error_mm_median", "palm (marker) translation, median", "mm", 2),
    ("tracked_fraction", "tracked fraction (marker wholly visible)", "", 3),
    ("palm_measured_fraction_all", "palm measured, all frames", "", 3),
    ("confident_wrong_fraction", "confident-wrong (conf >= 0.5, > 15 mm)", "", 3),
)


def _cell(stat: dict[str, Any], decimals: int) -> str:
    med, p95 = stat.get("median"), stat.get("p95")
    if med is None or p95 is None or not (math.isfinite(med) and math.isfinite(p95)):
        return "-"
    return f"{med:.{decimals}f} / {p95:.{decimals}f}"


def format_population(section: dict[str, Any]) -> str:
    """The population section as text: per window a table of every figure's median / p95
    over wearers (columns: method and hand), then the reliability table."""
    cfg = section["config"]
    lines = [
        f"{section['label']}",
        f"  {cfg['wearers']} wearers ({cfg['right']} right, {cfg['left']} left), seed "
        f"{cfg['seed']}; session: {', '.join(cfg['session'])} ({cfg['frames_per_motion']} "
        f"frames each, {cfg['session_s']:.1f} s); each cell: median / p95 over wearers",
    ]
    methods = list(section["summary"])
    cols = [(m, g) for m in methods for g in GROUPS]
    label_w = max(len(f"{lab} ({u})") for _, lab, u, _ in TEXT_ROWS) + 2
    cell_w = 17
    for win in WINDOWS:
        title = "all frames" if win == "all_frames" else f"after 10 s: {cfg['after_10s']}"
        lines += ["", f"window: {title}"]
        head = "figure".ljust(label_w) + "".join(f"{m}:{g}".rjust(cell_w) for m, g in cols)
        lines += [head, "-" * len(head)]
        for key, label, unit, decimals in TEXT_ROWS:
            name = f"{label} ({unit})" if unit else label
            cells = "".join(
                _cell(section["summary"][m][g][win][key], decimals).rjust(cell_w) for m, g in cols
            )
            lines.append(name.ljust(label_w) + cells)
        counted = "".join(
            (
                f"{section['summary'][m][g][win]['fingertip_error_mm_median']['wearers']}"
                f"/{sum(g in ('all', w['hand']) for w in section['wearers'])}"
            ).rjust(cell_w)
            for m, g in cols
        )
        lines.append("wearers with a fingertip figure".ljust(label_w) + counted)
    lines += [
        "",
        "reliability: every reported tip of every wearer (all frames, 5 digits) by its "
        "confidence vs its 3D error",
    ]
    head = (
        "method".ljust(10)
        + "confidence".ljust(13)
        + "".join(h.rjust(11) for h in ("tips", "median mm", "p95 mm", "> 15 mm"))
    )
    lines += [head, "-" * len(head)]
    for m, rows in section["reliability"].items():
        for j, row in enumerate(rows):
            lo, hi = row["confidence"]

            def num(v: Any, fmt: str) -> str:
                return "-" if v is None or not math.isfinite(v) else format(v, fmt)

            lines.append(
                (m if j == 0 else "").ljust(10)
                + f"{lo:.2f}-{hi:.2f}".ljust(13)
                + str(row["tips"]).rjust(11)
                + num(row["error_mm_median"], ".1f").rjust(11)
                + num(row["error_mm_p95"], ".1f").rjust(11)
                + num(row["over_15mm_fraction"], ".3f").rjust(11)
            )
    return "\n".join(lines)
