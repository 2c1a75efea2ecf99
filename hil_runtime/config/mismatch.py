"""Model mismatch: the runtime's idea of the vehicle as scale factors on the plant's parameters.

The simulated ECU drives the scenario's vehicle; the runtime (controllers, estimator, backup) is
built on ``controller_vehicle`` (another vehicle file, default the same) scaled by
``model_mismatch``, so a calibration that is wrong the way a real one is wrong can be configured.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

from .vehicle import VehicleParams


@dataclass(frozen=True)
class ModelMismatch:
    """Scale factors from the plant's parameters to the runtime's (1 = the same)."""
    mass: float = 1.0                 # chassis.mass_kg
    yaw_inertia: float = 1.0          # chassis.yaw_inertia_kgm2
    wheel_inertia: float = 1.0        # wheel.inertia_kgm2
    wheel_radius: float = 1.0         # wheel.radius_m
    tyre_stiffness: float = 1.0       # slip stiffness: Magic Formula pkx1 (longitudinal), pky1 (cornering)
    tyre_peak: float = 1.0            # peak friction: pdx1, pdx2, pdy1, pdy2

    def validate(self):
        for f in fields(self):
            if not 0.2 <= getattr(self, f.name) <= 5.0:
                return (f.name, f"expected a scale factor from 0.2 to 5, got {getattr(self, f.name)}")

    @property
    def is_identity(self) -> bool:
        return all(getattr(self, f.name) == 1.0 for f in fields(self))


def mismatched(vehicle: VehicleParams, m: ModelMismatch) -> VehicleParams:
    """``vehicle`` with ``m``'s scale factors applied (the same object when they are all 1)."""
    if m.is_identity:
        return vehicle
    c, w, t = vehicle.chassis, vehicle.wheel, vehicle.tyre
    return replace(vehicle, name=f"{vehicle.name}_mismatched",
                   chassis=replace(c, mass_kg=c.mass_kg * m.mass, yaw_inertia_kgm2=c.yaw_inertia_kgm2 * m.yaw_inertia),
                   wheel=replace(w, radius_m=w.radius_m * m.wheel_radius,
                                 inertia_kgm2=w.inertia_kgm2 * m.wheel_inertia),
                   tyre=replace(t, pkx1=t.pkx1 * m.tyre_stiffness, pky1=t.pky1 * m.tyre_stiffness,
                                pdx1=t.pdx1 * m.tyre_peak, pdx2=t.pdx2 * m.tyre_peak,
                                pdy1=t.pdy1 * m.tyre_peak, pdy2=t.pdy2 * m.tyre_peak))


__all__ = ["ModelMismatch", "mismatched"]
