"""The benchmark: the thesis's four experiments, then harder conditions, tracked and scored.

Everything the demo and ``imageglove bench`` report comes from here; docs/benchmark.md
describes every condition and metric. Rendering is kept out of the timings; tracking runs
on one core (``cv2.setNumThreads(1)``). Sequences are rendered, tracked by every method and
scored one at a time, so memory holds one sequence's frames, not the whole benchmark's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

import cv2
import numpy as np

from imageglove.camera import CameraModel, default_camera
from imageglove.errors import InputError
from imageglove.evaluation import json_ready, score
from imageglove.glove import GloveProfile, default_glove
from imageglove.hand import DIGITS, HandModel
from imageglove.io.posestream import TRUTH_METHOD, PoseStream
from imageglove.pipeline import Method, Tracker, TrackerOptions
from imageglove.pose import DigitPose, DigitStatus, HandPose, PalmPose, PalmStatus, TruthFrame
from imageglove.synth.motions import THESIS_EXPERIMENTS, Motion, MotionName, make_motion
from imageglove.synth.render import FrameTruth, GloveRenderer, SceneOptions

EXPERIMENTS: tuple[str, ...] = tuple(m.value for m in THESIS_EXPERIMENTS)
#: One ``evaluation.score`` result: metric name to value.
Metrics = dict[str, float]
#: A method's summary in the report: its metrics and, under ``conditions``, each
#: condition's ``Metrics``.
MethodSummary = dict[str, float | dict[str, Metrics]]
#: Frame rate of every rendered sequence, Hz.
FPS = 30.0
#: Prefix of the conditions made from recorded motions (``synth/mocap.py``).
MOCAP_PREFIX = "mocap:"
#: What this module's figures are: the rendered hand is the tracker's own profile
#: (``bench_population`` measures other hands).
MODEL_FIGURE_LABEL = (
    "model figure: the tracker's own hand model (the rendered hand is the profile's "
    "hand; not an accuracy for other hands: see the population bench)"
)


#: Decimals the visible fractions of the truth keep: they are counts of pixels, and the
#: scores' thresholds (``evaluation.CAP_VISIBLE`` ...) have been decided on these values.
VISIBLE_FRACTION_DECIMALS = 4


def truth_frame(
    frame_index: int, timestamp_s: float, truth: FrameTruth, hand: HandModel
) -> TruthFrame:
    """The ground truth of one rendered frame (``hand`` the rendered glove's hand model,
    whose joints the renderer drew), as the pose stream holds it (docs/formats.md)."""
    joints_palm = hand.joint_points_palm(truth.angles_rad)
    digits = tuple(
        DigitPose(
            name,
            DigitStatus.SEEN,
            1.0,
            truth.angles_rad[i],
            joints_palm[i],
            truth.joints_camera[i],
            truth.tips_px[i],
        )
        for i, name in enumerate(DIGITS)
    )
    pose = HandPose(
        frame_index,
        timestamp_s,
        PalmPose(PalmStatus.MEASURED, truth.T_camera_palm),
        digits,
        TRUTH_METHOD,
    )
    return TruthFrame(
        pose,
        np.round(truth.cap_visible_fraction, VISIBLE_FRACTION_DECIMALS),
        round(float(truth.marker_visible_fraction), VISIBLE_FRACTION_DECIMALS),
    )


@dataclass(frozen=True)
class RenderedSequence:
    """``images`` (N,) BGR frames, ``timestamps_s`` (N,), ``truth`` each frame's truth."""

    name: str
    images: tuple[np.ndarray, ...]
    timestamps_s: np.ndarray
    truth: tuple[TruthFrame, ...]


def image_motion_px(motion: Motion, camera: CameraModel, glove: GloveProfile) -> np.ndarray:
    """(N, 2) pixels: how far the hand moves in the image over each frame, the mean of the
    marker centre's and the five tips' central differences (one-sided at the ends): the
    direction motion blur smears it along."""
    tips_palm = np.stack([glove.hand.tips_palm(a) for a in motion.angles_rad])  # (N, 5, 3)
    T = motion.T_camera_palm
    points = np.concatenate(
        [T[:, None, :3, 3], np.einsum("nij,nkj->nki", T[:, :3, :3], tips_palm) + T[:, None, :3, 3]],
        axis=1,
    )  # (N, 6, 3)
    n, k = points.shape[:2]
    uv = camera.project(np.ascontiguousarray(points.reshape(-1, 3))).reshape(n, k, 2)
    if n == 1:
        return np.zeros((1, 2))
    return np.asarray(np.gradient(uv, axis=0)).mean(axis=1)  # one axis: one array


