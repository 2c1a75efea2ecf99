"""Build a controller by name from its config file in ``configs/controllers/``."""
from __future__ import annotations

from dataclasses import replace

from ..config.loader import ConfigError, check_overrides, did_you_mean
from ..config.vehicle import VehicleParams
from ..paths import resolve_config
from ..preview.friction import FrictionMap
from .passive import PassiveController

# the scenario kinds each controller is made for
CONTROLLER_KINDS = {"passive": ("traction", "braking"), "nmpc": ("traction",), "pre_nmpc": ("traction",),
                    "dt_nmpc": ("braking",)}


def check_controller(name: str, kind: str, overrides: dict | None = None, *, source: str = "<scenario>",
                     flag: str = "controller") -> dict:
    """Check a controller against the scenario kind and its overrides' keys and types (nothing is
    compiled); returns the converted overrides. ``flag`` names where the controller came from."""
    if name not in CONTROLLER_KINDS:
        raise ConfigError(source, flag, f"unknown controller {name!r}{did_you_mean(name, CONTROLLER_KINDS)}; "
                          f"expected one of {', '.join(CONTROLLER_KINDS)}")
    if kind not in CONTROLLER_KINDS[name]:
        fits = [c for c, kinds in CONTROLLER_KINDS.items() if kind in kinds]
        fits = ", ".join(fits[:-1]) + " or " + fits[-1] if len(fits) > 1 else fits[0]
        raise ConfigError(source, flag, f"{name} is a {' / '.join(CONTROLLER_KINDS[name])} controller, this is a "
                          f"{kind} scenario: use {fits}")
    if name == "passive" or not overrides:
        return dict(overrides or {})
    return check_overrides(_config_class(name), overrides, source=source, path="controller_overrides")


def _config_class(name: str):
    if name == "dt_nmpc":
        from .braking import BrakingNMPCConfig
        return BrakingNMPCConfig
    from .traction import TractionNMPCConfig
    return TractionNMPCConfig


def make_controller(name: str, vehicle: VehicleParams, friction: FrictionMap, *, period_s: float,
                    delay_s: float, overrides: dict | None = None, path=None, source: str = "<scenario>"):
    """``passive``, ``nmpc``, ``pre_nmpc`` or ``dt_nmpc``.

    ``delay_s`` is the powertrain pure delay the pre-emptive controller compensates (eq. 11).
    ``overrides``: keys of the controller file, e.g. ``{"horizon_steps": 50, "step_s": 0.005}``.
    """
    brake_bar_per_pct = vehicle.brakes.max_pressure_bar / 100.0
    if name == "passive":
        return PassiveController(brake_bar_per_pedal_pct=brake_bar_per_pct)
    if name in ("nmpc", "pre_nmpc", "dt_nmpc") and overrides:
        overrides = check_overrides(_config_class(name), overrides, source=source, path="controller_overrides")
    if name in ("nmpc", "pre_nmpc"):
        from .traction import TractionNMPC, load_traction_config
        cfg = load_traction_config(resolve_config(name, "controllers"))
        cfg = replace(cfg, delay_compensation_s=delay_s if cfg.preview else 0.0,
                      map_offset_m=vehicle.chassis.cog_to_front_axle_m, **(overrides or {}))
        problem = cfg.validate()
        if problem:
            raise ConfigError(source, f"controller_overrides.{problem[0]}", problem[1])
        return TractionNMPC(cfg, vehicle, friction, period_s)
    if name == "dt_nmpc":
        from .braking import make_braking_controller
        return make_braking_controller(vehicle, friction, path, period_s=period_s, overrides=overrides or {})
    raise ConfigError(source, "controller", f"unknown controller {name!r}{did_you_mean(name, CONTROLLER_KINDS)}")
