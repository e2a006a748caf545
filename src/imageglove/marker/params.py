"""Every tuning value of the palm-marker detector, in one frozen ``MarkerParams``.

The way OpenCV's ``cv2.aruco.DetectorParameters`` holds ArUco's: one object, passed to
``MarkerDetector(..., params=...)`` and to the pure functions that use a value, so that a
caller can set any of them and none hides in a module constant. The defaults are the
values the detector was developed and benchmarked with (docs/benchmark.md); each field
says its unit and why it has its default.

In the glove profile the values are an optional ``[marker.params]`` table
(docs/formats.md): the same names, except that angles are in degrees there and their
names end in ``_deg`` instead of ``_rad`` (``trust_turn_deg = 8``). ``params_from_table``
reads and validates such a table; ``params_to_table`` gives the values that differ from
the defaults, which is all the profile writer writes.

Numerical guards (division epsilons, the Gauss-Newton damping, the nearest depth a point
may have) are not tuning values and stay with the code that needs them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from imageglove.errors import InputError

#: How a field's value is checked: a whole number, an odd whole number (an OpenCV window),
#: a real number, an odd whole number or None, or a list of fractions in (0, 1).
_Kind = Literal["int", "odd", "float", "odd_or_none", "fractions"]


def _param(
    default: Any,
    kind: _Kind,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
) -> Any:
    """A ``MarkerParams`` field: its default and how it is validated (``lo`` inclusive
    unless ``lo_open``, ``hi`` inclusive)."""
    return field(default=default, metadata={"kind": kind, "lo": lo, "lo_open": lo_open, "hi": hi})


@dataclass(frozen=True)
class MarkerParams:
    """Tuning values of ``MarkerDetector`` and the marker functions (module docstring).

    Units are in the names (``_px`` pixels, ``_mm`` millimetres, ``_rad`` radians,
    ``_cells`` the printed marker's cells as they appear in the image, ``_frames`` frames);
    a name without a unit is a count or a fraction. ``MarkerParams()`` is the default.

    Raises
    ------
    InputError
        A value of the wrong type or out of its range, naming the field.
    """

    # ----------------------------------------------------------- detection (ArUco)

    #: None: OpenCV's scan of three adaptive-threshold windows (3, 13 and 23 px), the most
    #: robust and its own default. An odd window >= 3 thresholds once: faster, and a few
    #: small, blurred markers fewer found (``make_aruco_detector``).
    threshold_window_px: int | None = _param(None, "odd_or_none", lo=3)
    #: Near last frame's marker, ArUco thresholds once with a window about one cell of
    #: that marker wide, but at least this (px, odd): 3 is OpenCV's smallest window.
    near_window_min_px: int = _param(3, "odd", lo=3)
    #: The smallest margin (px) around last frame's marker searched first, and around the
    #: region optical flow follows: otherwise the margin is one marker side (a hand at
    #: 1 m/s, 450 mm away, moves a 40 mm marker about half its side per 30 fps frame); a
    #: small, far marker still gets room to move.
    roi_margin_min_px: float = _param(24.0, "float", lo=0.0)

    # ----------------------------------------------------------- corner refinement

    #: Profiles sampled across each of the marker's four outer edges: the edge's line is
    #: a total-least-squares fit through one point per profile, so more average more
    #: pixel noise, each costing one profile.
    edge_samples: int = _param(16, "int", lo=2)
    #: Points per profile across an outer edge, spread evenly over ``±(h + r)`` px (``h``
    #: half the black border's width, at most 3 px, ``r = edge_search_px``): 21 keeps the
    #: step under half a pixel.
    profile_points: int = _param(21, "int", lo=3)
    #: How far beyond ``h`` the profiles reach, px: ArUco's contour corners sit up to about
    #: 1.5 px off the true edges at steep tilts. Also what unrefined corners
    #: (``CornerRefinement.NONE``) may be off when checked against the pattern.
    edge_search_px: float = _param(1.5, "float", lo=0.0, lo_open=True)
    #: Re-centrings of each profile's window on its gradient centroid (outer edges and the
    #: pattern's edges): the first window sits on the steepest rise, the second on the
    #: step's centroid, where it is symmetric about a blurred edge.
    window_iterations: int = _param(2, "int", lo=1)
    #: A refined corner further than this (px) from the detector's is a failed refinement
    #: and the detector's corners are kept: ArUco's corners are within about 2 px of the
    #: truth, so a larger move found something other than the marker's edge.
    max_refine_shift_px: float = _param(3.0, "float", lo=0.0, lo_open=True)

    # ----------------------------------------------------------- pose (planar ambiguity)

    #: The lower-error IPPE solution wins outright only when its mirror's RMS corner error
    #: is at least this many times larger (>= 1)...
    ambiguity_ratio_max: float = _param(3.0, "float", lo=1.0)
    #: ...and at least this large (px): below it both solutions explain the corners within
    #: the noise of sub-pixel corners, whatever their ratio, and the previous pose chooses.
    ambiguity_floor_px: float = _param(0.5, "float", lo=0.0)

    # ----------------------------------------------------------- detections trusted as they are

    #: A detection needs no fit to the printed pattern when its corners' RMS reprojection
    #: error is at most this (px): a covered corner bends the four corners off a square
    #: (tenths of a pixel), clean views fit it within a few hundredths...
    trust_rms_px: float = _param(0.08, "float", lo=0.0)
    #: ...its mirror solution explains the corners at least this many times worse (not
    #: ambiguous)...
    trust_ratio: float = _param(5.0, "float", lo=1.0)
    #: ...and it moved at most this far (mm) since last frame's measured pose (0.75 m/s at
    #: 30 fps: faster motion is checked against the pattern)...
    trust_step_mm: float = _param(25.0, "float", lo=0.0)
    #: ...and turned at most this much (radians; 8°, 240°/s at 30 fps).
    trust_turn_rad: float = _param(math.radians(8.0), "float", lo=0.0)

    # ----------------------------------------------------------- the printed pattern's edge fit

    #: Where edge points sit along each cell-side segment of a black/white boundary, as
    #: fractions of the segment: clear of the segment's ends, where the perpendicular
    #: edges' blur is.
    segment_fractions: tuple[float, ...] = _param((0.3, 0.7), "fractions")
    #: Search along each edge's normal in the first pass, in cells: an edge of the same
    #: polarity is at least two cells away, one of the other polarity one cell, so less
    #: than half a cell never reaches a neighbour.
    coarse_reach_cells: float = _param(0.45, "float", lo=0.0, lo_open=True)
    #: Search in the later passes, px (at most ``coarse_reach_cells``): as far as ArUco's
    #: corners may be off (``edge_search_px``).
    fine_reach_px: float = _param(1.5, "float", lo=0.0, lo_open=True)
    #: Most passes of search-and-fit in ``fit_pattern_pose``: a bound on the work per fit,
    #: which usually stops earlier...
    fit_max_passes: int = _param(5, "int", lo=1)
    #: ...and the fit stops after a fine pass that moved the marker's corners by less than
    #: this (px), well under the edge points' noise.
    settled_px: float = _param(0.05, "float", lo=0.0)
    #: Re-weighted Gauss-Newton iterations per pass: each pass searches the edges again
    #: from the new pose, so a pass need not converge.
    gauss_newton_iterations: int = _param(4, "int", lo=1)
    #: Gauss-Newton stops early when its step moves no edge point by more than this (px).
    converged_px: float = _param(0.01, "float", lo=0.0)
    #: Points per search profile across a pattern edge.
    fit_profile_points: int = _param(17, "int", lo=3)
    #: Half-window of the gradient centroid on a pattern edge, in cells (a quarter cell
    #: stays clear of the next edge, half a cell on)...
    window_cells: float = _param(0.25, "float", lo=0.0, lo_open=True)
    #: ...and its limits, px: at least one and a half pixels wide, so that a small marker's
    #: window still holds the whole of a blurred step...
    window_min_px: float = _param(0.75, "float", lo=0.0, lo_open=True)
    #: ...and at most five pixels wide, so that a large marker's window takes in the step,
    #: not the noise of the cells on either side.
    window_max_px: float = _param(2.5, "float", lo=0.0, lo_open=True)
    #: Edges across cells smaller than this (px) are not searched: too few pixels to tell
    #: ink from paper.
    min_cell_px: float = _param(2.0, "float", lo=0.0)
    #: Where an edge's two sides are read, in cells from the edge (cell centres are at 0.5):
    #: inside the cell, clear of the edge's blur.
    side_sample_cells: float = _param(0.3, "float", lo=0.0, lo_open=True)
    #: An edge counts when its two sides match the print's ink and paper levels within this
    #: fraction of their contrast: the glove's cloth next to ink is darker than paper by
    #: about 0.26 of it and must not pass for paper.
    level_tolerance: float = _param(0.2, "float", lo=0.0, lo_open=True, hi=1.0)
    #: Fewest cell samples of each colour within ``level_tolerance`` of the levels for the
    #: levels to be re-measured on a tracked frame (one cell's 3×3 samples).
    min_level_samples: int = _param(9, "int", lo=1)
    #: An edge point fits the pose when its normal distance to the projected edge is below
    #: this (px); also the cap of each point's squared distance in a fit's cost.
    inlier_px: float = _param(0.75, "float", lo=0.0, lo_open=True)
    #: A cell sample shows its cell's colour within this fraction of the contrast (wider
    #: than ``level_tolerance``: samples near a cell's side see some blur)...
    cell_tolerance: float = _param(0.3, "float", lo=0.0, lo_open=True, hi=1.0)
    #: ...and the opposite colour within this one (narrower: the glove's cloth over a black
    #: cell is about 0.26 of the contrast darker than paper and must not count).
    contradiction_tolerance: float = _param(0.15, "float", lo=0.0, lo_open=True, hi=1.0)

    # ----------------------------------------------------------- accepting a fit

    #: A fit is a measurement only with at least this many inlier edge points (twice the
    #: pose's six unknowns)...
    min_inliers: int = _param(12, "int", lo=6)
    #: ...spread over at least this fraction of the marker's area (their convex hull in
    #: the marker plane): points along one edge leave the tilt free...
    min_hull_fraction: float = _param(0.3, "float", lo=0.0, hi=1.0)
    #: ...with at most this RMS normal distance (px)...
    max_fit_rms_px: float = _param(0.4, "float", lo=0.0, lo_open=True)
    #: ...a position standard deviation of the marker centre of at most this (mm)...
    max_position_std_mm: float = _param(2.0, "float", lo=0.0, lo_open=True)
    #: ...and a rotation standard deviation of at most this (radians; 1.25°)...
    max_rotation_std_rad: float = _param(math.radians(1.25), "float", lo=0.0, lo_open=True)
    #: ...computed with a per-point noise of at least this (px), so that a fit that happens
    #: to fit a few points exactly does not claim an exact pose.
    noise_floor_px: float = _param(0.1, "float", lo=0.0)
    #: At least this fraction of the cell samples must show the expected ink or paper
    #: (as much of the marker as must be in view)...
    min_visible_fraction: float = _param(0.3, "float", lo=0.0, hi=1.0)
    #: ...and at most this fraction the opposite one: a pose a cell off reads the pattern
    #: shifted.
    max_contradicted_fraction: float = _param(0.1, "float", lo=0.0, hi=1.0)
    #: A detection the edge fit cannot confirm is dropped when fewer than this fraction of
    #: the edges found (ink and paper on their sides) lie on its edges.
    min_support: float = _param(0.5, "float", lo=0.0, hi=1.0)

    # ----------------------------------------------------------- detections against the fit

    #: A detection whose corners lie further than this (px) from where the edge fit puts
    #: them has a corner or an outer edge covered; the edge fit replaces it. Unoccluded,
    #: the two agree within a few hundredths of a pixel...
    corner_disagreement_px: float = _param(0.25, "float", lo=0.0)
    #: ...and in noisier images within about the fit's RMS edge residual: the threshold is
    #: at least this many times that RMS.
    corner_disagreement_rms: float = _param(2.0, "float", lo=0.0)
    #: An ambiguous detection's mirror pose replaces it when its edge fit's cost is below
    #: this fraction of the detection's; and of two different accepted fits
    #: (``best_pattern_fit``) the cheaper wins only below this fraction of the other's
    #: cost: clearly better, not by noise.
    mirror_cost_ratio: float = _param(0.5, "float", lo=0.0, lo_open=True, hi=1.0)
    #: Two fits closer than this (mm) are the same answer (``best_pattern_fit``)...
    agreement_mm: float = _param(2.0, "float", lo=0.0)
    #: ...and than this (radians; 2°).
    agreement_rad: float = _param(math.radians(2.0), "float", lo=0.0)
    #: Two starting poses closer than this (mm) are one start: the fit from either ends in
    #: the same place...
    same_start_mm: float = _param(0.25, "float", lo=0.0)
    #: ...and than this (radians; 0.25°).
    same_start_rad: float = _param(math.radians(0.25), "float", lo=0.0)

    # ----------------------------------------------------------- tracking through occlusion

    #: Frames a held pose stays a starting point for tracking: beyond that the hand may be
    #: anywhere and the whole frame is searched.
    track_max_age_frames: int = _param(2, "int", lo=0)
    #: Lucas-Kanade window for the pattern's corner features, px: about one cell of a 40 mm
    #: marker at 450 mm (600 px focal length), the texture around one feature...
    flow_window_px: int = _param(11, "int", lo=3)
    #: ...pyramid levels above the image (each doubles the motion it follows)...
    flow_levels: int = _param(2, "int", lo=0)
    #: ...the largest forward-backward discrepancy of a followed feature (px; the RANSAC
    #: homography's threshold is twice it)...
    flow_check_px: float = _param(0.5, "float", lo=0.0, lo_open=True)
    #: ...and the fewest features that must follow and fit the homography (four determine
    #: it; more check it).
    min_flow_points: int = _param(6, "int", lo=4)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            problem = _problem(f.metadata, value)
            if problem is not None:
                raise InputError(f"MarkerParams.{f.name} {problem}, got {value!r}")
            if f.metadata["kind"] == "fractions":
                object.__setattr__(self, f.name, tuple(float(x) for x in value))
            elif f.metadata["kind"] == "float":
                object.__setattr__(self, f.name, float(value))
        if self.window_min_px > self.window_max_px:
            raise InputError(
                "MarkerParams.window_min_px must be <= window_max_px, got "
                f"{self.window_min_px} > {self.window_max_px}"
            )


def _problem(meta: Mapping[str, Any], value: Any) -> str | None:
    """What is wrong with ``value`` for a field of metadata ``meta``, or None."""
    kind, lo, lo_open, hi = meta["kind"], meta["lo"], meta["lo_open"], meta["hi"]
    if kind == "odd_or_none":
        if value is None:
            return None
        kind = "odd"
    if kind == "fractions":
        ok = (
            isinstance(value, (tuple, list))
            and len(value) >= 1
            and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and 0.0 < x < 1.0
                for x in value
            )
        )
        return None if ok else "must be a list of one or more fractions, each in (0, 1)"
    if kind in ("int", "odd"):
        if isinstance(value, bool) or not isinstance(value, int):
            return "must be a whole number" + (" (odd)" if kind == "odd" else "")
        if kind == "odd" and value % 2 == 0:
            return "must be an odd whole number"
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "must be a finite number"
    if lo is not None and (value <= lo if lo_open else value < lo):
        return f"must be {'>' if lo_open else '>='} {lo:g}"
    if hi is not None and value > hi:
        return f"must be <= {hi:g}"
    return None


#: ``MarkerParams()``: the default of every ``params`` argument.
DEFAULT_MARKER_PARAMS = MarkerParams()


def _toml_key(name: str) -> str:
    """The profile's key for a field: degrees at the file's edge."""
    return name[: -len("_rad")] + "_deg" if name.endswith("_rad") else name


def params_from_table(table: Mapping[str, Any], where: str) -> MarkerParams:
    """``MarkerParams`` from a glove profile's ``[marker.params]`` table.

    Parameters
    ----------
    table : mapping
        TOML values by ``_toml_key`` name (angles in degrees); missing keys keep their
        defaults.
    where : str
        Names the table in errors, e.g. ``"glove.toml: marker.params"``.

    Raises
    ------
    InputError
        An unknown key, or a value of the wrong type or out of range, naming the key:
        ``"glove.toml: marker.params.min_inliers must be >= 6, got 3"``.
    """
    by_key = {_toml_key(f.name): f for f in fields(MarkerParams)}
    values: dict[str, Any] = {}
    for key, value in table.items():
        f = by_key.get(key)
        if f is None:
            raise InputError(
                f"{where}.{key} is not a marker parameter; known ones are in docs/formats.md"
            )
        if f.metadata["kind"] == "odd_or_none" and value is None:
            value = None  # TOML has no None; kept for mappings built in code
        if f.name.endswith("_rad"):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"{where}.{key} must be a number of degrees, got {value!r}")
            value = math.radians(value)
        problem = _problem(f.metadata, value)
        if problem is not None:
            shown = table[key]
            raise InputError(f"{where}.{key} {problem}, got {shown!r}")
        values[f.name] = tuple(value) if isinstance(value, list) else value
    try:
        return MarkerParams(**values)
    except InputError as exc:  # a rule between two fields
        raise InputError(f"{where}: {str(exc).removeprefix('MarkerParams.')}") from None


def params_to_table(params: MarkerParams) -> dict[str, float | list[float]]:
    """The values of ``params`` that differ from the defaults, by profile key (angles in
    degrees, tuples as lists): what the profile writer writes under ``[marker.params]``.
    Every value is a number or a list of numbers: the one field that may be None
    (``threshold_window_px``) is None by default, so only a number can differ."""
    out: dict[str, float | list[float]] = {}
    for f in fields(MarkerParams):
        value = getattr(params, f.name)
        if value == getattr(DEFAULT_MARKER_PARAMS, f.name):
            continue
        if f.name.endswith("_rad"):
            value = math.degrees(value)
        out[_toml_key(f.name)] = list(value) if isinstance(value, tuple) else value
    return out
