"""Paths and test courses (pure geometry): Path / Segment, ISO 3888-2, U-turn, straight, judge."""
from .courses import Gate, Track, iso3888_2, iso3888_2_gates, segment_track, straight, u_turn
from .judge import JudgeResult, judge
from .path import Path, Projection, Segment
from .trackfile import load_track

__all__ = ["Gate", "Track", "iso3888_2", "iso3888_2_gates", "segment_track", "straight", "u_turn",
           "JudgeResult", "judge", "Path", "Projection", "Segment", "load_track"]
