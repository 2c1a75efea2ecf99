"""Backup laws: what the safety gate sends when the optimiser cannot run but speed and position are known.

No optimiser, still looking ahead (DESIGN 3.3, BACKUP tier):
- traction: the grip-limited torque cap from the friction preview, mu taken as the lowest friction
  the front contact patch meets until the torque sent now acts (powertrain delay plus the motor's
  lag plus a margin), times ``grip_margin``; combined with a reactive slip limiter on the measured
  driven-wheel slip while the wheel speeds are valid. Standing in for the reactive ``nmpc`` it uses
  the current friction at the driven wheels, ``Estimate.mu_current`` (no preview, no map: the
  information that controller has);
- braking: a V_max tracker on the curvature preview: the highest speed from which braking at a
  share of the available grip still reaches V_max (16) at every point ahead; above it the motor
  torque goes to zero and the friction brakes close the gap.
Both never pass more than the driver asks for.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.tunable import tunable
from ..config.vehicle import VehicleParams
from ..estimation.estimate import DriverDemand, Estimate
from ..models.constants import G_MPS2
from ..models.loads import grip_limited_motor_torque_Nm
from ..preview.friction import FrictionMap
from ..preview.speed_limit import speed_limit_mps


@dataclass(frozen=True)
class BackupConfig:
    """Backup and limp-home laws (keys of the ``safety:`` section)."""
    grip_margin: float = tunable(0.8, "-", 0.05, 1.0, "share of the grip-limited torque the backup sends")
    preview_margin_s: float = 0.1            # look-ahead beyond delay + motor lag [s]
    slip_limit: float = tunable(0.06, "-", 0.01, 0.5, "reactive limiter: driven-wheel slip ratio where it starts")
    slip_gain: float = tunable(10.0, "-", 0.0, 100.0, "torque share removed per unit slip above the limit")
    brake_decel_share: float = tunable(0.5, "-", 0.05, 1.0, "braking: planned deceleration as a share of mu g")
    speed_gain_per_s: float = 2.0            # braking: extra deceleration per m/s above the allowed speed [1/s]
    speed_band_mps: float = 1.0              # braking: coast (no traction torque) this close below the allowed speed
    preview_s: float = 3.4                   # braking: look-ahead time of the curvature preview [s]

    def validate(self):
        if not 0.0 < self.grip_margin <= 1.0:
            return ("grip_margin", f"expected (0, 1], got {self.grip_margin}")
        if not 0.0 < self.brake_decel_share <= 1.0:
            return ("brake_decel_share", f"expected (0, 1], got {self.brake_decel_share}")
        if self.preview_s <= 0 or self.preview_margin_s < 0:
            return ("preview_s", "expected a positive preview time")


def _driver_brake_bar(veh: VehicleParams, driver: DriverDemand) -> float:
    return max(driver.brake_pedal_pct, 0.0) * veh.brakes.max_pressure_bar / 100.0 if driver.valid else 0.0


class TractionBackup:
    """Grip-limited torque cap from the friction preview at the delay-shifted position + slip limiter."""

    def __init__(self, cfg: BackupConfig, vehicle: VehicleParams, friction: FrictionMap, delay_s: float,
                 preview: bool = True):
        self.cfg, self.veh, self.friction, self.preview = cfg, vehicle, friction, preview
        # the same information as the controller it stands in for: the reactive nmpc has no preview
        self.lookahead_s = delay_s + 2.0 * max(d.motor.time_constant_s for d in vehicle.drives) \
            + cfg.preview_margin_s if preview else 0.0
        c = vehicle.chassis
        # per driven axle (front or only motor first): where its contact patches are relative to S [m]
        self.offsets_m = tuple(c.cog_to_front_axle_m if d.axle == "front" else -c.cog_to_rear_axle_m
                               for d in vehicle.drives)
        self._t = np.linspace(0.0, 1.0, 9)

    def torque_cap_Nm(self, est: Estimate, k: int = 0) -> float:
        """Torque [Nm] motor ``k`` (0: front or only) can put through its axle's tyres on the lowest mu
        they meet within the look-ahead."""
        V = max(est.speed_mps, 0.0)
        a = max(est.ax_mps2, 0.0) if est.is_valid("ax_mps2") else 0.0
        t = self._t * self.lookahead_s
        s = est.distance_m + self.offsets_m[k] + V * t + 0.5 * a * t * t
        # standing in for the reactive nmpc: its current friction (the estimation layer's), never the map
        mu = float(np.min(self.friction.mu_at(s))) if self.preview else float(est.mu_current)
        return self.cfg.grip_margin * grip_limited_motor_torque_Nm(self.veh, mu, a, self.veh.drives[k])

    def request(self, est: Estimate, driver: DriverDemand) -> tuple[float, float]:
        """(motor torque [Nm] of the front or only motor, brake pressure [bar])."""
        torques, brake = self.request_all(est, driver)
        return torques[0], brake

    def request_all(self, est: Estimate, driver: DriverDemand) -> tuple[tuple[float, ...], float]:
        """(torque per motor [Nm], front or only first; brake pressure [bar]): each axle capped on its own
        grip and slip, never more than the driver asks of that motor."""
        demands = (driver.motor_torque_Nm, driver.motor_torque_rear_Nm)
        out = []
        for k, d in enumerate(self.veh.drives):
            tau_d = demands[k] if driver.valid else 0.0
            tau = min(max(tau_d, 0.0), self.torque_cap_Nm(est, k))
            if est.is_valid("slip_ratio"):
                slip = max(est.slip_ratio[i] for i in d.wheels)
                if slip > self.cfg.slip_limit:
                    tau *= max(0.0, 1.0 - self.cfg.slip_gain * (slip - self.cfg.slip_limit))
            if tau_d < 0.0:
                tau = tau_d                     # the driver's regenerative request: never more dangerous
            out.append(tau)
        return tuple(out), _driver_brake_bar(self.veh, driver)


class BrakingBackup:
    """V_max tracker on the curvature preview (no optimiser)."""

    def __init__(self, cfg: BackupConfig, vehicle: VehicleParams, friction: FrictionMap, path,
                 safety_factor: float, v_veh_max_mps: float, curvature_floor_1pm: float = 1e-4):
        self.cfg, self.veh, self.friction, self.path = cfg, vehicle, friction, path
        self.safety_factor, self.v_veh_max, self.k_floor = safety_factor, v_veh_max_mps, curvature_floor_1pm
        b = vehicle.brakes
        self._nm_per_bar = 2.0 * (b.front_torque_per_bar_Nm + b.rear_torque_per_bar_Nm)
        self._u = np.linspace(0.0, 1.0, 41)

    def allowed_speed_mps(self, S: float, V: float) -> float:
        """The highest speed now from which braking at brake_decel_share mu g meets V_max ahead [m/s]."""
        d = self._u * (max(V, 1.0) * self.cfg.preview_s + 5.0)
        s = S + d
        K = self.path.curvature_at(s) if self.path is not None else np.zeros_like(s)
        mu = self.friction.mu_at(s)
        vmax = speed_limit_mps(K, mu, self.safety_factor, self.v_veh_max, self.k_floor)
        a_b = self.cfg.brake_decel_share * float(np.min(mu)) * G_MPS2
        return float(np.min(np.sqrt(vmax * vmax + 2.0 * a_b * d)))

    def request(self, est: Estimate, driver: DriverDemand) -> tuple[float, float]:
        """(motor torque [Nm] of the front or only motor, brake pressure [bar])."""
        torques, brake = self.request_all(est, driver)
        return torques[0], brake

    def request_all(self, est: Estimate, driver: DriverDemand) -> tuple[tuple[float, ...], float]:
        """(torque per motor [Nm], brake pressure [bar]): well below the allowed speed the driver's
        request; near it no traction torque (regeneration passes); above it the brakes close the gap."""
        cfg, veh = self.cfg, self.veh
        V = est.speed_mps
        excess = V - self.allowed_speed_mps(est.distance_m, V)
        demands = (driver.motor_torque_Nm, driver.motor_torque_rear_Nm)[:len(veh.drives)]
        taus = tuple(t if driver.valid else 0.0 for t in demands)
        p_d = _driver_brake_bar(veh, driver)
        if excess <= -cfg.speed_band_mps:
            return taus, p_d
        coast = tuple(min(t, 0.0) for t in taus)
        if excess <= 0.0:
            return coast, p_d
        mu0 = float(self.friction.mu_at(est.distance_m)[0])
        decel = min(cfg.brake_decel_share * mu0 * G_MPS2 + cfg.speed_gain_per_s * excess, 0.8 * mu0 * G_MPS2)
        p = decel * veh.chassis.mass_kg * veh.wheel.radius_m / self._nm_per_bar
        return coast, min(max(p, p_d), veh.brakes.max_pressure_bar)


def limp_torque_Nm(vehicle: VehicleParams, mu: float, margin: float, drive=None) -> float:
    """A torque the driven tyres transmit on friction ``mu`` at standstill load, times ``margin`` [Nm]
    (``drive``: an AxleDrive of ``vehicle.drives``; None: the first)."""
    return margin * grip_limited_motor_torque_Nm(vehicle, mu, 0.0, drive)


__all__ = ["BackupConfig", "TractionBackup", "BrakingBackup", "limp_torque_Nm"]
