"""Synthetic glove frames with exact ground truth, and the thesis's scripted motions."""

from __future__ import annotations

from imageglove.synth.motions import Motion, MotionName, make_motion
from imageglove.synth.render import FrameTruth, GloveRenderer, RenderedFrame, SceneOptions

__all__ = [
    "FrameTruth",
    "GloveRenderer",
    "Motion",
    "MotionName",
    "RenderedFrame",
    "SceneOptions",
    "make_motion",
]
