"""The palm marker: find the printed ArUco square, refine its corners, estimate its 6-DoF pose,
and keep the pose while fingers cover part of the marker.

One module per stage, each of pure functions, and a thin shell (``MarkerDetector``, in
``detector``) that holds the OpenCV detector, the previous pose and what tracking needs:

- ``detection``: ``cv2.aruco`` on the frame (or near last frame's marker) with
  ``CORNER_REFINE_NONE``, keeping only the spec's marker id;
- ``refinement``: sub-pixel corners from lines fitted to the marker's four outer edges,
  located by blur-invariant gradient centroids (``refine_corners``);
- ``pose``: the pose from the four corners with the planar mirror ambiguity resolved
  (``estimate_pose``), and the ``MarkerPose`` result;
- ``pattern``: the printed pattern's edges as a measurement, a pose fitted to the visible
  ones, and when such a fit is trusted (``fit_pattern_pose``, ``accept_pattern_fit``);
- ``tracking``: where to start that fit when ArUco does not find the marker (last frame's
  motion, optical flow: ``flow_start_pose``);
- ``params``: every tuning value, in one frozen ``MarkerParams``, settable from code and
  from the glove profile's ``[marker.params]`` table.

Everything public is importable from ``imageglove.marker``.
"""

from __future__ import annotations

from imageglove.marker.detection import (
    aruco_dictionary,
    cells_per_side,
    detect_corners,
    detect_corners_near,
    make_aruco_detector,
)
from imageglove.marker.detector import MarkerDetector
from imageglove.marker.params import (
    DEFAULT_MARKER_PARAMS,
    MarkerParams,
    params_from_table,
    params_to_table,
)
from imageglove.marker.pattern import (
    MarkerPattern,
    PatternFit,
    PrintLevels,
    accept_pattern_fit,
    best_pattern_fit,
    evaluate_pattern_pose,
    fit_pattern_pose,
    marker_pattern,
    pattern_corners,
    print_levels,
)
from imageglove.marker.pose import MarkerPose, MarkerSource, estimate_pose
from imageglove.marker.refinement import CornerRefinement, refine_corners
from imageglove.marker.tracking import flow_start_pose

#: The defaults of two values callers imported before ``MarkerParams`` held them: read-only
#: copies (setting them changes nothing; pass a ``MarkerParams`` instead).
AMBIGUITY_FLOOR_PX = DEFAULT_MARKER_PARAMS.ambiguity_floor_px
AMBIGUITY_RATIO_MAX = DEFAULT_MARKER_PARAMS.ambiguity_ratio_max
MIN_INLIERS = DEFAULT_MARKER_PARAMS.min_inliers

__all__ = [
    "AMBIGUITY_FLOOR_PX",
    "AMBIGUITY_RATIO_MAX",
    "DEFAULT_MARKER_PARAMS",
    "MIN_INLIERS",
    "CornerRefinement",
    "MarkerDetector",
    "MarkerParams",
    "MarkerPattern",
    "MarkerPose",
    "MarkerSource",
    "PatternFit",
    "PrintLevels",
    "accept_pattern_fit",
    "aruco_dictionary",
    "best_pattern_fit",
    "cells_per_side",
    "detect_corners",
    "detect_corners_near",
    "estimate_pose",
    "evaluate_pattern_pose",
    "fit_pattern_pose",
    "flow_start_pose",
    "make_aruco_detector",
    "marker_pattern",
    "params_from_table",
    "params_to_table",
    "pattern_corners",
    "print_levels",
    "refine_corners",
]
