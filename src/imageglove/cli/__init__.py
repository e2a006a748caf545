"""The ``imageglove`` command line.

Expected errors (bad files, impossible values, a garbage frame) become one line on stderr
and exit code 2; whatever was already written stays valid.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from imageglove import __version__
from imageglove.cli.common import (
    EXIT_INPUT,
    Parser,
    Progress,
    method_choices,
    nonneg_float,
    positive_float,
    positive_int,
    save_camera_checked,
)
from imageglove.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="imageglove", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--version", action="version", version=f"imageglove {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)

    d = sub.add_parser("demo", help="render the four thesis experiments, track and score them")
    d.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder")
    d.add_argument("--frames", type=positive_int, default=60, help="frames per experiment")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--method", choices=method_choices(), default=method_choices()[-1])

    from imageglove.synth.motions import MotionName

    r = sub.add_parser("render", help="render a synthetic gloved-hand sequence with its truth")
    r.add_argument(
        "motion",
        choices=[m.value for m in MotionName],
        help="the thesis's four experiments, the bench's motions, or 'calibrate' (the "
        "motion 'calibrate hand' fits to, docs/calibration-hand.md)",
    )
    r.add_argument("--out", type=Path, required=True, help="output folder")
    r.add_argument("--frames", type=positive_int, default=90)
    r.add_argument("--fps", type=positive_float, default=30.0)
    r.add_argument(
        "--distance-mm",
        type=positive_float,
        default=450.0,
        help="mean palm distance from the camera",
    )
    r.add_argument(
        "--noise", type=nonneg_float, default=2.0, help="sensor noise sigma, grey levels"
    )
    r.add_argument("--blur", type=nonneg_float, default=0.0, help="blur, pixels")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--no-video", action="store_true", help="write PNG frames only")

    s = sub.add_parser("score", help="score a pose stream against its truth")
    s.add_argument("poses", type=Path)
    s.add_argument("truth", type=Path)
    s.add_argument("--json", action="store_true")

    b = sub.add_parser(
        "bench", help="accuracy and speed on the synthetic benchmark (docs/benchmark.md)"
    )
    b.add_argument("--json", action="store_true", help="print one JSON object")
    size = b.add_mutually_exclusive_group()
    size.add_argument(
        "--frames",
        type=positive_int,
        default=None,
        help=f"frames per experiment and per condition motion (default "
        f"{BENCH_FRAMES}; still and sweep last 2 s at most)",
    )
    size.add_argument(
        "--quick",
        action="store_true",
        help=f"{BENCH_QUICK_FRAMES} frames per experiment and condition motion "
        f"(about half the default time)",
    )
    b.add_argument(
        "--conditions",
        nargs="*",
        metavar="NAME",
        help="conditions to run (default: all; none after the flag: none): "
        "baseline, dim_0.6, bright_1.4, warm_3000k, warm_3000k_calibrated, "
        "cool_6500k, motion_blur_8px, jpeg_q60, chroma_420, h264_style, occluded, "
        "distance_300, distance_500, distance_800, tilt_60, hand_small, "
        "hand_large, hand_small_calibrated, hand_large_calibrated, still, sweep, "
        "mocap (every recorded motion) or mocap:NAME",
    )
    b.add_argument("--seed", type=int, default=0)
    b.add_argument(
        "--population",
        type=int,
        default=None,
        metavar="N",
        help=f"synthetic wearers of the population bench (default {BENCH_WEARERS}, "
        f"--quick {BENCH_QUICK_WEARERS}; 0: none), each tracked with its 'glove init' profile",
    )
    b.add_argument(
        "--method",
        action="append",
        choices=method_choices(),
        help="method(s) to run (default: all)",
    )

    g = sub.add_parser("glove", help="glove profiles")
    gsub = g.add_subparsers(dest="glove_command", required=True, parser_class=Parser)
    gi = gsub.add_parser("init", help="write a profile with anthropometric defaults")
    gi.add_argument("--hand", choices=["right", "left"], required=True)
    gi.add_argument(
        "--hand-length-mm",
        type=positive_float,
        default=185.0,
        help="wrist crease to the tip of the middle finger",
    )
    gi.add_argument("--marker-dictionary", default="DICT_4X4_50")
    gi.add_argument("--marker-id", type=int, default=0)
    gi.add_argument("--marker-size-mm", type=positive_float, default=40.0)
    gi.add_argument("--out", type=Path, required=True)
    gc = gsub.add_parser("check", help="validate a profile")
    gc.add_argument("path", type=Path)

    # Commands that live in a module of their own each add their parser and set
    # ``handler`` (a function of the parsed arguments returning the exit code).
    from imageglove.cli import (
        bench_latency,
        bench_soak,
        calibrate_camera,
        calibrate_colors,
        calibrate_hand,
        doctor,
        export,
        kit,
        track,
        view,
    )

    track.register(sub)
    export.register(sub)
    bench_latency.register(sub)
    bench_soak.register(sub)
    view.register(sub)
    kit.register(sub)
    c = sub.add_parser("calibrate", help="measure the camera, the cap colours or the hand")
    csub = c.add_subparsers(dest="calibrate_command", required=True, parser_class=Parser)
    calibrate_camera.register(csub)
    calibrate_colors.register(csub)
    calibrate_hand.register(csub)
    doctor.register(sub)
    return p


# --------------------------------------------------------------------------- commands


def cmd_glove_init(a: argparse.Namespace) -> int:
    from imageglove.glove import MarkerSpec, default_glove, save_glove
    from imageglove.io.outputs import atomic_output, refuse_overwriting_inputs

    refuse_overwriting_inputs([("--out", a.out)], [])
    marker = MarkerSpec(a.marker_dictionary, a.marker_id, a.marker_size_mm)
    glove = default_glove(a.hand, a.hand_length_mm, marker=marker)
    with atomic_output(a.out, what="glove profile") as tmp:
        save_glove(glove, tmp)
    print(
        f"wrote {a.out}: {a.hand} hand, {a.hand_length_mm:g} mm, marker "
        f"{marker.dictionary} id {marker.marker_id} at {marker.size_mm:g} mm"
    )
    return 0


def cmd_glove_check(a: argparse.Namespace) -> int:
    from imageglove.glove import load_glove

    g = load_glove(a.path)
    print(
        f"{a.path}: valid ({g.handedness} hand, {g.hand_length_mm:g} mm, marker "
        f"{g.marker.dictionary} id {g.marker.marker_id}, {g.marker.size_mm:g} mm)"
    )
    return 0


def cmd_render(a: argparse.Namespace) -> int:
    import cv2

    from imageglove.bench import render_sequence
    from imageglove.camera import default_camera
    from imageglove.glove import default_glove, save_glove
    from imageglove.io.outputs import atomic_outputs, replace_folder, write_error
    from imageglove.io.posestream import PoseStreamWriter
    from imageglove.io.video import VideoSink
    from imageglove.synth.render import SceneOptions

    out: Path = a.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    camera, glove = default_camera(), default_glove()
    prog = Progress(a.frames, f"render {a.motion}")
    seq = render_sequence(
        a.motion,
        camera,
        glove,
        frames=a.frames,
        seed=a.seed,
        distance_mm=a.distance_mm,
        fps=a.fps,
        scene=SceneOptions(noise_sigma=a.noise, blur_px=a.blur),
        on_frame=prog,
    )
    # everything is written beside its place first and put in place at the end: a run
    # that fails (a full disk) leaves a previous render as it was
    names = ["camera.yaml", "glove.toml", "truth.jsonl"] + ([] if a.no_video else ["video.mp4"])
    with atomic_outputs([out / n for n in names], what="rendered sequence") as paths:
        tmp = dict(zip(names, paths, strict=True))
        save_camera_checked(camera, tmp["camera.yaml"])
        save_glove(glove, tmp["glove.toml"])
        with PoseStreamWriter(tmp["truth.jsonl"]) as w:
            for rec in seq.truth:
                w.write(rec)
        frames = tmp["camera.yaml"].parent / "frames"
        frames.mkdir()
        for k, img in enumerate(seq.images):
            name = f"{k:06d}.png"
            ok, png = cv2.imencode(".png", img)  # the bytes cv2.imwrite writes
            try:
                if not ok:
                    raise OSError(0, "PNG encoding failed")
                (frames / name).write_bytes(png.tobytes())
            except OSError as exc:
                raise write_error(out / "frames" / name, "frame", exc) from None
        if not a.no_video:
            size = (camera.width, camera.height)
            with VideoSink(tmp["video.mp4"], fps=a.fps, size=size) as v:
                for img in seq.images:
                    v.write(img)
        replace_folder(frames, out / "frames")
    print(
        f"wrote {a.frames} frames of '{a.motion}' to {out}/ (frames/, "
        f"{'' if a.no_video else 'video.mp4, '}camera.yaml, glove.toml, truth.jsonl)"
    )
    return 0


#: Largest timestamp difference (s) between a pose and its truth frame (both are written
#: to the microsecond) for the two to be of one recording.
SCORE_TIME_TOLERANCE_S = 1e-3
#: Median palm errors beyond which the poses cannot be of the truth's recording: the
#: marker gives the palm to about a millimetre and a degree, another recording (another
#: motion at the same frame rate) to tens of them.
SCORE_PALM_LIMIT_MM = 15.0
SCORE_PALM_LIMIT_DEG = 10.0


def _check_same_recording(a: argparse.Namespace, est: Any, truth: Any) -> None:
    """Refuse (InputError) poses and a truth that are not of one recording."""
    import numpy as np

    common, ie, it = np.intersect1d(est.frames, truth.frames, return_indices=True)
    if common.size == 0:
        raise InputError(
            f"{a.poses} and {a.truth} share no frame numbers: score a pose stream "
            "against the truth of the same recording"
        )
    gap = np.abs(est.timestamps_s[ie] - truth.timestamps_s[it])
    if np.any(gap > SCORE_TIME_TOLERANCE_S):
        k = int(np.argmax(gap))
        raise InputError(
            f"{a.poses} and {a.truth} are not of one recording: frame {int(common[k])} "
            f"is at {est.timestamps_s[ie][k]:.6f} s in one and "
            f"{truth.timestamps_s[it][k]:.6f} s in the other"
        )


def cmd_score(a: argparse.Namespace) -> int:
    import math

    from imageglove.evaluation import format_table, json_ready, score
    from imageglove.io.posestream import PoseStream, read_poses, read_truth

    est = PoseStream.from_poses(read_poses(a.poses))
    truth = PoseStream.from_truth(read_truth(a.truth))  # refuses a stream without truth
    _check_same_recording(a, est, truth)
    summary = score(est, truth)
    mm = summary.get("palm_translation_error_mm_median", math.nan)
    deg = summary.get("palm_rotation_error_deg_median", math.nan)
    if (math.isfinite(mm) and mm > SCORE_PALM_LIMIT_MM) or (
        math.isfinite(deg) and deg > SCORE_PALM_LIMIT_DEG
    ):
        raise InputError(
            f"{a.poses} does not look like the recording of {a.truth}: its palm is a "
            f"median {mm:.0f} mm and {deg:.0f} deg from the truth's; score a pose stream "
            "against the truth of the same recording"
        )
    if summary["frames"] < max(len(est), len(truth)):
        print(
            f"imageglove: note: scored the {summary['frames']} frames both hold "
            f"({a.poses}: {len(est)}, {a.truth}: {len(truth)})",
            file=sys.stderr,
        )
    if a.json:
        print(json.dumps(json_ready(summary), indent=2))
    else:
        print(format_table({"estimate": summary}))
    return 0


#: Frames per experiment and per condition motion of ``imageglove bench`` and ``--quick``.
BENCH_FRAMES = 90
BENCH_QUICK_FRAMES = 30
#: Wearers of the population bench (``bench_population``) of ``bench`` and ``--quick``.
BENCH_WEARERS = 30
BENCH_QUICK_WEARERS = 6


def cmd_bench(a: argparse.Namespace) -> int:
    from imageglove.bench import BenchConfig, condition_rows, run_bench, summary_columns
    from imageglove.evaluation import format_conditions_table, format_table
    from imageglove.pipeline import Method

    methods = tuple(Method(m) for m in (a.method or method_choices()))
    frames = a.frames or (BENCH_QUICK_FRAMES if a.quick else BENCH_FRAMES)
    if frames < 2:
        raise InputError(f"--frames must be at least 2, got {frames}")
    cfg = BenchConfig(
        frames_per_experiment=frames,
        frames_per_condition=frames,
        seed=a.seed,
        methods=methods,
        conditions=None if a.conditions is None else tuple(a.conditions),
    )
    wearers = (
        a.population
        if a.population is not None
        else (BENCH_QUICK_WEARERS if a.quick else BENCH_WEARERS)
    )
    if wearers < 0:
        raise InputError(f"--population must be 0 or more wearers, got {wearers}")
    bar: list[Progress] = []

    def progress(done: int, total: int) -> None:
        if not bar:
            bar.append(Progress(total, "bench (render + track)"))
        bar[0]()

    t0 = time.perf_counter()
    report = run_bench(cfg, progress=None if a.json else progress)
    if wearers > 0:
        from imageglove.bench_population import PopulationConfig, run_population

        pop_bar: list[Progress] = [] if a.json else [Progress(1, "population (render + track)")]

        def pop_progress(done: int, total: int) -> None:
            pop_bar[0].total = total
            pop_bar[0]()

        report["population"] = run_population(
            PopulationConfig(
                wearers=wearers, frames_per_motion=frames, seed=a.seed, methods=methods
            ),
            progress=pop_progress if pop_bar else None,
        )
    report["config"]["wall_time_s"] = round(time.perf_counter() - t0, 1)
    if a.json:
        print(json.dumps(report, indent=2))
    else:
        from imageglove.bench import MODEL_FIGURE_LABEL

        names = [m.value for m in methods]
        print(MODEL_FIGURE_LABEL)
        print(format_table(summary_columns(report, names)))
        rows = condition_rows(report, names)
        if rows:
            print()
            print(
                "conditions (docs/benchmark.md): tip = 4 fingertips, mm; jnt = all 20 "
                "joints, deg; tracked = tracked fraction;\n  hid flag = hidden caps not "
                "reported tracked; palm part = palm within 5 mm/3 deg, marker partly "
                "covered; jitter: mm; lag: frames"
            )
            print(format_conditions_table(rows))
        if "population" in report:
            from imageglove.bench_population import format_population

            print()
            print(format_population(report["population"]))
        print(f"\nbench: {report['config']['wall_time_s']:.0f} s wall time")
    return 0


def cmd_demo(a: argparse.Namespace) -> int:
    from imageglove.camera import default_camera
    from imageglove.glove import default_glove
    from imageglove.io.outputs import atomic_outputs

    out: Path = a.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    camera, glove = default_camera(), default_glove()
    names = ["camera.yaml", "glove.toml", "poses.jsonl", "truth.jsonl", "annotated.mp4"]
    # written beside their places and put in place at the end (a failed run leaves a
    # previous demo's files as they were)
    with atomic_outputs([out / n for n in names], what="demo output") as paths:
        _demo(a, camera, glove, dict(zip(names, paths, strict=True)))
    print(
        f"wrote {out}/annotated.mp4, {out}/poses.jsonl, {out}/truth.jsonl, "
        f"{out}/camera.yaml, {out}/glove.toml"
    )
    print(f"score it again: imageglove score {out}/poses.jsonl {out}/truth.jsonl")
    return 0


def _demo(a: argparse.Namespace, camera: Any, glove: Any, tmp: dict[str, Path]) -> None:
    import cv2

    from imageglove.bench import EXPERIMENTS, render_sequence, track_sequence
    from imageglove.evaluation import format_table, score
    from imageglove.glove import save_glove
    from imageglove.io.posestream import PoseStream, PoseStreamWriter
    from imageglove.io.video import VideoSink
    from imageglove.overlay import annotate
    from imageglove.pipeline import Method
    from imageglove.pose import HandPose, TruthFrame

    save_camera_checked(camera, tmp["camera.yaml"])
    save_glove(glove, tmp["glove.toml"])
    method = Method(a.method)
    cv2.setNumThreads(1)
    total = a.frames * len(EXPERIMENTS)
    columns: dict[str, dict[str, float]] = {}
    est_all: list[HandPose] = []
    truth_all: list[TruthFrame] = []
    print(
        f"imageglove demo: {len(EXPERIMENTS)} synthetic experiments x {a.frames} frames, "
        f"method '{method.value}', camera {camera.width}x{camera.height} (no camera needed)"
    )
    with (
        PoseStreamWriter(tmp["poses.jsonl"]) as poses,
        PoseStreamWriter(tmp["truth.jsonl"]) as truth_w,
        VideoSink(tmp["annotated.mp4"], fps=30.0, size=(camera.width, camera.height)) as video,
    ):
        render_prog = Progress(total, "render")
        track_prog = Progress(total, "track ")
        first = 0
        for i, name in enumerate(EXPERIMENTS):
            seq = render_sequence(
                name,
                camera,
                glove,
                frames=a.frames,
                seed=a.seed + i,
                first_index=first,
                on_frame=render_prog,
            )

            def on_pose(pose: HandPose, img: Any, _name: str = name) -> None:
                video.write(annotate(img, pose, camera, glove, label=_name))
                track_prog()

            est = track_sequence(seq, camera, glove, method, first_index=first, on_pose=on_pose)
            for pose in est:
                poses.write(pose)
            for frame in seq.truth:
                truth_w.write(frame)
            columns[name] = score(PoseStream.from_poses(est), PoseStream.from_truth(seq.truth))
            est_all += est
            truth_all += seq.truth
            first += a.frames
    columns = {
        "all": score(PoseStream.from_poses(est_all), PoseStream.from_truth(truth_all)),
        **columns,
    }
    print()
    print(format_table(columns))
    print()


COMMANDS = {
    "demo": cmd_demo,
    "render": cmd_render,
    "score": cmd_score,
    "bench": cmd_bench,
}


#: Exit code after a closed pipe (128 + SIGPIPE, what a shell reports for a killed writer).
EXIT_PIPE = 141
#: Exit code after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130


def _quiet_closed_pipe() -> None:
    """stdout (or stderr) went to a pipe that was closed (``imageglove bench | head``):
    point both at /dev/null so that nothing more, not even Python's flush at exit, tries
    to write to it (the recipe of Python's ``signal`` documentation)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        try:
            os.dup2(devnull, stream.fileno())
        except (OSError, ValueError, AttributeError):
            pass  # not a real file (a test's capture)
    os.close(devnull)


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is not None:
        return int(handler(args))
    if args.command == "glove":
        return {"init": cmd_glove_init, "check": cmd_glove_check}[args.glove_command](args)
    return COMMANDS[args.command](args)


def _say(line: str) -> None:
    """One line on stderr; when stderr is a closed pipe, the exit code says it alone."""
    try:
        print(line, file=sys.stderr, flush=True)
    except BrokenPipeError:
        _quiet_closed_pipe()


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit code: 0 success, 1 a check failed or a camera went away,
    2 bad input (one line on stderr), 130 Ctrl-C, 141 the output pipe was closed."""
    try:
        try:
            code = _run(argv)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return code
        except SystemExit:  # --help, --version, a usage error: flush inside the guard
            sys.stdout.flush()
            raise
        except InputError as exc:
            _say(f"imageglove: error: {exc}")
            return EXIT_INPUT
        except KeyboardInterrupt:
            _say("imageglove: interrupted; files written so far are complete up to the last frame")
            return EXIT_INTERRUPTED
        except BrokenPipeError:
            raise
        except OSError as exc:
            # what the commands do not foresee (a file vanished, a device error): one
            # line all the same
            where = f"{exc.filename}: " if exc.filename else ""
            _say(f"imageglove: error: {where}{exc.strerror or exc}")
            return EXIT_INPUT
    except BrokenPipeError:
        _quiet_closed_pipe()
        return EXIT_PIPE


if __name__ == "__main__":
    sys.exit(main())
