"""Dotted key paths into a scenario: ``powertrain_delay_s``, ``friction.segments[1][1]``,
``controller_overrides.horizon_steps``, ``sensors.bias.gps_position_m``.

``check_path`` walks the path through the Scenario dataclass (nested dataclasses, list indices
against the base scenario's lists, ``safety`` through SafetyConfig, ``controller_overrides``
through the config classes of the sweep's controllers) and returns the leaf type where one is
known. Sections whose schema lives in the simulator (``sensors``, ``driver``) are accepted here
and checked when the run builds them (the runner stops the sweep on an unknown key there).
``set_path`` writes a value into a plain scenario dict, creating missing mappings.
"""
from __future__ import annotations

import copy
import dataclasses
import re
import types
from typing import Any, Union, get_args, get_origin, get_type_hints

from ...config.loader import ConfigError, did_you_mean
from ...config.scenario import Scenario
from ...control.registry import config_class

_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|(\.)")


def parse_path(path: str, *, source: str, key: str) -> list[str | int]:
    """``"a.b[1][2]"`` -> ``["a", "b", 1, 2]``; a malformed path is a ConfigError at ``key``."""
    tokens: list[str | int] = []
    pos, want_name = 0, True
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if not m or (m.group(3) and want_name) or (m.group(1) and not want_name):
            raise ConfigError(source, key, f"malformed key path {path!r} at character {pos + 1} "
                                           "(expected names joined by '.' and list indices like [1])")
        if m.group(1):
            tokens.append(m.group(1))
            want_name = False
        elif m.group(2):
            if not tokens:
                raise ConfigError(source, key, f"malformed key path {path!r}: starts with an index")
            tokens.append(int(m.group(2)))
        else:
            want_name = True
        pos = m.end()
    if not tokens or want_name:
        raise ConfigError(source, key, f"malformed key path {path!r}")
    return tokens


def join_path(tokens) -> str:
    out = ""
    for t in tokens:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out


def _unwrap(tp):
    """Optional[X] -> X (other unions stay)."""
    if get_origin(tp) in (Union, types.UnionType):
        members = [a for a in get_args(tp) if a is not type(None)]
        if len(members) == 1:
            return members[0]
    return tp


def _plain(value):
    """A dataclass default as the YAML would give it (lists, dicts)."""
    if dataclasses.is_dataclass(value):
        return {k: _plain(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _field_default(cls, name):
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default is not dataclasses.MISSING:
        return _plain(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return _plain(f.default_factory())
    return None


def section_schemas(controllers) -> dict[str, list[type]]:
    """Dataclasses behind the scenario's mapping sections (layers the sweep may import)."""
    from ...safety.gate import SafetyConfig   # deferred: safety.gate pulls the CAN codec and cantools (~80 ms)
    ctrl = [c for c in dict.fromkeys(config_class(n) for n in controllers) if c is not None]
    return {"safety": [SafetyConfig], "controller_overrides": ctrl}


def check_path(tokens, base: dict, schemas: dict, *, source: str, key: str):
    """Walk ``tokens`` from Scenario over ``base`` (the scenario's YAML dict); returns (leaf type or
    None, the base value at every step, for ``set_path``). Errors name ``key`` of ``source``."""
    tp, value, steps = Scenario, base, []
    for i, tok in enumerate(tokens):
        here = join_path(tokens[: i + 1])
        tp = _unwrap(tp)
        if i == 1 and tokens[0] in schemas:          # a mapping section with known dataclasses
            classes = schemas[tokens[0]]
            if not classes:
                return None, steps + [None] * (len(tokens) - i)   # e.g. passive only: nothing to check
            names = {f.name: c for c in reversed(classes) for f in dataclasses.fields(c) if f.init}
            if tok not in names:
                raise ConfigError(source, key, f"unknown key {here!r}{did_you_mean(tok, names)}; expected one of: "
                                               f"{', '.join(sorted(names))}")
            tp = get_type_hints(names[tok])[tok]
            value = value.get(tok, _field_default(names[tok], tok)) if isinstance(value, dict) else None
        elif dataclasses.is_dataclass(tp):
            fields = {f.name for f in dataclasses.fields(tp) if f.init and f.name != "source"}
            if not isinstance(tok, str) or tok not in fields:
                raise ConfigError(source, key, f"unknown key {here!r}{did_you_mean(tok, fields)}; "
                                               f"expected one of: {', '.join(sorted(fields))}")
            hint = get_type_hints(tp)[tok]
            value = value.get(tok, _field_default(tp, tok)) if isinstance(value, dict) else _field_default(tp, tok)
            tp = Any if i == 0 and tok in schemas else hint
        elif get_origin(tp) in (list, tuple):
            if not isinstance(tok, int):
                raise ConfigError(source, key, f"{join_path(tokens[:i])!r} is a list: expected an index like [0]")
            if isinstance(value, (list, tuple)) and tok >= len(value):
                raise ConfigError(source, key, f"index {here!r} out of range: the base scenario's "
                                               f"{join_path(tokens[:i])} has {len(value)} items")
            args = get_args(tp)
            tp = args[tok] if get_origin(tp) is tuple and args and args[-1] is not Ellipsis and tok < len(args) \
                else (args[0] if args else Any)
            value = value[tok] if isinstance(value, (list, tuple)) and tok < len(value) else None
        elif tp is Any or get_origin(tp) is dict:
            value = value.get(tok) if isinstance(value, dict) and isinstance(tok, str) else None
            tp = Any
            if value is None:                        # not in the base: the section's owner checks it
                return None, steps + [None] * (len(tokens) - i)
        else:
            raise ConfigError(source, key, f"{join_path(tokens[:i])!r} is a single value, it has no {here!r}")
        steps.append(copy.deepcopy(value))
    tp = _unwrap(tp)
    return (None if tp is Any else tp), steps


def set_path(data: dict, tokens, value, steps=None) -> None:
    """Set ``data[tokens...] = value`` in place; a missing container is filled from ``steps`` (the
    base values ``check_path`` found, e.g. a dataclass default) or a new mapping."""
    node = data
    for i, tok in enumerate(tokens[:-1]):
        nxt = tokens[i + 1]
        if isinstance(tok, int):
            child = node[tok]
        else:
            child = node.get(tok)
        if child is None or not isinstance(child, (dict, list, tuple)):
            base = steps[i] if steps and i < len(steps) else None
            child = copy.deepcopy(base) if isinstance(base, (dict, list, tuple)) else ([] if isinstance(nxt, int)
                                                                                       else {})
        if isinstance(child, tuple):
            child = list(child)
        node[tok] = child
        node = child
    last = tokens[-1]
    if isinstance(last, int) and last >= len(node):
        raise IndexError(f"{join_path(tokens)}: index out of range")
    node[last] = copy.deepcopy(value)


__all__ = ["parse_path", "join_path", "check_path", "set_path", "section_schemas"]
