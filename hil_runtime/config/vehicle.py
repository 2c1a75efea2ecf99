"""Vehicle parameters shared by the plant (sim_ecu) and the controllers' prediction models.

Loaded from ``configs/vehicles/<name>.yaml``; every number carries its unit in its name.
Any value in the YAML may be written as ``{value: X, source: "where it came from"}``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

from .loader import load_dataclass


@dataclass(frozen=True)
class Chassis:
    mass_kg: float                   # total mass incl. driver
    yaw_inertia_kgm2: float
    cog_to_front_axle_m: float       # a
    cog_to_rear_axle_m: float        # b
    cog_height_m: float
    track_front_m: float
    track_rear_m: float
    width_m: float                   # body width (ISO 3888 lane widths derive from it)
    roll_stiffness_front_share: float = 0.55

    @property
    def wheelbase_m(self) -> float:
        return self.cog_to_front_axle_m + self.cog_to_rear_axle_m

    OVERHANG_M = 0.6                 # assumed body overhang ahead of the front / behind the rear axle [m]

    @property
    def length_m(self) -> float:
        """Body length [m]: wheelbase + the two assumed overhangs (track builder, cone judge, views)."""
        return self.wheelbase_m + 2 * self.OVERHANG_M

    def validate(self):
        if self.mass_kg <= 0:
            return ("mass_kg", f"expected a positive mass, got {self.mass_kg}")
        if not 0.0 <= self.roll_stiffness_front_share <= 1.0:
            return ("roll_stiffness_front_share", "expected a value in [0, 1]")


@dataclass(frozen=True)
class Wheel:
    radius_m: float                  # rolling radius
    inertia_kgm2: float              # one wheel incl. hub, brake disc, outer CV joint
    rolling_resistance_coeff: float  # f_R, rolling resistance force = f_R * F_z


@dataclass(frozen=True)
class Tyre:
    """Magic Formula coefficients (MF 5.2 naming, pure and combined slip)."""
    nominal_load_N: float            # F_z0
    relaxation_length_m: float
    # longitudinal
    pcx1: float
    pdx1: float
    pdx2: float
    pex1: float
    pkx1: float
    pkx2: float
    pkx3: float
    # lateral
    pcy1: float
    pdy1: float
    pdy2: float
    pey1: float
    pky1: float
    pky2: float
    # combined slip weighting
    rbx1: float
    rbx2: float
    rcx1: float
    rby1: float
    rby2: float
    rcy1: float


@dataclass(frozen=True)
class Motor:
    max_torque_Nm: float
    max_power_W: float
    max_speed_rpm: float
    min_torque_Nm: float             # most negative (regenerative) torque, <= 0
    inertia_kgm2: float              # rotor
    time_constant_s: float           # first-order torque lag
    pure_delay_s: float = 0.0        # powertrain pure time delay (0..0.3 s)

    def validate(self):
        if not 0.0 <= self.pure_delay_s <= 0.3:
            return ("pure_delay_s", f"expected 0 to 0.3 s, got {self.pure_delay_s}")
        if self.min_torque_Nm > 0:
            return ("min_torque_Nm", "expected a value <= 0 (regenerative limit)")


@dataclass(frozen=True)
class Driveline:
    driven_axle: Literal["front", "rear"]
    gear_ratio: float                # motor speed / differential carrier speed
    differential_inertia_kgm2: float # carrier + gears, at the carrier
    halfshaft_stiffness_Nm_per_rad: float
    halfshaft_damping_Nms_per_rad: float


@dataclass(frozen=True)
class Brakes:
    front_torque_per_bar_Nm: float   # one front wheel
    rear_torque_per_bar_Nm: float    # one rear wheel
    time_constant_s: float
    max_pressure_bar: float


@dataclass(frozen=True)
class Aero:
    drag_coefficient: float
    frontal_area_m2: float
    air_density_kg_per_m3: float = 1.2


@dataclass(frozen=True)
class Steering:
    ratio: float                     # steering-wheel angle / road-wheel angle
    max_road_wheel_angle_deg: float


Drivetrain = Literal["fwd", "rwd", "awd"]
AXLE_WHEELS = {"front": (0, 1), "rear": (2, 3)}     # wheel indices (FL, FR, RL, RR order) per axle


@dataclass(frozen=True)
class AxleDrive:
    """One driven axle: its motor, gear and open differential, and its wheels' indices."""
    axle: Literal["front", "rear"]
    motor: Motor
    driveline: Driveline

    @property
    def wheels(self) -> tuple[int, int]:
        return AXLE_WHEELS[self.axle]


