"""Sensor models of the simulated vehicle: plant truth -> logical sensor inputs (runtime units).

Per quantity: value = quantise(truth(t - latency) + bias + noise), in the units of ``SensorNoise``.
Per sensor group (wheel speed, IMU, optical, GPS): latency (whole base ticks) and a dropout
probability per frame tick (all the group's frames of that tick are not sent). GPS: a fix every
1/fix_rate s (frames between fixes repeat it), position error = bias + a Gauss-Markov random
walk (per axis) + white noise, and the HDOP, fix type and satellites it reports. Noise draws,
dropouts and the GPS walk come from three generators seeded from ``seed``: runs are reproducible.
The dataclass defaults are perfect sensors; ``REALISTIC`` holds the datasheet-like values every
scenario gets unless it sets ``perfect_sensors: true`` (sources: docs/sensors.md). The DBC's
resolution quantises again when the frame is encoded; the node saturates to the DBC's range.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from hil_runtime.config.scenario import GPS_ORIGIN_DEG
from hil_runtime.config.sensors import SensorConfig
from hil_runtime.models.constants import G_MPS2
from hil_runtime.models.geo import local_to_latlon

from .plant.vehicle_plant import PlantTruth


_WHEEL_INDEX = {"wheel_speed_fl": 0, "wheel_speed_fr": 1, "wheel_speed_rl": 2, "wheel_speed_rr": 3}
GROUP_OF = {**{n: "wheel_speed" for n in _WHEEL_INDEX},
            **{n: "imu" for n in ("accel_x", "accel_y", "accel_z", "yaw_rate", "roll_rate", "pitch_rate")},
            **{n: "optical" for n in ("optical_vx", "optical_vy", "optical_sideslip")},
            **{n: "gps" for n in ("gps_latitude", "gps_longitude", "gps_fix", "gps_satellites", "gps_speed",
                                  "gps_heading", "gps_hdop")}}
SENSOR_INPUTS = frozenset(GROUP_OF)
_GROUPS = ("wheel_speed", "imu", "optical", "gps")


class Sensors:
    def __init__(self, config: SensorConfig | None = None, gps_origin_deg: tuple[float, float] = GPS_ORIGIN_DEG,
                 tick_s: float = 0.01):
        self.config = cfg = config or SensorConfig()
        self.gps_origin_deg = gps_origin_deg      # (lat, lon) [deg]: the scenario's local frame
        self.rng = np.random.default_rng(cfg.seed)                 # noise
        self._drop_rng = np.random.default_rng([cfg.seed, 1])      # dropouts
        self._walk_rng = np.random.default_rng([cfg.seed, 2])      # GPS random walk
        self._lag = {g: int(round(getattr(cfg.latency_s, g) / tick_s)) for g in _GROUPS}
        self._history: deque = deque(maxlen=max(self._lag.values()) + 1)
        self._dropped = dict.fromkeys(_GROUPS, False)
        self._readers: dict = {}           # logical input -> truth -> value
        self._fix = None                   # GPS: (x, y, speed, heading) of the current fix
        self._next_fix_t = -math.inf
        self._gps_errors = tuple(self._error(k) for k in ("gps_position_m", "gps_position_m", "gps_speed_mps",
                                                             "gps_heading_deg"))
        self._walk = [0.0, 0.0]            # GPS random-walk state (east, north) [m]

    # ------------------------------------------------------------ per tick
    def observe(self, truth: PlantTruth) -> None:
        """The truth of this tick (call once per tick before reading): feeds the latency history and
        draws this tick's dropouts."""
        self._history.append(truth)
        drop = self.config.dropout
        for g in _GROUPS:
            p = getattr(drop, g)
            self._dropped[g] = p > 0.0 and float(self._drop_rng.random()) < p

    def dropped(self, group: str | None) -> bool:
        """True when ``group``'s frames of this tick are lost (a dropout)."""
        return group is not None and self._dropped[group]

    def _delayed(self, group: str, truth: PlantTruth) -> PlantTruth:
        lag, h = self._lag[group], self._history
        if lag == 0 or not h:
            return truth
        return h[max(0, len(h) - 1 - lag)]

    # ------------------------------------------------------------ readers
    def value(self, name: str, truth: PlantTruth) -> float:
        """Logical sensor input ``name`` (interface catalogue, runtime units) for this truth, with its errors."""
        return self.reader(name)(truth)

    def reader(self, name: str):
        """``value(name, ·)`` as a function truth -> value, built once per name (the same draws in the
        same order as ``value``); KeyError for a name without a sensor model."""
        fn = self._readers.get(name)
        if fn is None:
            fn = self._readers[name] = self._make_reader(name)
        return fn

    def _error(self, key: str):
        """A function () -> bias + one noise draw [unit of ``key``] (no draw when the deviation is 0)."""
        sd, b = getattr(self.config.noise, key), getattr(self.config.bias, key)
        if sd > 0:
            normal = self.rng.normal
            return lambda: b + float(normal(0.0, sd))
        return lambda: b + 0.0

    def _measure(self, name: str, key: str, quantity, scale: float = 1.0):
        """Reader of ``quantity(truth)`` with the error of ``key`` (times ``scale``: deg -> rad), delayed, quantised."""
        err, group = self._error(key), GROUP_OF[name]
        q = getattr(self.config.resolution, key) * scale
        lagged = self._lag[group] > 0
        delayed = self._delayed

        def read(tr):
            v = quantity(delayed(group, tr) if lagged else tr) + scale * err()
            return round(v / q) * q if q > 0 else v
        return read

    def _make_reader(self, name: str):
        rad = math.pi / 180.0
        wheel = _WHEEL_INDEX.get(name)
        if wheel is not None:
            return self._measure(name, "wheel_speed_rad_s", lambda tr: tr.wheel_speed_rad_s[wheel])
        quantities = {
            "accel_x": ("accel_mps2", lambda tr: tr.ax_mps2, 1.0),
            "accel_y": ("accel_mps2", lambda tr: tr.ay_mps2, 1.0),
            "accel_z": ("accel_mps2", lambda tr: G_MPS2, 1.0),
            "yaw_rate": ("rate_deg_s", lambda tr: tr.yaw_rate_rad_s, rad),
            "roll_rate": ("rate_deg_s", lambda tr: 0.0, rad),
            "pitch_rate": ("rate_deg_s", lambda tr: 0.0, rad),
            "optical_vx": ("optical_velocity_mps", lambda tr: tr.vx_mps, 1.0),
            "optical_vy": ("optical_velocity_mps", lambda tr: tr.vy_mps, 1.0),
            "optical_sideslip": ("sideslip_deg", lambda tr: tr.sideslip_rad, rad),
        }
        if name in quantities:
            key, quantity, scale = quantities[name]
            return self._measure(name, key, quantity, scale)
        gps = self.config.gps
        fields = {"gps_latitude": 0, "gps_longitude": 1, "gps_speed": 2, "gps_heading": 3}
        if name in fields and gps.fix_rate_hz == 0:
            return self._frame_gps_reader(name, fields[name])
        if name in fields:
            i = fields[name]
            if i < 2:
                return lambda tr: local_to_latlon(*self._gps_fix(tr)[:2], *self.gps_origin_deg)[i]
            return lambda tr: self._gps_fix(tr)[i]
        constants = {"gps_fix": gps.fix_type, "gps_satellites": gps.satellites, "gps_hdop": gps.hdop}
        if name in constants:
            c = constants[name]
            return lambda tr: c
        raise KeyError(f"no sensor model for input {name}")

    def _frame_gps_reader(self, name: str, i: int):
        """fix_rate_hz 0: every GPS frame is an independent measurement with its own draws (lat and lon
        frames each draw east and north noise; no random walk)."""
        delayed = self._delayed
        if i == 2:
            err = self._error("gps_speed_mps")
            return lambda tr: max(0.0, delayed("gps", tr).speed_mps + err())
        if i == 3:
            err = self._error("gps_heading_deg")

            def heading(tr):
                d = delayed("gps", tr)
                return _compass(math.degrees(d.yaw_rad + d.sideslip_rad) + err())
            return heading
        n, origin = self._error("gps_position_m"), self.gps_origin_deg

        def position(tr):
            d = delayed("gps", tr)
            return local_to_latlon(d.x_m + n(), d.y_m + n(), *origin)[i]
        return position

    def _gps_fix(self, truth: PlantTruth) -> tuple[float, float, float, float]:
        """The current GPS fix (east, north [m], speed [m/s], compass heading [deg]); a new one when it is due
        (fix_rate_hz > 0)."""
        gps = self.config.gps
        t = truth.t_s
        if self._fix is not None and t < self._next_fix_t - 1e-9:
            return self._fix
        period = 1.0 / gps.fix_rate_hz
        first = self._fix is None
        self._next_fix_t = t + period
        q = gps.random_walk_m_per_sqrt_s
        if q > 0 and not first:
            a = math.exp(-period / gps.random_walk_tau_s) if gps.random_walk_tau_s > 0 else 1.0
            step = q * math.sqrt(period)
            self._walk = [a * w + step * float(self._walk_rng.standard_normal()) for w in self._walk]
        tr = self._delayed("gps", truth)
        ex, ey, speed, heading = self._gps_errors
        self._fix = (tr.x_m + self._walk[0] + ex(), tr.y_m + self._walk[1] + ey(), max(0.0, tr.speed_mps + speed()),
                     _compass(math.degrees(tr.yaw_rad + tr.sideslip_rad) + heading()))
        return self._fix


def _compass(course_deg: float) -> float:
    """ISO yaw course (CCW from east) [deg] -> compass heading [deg] in [0, 359.99]."""
    return min((90.0 - course_deg) % 360.0, 359.99)