def render_motion(
    motion: Motion,
    camera: CameraModel,
    glove: GloveProfile,
    *,
    rng: np.random.Generator,
    scene: SceneOptions | None = None,
    first_index: int = 0,
    name: str | None = None,
    on_frame: Callable[[], None] | None = None,
) -> RenderedSequence:
    """Render a motion with its truth; ``rng`` draws the background and the sensor noise;
    frame numbers start at ``first_index``."""
    scene = scene or SceneOptions()
    renderer = GloveRenderer(camera, glove, options=scene, rng=rng)
    blur_px = image_motion_px(motion, camera, glove) if scene.motion_blur_px > 0 else None
    images, truth = [], []
    for k in range(len(motion)):
        r = renderer.render(
            motion.T_camera_palm[k],
            motion.angles_rad[k],
            motion_px=None if blur_px is None else blur_px[k],
        )
        images.append(r.image_bgr)
        truth.append(
            truth_frame(first_index + k, float(motion.timestamps_s[k]), r.truth, glove.hand)
        )
        if on_frame is not None:
            on_frame()
    label = name if name is not None else str(getattr(motion.name, "value", motion.name))
    return RenderedSequence(label, tuple(images), motion.timestamps_s, tuple(truth))


def render_sequence(
    name: str,
    camera: CameraModel,
    glove: GloveProfile,
    *,
    frames: int,
    seed: int,
    distance_mm: float = 450.0,
    scene: SceneOptions | None = None,
    fps: float = FPS,
    first_index: int = 0,
    tilt_deg: float | None = None,
    distance_range_ratio: tuple[float, float] | None = None,
    on_frame: Callable[[], None] | None = None,
) -> RenderedSequence:
    """Render one scripted motion (``make_motion``) with its truth; one seed draws the
    motion, then the background and the noise. Frame numbers start at ``first_index``."""
    rng = np.random.default_rng(seed)
    motion = make_motion(
        MotionName(name),
        glove,
        n_frames=frames,
        fps=fps,
        distance_mm=distance_mm,
        tilt_deg=tilt_deg,
        distance_range_ratio=distance_range_ratio,
        rng=rng,
    )
    return render_motion(
        motion,
        camera,
        glove,
        rng=rng,
        scene=scene,
        first_index=first_index,
        name=name,
        on_frame=on_frame,
    )


def track_sequence(
    seq: RenderedSequence,
    camera: CameraModel,
    glove: GloveProfile,
    method: Method,
    *,
    first_index: int = 0,
    on_pose: Callable[[HandPose, np.ndarray], None] | None = None,
    tracker: Tracker | None = None,
) -> list[HandPose]:
    """Track a rendered sequence from a fresh tracker; returns the poses.

    ``tracker``: one to reuse (built for this camera, glove and method), ``reset()`` first
    so that it starts as a fresh one would, and saves building its tables again.
    """
    if tracker is None:
        tracker = Tracker(camera, glove, options=TrackerOptions(method=method))
    elif tracker.options.method is not method:
        raise InputError(
            f"track_sequence: the tracker runs {tracker.method!r}, not {method.value!r}"
        )
    else:
        tracker.reset()
    poses = []
    for k, (img, ts) in enumerate(zip(seq.images, seq.timestamps_s, strict=True)):
        pose = tracker.process(img, float(ts))
        pose = replace(pose, frame_index=first_index + k)
        poses.append(pose)
        if on_pose is not None:
            on_pose(pose, img)
    return poses


# --------------------------------------------------------------------------- conditions


class Calibration(Enum):
    """A set-up step of issue 4 that a bench condition can run before tracking."""

    COLORS = "colors"  # imageglove calibrate colors
    HAND = "hand"  # imageglove calibrate hand


