"""Linear steady-state handling from the Magic Formula cornering stiffness at static load (floats, no casadi)."""
from __future__ import annotations

from ..config.vehicle import VehicleParams
from .loads import static_wheel_loads_N
from .tyre import lateral_coefficients


def _cornering_stiffness_N(veh: VehicleParams) -> tuple[float, float]:
    """(front, rear) axle cornering stiffness [N/rad]: 2 x B C D of one wheel at its static load, mu = 1."""
    front, rear = static_wheel_loads_N(veh)
    bf, cf, df, _ = lateral_coefficients(veh.tyre, front, 1.0)
    br, cr, dr, _ = lateral_coefficients(veh.tyre, rear, 1.0)
    return 2 * float(bf * cf * df), 2 * float(br * cr * dr)


def understeer_gradient(veh: VehicleParams) -> float:
    """K_us [rad/(m/s^2)] = m_F/C_F - m_R/C_R."""
    c = veh.chassis
    CF, CR = _cornering_stiffness_N(veh)
    L = c.wheelbase_m
    return c.mass_kg * c.cog_to_rear_axle_m / L / CF - c.mass_kg * c.cog_to_front_axle_m / L / CR


def rear_sideslip_gradient(veh: VehicleParams) -> float:
    """m a / (L C_R) [s^2/m]: linear steady-state sideslip beta_ss = K (b - this V^2)."""
    c = veh.chassis
    return c.mass_kg * c.cog_to_front_axle_m / (c.wheelbase_m * _cornering_stiffness_N(veh)[1])
