"""The controller registry: the table of ``config.controllers`` (names, DBC ids, kinds, needed
inputs) plus loading each controller's class and config class by name."""
from __future__ import annotations

import importlib

from ..config.controllers import (CONTROLLER_IDS, CONTROLLER_KINDS, CONTROLLER_NAMES, NEEDED_INPUTS, REGISTRY,
                                  ControllerSpec)


def _load(ref: str):
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


def controller_class(name: str) -> type:
    return _load(REGISTRY[name].controller_class)


def config_class(name: str) -> type | None:
    """The config dataclass of ``name`` (None for a controller without a config file)."""
    ref = REGISTRY[name].config_class
    return _load(ref) if ref else None


def check_dbc_ids(value_table: dict) -> str:
    """The difference between a DBC ControllerId value table {int: name} and the registry ("" if none)."""
    dbc = {str(v): int(k) for k, v in value_table.items()}
    return "" if dbc == CONTROLLER_IDS else \
        f"DBC RUNTIME_STATUS.ControllerId {dbc} != controller registry {CONTROLLER_IDS}"


__all__ = ["ControllerSpec", "REGISTRY", "CONTROLLER_NAMES", "CONTROLLER_KINDS", "CONTROLLER_IDS",
           "NEEDED_INPUTS", "controller_class", "config_class", "check_dbc_ids"]