#: Frames of the recording ``calibrated_profile`` renders for the colour calibration (of
#: which ``COLOR_CALIBRATION_USED`` with the whole marker in view are used), and its seed
#: offset: a different draw from every sequence that is scored.
COLOR_CALIBRATION_FRAMES = 30
COLOR_CALIBRATION_USED = 10
CALIBRATION_SEED_OFFSET = 5000
#: The 'calibrate' motion recorded for ``calibrate hand``: 18.6 s (twelve shapes held about
#: a second each, docs/calibration-hand.md) at 10 fps, which the fit needs no more than.
HAND_CALIBRATION_FRAMES = 186
HAND_CALIBRATION_FPS = 10.0


@dataclass(frozen=True)
class Condition:
    """One harder benchmark condition: what it changes from the default bench.

    Parameters
    ----------
    name : its key in the report
    description : one line for the report and the docs
    motions : the scripted motions it renders, one sequence each, scored together
    scene : the scene options (lighting, blur, compression)
    distance_mm : the marker's distance (None: the bench's)
    distance_range_ratio, tilt_deg : ``make_motion`` options (None: the motion's own)
    hand_scale : the rendered hand's length as a multiple of the tracked profile's (the
        tracker keeps the profile: a hand smaller or larger than it was set up for)
    seconds : a fixed duration per motion (None: the bench's frames per condition);
        never longer than the bench's frames per condition
    calibrate : set-up steps run first, in order, on a separate recording rendered with
        the condition's hand and scene (``calibrated_profile``); the condition is then
        tracked with the calibrated profile
    """

    name: str
    description: str
    motions: tuple[MotionName, ...] = (MotionName.FIST, MotionName.FREE)
    scene: SceneOptions = field(default_factory=SceneOptions)
    distance_mm: float | None = None
    distance_range_ratio: tuple[float, float] | None = None
    tilt_deg: float | None = None
    hand_scale: float = 1.0
    seconds: float | None = None
    calibrate: tuple[Calibration, ...] = ()


#: The depth range (multiples of the distance) of the conditions that put the hand at one
#: distance: the free motion's own range would span 300–700 mm at 450.
_AT_DISTANCE = (0.95, 1.05)

