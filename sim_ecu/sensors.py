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

    def _n(self, key: str) -> float:
        sd = getattr(self.config.noise, key)
        b = getattr(self.config.bias, key)
        return b + (float(self.rng.normal(0.0, sd)) if sd > 0 else 0.0)

    def value(self, name: str, truth: PlantTruth) -> float:
        """Logical sensor input ``name`` (interface catalogue, runtime units) for this truth, with noise."""
        n = self._n
        w = truth.wheel_speed_rad_s
        wheel = _WHEEL_INDEX.get(name)
        if wheel is not None:
            return w[wheel] + n("wheel_speed_rad_s")
        if name == "accel_x":
            return truth.ax_mps2 + n("accel_mps2")
        if name == "accel_y":
            return truth.ay_mps2 + n("accel_mps2")
        if name == "accel_z":
            return G_MPS2 + n("accel_mps2")
        if name == "yaw_rate":
            return truth.yaw_rate_rad_s + math.radians(n("rate_deg_s"))
        if name in ("roll_rate", "pitch_rate"):
            return math.radians(n("rate_deg_s"))
        if name == "optical_vx":
            return truth.vx_mps + n("optical_velocity_mps")
        if name == "optical_vy":
            return truth.vy_mps + n("optical_velocity_mps")
        if name == "optical_sideslip":
            return truth.sideslip_rad + math.radians(n("sideslip_deg"))
        if name in ("gps_latitude", "gps_longitude"):
            lat, lon = local_to_latlon(truth.x_m + n("gps_position_m"), truth.y_m + n("gps_position_m"),
                                       *self.gps_origin_deg)
            return lat if name == "gps_latitude" else lon
        if name == "gps_fix":
            return self.config.gps_fix_type
        if name == "gps_satellites":
            return self.config.gps_satellites
        if name == "gps_speed":
            return max(0.0, truth.speed_mps + n("gps_speed_mps"))
        if name == "gps_heading":
            course = math.degrees(truth.yaw_rad + truth.sideslip_rad) + n("gps_heading_deg")
            return min((90.0 - course) % 360.0, 359.99)   # ISO yaw (CCW from east) -> compass heading
        if name == "gps_hdop":
            return 0.8
        raise KeyError(f"no sensor model for input {name}")


_WHEEL_INDEX = {"wheel_speed_fl": 0, "wheel_speed_fr": 1, "wheel_speed_rl": 2, "wheel_speed_rr": 3}
SENSOR_INPUTS = frozenset(_WHEEL_INDEX) | {"accel_x", "accel_y", "accel_z", "yaw_rate", "roll_rate", "pitch_rate",
                                          "optical_vx", "optical_vy", "optical_sideslip", "gps_latitude",
                                          "gps_longitude", "gps_fix", "gps_satellites", "gps_speed", "gps_heading",
                                          "gps_hdop"}
