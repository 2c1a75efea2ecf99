"""Sensor models of the simulated vehicle: plant truth -> logical sensor inputs (runtime units).

Gaussian noise (standard deviation) and a constant bias per quantity (in the units of
``SensorNoise``), from a seeded generator so runs are reproducible; quantisation is the DBC's
own (the encoder rounds to the signal resolution) and the node saturates values to the DBC
range as a real sensor would. GPS is latitude/longitude around a configured origin (equirectangular projection).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hil_runtime.config.scenario import GPS_ORIGIN_DEG
from hil_runtime.models.constants import G_MPS2
from hil_runtime.models.geo import local_to_latlon

from .plant.vehicle_plant import PlantTruth


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations (and the same keys for biases)."""
    wheel_speed_rad_s: float = 0.0
    accel_mps2: float = 0.0
    rate_deg_s: float = 0.0
    optical_velocity_mps: float = 0.0
    sideslip_deg: float = 0.0
    gps_position_m: float = 0.0
    gps_speed_mps: float = 0.0
    gps_heading_deg: float = 0.0


@dataclass(frozen=True)
class SensorConfig:
    seed: int = 1
    noise: SensorNoise = field(default_factory=SensorNoise)
    bias: SensorNoise = field(default_factory=SensorNoise)
    gps_fix_type: int = 5                  # RTK_FIXED
    gps_satellites: int = 14


class Sensors:
    def __init__(self, config: SensorConfig | None = None, gps_origin_deg: tuple[float, float] = GPS_ORIGIN_DEG):
        self.config = config or SensorConfig()
        self.gps_origin_deg = gps_origin_deg      # (lat, lon) [deg]: the scenario's local frame
        self.rng = np.random.default_rng(self.config.seed)
        self._readers: dict = {}           # logical input -> truth -> value

    def _noise(self, key: str):
        """``_n(key)`` as a function without arguments: bias plus one draw (none when the deviation is 0)."""
        sd = getattr(self.config.noise, key)
        b = getattr(self.config.bias, key)
        if sd > 0:
            return lambda: b + float(self.rng.normal(0.0, sd))
        return lambda: b + 0.0

    def value(self, name: str, truth: PlantTruth) -> float:
        """Logical sensor input ``name`` (interface catalogue, runtime units) for this truth, with noise."""
        return self.reader(name)(truth)

    def reader(self, name: str):
        """``value(name, ·)`` as a function truth -> value, built once per name (the same draws in the
        same order as ``value``); KeyError for a name without a sensor model."""
        fn = self._readers.get(name)
        if fn is None:
            fn = self._readers[name] = self._make_reader(name)
        return fn

    def _make_reader(self, name: str):
        wheel = _WHEEL_INDEX.get(name)
        if wheel is not None:
            n = self._noise("wheel_speed_rad_s")
            return lambda tr: tr.wheel_speed_rad_s[wheel] + n()
        if name in ("accel_x", "accel_y", "accel_z"):
            n = self._noise("accel_mps2")
            if name == "accel_x":
                return lambda tr: tr.ax_mps2 + n()
            if name == "accel_y":
                return lambda tr: tr.ay_mps2 + n()
            return lambda tr: G_MPS2 + n()
        if name == "yaw_rate":
            n = self._noise("rate_deg_s")
            return lambda tr: tr.yaw_rate_rad_s + math.radians(n())
        if name in ("roll_rate", "pitch_rate"):
            n = self._noise("rate_deg_s")
            return lambda tr: math.radians(n())
        if name in ("optical_vx", "optical_vy"):
            n = self._noise("optical_velocity_mps")
            return (lambda tr: tr.vx_mps + n()) if name == "optical_vx" else (lambda tr: tr.vy_mps + n())
        if name == "optical_sideslip":
            n = self._noise("sideslip_deg")
            return lambda tr: tr.sideslip_rad + math.radians(n())
        if name in ("gps_latitude", "gps_longitude"):
            n, i = self._noise("gps_position_m"), 0 if name == "gps_latitude" else 1
            return lambda tr: local_to_latlon(tr.x_m + n(), tr.y_m + n(), *self.gps_origin_deg)[i]
        if name == "gps_fix":
            return lambda tr: self.config.gps_fix_type
        if name == "gps_satellites":
            return lambda tr: self.config.gps_satellites
        if name == "gps_speed":
            n = self._noise("gps_speed_mps")
            return lambda tr: max(0.0, tr.speed_mps + n())
        if name == "gps_heading":
            n = self._noise("gps_heading_deg")
            return lambda tr: _compass(math.degrees(tr.yaw_rad + tr.sideslip_rad) + n())
        if name == "gps_hdop":
            return lambda tr: 0.8
        raise KeyError(f"no sensor model for input {name}")


def _compass(course_deg: float) -> float:
    """ISO yaw course (CCW from east) [deg] -> compass heading [deg] in [0, 359.99]."""
    return min((90.0 - course_deg) % 360.0, 359.99)


_WHEEL_INDEX = {"wheel_speed_fl": 0, "wheel_speed_fr": 1, "wheel_speed_rl": 2, "wheel_speed_rr": 3}
SENSOR_INPUTS = frozenset(_WHEEL_INDEX) | {"accel_x", "accel_y", "accel_z", "yaw_rate", "roll_rate", "pitch_rate",
                                          "optical_vx", "optical_vy", "optical_sideslip", "gps_latitude",
                                          "gps_longitude", "gps_fix", "gps_satellites", "gps_speed", "gps_heading",
                                          "gps_hdop"}
