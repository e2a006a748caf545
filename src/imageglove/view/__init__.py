"""The live view: a local web page with the camera image, a 3D hand and the tracking status.

``imageglove track --view`` streams every frame to a :class:`LiveView`; ``imageglove view
poses.jsonl`` replays a recording into the same page (:func:`open_replay`). docs/live-view.md
describes the page and its event stream.
"""

from __future__ import annotations

from imageglove.view.server import (
    LiveView,
    Replay,
    ViewControls,
    frame_event,
    load_poses,
    open_replay,
    scene_config,
)

__all__ = [
    "LiveView",
    "Replay",
    "ViewControls",
    "frame_event",
    "load_poses",
    "open_replay",
    "scene_config",
]
