"""Quasi-static axle loads: static share plus longitudinal load transfer (pure functions)."""
from __future__ import annotations

from ..config.vehicle import VehicleParams
from .constants import G_MPS2


def static_wheel_loads_N(veh: VehicleParams) -> tuple[float, float]:
    """Static load of one front and one rear wheel [N]."""
    c = veh.chassis
    L = c.wheelbase_m
    return c.mass_kg * G_MPS2 * c.cog_to_rear_axle_m / (2 * L), c.mass_kg * G_MPS2 * c.cog_to_front_axle_m / (2 * L)


def mean_static_wheel_load_N(veh: VehicleParams) -> float:
    """m g / 4 [N]: the load of the average wheel (tyre peaks, damping times)."""
    return veh.chassis.mass_kg * G_MPS2 / 4.0


class AxleLoads:
    """(front axle, rear axle) vertical load [N] of one vehicle as a function of the longitudinal acceleration
    [m/s^2]: static share minus transfer, each within [0, m g] (a wheel cannot pull the road); the vehicle's
    constants taken once (the control tick calls it)."""

    def __init__(self, veh: VehicleParams):
        c = veh.chassis
        self._transfer = c.mass_kg * c.cog_height_m / c.wheelbase_m    # load moved per m/s^2 [kg = N s^2/m]
        self._weight = weight = c.mass_kg * G_MPS2
        self._front_static = weight * c.cog_to_rear_axle_m / c.wheelbase_m

    def __call__(self, ax_mps2: float = 0.0, lower=max, upper=min) -> tuple[float, float]:
        """``lower`` / ``upper``: max / min of two numbers (casadi's fmax / fmin for a symbolic ``ax_mps2``: the
        compiled control tick computes the same formula)."""
        transfer = ax_mps2 * self._transfer      # one product (casadi would regroup a chain: c1 (c2 x) = (c1 c2) x)
        front = upper(lower(self._front_static - transfer, 0.0), self._weight)
        return front, self._weight - front


def axle_loads_N(veh: VehicleParams, ax_mps2: float = 0.0) -> tuple[float, float]:
    """(front axle, rear axle) vertical load [N] at longitudinal acceleration ``ax_mps2`` (``AxleLoads``)."""
    return AxleLoads(veh)(ax_mps2)


def driven_axle_load_N(veh: VehicleParams, ax_mps2: float = 0.0, axle: str | None = None) -> float:
    """Vertical load on the driven axle [N] (``axle``: "front" or "rear"; None: the first driven axle)."""
    front, rear = axle_loads_N(veh, ax_mps2)
    return front if (axle or veh.driveline.driven_axle) == "front" else rear


def grip_limited_motor_torque_Nm(veh: VehicleParams, mu: float, ax_mps2: float = 0.0, drive=None) -> float:
    """Motor torque [Nm] whose drive force equals mu x the driven axle's load (open differential,
    equal side loads): what the tyres can transmit at friction ``mu``. ``drive``: an AxleDrive of
    ``veh.drives`` (None: the first, the only one for fwd and rwd)."""
    drive = drive or veh.drives[0]
    return mu * driven_axle_load_N(veh, ax_mps2, drive.axle) * veh.wheel.radius_m / drive.driveline.gear_ratio


def drive_shares(veh: VehicleParams) -> tuple[float, ...]:
    """Share of a total drive wheel torque per driven axle (``veh.drives`` order) [-]: 1 for one
    motor; awd: front 1 - rear_share, rear ``VehicleParams.rear_share`` (the vehicle's own split)."""
    if len(veh.drives) == 1:
        return (1.0,)
    return (1.0 - veh.rear_share, veh.rear_share)
