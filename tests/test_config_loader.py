"""The YAML loader: types checked recursively, errors naming file, key path and expectation."""
from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest

from hil_runtime.config.loader import ConfigError, from_dict


@dataclass(frozen=True)
class Inner:
    gain_per_s: float
    mode: Literal["a", "b"] = "a"


@dataclass(frozen=True)
class Outer:
    name: str
    inner: Inner | None = None
    inner2: Optional[Inner] = None
    items: list[tuple[float, float]] = field(default_factory=list)
    count: int = 0


def test_nested_optional_dataclasses_are_converted_both_spellings():
    o = from_dict(Outer, {"name": "x", "inner": {"gain_per_s": 2}, "inner2": {"gain_per_s": 1.5, "mode": "b"}})
    assert isinstance(o.inner, Inner) and o.inner.gain_per_s == 2.0
    assert isinstance(o.inner2, Inner) and o.inner2.mode == "b"


@pytest.mark.parametrize("data,where,what", [
    ({"name": "x", "inner": {"gain_per_s": "fast"}}, "inner.gain_per_s", "expected a number, got 'fast'"),
    ({"name": "x", "inner2": {"gain_per_s": 1, "mode": "c"}}, "inner2.mode", "expected one of 'a', 'b'"),
    ({"name": "x", "items": [[0, 1], [2]]}, "items[1]", "expected a list of 2 items, got 1"),
    ({"name": "x", "count": 1.5}, "count", "expected an integer"),
    ({"name": "x", "inner": {"gain_per_s": 1, "gian": 2}}, "inner.gian", "unknown key"),
    ({}, "name", "missing required key"),
    ({"name": "x", "inner": {"gain_per_s": float("nan")}}, "inner.gain_per_s", "expected a finite number"),
])
def test_errors_name_the_file_the_key_path_and_the_expectation(data, where, what):
    with pytest.raises(ConfigError) as exc:
        from_dict(Outer, data, source="f.yaml")
    assert str(exc.value).startswith(f"f.yaml: {where}: ")
    assert what in str(exc.value)


def test_provenance_form_value_source():
    o = from_dict(Inner, {"gain_per_s": {"value": 3, "source": "datasheet p. 4"}})
    assert o.gain_per_s == 3.0
