"""Config values resolved over layers (dataclass default < file < ... < command line), with the
source of each value: the one validated override path of the controller configs."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .loader import ConfigError, join_key, check_overrides

DEFAULT = "dataclass default"


@dataclass(frozen=True)
class Layer:
    """Values of one source: ``source`` names the file (or "command line"), ``path`` the key path in it."""
    source: str
    values: dict = field(default_factory=dict)
    path: str = ""
    note: str = ""         # shown instead of "<source>: <key path>" (values derived from other files)

    def where(self, key: str) -> str:
        return self.note or f"{self.source}: {join_key(self.path, key)}"


@dataclass(frozen=True)
class Resolved:
    config: object
    sources: dict          # key -> "dataclass default" or "<file>: <key path>"


def resolve_layers(cls: type, layers: list[Layer]) -> Resolved:
    """``cls`` from its defaults with each layer's keys over the previous ones; every layer is
    checked (unknown keys, types) and the result validated; errors name the layer that set the key."""
    # the defaults read from the fields (not the generated __init__): the one place they live
    fields = [f for f in dataclasses.fields(cls) if f.init]
    values = {f.name: f.default for f in fields if f.default is not dataclasses.MISSING}
    values.update({f.name: f.default_factory() for f in fields if f.default_factory is not dataclasses.MISSING})
    setter = {}
    for layer in layers:
        if layer.values is None:
            continue
        for key, value in check_overrides(cls, layer.values, source=layer.source, path=layer.path).items():
            values[key], setter[key] = value, layer
    for f in fields:
        if f.name not in values and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            first = layers[0] if layers else Layer("<config>")
            raise ConfigError(first.source, join_key(first.path, f.name), f"missing required key ({cls.__name__})")
    cfg = cls(**values)
    check = getattr(cfg, "validate", None)
    problem = check() if callable(check) else None
    if problem:
        key, message = problem if isinstance(problem, tuple) else ("", problem)
        layer = setter.get(key)
        if layer is None:
            raise ConfigError(DEFAULT, f"{cls.__name__}.{key}", message)
        raise ConfigError(layer.source, join_key(layer.path, key), message)
    sources = {f.name: setter[f.name].where(f.name) if f.name in setter else DEFAULT for f in fields}
    return Resolved(cfg, sources)


__all__ = ["DEFAULT", "Layer", "Resolved", "resolve_layers"]
