"""YAML to dataclasses, with errors that name the file, the key path and what was expected.

Usage::

    @dataclass(frozen=True)
    class Motor:
        max_torque_Nm: float
        delay_s: float = 0.0

    motor = from_dict(Motor, {"max_torque_Nm": 280}, source="tell_ev.yaml", path="powertrain.motor")

Rules: a field without a default is required; unknown keys are errors (a typo must not be
silently ignored); ints are accepted where floats are expected; nested dataclasses, lists,
tuples, dicts and Optional/Literal types are checked recursively. Every value may also be
given as a mapping ``{value: X, source: "..."}`` so a parameter file can say where each
number came from; the ``source`` text is kept out of the dataclass.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import types
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import yaml


class ConfigError(ValueError):
    """A configuration value is missing, mistyped or out of range.

    The message reads ``<file>: <key.path>: expected <what>, got <value>``.
    """

    def __init__(self, source: str, path: str, message: str):
        self.source = str(source)
        self.path = path
        self.message = message
        super().__init__(f"{source}: {path or '<top>'}: {message}")


def load_yaml(path: str | Path) -> dict:
    """Read a YAML mapping; syntax errors name the file, line and column."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        raise ConfigError(str(p), "", f"invalid YAML at {where}: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(str(p), "", f"expected a mapping at the top level, got {type(data).__name__}")
    return data


def join_key(path: str, key: Any) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin is Union or origin is types.UnionType:
        return " or ".join(_type_name(a) for a in get_args(tp))
    if dataclasses.is_dataclass(tp):
        return f"a mapping ({tp.__name__})"
    if origin in (list, tuple):
        return "a list"
    if origin is dict:
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    if isinstance(value, dict) and "value" in value and set(value) <= {"value", "source", "unit", "note"}:
        value = value["value"]  # {value: X, source: "..."} provenance form
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Union or origin is types.UnionType:
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        members = [a for a in args if a is not type(None)]
        if len(members) == 1:   # Optional[X]: X's own error is the useful one
            return _convert(members[0], value, source, path)
        for arg in members:
            try:
                return _convert(arg, value, source, path)
            except ConfigError:
                pass
        raise ConfigError(source, path, f"expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(source, path, f"expected {_type_name(tp)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, source=source, path=path)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, path, f"expected a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(source, path, f"expected a list of {len(args)} items, got {len(value)}")
            return tuple(_convert(a, v, source, join_key(path, i)) for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        items = [_convert(item, v, source, join_key(path, i)) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, path, f"expected a mapping, got {value!r}")
        kt, vt = get_args(tp) or (Any, Any)
        return {_convert(kt, k, source, path): _convert(vt, v, source, join_key(path, k)) for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, path, f"expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(source, path, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, path, f"expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, path, f"expected a string, got {value!r}")
        return value
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ConfigError(source, path, f"expected {_type_name(tp)}, got {value!r}")
    return value


def from_dict(cls: type, data: Any, *, source: str = "<config>", path: str = ""):
    """Build dataclass ``cls`` from a mapping, checking every key and type."""
    if not isinstance(data, dict):
        raise ConfigError(source, path, f"expected a mapping ({cls.__name__}), got {data!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields), key=str)
    if unknown:
        raise ConfigError(source, join_key(path, unknown[0]), f"unknown key{did_you_mean(unknown[0], fields)}; "
                          f"expected one of: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, field in fields.items():
        key_path = join_key(path, name)
        if name not in data:
            if field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
                raise ConfigError(source, key_path, f"missing required key (expected {_type_name(hints[name])})")
            continue
        kwargs[name] = _convert(hints[name], data[name], source, key_path)
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if callable(check):
        problem = check()
        if problem:
            key, message = problem if isinstance(problem, tuple) else ("", problem)
            raise ConfigError(source, join_key(path, key) if key else path, message)
    return obj


def did_you_mean(name: Any, choices) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices`` (difflib), else ``""``."""
    close = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_overrides(cls: type, overrides: dict, *, source: str, path: str) -> dict:
    """``overrides`` (keys of dataclass ``cls``) checked and converted like a config file's keys."""
    if not isinstance(overrides, dict):
        raise ConfigError(source, path, f"expected a mapping of {cls.__name__} keys, got {overrides!r}")
    hints = get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    out = {}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(source, join_key(path, key), f"unknown key for {cls.__name__}"
                              f"{did_you_mean(key, fields)}; expected one of: {', '.join(sorted(fields))}")
        out[key] = _convert(hints[key], value, source, join_key(path, key))
    return out


def load_dataclass(cls: type, path: str | Path, *, key: str = ""):
    """Load ``cls`` from a YAML file (optionally from the sub-mapping ``key``)."""
    data = load_yaml(path)
    if key:
        if key not in data:
            raise ConfigError(str(path), key, f"missing required key (expected a mapping ({cls.__name__}))")
        data = data[key]
    return from_dict(cls, data, source=str(path), path=key)


__all__ = ["ConfigError", "load_yaml", "from_dict", "load_dataclass", "check_overrides", "did_you_mean"]
