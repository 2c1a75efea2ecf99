"""The DBC unit aliases (production spellings such as opendbc's ``Unit_KiloMeterPerHour``) and their factors."""
import math

import pytest

from hil_runtime.interface.units import _ALIASES, _SPELLINGS, DIMENSIONS, dimension_of, factor, normalise
from hil_runtime.models.constants import G_MPS2


@pytest.mark.parametrize("unit, to_unit, expected", [
    ("Unit_KiloMeterPerHour", "m/s", 1 / 3.6),
    ("Unit_KilometerPerHour", "m/s", 1 / 3.6),
    ("KPH", "m/s", 1 / 3.6),
    ("km^h", "km/h", 1.0),
    ("MPH", "m/s", 0.44704),
    ("Unit_MeterPerSecond", "km/h", 3.6),
    ("Unit_DegreOfArcPerSecon", "rad/s", math.pi / 180),
    ("°Grad/s", "deg/s", 1.0),
    ("Unit_MinutInver", "rad/s", 2 * math.pi / 60),
    ("U/min", "rpm", 1.0),
    ("Unit_MeterPerSeconSquar", "m/s^2", 1.0),
    ("Unit_ForceOfGravi", "m/s^2", G_MPS2),
    ("Unit_NewtoMeter", "Nm", 1.0),
    ("NM", "kNm", 1e-3),
    ("Unit_Bar", "kPa", 100.0),
    ("KiloPascal", "bar", 0.01),
    ("Unit_PerCent", "%", 1.0),
    ("Unit_DegreOfArc", "rad", math.pi / 180),
    ("Unit_MilliSecon", "s", 1e-3),
    ("Unit_Secon", "ms", 1e3),
    ("mm", "m", 1e-3),
    ("Unit_MilliMeter", "cm", 0.1),
    ("km", "m", 1e3),
    ("Unit_KiloMeter", "km", 1.0),
])
def test_an_alias_converts_with_its_units_factor(unit, to_unit, expected):
    assert factor(unit, to_unit) == pytest.approx(expected, rel=1e-12)


def test_mm_is_a_length():
    assert DIMENSIONS["length"]["mm"] == 1e-3 and dimension_of("mm") == "length"
    assert factor("mm", "m") == 1e-3


@pytest.mark.parametrize("marker", [None, "", "  ", "-", "1", "0", "unitless", "Unit_None", "counts", "flag", "SED"])
def test_strings_that_are_no_unit_normalise_to_nothing(marker):
    assert normalise(marker) == "" and dimension_of(marker) == "none"


def test_a_utf8_unit_that_cantools_read_as_cp1252_is_repaired():
    assert normalise("°C".encode().decode("cp1252")) == "°C"           # "Â°C": known text, unknown unit
    assert normalise("°Grad/s".encode().decode("cp1252")) == "deg/s"
    assert normalise("µs".encode().decode("cp1252")) == "us"
    assert normalise("m/s²") == "m/s^2" and normalise("°") == "deg"    # read right: unchanged


def test_an_unmapped_string_stays_unknown():
    with pytest.raises(ValueError, match="unknown unit 'Unit_DegreCelsi'"):
        factor("Unit_DegreCelsi", "deg")


@pytest.mark.parametrize("alias", sorted(_ALIASES))
def test_every_alias_names_a_known_unit_and_no_unit_is_an_alias(alias):
    unit = _ALIASES[alias]
    assert dimension_of(unit) is not None, f"{alias!r} -> {unit!r}: not in DIMENSIONS"
    assert normalise(alias) == unit
    assert all(alias not in table for table in DIMENSIONS.values()), f"{alias!r} shadows a unit"


def test_every_spelling_is_listed_once():
    spellings = [s for group in _SPELLINGS.values() for s in group]
    assert len(spellings) == len(set(spellings)) == len(_ALIASES)