@dataclass(frozen=True)
class VehicleParams:
    name: str
    chassis: Chassis
    wheel: Wheel
    tyre: Tyre
    motor: Motor                     # the front motor (fwd, awd) or the only, rear motor (rwd)
    driveline: Driveline             # that motor's gear and open differential (driven_axle says which axle)
    brakes: Brakes
    aero: Aero
    steering: Steering
    description: str = ""
    max_speed_mps: float = field(default=40.0)  # V_veh,max
    drivetrain: Optional[Drivetrain] = None     # fwd | rwd | awd; omitted: from driveline.driven_axle
    rear_motor: Optional[Motor] = None          # awd: the rear axle's motor
    rear_driveline: Optional[Driveline] = None  # awd: its gear and open differential (driven_axle: rear)
    rear_torque_share: Optional[float] = None   # awd: the rear motor's share [0, 1] of the driver's wheel torque
    #                                             (the pedal map's split); omitted: the motors' capacity share

    def __post_init__(self):
        if self.drivetrain is None:     # older files: one motor, its axle in the driveline
            object.__setattr__(self, "drivetrain", "fwd" if self.driveline.driven_axle == "front" else "rwd")

    def validate(self):
        axle = self.driveline.driven_axle
        if self.drivetrain == "rwd" and axle != "rear":
            return ("driveline.driven_axle", "expected rear for drivetrain rwd (motor/driveline are the rear drive)")
        if self.drivetrain in ("fwd", "awd") and axle != "front":
            return ("driveline.driven_axle", f"expected front for drivetrain {self.drivetrain} "
                                             "(motor/driveline are the front drive)")
        if self.drivetrain == "awd":
            if self.rear_motor is None or self.rear_driveline is None:
                return ("rear_motor" if self.rear_motor is None else "rear_driveline",
                        "required for drivetrain awd (the rear axle's motor and its gear/differential)")
            if self.rear_driveline.driven_axle != "rear":
                return ("rear_driveline.driven_axle", "expected rear")
            if self.rear_torque_share is not None and not 0.0 <= self.rear_torque_share <= 1.0:
                return ("rear_torque_share", f"expected a share in [0, 1], got {self.rear_torque_share}")
        elif self.rear_motor is not None or self.rear_driveline is not None or self.rear_torque_share is not None:
            key = "rear_motor" if self.rear_motor is not None else \
                "rear_driveline" if self.rear_driveline is not None else "rear_torque_share"
            return (key, f"only for drivetrain awd (this vehicle is {self.drivetrain})")

    @property
    def drives(self) -> tuple[AxleDrive, ...]:
        """The driven axles, front first: one for fwd and rwd, two for awd."""
        first = AxleDrive(self.driveline.driven_axle, self.motor, self.driveline)
        if self.drivetrain != "awd":
            return (first,)
        return (first, AxleDrive("rear", self.rear_motor, self.rear_driveline))

    @property
    def rear_share(self) -> float:
        """The rear axle's share [0, 1] of the driver's wheel torque: 0 fwd, 1 rwd; awd ``rear_torque_share``,
        else the rear motor's share of the two motors' peak wheel torques (max torque x gear ratio)."""
        if self.drivetrain != "awd":
            return 0.0 if self.drivetrain == "fwd" else 1.0
        if self.rear_torque_share is not None:
            return self.rear_torque_share
        front = self.motor.max_torque_Nm * self.driveline.gear_ratio
        rear = self.rear_motor.max_torque_Nm * self.rear_driveline.gear_ratio
        return rear / (front + rear)

    @property
    def driven_wheels(self) -> tuple[int, ...]:
        """Indices (FL, FR, RL, RR order) of the driven wheels."""
        return tuple(i for d in self.drives for i in d.wheels)


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load a vehicle file; errors name the file and the key path."""
    return load_dataclass(VehicleParams, path)
