"""Config fields that may change while the runtime runs (live calibration over XCP, ``--cal`` files).

A field is tunable when its dataclass declares it with ``tunable(default, unit, minimum, maximum)``
and the object holding the config reads it at every step (never compiled into a solver). The
range is what a calibration write is checked against, in the field's own unit.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Tunable:
    """Unit and admissible range [unit] of one tunable field, and its one-line meaning."""
    unit: str
    minimum: float
    maximum: float
    doc: str = ""


def tunable(default: float, unit: str, minimum: float, maximum: float, doc: str = ""):
    """A dataclass field (float, default ``default``) that live calibration may set within [minimum, maximum]."""
    return dataclasses.field(default=default, metadata={"tunable": Tunable(unit, float(minimum), float(maximum), doc)})


def tunable_fields(cls_or_obj) -> dict[str, Tunable]:
    """The tunable fields of a config dataclass (or instance), in declaration order."""
    return {f.name: f.metadata["tunable"] for f in dataclasses.fields(cls_or_obj) if "tunable" in f.metadata}


__all__ = ["Tunable", "tunable", "tunable_fields"]
