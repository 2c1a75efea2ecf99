"""Unit strings of DBC signals and their factors to the runtime's units (pure functions).

A DBC unit string is normalised (``m/s²``, ``m/s2`` -> ``m/s^2``; ``°/s`` -> ``deg/s``; ``kph`` ->
``km/h``; ``N.m`` -> ``Nm``) and looked up in its dimension's table of factors to that dimension's
base unit. Wheel speeds accept angular units and road speeds (divided by the wheel radius).

The aliases cover the unit strings of production DBCs (opendbc's): the VW/AUTOSAR ``Unit_...`` names
(``Unit_KiloMeterPerHour``, ``Unit_MinutInver``: their spelling, truncated words and all), German and
French spellings (``U/min``, ``°Grad/s``, ``Degré/s``) and case variants (``KPH``, ``MPH``). Markers
that are no unit (``-``, ``1``, ``unitless``, ``counts``, ``flag``, ``SED``) normalise to "". A UTF-8
unit that cantools read as cp1252 (``Â°C``) is repaired first.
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
    "length": {"m": 1.0, "km": 1000.0, "cm": 0.01, "mm": 1e-3},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "percent": {"%": 1.0},
    "none": {"": 1.0},
}
# unit -> the DBC spellings that mean it ("" for strings that are no unit); one spelling, one unit
_SPELLINGS: dict[str, tuple[str, ...]] = {
    "rad/s": ("rad/sec", "radians/second", "radians/sec"),
    "deg/s": ("°/s", "deg/sec", "Deg/s", "deg/S", "deg/sek", "degree/s", "degrees/second", "degrees/sec",
              "Unit_DegreOfArcPerSecon", "Unit_DegreePerSecond", "grad/s", "Grad/sec", "°Grad/s", "Degré/s", "º/s"),
    "rpm": ("1/min", "rev/min", "RPM", "Unit_MinutInver", "U/min", "R/min", "r/min", "upm", "Umin"),
    "m/s": ("m/sec", "meters/sec", "Unit_MeterPerSecond", "Unit_MeterPerSecon"),
    "km/h": ("kph", "kmh", "km/hr", "KPH", "Kph", "Km/h", "km / h", "km^h", "kilometer/hour",
             "Unit_KiloMeterPerHour", "Unit_KilometerPerHour"),
    "mph": ("MPH",),
    "m/s^2": ("m/s²", "m/s2", "m/s/s", "m/s**2", "m/sec^2", "Unit_MeterPerSeconSquar", "Unit_MeterPerSquareSecond"),
    "g": ("G", "Unit_ForceOfGravi"),
    "rad": ("radians",),
    "deg": ("°", "degree", "degrees", "Deg", "Degree", "Degrees", "degs", "°Grad", "Unit_DegreOfArc",
            "Unit_DegreeOfArc"),
    "Nm": ("N.m", "N*m", "N m", "NM", "nM", "Unit_NewtoMeter"),
    "bar": ("Bar", "Unit_Bar"),
    "kPa": ("kpa", "KPa", "KiloPascal", "kilopascal"),
    "MPa": ("Mpa",),
    "psi": ("PSI", "Psi"),
    "m": ("meter", "Meters", "Unit_Meter"),
    "km": ("Km", "kilometer", "Unit_KiloMeter"),
    "cm": ("Unit_Centimeter",),
    "mm": ("millimeter", "Unit_MilliMeter"),
    "s": ("sec", "secs", "second", "seconds", "Seconds", "Unit_Secon"),
    "ms": ("millisecond", "Unit_MilliSecon"),
    "us": ("µs", "usec", "uSec"),
    "%": ("pct", "percent", "Percent", "Unit_PerCent", "Unit_Percent", "percent duty cycle", "% full",
          "% Intensity", "% Indication", "% water"),
    "": ("-", "0", "1", "x", "unitless", "Unitless", "Unit_None", "N/A", "Number", "counts", "Counts", "Cnt",
         "Zaehler", "Steps", "Stage", "Pulse", "pulse count", "Detents", "Detentions", "reps", "piece", "rows",
         "Bars_On", "# of Bars", "flag", "Binary", "yes/no", "on/off", "Enum", "Discrete", "direction", "ASCII",
         "BCD", "Encrypted", "passwrd", "SED", "SE", "SES", "Unit_Bit", "Unit_ObjectID", "Color Index", "Cyl Nr.",
         "Vent./Zyl.", "Kennlinie"),
}
_ALIASES = {spelling: unit for unit, spellings in _SPELLINGS.items() for spelling in spellings}


def _repair(unit: str) -> str:
    """A UTF-8 unit string that was read as cp1252 (``Â°C``), back as written (``°C``); others unchanged."""
    if unit.isascii():
        return unit
    try:
        return unit.encode("cp1252").decode("utf-8")
    except UnicodeError:
        return unit


def normalise(unit: str | None) -> str:
    """The runtime's spelling of a DBC unit string ("" for none); unknown strings come back stripped."""
    u = _repair((unit or "").strip())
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
