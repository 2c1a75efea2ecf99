"""`passive`: the driver's request passes through unchanged."""
from __future__ import annotations

from .base import SOLVER_NOT_RUN, ControlInput, ControlOutput


class PassiveController:
    name = "passive"

    def __init__(self, brake_bar_per_pedal_pct: float = 1.0):
        self.brake_bar_per_pedal_pct = brake_bar_per_pedal_pct

    def reset(self) -> None:
        pass

    def step(self, inp: ControlInput) -> ControlOutput:
        return ControlOutput(motor_torque_Nm=inp.driver.motor_torque_Nm,
                             motor_torque_rear_Nm=inp.driver.motor_torque_rear_Nm,
                             brake_pressure_bar=inp.driver.brake_pedal_pct * self.brake_bar_per_pedal_pct,
                             solver_status=SOLVER_NOT_RUN)