CONDITIONS: tuple[Condition, ...] = (
    Condition(
        "baseline",
        "the default scene: the fist and free motions every condition below changes one thing of",
    ),
    Condition(
        "dim_0.6",
        "exposure gain 0.6 on every surface and the background",
        scene=SceneOptions(brightness=0.6),
    ),
    Condition(
        "bright_1.4",
        "exposure gain 1.4 (white paper and light cloth clip)",
        scene=SceneOptions(brightness=1.4),
    ),
    Condition(
        "warm_3000k",
        "tungsten-like light at 3000 K under a 5500 K white balance",
        scene=SceneOptions(color_temperature_k=3000.0),
    ),
    Condition(
        "warm_3000k_calibrated",
        "warm_3000k after 'calibrate colors' on a separate recording under the same light",
        scene=SceneOptions(color_temperature_k=3000.0),
        calibrate=(Calibration.COLORS,),
    ),
    Condition(
        "cool_6500k",
        "overcast-daylight light at 6500 K under a 5500 K white balance",
        scene=SceneOptions(color_temperature_k=6500.0),
    ),
    Condition(
        "motion_blur_8px",
        "the hand smeared by an 8 px line along its image motion",
        scene=SceneOptions(motion_blur_px=8.0),
    ),
    Condition(
        "jpeg_q60",
        "a standard JPEG at quality 60: chroma 4:2:0 and 8x8 DCT quantisation",
        scene=SceneOptions(chroma_subsample="4:2:0", jpeg_quality=60),
    ),
    Condition(
        "chroma_420",
        "chroma subsampled 4:2:0 only (what every video codec does)",
        scene=SceneOptions(chroma_subsample="4:2:0"),
    ),
    Condition(
        "h264_style",
        "a low-bitrate H.264 stand-in: chroma 4:2:0 and coarse DCT "
        "quantisation (JPEG quality 35), intra only",
        scene=SceneOptions(chroma_subsample="4:2:0", jpeg_quality=35),
    ),
    Condition(
        "occluded",
        "caps hidden by other digits: fingers curl, the thumb wraps "
        "over them, the hand turns (motion 'curl')",
        motions=(MotionName.CURL,),
    ),
    Condition(
        "distance_300",
        "the hand at 300 mm (depth within +-5 %)",
        distance_mm=300.0,
        distance_range_ratio=_AT_DISTANCE,
    ),
    Condition(
        "distance_500",
        "the hand at 500 mm (depth within +-5 %)",
        distance_mm=500.0,
        distance_range_ratio=_AT_DISTANCE,
    ),
    Condition(
        "distance_800",
        "the hand at 800 mm (depth within +-5 %)",
        distance_mm=800.0,
        distance_range_ratio=_AT_DISTANCE,
    ),
    Condition("tilt_60", "the palm tilted up to 60 deg away from the camera", tilt_deg=60.0),
    Condition(
        "hand_small", "a hand 0.85x the profile's length, tracked with the profile", hand_scale=0.85
    ),
    Condition(
        "hand_large", "a hand 1.15x the profile's length, tracked with the profile", hand_scale=1.15
    ),
    Condition(
        "hand_small_calibrated",
        "hand_small after 'calibrate hand' on a separate recording of the 'calibrate' motion",
        hand_scale=0.85,
        calibrate=(Calibration.HAND,),
    ),
    Condition(
        "hand_large_calibrated",
        "hand_large after 'calibrate hand' on a separate recording of the 'calibrate' motion",
        hand_scale=1.15,
        calibrate=(Calibration.HAND,),
    ),
    Condition(
        "still",
        "a relaxed hand held still for 2 s: only sensor noise moves",
        motions=(MotionName.STILL,),
        seconds=2.0,
    ),
    Condition(
        "sweep",
        "the still hand translated at 0.5 m/s round a 60 mm circle for 2 s",
        motions=(MotionName.SWEEP,),
        seconds=2.0,
    ),
)
CONDITION_NAMES: tuple[str, ...] = tuple(c.name for c in CONDITIONS)

#: The metrics each condition reports (``score`` keys).
CONDITION_KEYS: tuple[str, ...] = (
    "frames",
    "fingertip_error_mm_median",
    "fingertip_error_mm_p95",
    "thumb_tip_error_mm_median",
    "joint_error_deg_median",
    "abduction_error_deg_median",
    "thumb_error_deg_median",
    "all_joints_error_deg_median",
    "all_joints_error_deg_p95",
    "palm_rotation_error_deg_median",
    "palm_translation_error_mm_median",
    "marker_visible_frames",
    "tracked_fraction",
    "palm_measured_fraction",
    "hidden_caps",
    "hidden_flagged_fraction",
    "partly_covered_frames",
    "palm_available_fraction_partly_covered",
    "palm_rotation_error_deg_partly_covered_median",
    "palm_translation_error_mm_partly_covered_median",
    "jitter_mm_std",
    "lag_frames",
    "ms_per_frame_median",
)
#: The summary keys taken from the occlusion pool (the four experiments and ``occluded``)
#: rather than from the four experiments alone, which hide no cap.
OCCLUSION_KEYS: tuple[str, ...] = (
    "hidden_caps",
    "hidden_flagged_fraction",
    "partly_covered_frames",
    "palm_available_fraction_partly_covered",
    "palm_rotation_error_deg_partly_covered_median",
    "palm_rotation_error_deg_partly_covered_p95",
    "palm_rotation_error_deg_partly_covered_mean",
    "palm_translation_error_mm_partly_covered_median",
    "palm_translation_error_mm_partly_covered_p95",
    "palm_translation_error_mm_partly_covered_mean",
)


