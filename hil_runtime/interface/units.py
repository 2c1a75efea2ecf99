"""Unit strings of DBC signals and their factors to the runtime's units (pure functions).

A DBC unit string is normalised (``m/s²``, ``m/s2`` -> ``m/s^2``; ``°/s`` -> ``deg/s``; ``kph`` ->
``km/h``; ``N.m`` -> ``Nm``) and looked up in its dimension's table of factors to that dimension's
base unit. Wheel speeds accept angular units and road speeds (divided by the wheel radius).
"""
from __future__ import annotations

import math

from ..models.constants import G_MPS2

# dimension -> {unit: factor to the dimension's base unit}
DIMENSIONS: dict[str, dict[str, float]] = {
    "angular_speed": {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0},
    "speed": {"m/s": 1.0, "km/h": 1.0 / 3.6, "mph": 0.44704},
    "acceleration": {"m/s^2": 1.0, "g": G_MPS2},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "torque": {"Nm": 1.0, "kNm": 1000.0},
    "pressure": {"bar": 1.0, "kPa": 0.01, "MPa": 10.0, "Pa": 1e-5, "psi": 0.0689475729},
    "length": {"m": 1.0, "km": 1000.0, "cm": 0.01},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "percent": {"%": 1.0},
    "none": {"": 1.0},
}
_ALIASES = {"m/s²": "m/s^2", "m/s2": "m/s^2", "m/s/s": "m/s^2", "°/s": "deg/s", "deg/sec": "deg/s",
            "rad/sec": "rad/s", "1/min": "rpm", "rev/min": "rpm", "RPM": "rpm", "kph": "km/h", "kmh": "km/h",
            "km/hr": "km/h", "N.m": "Nm", "N*m": "Nm", "N m": "Nm", "°": "deg", "degree": "deg", "degrees": "deg",
            "G": "g", "µs": "us", "-": "", "1": "", "pct": "%", "percent": "%"}


def normalise(unit: str | None) -> str:
    u = (unit or "").strip()
    return _ALIASES.get(u, u)


def dimension_of(unit: str) -> str | None:
    u = normalise(unit)
    for dim, table in DIMENSIONS.items():
        if u in table:
            return dim
    return None


def factor(unit: str, to_unit: str, *, wheel_radius_m: float | None = None) -> float:
    """``x [to_unit] = factor * x [unit]``; ValueError naming both units when they do not convert.

    A road speed converts to an angular wheel speed with ``wheel_radius_m`` (omega = v / R).
    """
    u, t = normalise(unit), normalise(to_unit)
    du, dt = dimension_of(u), dimension_of(t)
    if du is not None and du == dt:
        return DIMENSIONS[du][u] / DIMENSIONS[dt][t]
    if du == "speed" and dt == "angular_speed" and wheel_radius_m:
        return DIMENSIONS["speed"][u] / wheel_radius_m / DIMENSIONS["angular_speed"][t]
    if du is None:
        raise ValueError(f"unknown unit {unit!r}; known: {', '.join(known_units())}")
    raise ValueError(f"{unit!r} ({du}) does not convert to {to_unit!r} ({dt})")


def known_units() -> list[str]:
    return [u or '""' for table in DIMENSIONS.values() for u in table]
