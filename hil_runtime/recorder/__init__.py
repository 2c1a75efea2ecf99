"""Rerun recorder of the runtime: non-blocking logging from the control tick, sinks, blueprints.

    rec = make_recorder("save run.rrd", recording_id, blueprint="traction")
    rec.scalars(t_s, {"runtime/rx/WHEEL_SPEEDS_FRONT/WheelSpeedFL": 12.3})
    ...
    rec.close()
"""

from .blueprint import BLUEPRINT_KINDS, make_blueprint
from .recorder import (
    NullRecorder,
    Recorder,
    RecorderNaming,
    RecorderStats,
    RecorderTuning,
    make_recorder,
    mu_color,
    new_recording_id,
)
from .sinks import RerunSink, rerun_binary, web_viewer_url
from .view import has_display, optimize_file, view_command, view_file

__all__ = [
    "BLUEPRINT_KINDS", "NullRecorder", "Recorder", "RecorderNaming", "RecorderStats", "RecorderTuning", "RerunSink",
    "has_display", "make_blueprint", "make_recorder", "mu_color", "new_recording_id", "optimize_file", "rerun_binary",
    "view_command", "view_file", "web_viewer_url",
]
