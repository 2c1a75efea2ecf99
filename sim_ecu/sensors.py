"""Sensor models of the simulated vehicle: plant truth -> physical values of the DBC frames.

Gaussian noise (standard deviation) and a constant bias per quantity, from a seeded
generator so runs are reproducible; quantisation is the DBC's own (the encoder rounds to the
signal resolution); values are saturated to the DBC range as a real sensor would. GPS is
latitude/longitude around a configured origin (equirectangular projection).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hil_runtime.canio.protocol import Protocol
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
    def __init__(self, protocol: Protocol, config: SensorConfig | None = None,
                 gps_origin_deg: tuple[float, float] = GPS_ORIGIN_DEG):
        self.config = config or SensorConfig()
        self.gps_origin_deg = gps_origin_deg      # (lat, lon) [deg]: the scenario's local frame
        self.rng = np.random.default_rng(self.config.seed)
        self._limits = {m.name: {s.name: (s.minimum, s.maximum) for s in m.payload_signals}
                        for m in protocol.messages}

    def _n(self, key: str) -> float:
        sd = getattr(self.config.noise, key)
        b = getattr(self.config.bias, key)
        return b + (float(self.rng.normal(0.0, sd)) if sd > 0 else 0.0)

    def _sat(self, msg: str, values: dict) -> dict:
        lim = self._limits[msg]
        return {k: min(max(v, lim[k][0]), lim[k][1]) if k in lim and lim[k][0] is not None else v
                for k, v in values.items()}

    def frame_values(self, name: str, truth: PlantTruth, motor_status: dict | None = None) -> dict:
        """Physical values of sensor message ``name`` for this truth."""
        w = truth.wheel_speed_rad_s
        n = self._n
        if name == "WHEEL_SPEEDS_FRONT":
            v = {"WheelSpeedFL": w[0] + n("wheel_speed_rad_s"), "WheelSpeedFR": w[1] + n("wheel_speed_rad_s")}
        elif name == "WHEEL_SPEEDS_REAR":
            v = {"WheelSpeedRL": w[2] + n("wheel_speed_rad_s"), "WheelSpeedRR": w[3] + n("wheel_speed_rad_s")}
        elif name == "IMU_ACCEL":
            v = {"AccelX": truth.ax_mps2 + n("accel_mps2"), "AccelY": truth.ay_mps2 + n("accel_mps2"),
                 "AccelZ": G_MPS2 + n("accel_mps2")}
        elif name == "IMU_RATES":
            v = {"YawRate": math.degrees(truth.yaw_rate_rad_s) + n("rate_deg_s"),
                 "RollRate": n("rate_deg_s"), "PitchRate": n("rate_deg_s")}
        elif name == "OPTICAL_SENSOR":
            v = {"VelocityX": truth.vx_mps + n("optical_velocity_mps"),
                 "VelocityY": truth.vy_mps + n("optical_velocity_mps"),
                 "SideslipAngle": math.degrees(truth.sideslip_rad) + n("sideslip_deg")}
        elif name in ("GPS_LATITUDE", "GPS_LONGITUDE"):
            c = self.config
            lat, lon = local_to_latlon(truth.x_m + n("gps_position_m"), truth.y_m + n("gps_position_m"),
                                       *self.gps_origin_deg)
            v = ({"Latitude": lat, "FixType": c.gps_fix_type, "Satellites": c.gps_satellites}
                 if name == "GPS_LATITUDE" else {"Longitude": lon})
        elif name == "GPS_VELOCITY":
            course = math.degrees(truth.yaw_rad + truth.sideslip_rad) + n("gps_heading_deg")
            heading = (90.0 - course) % 360.0   # ISO yaw (CCW from east) -> compass heading
            v = {"SpeedOverGround": max(0.0, truth.speed_mps + n("gps_speed_mps")), "Heading": min(heading, 359.99),
                 "HDOP": 0.8}
        else:
            raise KeyError(f"no sensor model for message {name}")
        return self._sat(name, v)
