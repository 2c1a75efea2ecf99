"""The simulated sensors' settings (a scenario's ``sensors:`` section): noise, bias, resolution, latency,
dropouts and the GPS fix model, in the units of each field.

The dataclass defaults are perfect sensors; ``REALISTIC`` holds the datasheet-like values every
scenario gets unless it sets ``perfect_sensors: true`` (sources: docs/sensors.md). ``sim_ecu.sensors``
models the sensors with them; the run plan types the section at load.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class SensorNoise:
    """One value per measured quantity, in its unit: noise (1 sigma), bias or quantisation step."""
    wheel_speed_rad_s: float = 0.0
    accel_mps2: float = 0.0
    rate_deg_s: float = 0.0
    optical_velocity_mps: float = 0.0
    sideslip_deg: float = 0.0
    gps_position_m: float = 0.0        # bias: added to both east and north (along the path on a straight track)
    gps_speed_mps: float = 0.0
    gps_heading_deg: float = 0.0


@dataclass(frozen=True)
class SensorGroups:
    """One value per sensor group: latency [s] (rounded to base ticks) or dropout probability per frame tick [-]."""
    wheel_speed: float = 0.0
    imu: float = 0.0
    optical: float = 0.0
    gps: float = 0.0

    def validate(self):
        for k in ("wheel_speed", "imu", "optical", "gps"):
            if not 0.0 <= getattr(self, k) < 1.0:
                return (k, f"expected 0 <= value < 1, got {getattr(self, k)}")


@dataclass(frozen=True)
class GpsConfig:
    fix_rate_hz: float = 0.0                  # new fixes per second (0: every GPS frame a fresh fix, no drift)
    random_walk_m_per_sqrt_s: float = 0.0     # position drift per axis [m/sqrt(s)]
    random_walk_tau_s: float = 0.0            # Gauss-Markov correlation time [s] (0: a pure random walk)
    hdop: float = 0.8                         # reported horizontal dilution of precision [-]
    fix_type: int = 5                         # reported fix (5 = RTK_FIXED)
    satellites: int = 14                      # reported satellites in view

    def validate(self):
        if self.fix_rate_hz < 0 or self.random_walk_m_per_sqrt_s < 0 or self.random_walk_tau_s < 0:
            return ("gps", "expected fix_rate_hz, random_walk_m_per_sqrt_s and random_walk_tau_s >= 0")


@dataclass(frozen=True)
class SensorConfig:
    seed: int = 1
    noise: SensorNoise = field(default_factory=SensorNoise)
    bias: SensorNoise = field(default_factory=SensorNoise)
    resolution: SensorNoise = field(default_factory=SensorNoise)   # 0: only the DBC's
    latency_s: SensorGroups = field(default_factory=SensorGroups)
    dropout: SensorGroups = field(default_factory=SensorGroups)
    gps: GpsConfig = field(default_factory=GpsConfig)


# Datasheet-like sensors (docs/sensors.md states the source or the assumption of each value).
REALISTIC = {
    "noise": {"wheel_speed_rad_s": 0.02, "accel_mps2": 0.03, "rate_deg_s": 0.05, "optical_velocity_mps": 0.01,
              "sideslip_deg": 0.1, "gps_position_m": 0.01, "gps_speed_mps": 0.05, "gps_heading_deg": 0.3},
    "bias": {"accel_mps2": 0.05, "rate_deg_s": 0.1, "sideslip_deg": 0.1},
    "resolution": {"accel_mps2": 0.0048, "rate_deg_s": 0.0076, "optical_velocity_mps": 0.004, "sideslip_deg": 0.1},
    "latency_s": {"wheel_speed": 0.01, "imu": 0.01, "optical": 0.01, "gps": 0.05},
    "dropout": {"wheel_speed": 0.001, "imu": 0.001, "optical": 0.005, "gps": 0.01},
    "gps": {"fix_rate_hz": 10.0, "random_walk_m_per_sqrt_s": 0.01, "random_walk_tau_s": 30.0, "hdop": 0.9},
}


def sensor_settings(section: dict, perfect: bool) -> dict:
    """The scenario's ``sensors:`` mapping over ``REALISTIC`` (or, with ``perfect``, over the perfect defaults)."""
    out = {k: dict(v) for k, v in ({} if perfect else REALISTIC).items()}
    for k, v in section.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


__all__ = ["GpsConfig", "REALISTIC", "SensorConfig", "SensorGroups", "SensorNoise", "sensor_settings"]
