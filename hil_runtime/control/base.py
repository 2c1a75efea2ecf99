"""The one small interface every controller implements."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..estimation.estimate import DriverDemand, Estimate
from ..nmpc import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_NOT_RUN, SOLVER_OK  # noqa: F401 - re-exported
# (traction falls back after 2 failed solves in a row, dt_nmpc after failure_hold_ticks + 1)


@dataclass
class ControlInput:
    t_s: float
    estimate: Estimate
    driver: DriverDemand
    last_request_Nm: float | None = None  # motor torque request actually sent last tick (after the safety gate)
    last_request_rear_Nm: float | None = None  # awd: the rear motor's, the same way


@dataclass
class ControlOutput:
    motor_torque_Nm: float                # request to the motor (after modification); awd: the front motor
    brake_pressure_bar: float = 0.0       # request to the friction brakes
    motor_torque_rear_Nm: float = 0.0     # awd: request to the rear motor (0 for one motor)
    solver_status: int = SOLVER_NOT_RUN
    solve_time_s: float = 0.0
    # for the recorder: predicted trajectories over the horizon, slacks, preview, ...
    # keys are names with units (e.g. "slip_ratio_FL", "mu_preview", "t_s"), values 1-D arrays
    prediction: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict[str, float] = field(default_factory=dict)


class Controller(Protocol):
    name: str

    def step(self, inp: ControlInput) -> ControlOutput: ...

    def reset(self) -> None: ...


def rows_slice(idx: list[int]) -> slice | list[int]:
    """Row indices ``idx`` as a slice where they are consecutive (indexing with it gives a view, and is cheaper),
    else the list itself."""
    if idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return idx
