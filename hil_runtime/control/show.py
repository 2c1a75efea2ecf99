"""`hil config show CONTROLLER [--scenario S] [--set KEY=VALUE]`: the resolved controller config,
one line per key (unit-suffixed names) with the source of its value."""
from __future__ import annotations

import yaml

from ..config.layers import DEFAULT
from ..config.loader import ConfigError
from .factory import check_controller, resolve_controller_config


def parse_sets(items) -> dict:
    """``["key=value", ...]`` (values in YAML syntax) -> {key: value}."""
    out = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError("command line", "--set", f"expected KEY=VALUE, got {item!r}")
        out[key.strip()] = yaml.safe_load(text)
    return out


def resolved(controller: str, scenario: str | None = None, cli_overrides: dict | None = None):
    """(config, {key: source}) as the runtime builds ``controller`` for ``scenario`` (None: no scenario)."""
    kwargs = {"cli_overrides": cli_overrides, "cli_source": "command line --set"}
    if scenario is not None:
        from ..config.scenario import load_scenario
        from ..scenario_parts import powertrain_delay_s, scenario_vehicle
        sc = load_scenario(scenario)
        check_controller(controller, sc.kind, sc.controller_overrides, source=sc.source)
        vehicle = scenario_vehicle(sc)
        kwargs.update(vehicle=vehicle, delay_s=powertrain_delay_s(sc, vehicle), overrides=sc.controller_overrides,
                      source=sc.source)
    res = resolve_controller_config(controller, **kwargs)
    return res.config, res.sources


def show_lines(controller: str, scenario: str | None = None, cli_overrides: dict | None = None) -> list[str]:
    cfg, sources = resolved(controller, scenario, cli_overrides)
    width = max(len(k) for k in sources)
    vals = {k: repr(getattr(cfg, k)) for k in sources}
    vwidth = min(max(len(v) for v in vals.values()), 44)
    n_set = sum(1 for s in sources.values() if s != DEFAULT)
    head = f"{controller} ({type(cfg).__name__}){f', scenario {scenario}' if scenario else ''}: " \
           f"{len(sources)} keys, {n_set} not the dataclass default"
    return [head] + [f"  {k:<{width}}  {vals[k]:<{vwidth}}  {sources[k]}" for k in sources]


__all__ = ["show_lines", "resolved", "parse_sets"]