@dataclass(frozen=True)
class BenchConfig:
    """What ``run_bench`` runs.

    ``frames_per_experiment``: frames of each of the four experiments; ``frames_per_condition``:
    frames of each motion of a condition (``still`` and ``sweep`` last 2 s at most);
    ``conditions``: names from ``CONDITION_NAMES``, ``"mocap"`` (every recorded motion) or
    ``"mocap:NAME"``; None runs them all, ``()`` none.
    """

    frames_per_experiment: int = 90
    seed: int = 0
    distance_mm: float = 450.0
    methods: tuple[Method, ...] = field(default_factory=lambda: tuple(Method))
    experiments: tuple[str, ...] = EXPERIMENTS
    frames_per_condition: int = 90
    conditions: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for key in ("frames_per_experiment", "frames_per_condition"):
            v = getattr(self, key)
            if not isinstance(v, int) or v < 2:
                raise InputError(f"{key} must be a whole number >= 2, got {v!r}")
        unknown = [e for e in self.experiments if e not in EXPERIMENTS]
        if unknown:
            raise InputError(
                f"unknown experiment(s) {', '.join(unknown)}; choose from {', '.join(EXPERIMENTS)}"
            )
        if self.conditions is not None:
            bad = [
                c
                for c in self.conditions
                if c not in CONDITION_NAMES
                and c != "mocap"
                and not (c.startswith(MOCAP_PREFIX) and len(c) > len(MOCAP_PREFIX))
            ]
            if bad:
                raise InputError(
                    f"unknown condition(s) {', '.join(bad)}; choose from "
                    f"{', '.join(CONDITION_NAMES)}, mocap, mocap:NAME"
                )


def load_mocap_motions(glove: GloveProfile, *, frames: int, fps: float = FPS) -> list[Motion]:
    """The recorded motions of ``imageglove.synth.mocap`` ([] when that module or its data
    is absent)."""
    try:
        from imageglove.synth import mocap
    except ModuleNotFoundError as exc:
        if exc.name == "imageglove.synth.mocap":
            return []
        raise
    return list(mocap.mocap_motions(glove, frames=frames, fps=fps))


@dataclass(frozen=True)
class _Planned:
    """One sequence to render: its group (``"experiments"`` or a condition's name), motion,
    rendered glove, scene and renderer rng."""

    group: str
    name: str
    motion: Motion
    glove: GloveProfile
    scene: SceneOptions
    rng: np.random.Generator
    calibrate: tuple[Calibration, ...] = ()


def _mocap_name(motion: Motion) -> str:
    """``mocap:<source>``: the recorded motion's name, prefixed unless it already is."""
    name = str(getattr(motion.name, "value", motion.name))
    return name if name.startswith(MOCAP_PREFIX) else MOCAP_PREFIX + name


def _motion_seed(seed: int, motion: MotionName) -> int:
    """Every condition renders the same draw of a motion (and background): only the
    condition differs between them."""
    return seed + 100 + list(MotionName).index(motion)


def plan_bench(config: BenchConfig, glove: GloveProfile) -> tuple[list[_Planned], dict[str, str]]:
    """Every sequence the bench renders, in order, and each condition's description."""
    plan: list[_Planned] = []
    for i, name in enumerate(config.experiments):
        rng = np.random.default_rng(config.seed + i)
        motion = make_motion(
            MotionName(name),
            glove,
            n_frames=config.frames_per_experiment,
            fps=FPS,
            distance_mm=config.distance_mm,
            rng=rng,
        )
        plan.append(_Planned("experiments", name, motion, glove, SceneOptions(), rng))
    wanted = config.conditions
    descriptions: dict[str, str] = {}
    for cond in CONDITIONS:
        if wanted is not None and cond.name not in wanted:
            continue
        descriptions[cond.name] = cond.description
        render_glove = (
            glove
            if cond.hand_scale == 1.0
            else default_glove(
                glove.handedness, glove.hand_length_mm * cond.hand_scale, marker=glove.marker
            )
        )
        frames = config.frames_per_condition
        if cond.seconds is not None:
            frames = min(frames, int(round(cond.seconds * FPS)))
        for m in cond.motions:
            rng = np.random.default_rng(_motion_seed(config.seed, m))
            motion = make_motion(
                m,
                render_glove,
                n_frames=frames,
                fps=FPS,
                distance_mm=cond.distance_mm or config.distance_mm,
                tilt_deg=cond.tilt_deg,
                distance_range_ratio=cond.distance_range_ratio,
                rng=rng,
            )
            plan.append(
                _Planned(cond.name, m.value, motion, render_glove, cond.scene, rng, cond.calibrate)
            )
    if wanted is None or any(c == "mocap" or c.startswith(MOCAP_PREFIX) for c in wanted):
        recorded = load_mocap_motions(glove, frames=config.frames_per_condition, fps=FPS)
        names = [_mocap_name(m) for m in recorded]
        if wanted is not None:
            missing = [c for c in wanted if c.startswith(MOCAP_PREFIX) and c not in names]
            if missing:
                raise InputError(
                    f"no recorded motion {', '.join(missing)} (available: "
                    f"{', '.join(names) or 'none'})"
                )
        for j, (name, motion) in enumerate(zip(names, recorded, strict=True)):
            if wanted is not None and "mocap" not in wanted and name not in wanted:
                continue
            descriptions[name] = "a recorded motion (synth/mocap.py), the default scene"
            plan.append(
                _Planned(
                    name,
                    name,
                    motion,
                    glove,
                    SceneOptions(),
                    np.random.default_rng(config.seed + 1000 + j),
                )
            )
    return plan, descriptions


