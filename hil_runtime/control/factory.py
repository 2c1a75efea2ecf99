"""Build a controller by name: its config resolved over dataclass default < configs/controllers/<name>.yaml
< values derived from the vehicle and scenario < the scenario's controller_overrides < the caller's
(command-line / API) overrides, every layer validated (``config.layers``)."""
from __future__ import annotations

from ..config.layers import Layer, Resolved, resolve_layers
from ..config.loader import ConfigError, check_overrides, did_you_mean, load_yaml
from ..config.vehicle import VehicleParams
from ..paths import resolve_config
from ..preview.friction import FrictionMap
from .passive import PassiveController
from .registry import CONTROLLER_KINDS, REGISTRY, config_class, controller_class

__all__ = ["CONTROLLER_KINDS", "check_controller", "controller_layers", "resolve_controller_config", "make_controller"]


def check_controller(name: str, kind: str, overrides: dict | None = None, *, source: str = "<scenario>",
                     flag: str = "controller") -> dict:
    """Check a controller against the scenario kind and its overrides' keys and types (nothing is
    compiled); returns the converted overrides. ``flag`` names where the controller came from."""
    if name not in REGISTRY:
        raise ConfigError(source, flag, f"unknown controller {name!r}{did_you_mean(name, REGISTRY)}; "
                          f"expected one of {', '.join(REGISTRY)}")
    if kind not in CONTROLLER_KINDS[name]:
        fits = [c for c, kinds in CONTROLLER_KINDS.items() if kind in kinds]
        fits = ", ".join(fits[:-1]) + " or " + fits[-1] if len(fits) > 1 else fits[0]
        raise ConfigError(source, flag, f"{name} is a {' / '.join(CONTROLLER_KINDS[name])} controller, this is a "
                          f"{kind} scenario: use {fits}")
    cls = config_class(name)
    if cls is None or not overrides:
        return dict(overrides or {})
    return check_overrides(cls, overrides, source=source, path="controller_overrides")


def controller_layers(name: str, *, vehicle: VehicleParams | None = None, delay_s: float | None = None,
                      overrides: dict | None = None, source: str = "<scenario>", cli_overrides: dict | None = None,
                      cli_source: str = "command line", config_path=None) -> tuple[type, list[Layer]]:
    """(config class, layers in order of precedence) of controller ``name``."""
    cls = config_class(name)
    if cls is None:
        raise ConfigError(source, "controller", f"controller {name!r} has no config file")
    path = str(config_path or resolve_config(name, "controllers"))
    layers = [Layer(path, load_yaml(path))]
    if name in ("nmpc", "pre_nmpc") and (vehicle is not None or delay_s is not None):
        preview = resolve_layers(cls, layers).config.preview
        if delay_s is not None:
            layers.append(Layer(path, {"delay_compensation_s": delay_s if preview else 0.0},
                                note="the powertrain delay (scenario powertrain_delay_s, else vehicle "
                                     "motor.pure_delay_s); 0 without preview"))
        if vehicle is not None:
            c = vehicle.chassis
            front = vehicle.drives[0].axle == "front"     # the (first) driven axle's contact patch
            layers.append(Layer(path, {"map_offset_m": c.cog_to_front_axle_m if front else -c.cog_to_rear_axle_m},
                                note="vehicle chassis.cog_to_front_axle_m (front contact patch)" if front else
                                "minus vehicle chassis.cog_to_rear_axle_m (rear contact patch)"))
    layers.append(Layer(source, overrides or {}, "controller_overrides"))
    layers.append(Layer(cli_source, cli_overrides or {}))
    return cls, layers


def resolve_controller_config(name: str, **kwargs) -> Resolved:
    """The config of ``name`` and the source of each value (keyword arguments: ``controller_layers``)."""
    cls, layers = controller_layers(name, **kwargs)
    return resolve_layers(cls, layers)


def make_controller(name: str, cfg, vehicle: VehicleParams, friction: FrictionMap, *, period_s: float, path=None):
    """``passive``, ``nmpc``, ``pre_nmpc`` or ``dt_nmpc`` with its resolved config ``cfg``
    (``resolve_controller_config(...).config``; None for passive), built (the NMPCs compile here)."""
    if name not in REGISTRY:
        raise ValueError(f"unknown controller {name!r}{did_you_mean(name, REGISTRY)}")
    if name == "passive":
        return PassiveController(brake_bar_per_pedal_pct=vehicle.brakes.max_pressure_bar / 100.0)
    cls = controller_class(name)
    if name == "dt_nmpc":
        return cls(cfg, vehicle, friction, path, period_s)
    return cls(cfg, vehicle, friction, period_s)
