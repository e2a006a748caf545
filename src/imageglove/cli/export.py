"""``imageglove export-bvh`` and ``export-csv``: a recorded pose stream in other formats."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from imageglove.cli.common import positive_float

#: Largest median tip distance (mm) between the stream and the profile's skeleton for which
#: the stream counts as tracked with that profile (it is about 0.001 mm when it was; the
#: other hand or another profile gives tens of millimetres).
MISMATCH_LIMIT_MM = 1.0


def register(sub: Any) -> None:
    b = sub.add_parser(
        "export-bvh",
        help="write a pose stream as a BVH animation of the hand",
        description="Write the glove profile's hand skeleton and the stream's palm pose and "
        "joint angles as BVH (millimetres, degrees, camera frame; "
        "docs/formats.md, 'BVH export').",
    )
    b.add_argument("poses", type=Path, help="pose stream (JSON Lines) from track or render")
    b.add_argument("--out", type=Path, required=True, help="BVH file to write")
    b.add_argument(
        "--glove",
        type=Path,
        help="the glove profile TOML the stream was tracked with (default: the "
        "default right hand, as track uses without --glove)",
    )
    b.add_argument(
        "--fps",
        type=positive_float,
        help="frame rate of the animation (default: from the stream's timestamps)",
    )
    b.set_defaults(handler=run_bvh)

    c = sub.add_parser(
        "export-csv",
        help="write a pose stream as a CSV table",
        description="Write one row per frame, one column per number: palm position and "
        "quaternion, each digit's status, tip and joint angles in degrees; "
        "empty cells for nulls (docs/formats.md, 'CSV export').",
    )
    c.add_argument("poses", type=Path, help="pose stream (JSON Lines) from track or render")
    c.add_argument("--out", type=Path, required=True, help="CSV file to write")
    c.set_defaults(handler=run_csv)


def run_bvh(a: argparse.Namespace) -> int:
    from imageglove.errors import InputError
    from imageglove.glove import default_glove, load_glove
    from imageglove.io.bvh import held_palm_poses, tip_mismatch_mm, write_bvh
    from imageglove.io.outputs import atomic_output, refuse_overwriting_inputs
    from imageglove.io.posestream import read_poses

    refuse_overwriting_inputs([("--out", a.out)], [a.poses, a.glove])
    # no hand model: a version-1 file's tips are then its own, which the check needs
    poses = list(read_poses(a.poses))
    glove = load_glove(a.glove) if a.glove else default_glove()
    gap = tip_mismatch_mm(poses, glove)
    if math.isfinite(gap) and gap > MISMATCH_LIMIT_MM:
        which = str(a.glove) if a.glove else "the default right-hand profile"
        raise InputError(
            f"{a.poses} was not tracked with {which}: its fingertips are a median "
            f"{gap:.1f} mm from that skeleton's; pass the profile used for tracking with "
            "--glove"
        )
    with atomic_output(a.out, what="BVH file") as tmp:
        write_bvh(poses, glove, tmp, fps=a.fps)
    _, held = held_palm_poses(poses)
    note = (
        f"; {held} frame{'s' if held != 1 else ''} without a palm pose hold the last pose"
        if held
        else ""
    )
    print(f"wrote {a.out}: {len(poses)} frames, {glove.handedness} hand{note}")
    return 0


def run_csv(a: argparse.Namespace) -> int:
    from imageglove.io.outputs import atomic_output, refuse_overwriting_inputs
    from imageglove.io.posestream import read_poses
    from imageglove.io.table import COLUMNS, write_csv

    refuse_overwriting_inputs([("--out", a.out)], [a.poses])
    poses = list(read_poses(a.poses))  # all read first: a bad line leaves no CSV
    with atomic_output(a.out, what="CSV table") as tmp:
        n = write_csv(poses, tmp)
    print(f"wrote {a.out}: {n} rows, {len(COLUMNS)} columns")
    return 0
