"""``imageglove view poses.jsonl``: replay a recording in the live view page."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from imageglove.cli.common import add_calibration_arg, port_number, positive_float, positive_int
from imageglove.streams.access import MAX_CLIENTS

#: The page's port when none is given (the same as ``track --view``).
DEFAULT_PORT = 8000


def register(sub: Any) -> None:
    p = sub.add_parser(
        "view",
        help="replay a pose stream in the live view page (docs/live-view.md)",
        description="Serve the live view page (the 3D hand, each digit's status) and play "
        "a recorded pose stream into it at its own timestamps, looping; the page can pause "
        "and seek. Stop with Ctrl-C.",
    )
    p.add_argument("poses", type=Path, help="a pose stream (JSON Lines) from track --out")
    p.add_argument(
        "--glove",
        type=Path,
        help="the glove profile it was tracked with (default: a right hand of 185 mm)",
    )
    add_calibration_arg(p)
    p.add_argument(
        "--port",
        type=port_number,
        default=DEFAULT_PORT,
        help=f"port of the page (default {DEFAULT_PORT})",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1: this computer only; "
        "0.0.0.0 opens it to the network)",
    )
    p.add_argument(
        "--max-clients",
        type=positive_int,
        default=MAX_CLIENTS,
        metavar="N",
        help=f"most connections served at once (default {MAX_CLIENTS})",
    )
    p.add_argument("--speed", type=positive_float, default=1.0, help="playback rate")
    p.add_argument("--once", action="store_true", help="play once and exit, not in a loop")
    p.set_defaults(handler=run)


def run(a: argparse.Namespace) -> int:
    from imageglove.camera import default_camera, load_camera
    from imageglove.glove import default_glove, load_glove
    from imageglove.streams.access import exposure_warning
    from imageglove.view.server import open_replay

    camera = load_camera(a.calibration) if a.calibration else default_camera()
    glove = load_glove(a.glove) if a.glove else default_glove()
    view, player = open_replay(
        a.poses,
        glove=glove,
        camera=camera,
        host=a.host,
        port=a.port,
        loop=not a.once,
        speed=a.speed,
        port_option="--port PORT",
        max_clients=a.max_clients,
    )
    try:
        print(
            f"view: {view.url}  ({len(player.poses)} frames of {a.poses}; Ctrl-C stops)",
            file=sys.stderr,
            flush=True,
        )
        warning = exposure_warning(a.host, {"replay view": view.port})
        if warning:
            print(warning, file=sys.stderr, flush=True)
        try:
            while not player.wait(timeout=0.5):
                pass
        except KeyboardInterrupt:
            pass
    finally:
        player.close()
        view.close()
    print(f"played {player.frames_sent} frames")
    return 0