def calibrated_profile(
    steps: Sequence[Calibration],
    camera: CameraModel,
    glove: GloveProfile,
    render_glove: GloveProfile,
    scene: SceneOptions,
    *,
    seed: int,
    distance_mm: float,
) -> GloveProfile:
    """``glove`` after the set-up steps, each run as a user would: on a recording of the
    hand (``render_glove``) under ``scene``, rendered for the purpose and never scored."""
    profile = glove
    for step in steps:
        if step is Calibration.COLORS:
            from imageglove.calibrate.colors import calibrate_colors, with_colors

            seq = render_sequence(
                MotionName.FREE.value,
                camera,
                render_glove,
                frames=COLOR_CALIBRATION_FRAMES,
                seed=seed,
                distance_mm=distance_mm,
                scene=scene,
            )
            result = calibrate_colors(
                seq.images,
                camera,
                profile,
                max_frames=COLOR_CALIBRATION_USED,
                rng=np.random.default_rng(seed),
            )
            profile = with_colors(profile, result.model)
        elif step is Calibration.HAND:
            from imageglove.calibrate.hand import calibrate_hand, observe
            from imageglove.io.sources import Frame

            seq = render_sequence(
                MotionName.CALIBRATION.value,
                camera,
                render_glove,
                frames=HAND_CALIBRATION_FRAMES,
                seed=seed,
                distance_mm=distance_mm,
                scene=scene,
                fps=HAND_CALIBRATION_FPS,
            )
            frames = (
                Frame(i, float(t), img)
                for i, (img, t) in enumerate(zip(seq.images, seq.timestamps_s, strict=True))
            )
            profile = calibrate_hand(observe(frames, camera, profile), camera, profile).glove
        else:
            raise InputError(f"unknown calibration step {step!r}")
    return profile


