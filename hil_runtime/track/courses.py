"""Test courses: a reference path plus lane limits and cones.

* ``iso3888_2``: ISO 3888-2 obstacle avoidance ("moose test") for vehicle width w, geometry as in
  /work/shared/reference/vehicle-models.md section 4. X = 0 at the start of section 1.
* ``u_turn``: straight entry, semicircle, straight exit, lane along the path (paper Fig. 6).
* ``straight``: one straight lane (traction scenarios).

Lane limits are stored as signed lateral offsets (left positive) of the right and left limit from a
``lane_axis`` path, sampled at ``lane_axis.s_m``; NaN where there is no limit (ISO transitions).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

from .path import DEFAULT_STEP_M, Path, Segment
from .refpath import CarBody, LineWeights, min_curvature_line

ExitLaneRule = Literal["max", "fixed", "min"]
ReferenceLine = Literal["min_curvature", "lane_centres"]


@dataclass(frozen=True)
class Gate:
    """A section of the ISO course bounded by cones: x in [x_start, x_end], y in [y_right, y_left]."""
    name: str
    x_start_m: float
    x_end_m: float
    y_right_m: float
    y_left_m: float

    @property
    def width_m(self) -> float:
        return self.y_left_m - self.y_right_m

    @property
    def centre_m(self) -> float:
        return 0.5 * (self.y_left_m + self.y_right_m)


@dataclass(frozen=True, eq=False)
class Track:
    name: str
    path: Path                      # reference path for the driver and the curvature preview
    lane_axis: Path                 # the lane limits are lateral offsets from this path
    lane_right_m: np.ndarray        # offset of the right limit at lane_axis.s_m [m] (NaN: none)
    lane_left_m: np.ndarray         # offset of the left limit [m] (NaN: none)
    cones_left_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # (M, 2) [m]
    cones_right_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    gates: tuple = ()               # tuple[Gate, ...] (ISO only)
    markers: dict = field(default_factory=dict)  # name -> s along ``path`` [m]
    lane_width_m: float | None = None

    @property
    def cones_xy(self) -> np.ndarray:
        """All cones, left lines first, (M, 2) [m]."""
        return np.vstack((self.cones_left_xy, self.cones_right_xy))

    def lane_limit_polylines(self) -> tuple[list, list]:
        """(left, right): lists of (N, 2) polylines of the lane limits (split where there is none)."""
        out = []
        for off in (self.lane_left_m, self.lane_right_m):
            pts = self.lane_axis.offset_polyline(np.nan_to_num(off))
            ok = np.isfinite(off)
            runs, start = [], None
            for i, v in enumerate(np.append(ok, False)):
                if v and start is None:
                    start = i
                elif not v and start is not None:
                    if i - start >= 2:
                        runs.append(pts[start:i])
                    start = None
            out.append(runs)
        return out[0], out[1]


def _smoothstep5(u):
    """Quintic 0 -> 1 with zero 1st and 2nd derivative at both ends; returns (f, f', f'')."""
    u = np.clip(u, 0.0, 1.0)
    return (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4,
            60 * u - 180 * u**2 + 120 * u**3)


def iso3888_2_gates(vehicle_width_m: float, exit_lane_rule: ExitLaneRule = "max") -> tuple[Gate, Gate, Gate]:
    """The three cone gates. Lane widths: A = 1.1 w + 0.25, B = w + 1, C = max(1.3 w + 0.25, 3)
    ('max' rule; 'fixed' = 3.0 m as Chrono; 'min' = min(1.3 w + 0.25, 3))."""
    w = float(vehicle_width_m)
    a, b, c13 = 1.1 * w + 0.25, w + 1.0, 1.3 * w + 0.25
    c = {"max": max(c13, 3.0), "fixed": 3.0, "min": min(c13, 3.0)}[exit_lane_rule]
    g1 = Gate("section1", 0.0, 12.0, -a / 2, a / 2)
    g3 = Gate("section3", 25.5, 36.5, a / 2 + 1.0, a / 2 + 1.0 + b)
    g5 = Gate("section5", 49.0, 61.0, -a / 2, -a / 2 + c)
    return g1, g3, g5


@dataclass(frozen=True)
class Iso3888Geometry:
    """The ISO 3888-2 course around the gates: straight lengths before X = 0 and after X = 61 m, the
    section 5 width rule (``iso3888_2_gates``), the max spacing and the radius of the cones."""
    approach_length_m: float = 80.0
    exit_length_m: float = 40.0
    exit_lane_rule: ExitLaneRule = "max"
    cone_spacing_m: float = 3.0
    cone_radius_m: float = 0.1


@dataclass(frozen=True)
class Iso3888Line:
    """How ``iso3888_2`` lays its reference path through the gates (see there)."""
    reference_line: ReferenceLine = "min_curvature"
    vehicle_length_m: float = 4.0
    ref_to_front_m: float | None = None
    body_margin_m: float = 0.05
    wide_gate_margin_m: float = 0.15
    peak_curvature_weight: float = 0.0
    transition_margin_m: tuple[float, float] = (1.5, 1.0)


def iso3888_2(vehicle_width_m: float, geometry: Iso3888Geometry = Iso3888Geometry(),
              line: Iso3888Line = Iso3888Line(), *, step_m: float = DEFAULT_STEP_M,
              name: str = "iso3888_2") -> Track:
    """ISO 3888-2 course; the path starts at X = -geometry.approach_length_m (s = 0 there).

    Sections (x, m): 1 [0, 12], 2 [12, 25.5], 3 [25.5, 36.5], 4 [36.5, 49], 5 [49, 61].
    Reference path (``line.reference_line``; the names below are fields of ``geometry`` and ``line``):
    * 'min_curvature' (default): the line minimising the integral of y''^2 + y'''^2 such that the
      body of a car (vehicle_length_m x vehicle_width_m, reference point ref_to_front_m behind the
      front, default mid-length) clears every cone (radius cone_radius_m) by body_margin_m;
      straight before X = -5 m and at the exit (refpath.min_curvature_line). Sections 3 and 5
      (lanes w + 1 and >= 3 m: 0.4 / 0.56 m of room per side for the body) get a clearance of
      max(body_margin_m, wide_gate_margin_m): a path-tracking driver lags 0.1-0.15 m in the lane
      changes at ~50 km/h, while section 1 (1.1 w + 0.25: 0.11 m per side) is driven straight.
      ``peak_curvature_weight`` > 0 also penalises the peak |y''| (refpath.min_curvature_line).
    * 'lane_centres': straight on each gate's centre line, joined by quintic (curvature-continuous)
      transitions from (gate end + margin[0]) to (next gate start - margin[1]).
    Markers: 'course_start' (X = 0), 'section{1..5}_start', 'course_end' (X = 61).
    """
    cone_spacing_m, cone_radius_m = geometry.cone_spacing_m, geometry.cone_radius_m
    body_margin_m, wide_gate_margin_m = line.body_margin_m, line.wide_gate_margin_m
    g1, g3, g5 = iso3888_2_gates(vehicle_width_m, geometry.exit_lane_rule)
    x0, x_end = -float(geometry.approach_length_m), 61.0 + float(geometry.exit_length_m)
    if line.reference_line == "min_curvature":
        dxg = 0.25
        xg = np.arange(-10.0, 71.0 + 1e-9, dxg)
        lo = np.full(xg.shape, np.nan)
        hi = np.full(xg.shape, np.nan)
        for g in (g1, g3, g5):
            sel = (xg >= g.x_start_m - cone_radius_m - 1e-9) & (xg <= g.x_end_m + cone_radius_m + 1e-9)
            extra = 0.0 if g is g1 else max(wide_gate_margin_m - body_margin_m, 0.0)
            lo[sel], hi[sel] = g.y_right_m + cone_radius_m + extra, g.y_left_m - cone_radius_m - extra
        yg = min_curvature_line(xg, lo, hi, CarBody(line.vehicle_length_m, vehicle_width_m, line.ref_to_front_m),
                                margin_m=body_margin_m, y_start_m=g1.centre_m, fixed_until_x_m=-5.0,
                                weights=LineWeights(peak_weight=line.peak_curvature_weight))
        xa = np.arange(x0, xg[0] - 1e-9, dxg)
        xe = np.arange(xg[-1] + dxg, x_end + 1e-9, dxg)
        x = np.concatenate((xa, xg, xe))
        y = np.concatenate((np.full(xa.shape, yg[0]), yg, np.full(xe.shape, yg[-1])))
        dy = np.gradient(y, x)
        ddy = np.gradient(dy, x)
    else:
        m0, m1 = line.transition_margin_m
        x = np.arange(x0, x_end + 1e-9, min(step_m, 0.1) / 5.0)
        y, dy, ddy = np.full_like(x, g1.centre_m), np.zeros_like(x), np.zeros_like(x)
        for ga, gb in ((g1, g3), (g3, g5)):
            xa, xb = ga.x_end_m + m0, gb.x_start_m - m1
            if not xb > xa:
                raise ValueError("iso3888_2: transition margins leave no room for the lane change")
            f, f1, f2 = _smoothstep5((x - xa) / (xb - xa))
            amp = gb.centre_m - ga.centre_m
            sel = x >= xa
            y = np.where(sel, ga.centre_m + amp * f, y)
            dy = np.where(sel, amp * f1 / (xb - xa), dy)
            ddy = np.where(sel, amp * f2 / (xb - xa) ** 2, ddy)
    path = Path.from_points(x, y, np.arctan(dy), ddy / (1.0 + dy**2) ** 1.5, step_m=step_m)
    axis = Path.from_segments([Segment.straight(x_end - x0)], x0, 0.0, 0.0, step_m=step_m)
    right = np.full(axis.s_m.shape, np.nan)
    left = np.full(axis.s_m.shape, np.nan)
    cl, cr = [], []
    for g in (g1, g3, g5):
        sel = (axis.x_m >= g.x_start_m - 1e-9) & (axis.x_m <= g.x_end_m + 1e-9)
        right[sel], left[sel] = g.y_right_m, g.y_left_m
        n = max(1, int(math.ceil((g.x_end_m - g.x_start_m) / cone_spacing_m - 1e-9)))
        xs = np.linspace(g.x_start_m, g.x_end_m, n + 1)
        cl.append(np.column_stack((xs, np.full_like(xs, g.y_left_m))))
        cr.append(np.column_stack((xs, np.full_like(xs, g.y_right_m))))
    s_of_x = lambda xv: float(path.project(xv, float(np.interp(xv, x, y))).s_m)  # noqa: E731
    markers = {"course_start": s_of_x(0.0), "course_end": s_of_x(61.0)}
    for i, xs in enumerate((0.0, 12.0, 25.5, 36.5, 49.0), start=1):
        markers[f"section{i}_start"] = s_of_x(xs)
    return Track(name, path, axis, right, left, np.vstack(cl), np.vstack(cr), (g1, g3, g5), markers, None)


def segment_track(name: str, segments: Sequence[Segment], lane_width_m: float, x0_m: float = 0.0,
                  y0_m: float = 0.0, heading0_rad: float = 0.0, step_m: float = DEFAULT_STEP_M,
                  segment_names: Sequence[str] | None = None) -> Track:
    """A lane of constant width centred on a path made of segments. Markers '<name>_start' /
    '<name>_end' for every named segment, plus 'end'."""
    path = Path.from_segments(segments, x0_m, y0_m, heading0_rad, step_m)
    half = 0.5 * float(lane_width_m)
    markers, s = {}, 0.0
    for i, seg in enumerate(segments):
        nm = segment_names[i] if segment_names else ""
        if nm:
            markers[f"{nm}_start"], markers[f"{nm}_end"] = s, s + seg.length_m
        s += seg.length_m
    markers["end"] = s
    return Track(name, path, path, np.full(path.s_m.shape, -half), np.full(path.s_m.shape, half),
                 markers=markers, lane_width_m=float(lane_width_m))


def u_turn(entry_length_m: float = 28.5, radius_m: float = 10.0, exit_length_m: float = 30.0,
           lane_width_m: float = 3.5, direction: Literal["left", "right"] = "left",
           step_m: float = DEFAULT_STEP_M) -> Track:
    """U-turn along +x then back along -x. Default entry 28.5 m puts the end of the 10 m
    semicircle (length pi R = 31.4 m) at s = 59.9 m, as in the paper ("ends at s ~ 60 m").
    Markers: 'entry_start/_end', 'arc_start/_end', 'exit_start/_end', 'end'."""
    sign = 1.0 if direction == "left" else -1.0
    segs = [Segment.straight(entry_length_m), Segment.arc(radius_m, sign * math.pi),
            Segment.straight(exit_length_m)]
    return segment_track("u_turn", segs, lane_width_m, step_m=step_m, segment_names=("entry", "arc", "exit"))


def straight(length_m: float = 200.0, lane_width_m: float = 3.5, step_m: float = DEFAULT_STEP_M) -> Track:
    return segment_track("straight", [Segment.straight(length_m)], lane_width_m, step_m=step_m,
                         segment_names=("straight",))


__all__ = ["Gate", "Iso3888Geometry", "Iso3888Line", "Track", "iso3888_2", "iso3888_2_gates", "segment_track",
           "u_turn", "straight"]
