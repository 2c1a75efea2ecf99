"""Safety gate: the last word before anything goes on the bus.

Every tick it turns the controller's output into the requests that are sent:
- faults: a required sensor frame timed out, E2E (counter/CRC) rejections this tick, a
  non-finite or out-of-range controller output, a solver fallback, an overrun streak, a lost
  lockstep acknowledgement;
- while any fault is present (and for ``recovery_ticks`` after the last one) the mode is
  FALLBACK: the driver's request passes through, clipped to ``fallback_max_motor_torque_Nm``;
- in every mode the requests are clipped to the actuator range and replaced by a safe value
  when non-finite: nothing non-finite or out of range is ever sent.
Mode values are those of RUNTIME_STATUS.Mode in the DBC.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..control.base import SOLVER_FALLBACK, ControlOutput
from ..estimation.estimate import DriverDemand

MODE_INIT, MODE_ACTIVE, MODE_PASSTHROUGH, MODE_FALLBACK = 0, 1, 2, 3
MODE_NAMES = {MODE_INIT: "INIT", MODE_ACTIVE: "ACTIVE", MODE_PASSTHROUGH: "PASSTHROUGH", MODE_FALLBACK: "FALLBACK"}

FAULT_RX_TIMEOUT = "FaultRxTimeout"
FAULT_RX_E2E = "FaultRxE2E"
FAULT_BAD_VALUE = "FaultBadValue"
FAULT_SOLVER = "FaultSolver"
FAULT_OVERRUN = "FaultOverrun"
FAULT_BUS = "FaultBusError"
FAULT_LOCKSTEP = "FaultLockstep"
FAULT_CONFIG = "FaultConfig"
FAULTS = (FAULT_RX_TIMEOUT, FAULT_RX_E2E, FAULT_BAD_VALUE, FAULT_SOLVER, FAULT_OVERRUN, FAULT_BUS,
          FAULT_LOCKSTEP, FAULT_CONFIG)


@dataclass(frozen=True)
class SafetyConfig:
    min_motor_torque_Nm: float            # actuator range (vehicle motor envelope)
    max_motor_torque_Nm: float
    max_brake_pressure_bar: float
    fallback_max_motor_torque_Nm: float   # clip of the driver request in FALLBACK
    brake_bar_per_pedal_pct: float = 1.0  # driver brake pedal -> pressure in pass-through
    overrun_streak_limit: int = 3
    recovery_ticks: int = 10              # fault-free ticks before leaving FALLBACK


@dataclass
class GateResult:
    motor_torque_Nm: float
    brake_pressure_bar: float
    mode: int
    faults: dict                          # fault name -> bool (this tick)
    modified: bool                        # the controller changed the driver's request


def _clip(x: float, lo: float, hi: float, fallback: float) -> float:
    if not math.isfinite(x):
        return min(max(fallback, lo), hi)
    return min(max(x, lo), hi)


class SafetyGate:
    def __init__(self, config: SafetyConfig, passthrough_controller: bool = False):
        self.config = config
        self.passthrough = passthrough_controller
        self.mode = MODE_INIT
        self._clean_ticks = 0
        self.fallback_entries = 0
        self.fault_counts = {f: 0 for f in FAULTS}

    def apply(self, out: ControlOutput | None, driver: DriverDemand, *, inputs_valid: bool,
              e2e_errors: int = 0, overrun_streak: int = 0, lockstep_fault: bool = False,
              bus_error: bool = False) -> GateResult:
        c = self.config
        driver_brake = driver.brake_pedal_pct * c.brake_bar_per_pedal_pct
        faults = dict.fromkeys(FAULTS, False)
        faults[FAULT_RX_TIMEOUT] = not inputs_valid
        faults[FAULT_RX_E2E] = e2e_errors > 0
        faults[FAULT_OVERRUN] = overrun_streak >= c.overrun_streak_limit
        faults[FAULT_LOCKSTEP] = lockstep_fault
        faults[FAULT_BUS] = bus_error
        if out is not None:
            finite = math.isfinite(out.motor_torque_Nm) and math.isfinite(out.brake_pressure_bar)
            in_range = finite and (c.min_motor_torque_Nm - 1e-6 <= out.motor_torque_Nm <= c.max_motor_torque_Nm + 1e-6
                                   and -1e-6 <= out.brake_pressure_bar <= c.max_brake_pressure_bar + 1e-6)
            faults[FAULT_BAD_VALUE] = not in_range
            faults[FAULT_SOLVER] = out.solver_status == SOLVER_FALLBACK
        for f, on in faults.items():
            self.fault_counts[f] += on

        any_fault = any(faults.values())
        if any_fault:
            self._clean_ticks = 0
            if self.mode != MODE_FALLBACK and self.mode != MODE_INIT:
                self.fallback_entries += 1
            if self.mode != MODE_INIT or inputs_valid:
                self.mode = MODE_FALLBACK
        else:
            self._clean_ticks += 1
            if self.mode == MODE_INIT or self._clean_ticks >= c.recovery_ticks:
                self.mode = MODE_PASSTHROUGH if self.passthrough else MODE_ACTIVE

        if self.mode in (MODE_ACTIVE, MODE_PASSTHROUGH) and out is not None:
            torque = _clip(out.motor_torque_Nm, c.min_motor_torque_Nm, c.max_motor_torque_Nm, 0.0)
            brake = _clip(out.brake_pressure_bar, 0.0, c.max_brake_pressure_bar, 0.0)
        else:
            # FALLBACK / INIT: the driver's request, clipped to the safe limit (0 if the driver frame is stale)
            d_torque = driver.motor_torque_Nm if driver.valid else 0.0
            torque = _clip(d_torque, c.min_motor_torque_Nm,
                           min(c.max_motor_torque_Nm, c.fallback_max_motor_torque_Nm), 0.0)
            brake = _clip(driver_brake if driver.valid else 0.0, 0.0, c.max_brake_pressure_bar, 0.0)
        modified = abs(torque - driver.motor_torque_Nm) > 0.05 or abs(brake - driver_brake) > 0.05
        return GateResult(torque, brake, self.mode, faults, modified)