def run_bench(
    config: BenchConfig = BenchConfig(),
    *,
    camera: CameraModel | None = None,
    glove: GloveProfile | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Render, track and score; returns the JSON-ready report (docs/benchmark.md).

    ``progress(done, total)`` is called after every rendered and every tracked frame.
    """
    camera = camera or default_camera()
    glove = glove or default_glove()
    plan, descriptions = plan_bench(config, glove)
    total = sum(len(p.motion) for p in plan) * (1 + len(config.methods))
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    # group -> method -> (estimated poses, truth)
    streams: dict[str, dict[str, tuple[list[HandPose], list[TruthFrame]]]] = {}
    per_exp: dict[str, dict[str, Metrics]] = {}
    first = 0
    threads = cv2.getNumThreads()
    trackers = {m: Tracker(camera, glove, options=TrackerOptions(method=m)) for m in config.methods}
    # condition -> (its calibrated profile, a tracker per method for it)
    calibrated: dict[str, tuple[GloveProfile, dict[Method, Tracker]]] = {}
    for p in plan:
        profile, tracker_of = glove, trackers
        if p.calibrate:
            if p.group not in calibrated:
                fitted = calibrated_profile(
                    p.calibrate,
                    camera,
                    glove,
                    p.glove,
                    p.scene,
                    seed=config.seed + CALIBRATION_SEED_OFFSET,
                    distance_mm=config.distance_mm,
                )
                calibrated[p.group] = (
                    fitted,
                    {
                        m: Tracker(camera, fitted, options=TrackerOptions(method=m))
                        for m in config.methods
                    },
                )
            profile, tracker_of = calibrated[p.group]
        # Rendering may use every core; it is not timed.
        seq = render_motion(
            p.motion,
            camera,
            p.glove,
            rng=p.rng,
            scene=p.scene,
            first_index=first,
            name=p.name,
            on_frame=tick,
        )
        cv2.setNumThreads(1)  # processing times are one core's
        try:
            for method in config.methods:
                est = track_sequence(
                    seq,
                    camera,
                    profile,
                    method,
                    first_index=first,
                    on_pose=lambda *_: tick(),
                    tracker=tracker_of[method],
                )
                est_all, truth_all = streams.setdefault(p.group, {}).setdefault(
                    method.value, ([], [])
                )
                est_all += est
                truth_all += seq.truth
                if p.group == "experiments":
                    per_exp.setdefault(p.name, {})[method.value] = score(
                        PoseStream.from_poses(est), PoseStream.from_truth(seq.truth)
                    )
        finally:
            cv2.setNumThreads(threads)
        first += len(seq.images)

    summary: dict[str, MethodSummary] = {}
    for method in config.methods:
        m = method.value
        s: MethodSummary = dict(_score_pool(streams, ["experiments"], m))
        occlusion = _score_pool(streams, ["experiments", "occluded"], m)
        for key in OCCLUSION_KEYS:
            s[key] = occlusion.get(key, math.nan)
        conditions: dict[str, Metrics] = {}
        for group in descriptions:
            c = _score_pool(streams, [group], m)
            conditions[group] = {k: c.get(k, math.nan) for k in CONDITION_KEYS}
        s["jitter_mm_std"] = conditions.get("still", {}).get("jitter_mm_std", math.nan)
        s["lag_frames"] = conditions.get("sweep", {}).get("lag_frames", math.nan)
        s["conditions"] = conditions
        summary[m] = s
    return {
        "format": "imageglove-bench",
        "version": 1,
        "model_figure": MODEL_FIGURE_LABEL,
        "config": {
            "frames_per_experiment": config.frames_per_experiment,
            "frames_per_condition": config.frames_per_condition,
            "seed": config.seed,
            "distance_mm": config.distance_mm,
            "experiments": list(config.experiments),
            "conditions": descriptions,
            "methods": [m.value for m in config.methods],
            "camera": f"{camera.width}x{camera.height} f={camera.fx:.0f}px",
            "hand_length_mm": glove.hand_length_mm,
            "threads": 1,
        },
        "summary": json_ready(summary),
        "experiments": json_ready(per_exp),
    }


def _score_pool(
    streams: dict[str, dict[str, tuple[list[HandPose], list[TruthFrame]]]],
    groups: Sequence[str],
    method: str,
) -> Metrics:
    """``score`` of the named groups' sequences pooled (an empty dict if none ran)."""
    est: list[HandPose] = []
    truth: list[TruthFrame] = []
    for g in groups:
        e, t = streams.get(g, {}).get(method, ([], []))
        est += e
        truth += t
    if not est:
        return {}
    return score(PoseStream.from_poses(est), PoseStream.from_truth(truth))


def summary_columns(
    report: Mapping[str, Any], methods: Sequence[str]
) -> dict[str, Mapping[str, Any]]:
    """Table columns: each method overall, then per experiment."""
    cols = {f"{m}": report["summary"][m] for m in methods}
    for name, by_method in report["experiments"].items():
        for m in methods:
            cols[f"{m}:{name}"] = by_method[m]
    return cols


def condition_rows(
    report: Mapping[str, Any], methods: Sequence[str]
) -> dict[str, dict[str, Mapping[str, Any]]]:
    """``{condition: {method: metrics}}`` for ``evaluation.format_conditions_table``."""
    rows: dict[str, dict[str, Mapping[str, Any]]] = {}
    for m in methods:
        for name, metrics in report["summary"][m].get("conditions", {}).items():
            rows.setdefault(name, {})[m] = metrics
    return rows
