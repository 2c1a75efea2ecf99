"""Track files ``configs/tracks/<name>.yaml`` -> ``Track``. Errors name the file and the key path.

Two kinds (key ``course``):

* ``segments``: a lane of ``lane_width_m`` centred on a path of segments from ``start``::

      segments:
        - {type: straight, length_m: 28.5, name: entry}
        - {type: arc, radius_m: 10.0, angle_deg: 180.0, name: arc}   # + = left turn
        - {type: arc, curvature_1pm: -0.05, length_m: 10.0}          # or signed curvature + length
        - {type: clothoid, length_m: 5.0, start_curvature_1pm: 0.0, end_curvature_1pm: 0.1}

* ``iso3888_2``: the ISO 3888-2 course, generated for the vehicle width (block ``iso3888_2``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Literal, Optional

from ..config.loader import ConfigError, load_dataclass
from .courses import Iso3888Geometry, Iso3888Line, Track, iso3888_2, segment_track
from .path import Segment


@dataclass(frozen=True)
class SegmentSpec:
    type: Literal["straight", "arc", "clothoid"]
    length_m: Optional[float] = None
    radius_m: Optional[float] = None            # arc: > 0, with angle_deg
    angle_deg: Optional[float] = None           # arc: signed heading change, + = left
    curvature_1pm: Optional[float] = None       # arc: signed, with length_m
    start_curvature_1pm: float = 0.0            # clothoid
    end_curvature_1pm: float = 0.0              # clothoid
    name: str = ""                              # gives markers <name>_start / <name>_end

    def validate(self):
        if self.length_m is not None and not self.length_m > 0:
            return ("length_m", f"expected a length > 0 m, got {self.length_m}")
        if self.type in ("straight", "clothoid") and self.length_m is None:
            return ("length_m", f"missing required key for a {self.type} (expected a length > 0 m)")
        if self.type == "arc":
            if self.radius_m is not None and not self.radius_m > 0:
                return ("radius_m", f"expected a radius > 0 m, got {self.radius_m}")
            if self.radius_m is not None and self.curvature_1pm is not None:
                return ("radius_m", "give either radius_m (+ angle_deg or length_m) or curvature_1pm, not both")
            if self.radius_m is None and self.curvature_1pm is None:
                return ("radius_m", "missing: an arc needs radius_m or curvature_1pm")
            if self.curvature_1pm == 0.0:
                return ("curvature_1pm", "expected a non-zero curvature (use a straight)")
            if (self.angle_deg is None) == (self.length_m is None):
                return ("angle_deg", "an arc needs exactly one of angle_deg or length_m")
            if self.curvature_1pm is not None and self.length_m is None:
                return ("length_m", "an arc given by curvature_1pm needs length_m")
        return None

    def to_segment(self) -> Segment:
        if self.type == "straight":
            return Segment.straight(self.length_m)
        if self.type == "clothoid":
            return Segment.clothoid(self.length_m, self.start_curvature_1pm, self.end_curvature_1pm)
        ang = None if self.angle_deg is None else math.radians(self.angle_deg)
        return Segment.arc(self.radius_m, ang, length_m=self.length_m, curvature_1pm=self.curvature_1pm)


@dataclass(frozen=True)
class StartPose:
    x_m: float = 0.0
    y_m: float = 0.0
    heading_deg: float = 0.0


@dataclass(frozen=True)
class Iso3888Params:
    vehicle_width_m: Optional[float] = None     # null: taken from the vehicle (chassis.width_m)
    approach_length_m: float = 80.0             # path starts at X = -approach_length_m
    exit_length_m: float = 40.0                 # straight after X = 61 m
    exit_lane_rule: Literal["max", "fixed", "min"] = "max"  # section 5 width rule (see courses)
    cone_spacing_m: float = 3.0                 # max spacing of cones along a gate edge
    reference_line: Literal["min_curvature", "lane_centres"] = "min_curvature"
    vehicle_length_m: Optional[float] = None    # body length the min-curvature line clears cones for;
                                                # null: load_track's argument, else 4.0 m
    body_margin_m: float = 0.05                 # extra clearance body-to-cone in that QP [m]
    # clearance in sections 3 and 5 (wider lanes) [m]; the larger of it and body_margin_m is used
    wide_gate_margin_m: float = 0.15
    peak_curvature_weight: float = 0.0          # that QP also minimises this x max|K| [per 1/m]: 0 = integral only
    transition_margin_m: tuple[float, float] = (1.5, 1.0)   # lane_centres: after gate end, before next gate

    def validate(self):
        if self.vehicle_width_m is not None and not 0.5 < self.vehicle_width_m < 3.0:
            return ("vehicle_width_m", f"expected 0.5..3 m, got {self.vehicle_width_m}")
        if not self.wide_gate_margin_m >= 0:
            return ("wide_gate_margin_m", f"expected >= 0 m, got {self.wide_gate_margin_m}")
        if not self.peak_curvature_weight >= 0:
            return ("peak_curvature_weight", f"expected >= 0, got {self.peak_curvature_weight}")
        if not self.cone_spacing_m > 0:
            return ("cone_spacing_m", f"expected > 0 m, got {self.cone_spacing_m}")
        if self.approach_length_m < 0 or self.exit_length_m < 0:
            return ("approach_length_m", "expected lengths >= 0 m")
        return None


@dataclass(frozen=True)
class TrackFile:
    name: str
    course: Literal["segments", "iso3888_2"]
    description: str = ""
    step_m: float = 0.1                         # path sampling step
    lane_width_m: Optional[float] = None        # segments: lane width centred on the path
    start: StartPose = field(default_factory=StartPose)
    segments: list[SegmentSpec] = field(default_factory=list)       # course 'segments'
    iso3888_2: Iso3888Params = field(default_factory=Iso3888Params)  # course 'iso3888_2'
    # (not Optional: the loader then reports errors inside these blocks with their key path)

    def validate(self):
        if not 0.0 < self.step_m <= 1.0:
            return ("step_m", f"expected 0 < step_m <= 1 m, got {self.step_m}")
        if self.course == "segments":
            if not self.segments:
                return ("segments", "missing required key for course 'segments' (expected a non-empty list)")
            if self.lane_width_m is None or not self.lane_width_m > 0:
                return ("lane_width_m", f"expected a lane width > 0 m, got {self.lane_width_m}")
        return None


def build_track(spec: TrackFile, vehicle_width_m: float | None = None, source: str = "<config>",
                vehicle_length_m: float | None = None) -> Track:
    """Track from a parsed file. ``vehicle_width_m`` / ``vehicle_length_m`` are used by the ISO
    course when the file gives none."""
    if spec.course == "segments":
        return segment_track(spec.name, [s.to_segment() for s in spec.segments], spec.lane_width_m,
                             spec.start.x_m, spec.start.y_m, math.radians(spec.start.heading_deg),
                             spec.step_m, [s.name for s in spec.segments])
    p = spec.iso3888_2
    w = p.vehicle_width_m if p.vehicle_width_m is not None else vehicle_width_m
    if w is None:
        raise ConfigError(source, "iso3888_2.vehicle_width_m",
                          "no vehicle width: set it here or pass the vehicle's chassis.width_m")
    length = p.vehicle_length_m if p.vehicle_length_m is not None else (vehicle_length_m or 4.0)
    return iso3888_2(w, Iso3888Geometry(approach_length_m=p.approach_length_m, exit_length_m=p.exit_length_m,
                                        exit_lane_rule=p.exit_lane_rule, cone_spacing_m=p.cone_spacing_m),
                     Iso3888Line(reference_line=p.reference_line, vehicle_length_m=length,
                                 body_margin_m=p.body_margin_m, peak_curvature_weight=p.peak_curvature_weight,
                                 wide_gate_margin_m=p.wide_gate_margin_m,
                                 transition_margin_m=tuple(p.transition_margin_m)),
                     step_m=spec.step_m, name=spec.name)


def load_track(path: str | FsPath, vehicle_width_m: float | None = None,
               vehicle_length_m: float | None = None) -> Track:
    """Load ``configs/tracks/<name>.yaml``; errors (ConfigError) name the file and key path."""
    spec = load_dataclass(TrackFile, path)
    return build_track(spec, vehicle_width_m, str(path), vehicle_length_m)


__all__ = ["SegmentSpec", "StartPose", "Iso3888Params", "TrackFile", "build_track", "load_track"]
