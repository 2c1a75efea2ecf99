"""Build a controller by name from its config file in ``configs/controllers/``."""
from __future__ import annotations

from dataclasses import replace

from ..config.loader import ConfigError
from ..config.vehicle import VehicleParams
from ..paths import resolve_config
from ..preview.friction import FrictionMap
from .passive import PassiveController


def make_controller(name: str, vehicle: VehicleParams, friction: FrictionMap, *, period_s: float,
                    delay_s: float, overrides: dict | None = None, path=None, source: str = "<scenario>"):
    """``passive``, ``nmpc``, ``pre_nmpc`` or ``dt_nmpc``.

    ``delay_s`` is the powertrain pure delay the pre-emptive controller compensates (eq. 11).
    ``overrides``: keys of the controller file, e.g. ``{"horizon_steps": 50, "step_s": 0.005}``.
    """
    brake_bar_per_pct = vehicle.brakes.max_pressure_bar / 100.0
    if name == "passive":
        return PassiveController(brake_bar_per_pedal_pct=brake_bar_per_pct)
    if name in ("nmpc", "pre_nmpc"):
        from .traction import TractionNMPC, load_traction_config
        cfg = load_traction_config(resolve_config(name, "controllers"))
        try:
            cfg = replace(cfg, delay_compensation_s=delay_s if cfg.preview else 0.0,
                          map_offset_m=vehicle.chassis.cog_to_front_axle_m, **(overrides or {}))
        except TypeError as exc:
            raise ConfigError(source, "controller_overrides", str(exc)) from None
        return TractionNMPC(cfg, vehicle, friction, period_s)
    if name == "dt_nmpc":
        from .braking import make_braking_controller
        return make_braking_controller(vehicle, friction, path, period_s=period_s, overrides=overrides or {})
    raise ConfigError(source, "controller", f"unknown controller {name!r}")
