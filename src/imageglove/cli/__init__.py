"""The ``imageglove`` command line.

Expected errors (bad files, impossible values, a garbage frame) become one line on stderr
and exit code 2; whatever was already written stays valid.
"""

from __future__ import annotations

import argparse
import json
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

    marker = MarkerSpec(a.marker_dictionary, a.marker_id, a.marker_size_mm)
    glove = default_glove(a.hand, a.hand_length_mm, marker=marker)
    save_glove(glove, a.out)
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
    from imageglove.camera import default_camera, save_camera
    from imageglove.glove import default_glove, save_glove
    from imageglove.io.posestream import PoseStreamWriter
    from imageglove.io.video import VideoSink
    from imageglove.synth.render import SceneOptions

    out: Path = a.out
    try:
        (out / "frames").mkdir(parents=True, exist_ok=True)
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
    save_camera(camera, out / "camera.yaml")
    save_glove(glove, out / "glove.toml")
    with PoseStreamWriter(out / "truth.jsonl") as w:
        for rec in seq.truth:
            w.write(rec)
    for k, img in enumerate(seq.images):
        cv2.imwrite(str(out / "frames" / f"{k:06d}.png"), img)
    if not a.no_video:
        with VideoSink(out / "video.mp4", fps=a.fps, size=(camera.width, camera.height)) as v:
            for img in seq.images:
                v.write(img)
    print(
        f"wrote {a.frames} frames of '{a.motion}' to {out}/ (frames/, "
        f"{'' if a.no_video else 'video.mp4, '}camera.yaml, glove.toml, truth.jsonl)"
    )
    return 0


def cmd_score(a: argparse.Namespace) -> int:
    from imageglove.evaluation import format_table, json_ready, score
    from imageglove.io.posestream import read_pose_stream

    summary = score(read_pose_stream(a.poses), read_pose_stream(a.truth))
    if a.json:
        print(json.dumps(json_ready(summary), indent=2))
    else:
        print(format_table({"estimate": summary}))
    return 0


#: Frames per experiment and per condition motion of ``imageglove bench`` and ``--quick``.
BENCH_FRAMES = 90
BENCH_QUICK_FRAMES = 30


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
    bar: list[Progress] = []

    def progress(done: int, total: int) -> None:
        if not bar:
            bar.append(Progress(total, "bench (render + track)"))
        bar[0]()

    t0 = time.perf_counter()
    report = run_bench(cfg, progress=None if a.json else progress)
    report["config"]["wall_time_s"] = round(time.perf_counter() - t0, 1)
    if a.json:
        print(json.dumps(report, indent=2))
    else:
        names = [m.value for m in methods]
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
        print(f"\nbench: {report['config']['wall_time_s']:.0f} s wall time")
    return 0


def cmd_demo(a: argparse.Namespace) -> int:
    import cv2

    from imageglove.bench import EXPERIMENTS, render_sequence, track_sequence
    from imageglove.camera import default_camera, save_camera
    from imageglove.evaluation import format_table, score
    from imageglove.glove import default_glove, save_glove
    from imageglove.io.posestream import PoseStreamWriter, stream_from_records
    from imageglove.io.video import VideoSink
    from imageglove.overlay import annotate
    from imageglove.pipeline import Method

    out: Path = a.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    camera, glove = default_camera(), default_glove()
    save_camera(camera, out / "camera.yaml")
    save_glove(glove, out / "glove.toml")
    method = Method(a.method)
    cv2.setNumThreads(1)
    total = a.frames * len(EXPERIMENTS)
    columns: dict[str, dict[str, Any]] = {}
    est_all: list[dict[str, Any]] = []
    truth_all: list[dict[str, Any]] = []
    print(
        f"imageglove demo: {len(EXPERIMENTS)} synthetic experiments x {a.frames} frames, "
        f"method '{method.value}', camera {camera.width}x{camera.height} (no camera needed)"
    )
    with (
        PoseStreamWriter(out / "poses.jsonl") as poses,
        PoseStreamWriter(out / "truth.jsonl") as truth_w,
        VideoSink(out / "annotated.mp4", fps=30.0, size=(camera.width, camera.height)) as video,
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

            def on_pose(pose, img, _name=name) -> None:
                video.write(annotate(img, pose, camera, glove, label=_name))
                track_prog()

            est = track_sequence(seq, camera, glove, method, first_index=first, on_pose=on_pose)
            for rec in est:
                poses.write(rec)
            for rec in seq.truth:
                truth_w.write(rec)
            columns[name] = score(stream_from_records(est), stream_from_records(list(seq.truth)))
            est_all += est
            truth_all += seq.truth
            first += a.frames
    columns = {
        "all": score(stream_from_records(est_all), stream_from_records(truth_all)),
        **columns,
    }
    print()
    print(format_table(columns))
    print()
    print(
        f"wrote {out}/annotated.mp4, {out}/poses.jsonl, {out}/truth.jsonl, "
        f"{out}/camera.yaml, {out}/glove.toml"
    )
    print(f"score it again: imageglove score {out}/poses.jsonl {out}/truth.jsonl")
    return 0


COMMANDS = {
    "demo": cmd_demo,
    "render": cmd_render,
    "score": cmd_score,
    "bench": cmd_bench,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        handler = getattr(args, "handler", None)
        if handler is not None:
            return int(handler(args))
        if args.command == "glove":
            return {"init": cmd_glove_init, "check": cmd_glove_check}[args.glove_command](args)
        return COMMANDS[args.command](args)
    except InputError as exc:
        print(f"imageglove: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(
            "imageglove: interrupted; files written so far are complete up to the last frame",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
