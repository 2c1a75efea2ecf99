"""Scenario and run files.

A scenario (``configs/scenarios/<name>.yaml``) fixes the manoeuvre: vehicle, track, road
friction, the V2X gateway, driver, sensors, duration. A run file (``configs/runs/<name>.yaml``) picks a
scenario, a controller and the bus. Sections that belong to the simulator (``driver``,
``sensors``, ``v2x``) are kept as mappings here and checked by ``sim_ecu`` with the same error style.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from ..canio.bus import BusConfig
from ..paths import resolve_config
from .controllers import CONTROLLER_NAMES as CONTROLLERS
from .loader import ConfigError, from_dict, load_yaml


@dataclass(frozen=True)
class FrictionConfig:
    """Road friction mu(s) along the path: [[start_m, mu], ...], mu holds until the next start."""
    segments: list[tuple[float, float]] = field(default_factory=lambda: [(0.0, 1.0)])
    known_to_runtime: bool = False   # programmed a priori: the runtime starts with this map (default: it knows
    #                                  only what the V2X gateway sends, see the scenario's v2x: section)
    runtime_segments: list[tuple[float, float]] | None = None   # the a-priori map when it differs (a stale map)
    current_mu_truth: bool = False   # paper conditions: the runtime's current mu at the driven wheels is the road's
    #                                  truth there (the paper's idealised reactive baseline), not its on-board estimate

    def validate(self):
        starts = [s for s, _ in self.segments]
        if starts != sorted(starts):
            return ("segments", "expected segment starts in increasing order")
        for i, (_, mu) in enumerate(self.segments):
            if not 0.0 < mu <= 1.5:
                return (f"segments[{i}]", f"expected mu in (0, 1.5], got {mu}")


@dataclass(frozen=True)
class V2XPatchEvent:
    """A friction patch the V2X gateway sends on the bus at ``t_s``."""
    t_s: float
    patch_id: int
    start_m: float
    length_m: float
    mu: float


GPS_ORIGIN_DEG = (51.2426, -0.5895)   # (lat, lon) [deg] of the default test site (Guildford, Surrey)


@dataclass(frozen=True)
class Scenario:
    name: str
    vehicle: str                                  # configs/vehicles/<vehicle>.yaml
    duration_s: float
    kind: Literal["traction", "braking"] = "traction"
    description: str = ""
    track: str = "straight"                       # configs/tracks/<track>.yaml
    tick_s: float = 0.01
    initial_speed_mps: float = 0.0
    start_s_m: float = 0.0                        # where on the path the CoG starts
    gps_origin_deg: tuple[float, float] = GPS_ORIGIN_DEG   # (lat, lon) of the local frame: the simulated
                                                  # GPS reports in it, the runtime projects fixes back with it
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    v2x_patches: list[V2XPatchEvent] = field(default_factory=list)
    powertrain_delay_s: float | None = None       # overrides the vehicle's motor.pure_delay_s
    controller_delay_s: float | None = None       # the delay the runtime assumes [s] (default: the powertrain's)
    controller_vehicle: str | None = None         # the runtime's vehicle file (default: the scenario's vehicle)
    model_mismatch: dict[str, Any] = field(default_factory=dict)   # config.mismatch.ModelMismatch scale factors
    controller: str = "passive"
    controller_overrides: dict[str, Any] = field(default_factory=dict)  # keys of the controller file
    driver: dict[str, Any] = field(default_factory=dict)    # sim_ecu.driver.DriverConfig keys
    sensors: dict[str, Any] = field(default_factory=dict)   # sim_ecu.sensors.SensorConfig keys (over REALISTIC)
    perfect_sensors: bool = False                 # True: no sensor errors beyond the sensors: section's own
    v2x: dict[str, Any] = field(default_factory=dict)       # sim_ecu.v2x_gateway.V2XGatewayConfig keys
    lockstep_ack_timeout_s: float = 2.0
    safety: dict[str, Any] = field(default_factory=dict)    # keys of hil_runtime.safety.gate.SafetyConfig
    faults: list[dict[str, Any]] = field(default_factory=list)   # fault injection, see hil_runtime.faults
    source: str = ""

    def validate(self):
        if self.duration_s <= 0:
            return ("duration_s", "expected a positive duration")
        if self.controller not in CONTROLLERS:
            return ("controller", f"expected one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if not 0.001 <= self.tick_s <= 0.1:
            return ("tick_s", f"expected 0.001 to 0.1 s, got {self.tick_s}")
        lat, lon = self.gps_origin_deg
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0):
            return ("gps_origin_deg", f"expected (lat in (-90, 90), lon in [-180, 180]) deg, got {self.gps_origin_deg}")
        if self.powertrain_delay_s is not None and not 0.0 <= self.powertrain_delay_s <= 0.3:
            return ("powertrain_delay_s", f"expected 0 to 0.3 s, got {self.powertrain_delay_s}")
        if self.controller_delay_s is not None and not 0.0 <= self.controller_delay_s <= 0.3:
            return ("controller_delay_s", f"expected 0 to 0.3 s, got {self.controller_delay_s}")


CONDITIONS = ("realistic", "paper")


def with_conditions(sc: Scenario, conditions: str) -> Scenario:
    """``sc`` as it is ("realistic": its sensors, map over V2X) or in the paper's idealised setting ("paper"):
    perfect sensors, the road's map programmed a priori, no localisation margin in the traction preview and
    the road's true current friction at the driven wheels for the reactive controller (``current_mu_truth``)."""
    if conditions == "realistic":
        return sc
    if conditions != "paper":
        raise ValueError(f"conditions {conditions!r}: expected one of {', '.join(CONDITIONS)}")
    ov = dict(sc.controller_overrides)
    if sc.kind == "traction":
        ov["localisation_margin_m"] = 0.0
    return replace(sc, perfect_sensors=True, controller_overrides=ov,
                   friction=replace(sc.friction, known_to_runtime=True, current_mu_truth=sc.kind == "traction"))


def load_scenario(path_or_name: str | Path, **overrides) -> Scenario:
    p = resolve_config(path_or_name, "scenarios")
    data = load_yaml(p)
    sc = from_dict(Scenario, data, source=str(p))
    sc = replace(sc, source=str(p), **overrides)
    problem = sc.validate()
    if problem:
        raise ConfigError(str(p), problem[0], problem[1])
    return sc


@dataclass(frozen=True)
class RunFile:
    scenario: str
    controller: str | None = None
    bus: BusConfig = field(default_factory=BusConfig)
    lockstep: bool = True
    rerun: str = "save"                           # off | save | serve | spawn | connect URL | save PATH
    output_dir: str | None = None
    powertrain_delay_s: float | None = None
    safety: dict[str, Any] = field(default_factory=dict)    # merged over the scenario's safety section
    faults: list[dict[str, Any]] = field(default_factory=list)   # added to the scenario's faults
    interface_map: str | None = None              # configs/interfaces/<name>.yaml or a path (default hil_vehicle)
    dbc: str | None = None                        # the DBC the map is resolved against (default: the map's dbc:)

    def validate(self):
        if self.controller is not None and self.controller not in CONTROLLERS:
            return ("controller", f"expected one of {', '.join(CONTROLLERS)}, got {self.controller!r}")


def load_run_file(path: str | Path) -> RunFile:
    p = resolve_config(path, "runs")
    return from_dict(RunFile, load_yaml(p), source=str(p))
