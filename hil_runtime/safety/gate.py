"""Safety gate: the last word before anything goes on the bus. Faults degrade in tiers.

Each control tick it takes the controller's output, the input health and the run's faults, picks
a tier and turns it into the requests that are sent:
- ACTIVE (PASSTHROUGH for ``passive``): the controller's output;
- DEGRADED: the controller still runs, on inputs briefly held within their E2E window, or with an
  overrun streak, a bus error, a lockstep gap, a held plan after one failed solve, or the vehicle
  reporting that it ignores our requests;
- BACKUP: the controller cannot run (inputs invalid past their window, solver given up, exception,
  non-finite or out-of-range plan) but speed and position are known: a backup law (``backup.py``)
  that needs no optimiser and still looks ahead — never the raw driver request;
- LIMP: speed or position unknown: the driver's request limited to ``limp_max_motor_torque_Nm``;
- INIT: before the inputs were valid once (same output as LIMP).
A worse tier is entered at once; a better one after ``recovery_cycles`` consecutive cycles that
qualify for it. In BACKUP and LIMP, and after leaving them until the request has caught up, the
torque request moves at most ``torque_rate_Nm_per_s``: transitions are bumpless. In every tier the
requests are clipped to the actuator range and a non-finite value is replaced: nothing non-finite
or out of range is ever sent. Mode values are those the status output ``mode`` carries.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..canio.monitor import E2EWindow
from ..control.base import SOLVER_FAILED, SOLVER_FALLBACK, ControlOutput
from ..estimation.estimate import DriverDemand, Estimate
from ..interface.catalogue import FAULT_FLAGS
from .backup import BackupConfig

MODE_INIT, MODE_ACTIVE, MODE_PASSTHROUGH, MODE_DEGRADED, MODE_BACKUP, MODE_LIMP = range(6)
MODE_NAMES = {MODE_INIT: "INIT", MODE_ACTIVE: "ACTIVE", MODE_PASSTHROUGH: "PASSTHROUGH",
              MODE_DEGRADED: "DEGRADED", MODE_BACKUP: "BACKUP", MODE_LIMP: "LIMP"}
# how far from full function: a larger rank is a deeper tier
MODE_RANK = {MODE_ACTIVE: 0, MODE_PASSTHROUGH: 0, MODE_DEGRADED: 1, MODE_BACKUP: 2, MODE_LIMP: 3, MODE_INIT: 4}

# the fault flags, as the status output names them (fault_<flag>)
FAULTS = FAULT_FLAGS
(FAULT_RX_TIMEOUT, FAULT_RX_E2E, FAULT_BAD_VALUE, FAULT_SOLVER, FAULT_OVERRUN, FAULT_BUS, FAULT_LOCKSTEP, FAULT_CONFIG,
 FAULT_VEHICLE_FALLBACK, FAULT_CONTROLLER) = FAULT_FLAGS


@dataclass(frozen=True)
class SafetyConfig:
    """The ``safety:`` section of a scenario or run file (every default here)."""
    recovery_cycles: int = 2                  # qualifying control cycles before a better tier
    torque_rate_Nm_per_s: float = 2000.0      # request rate limit in BACKUP / LIMP and when leaving them
    overrun_streak_limit: int = 3             # consecutive real-time overruns that make DEGRADED
    limp_max_motor_torque_Nm: float | None = None   # None: limp_grip_margin x the grip-limited torque at limp_mu
    limp_mu: float = 0.1                      # friction LIMP assumes (ice) [-]
    limp_grip_margin: float = 0.8
    backup: BackupConfig = field(default_factory=BackupConfig)
    e2e: E2EWindow = field(default_factory=E2EWindow)      # receive window of every message
    e2e_messages: dict = field(default_factory=dict)       # message -> keys of E2EWindow (overrides)
    v2x_patch_expiry_s: float = 1.0           # a V2X patch not received again within this is forgotten [s]
    #                                           (0: never; the gateway re-sends every 0.2 s)

    def validate(self):
        if self.v2x_patch_expiry_s < 0:
            return ("v2x_patch_expiry_s", f"expected >= 0 s (0: never), got {self.v2x_patch_expiry_s}")
        if self.recovery_cycles < 1:
            return ("recovery_cycles", f"expected >= 1, got {self.recovery_cycles}")
        if self.torque_rate_Nm_per_s <= 0:
            return ("torque_rate_Nm_per_s", f"expected > 0, got {self.torque_rate_Nm_per_s}")
        if not 0.0 < self.limp_mu <= 1.5:
            return ("limp_mu", f"expected (0, 1.5], got {self.limp_mu}")
        if self.limp_max_motor_torque_Nm is not None and self.limp_max_motor_torque_Nm < 0:
            return ("limp_max_motor_torque_Nm", "expected >= 0")


@dataclass(frozen=True)
class ActuatorLimits:
    """The vehicle's actuator range (from its vehicle file)."""
    min_motor_torque_Nm: float
    max_motor_torque_Nm: float
    max_brake_pressure_bar: float
    brake_bar_per_pedal_pct: float            # driver brake pedal -> pressure
    rear_motor_torque_Nm: tuple[float, float] | None = None   # awd: the rear motor's (min, max) [Nm]


@dataclass
class Health:
    """What the node knows this tick about its inputs, its bus and itself."""
    inputs_valid: bool = False        # every input the controller needs is valid (E2E state VALID)
    inputs_fresh: bool = False        # ... and none is held (frames briefly missing)
    speed_known: bool = False
    position_known: bool = False
    rx_timeout: bool = False          # a required input is without data (status bit)
    e2e_error: bool = False           # a required input has errors in its window (status bit)
    bus_error: bool = False
    overrun_streak: int = 0
    lockstep_fault: bool = False
    controller_error: str | None = None   # the exception text when the controller raised
    vehicle_fallback: bool = False    # the vehicle reports it follows the driver, not us


@dataclass
class GateResult:
    motor_torque_Nm: float
    brake_pressure_bar: float
    mode: int
    faults: dict                          # fault name -> bool (this tick)
    modified: bool                        # the request differs from the driver's
    reason: str = ""                      # why this tier (for the event log)
    motor_torque_rear_Nm: float = 0.0     # awd: the rear motor's request (0 with one motor)


def _clip(x: float, lo: float, hi: float, fallback: float) -> float:
    if not math.isfinite(x):
        return min(max(fallback, lo), hi)
    return min(max(x, lo), hi)


class SafetyGate:
    """``backup``: an object with ``request(est, driver) -> (torque Nm, brake bar)`` (None: LIMP
    instead of BACKUP); ``passthrough_controller``: the controller is ``passive`` (no tiers)."""

    def __init__(self, config: SafetyConfig, limits: ActuatorLimits, *, tick_s: float, limp_torque_Nm: float,
                 backup=None, passthrough_controller: bool = False, limp_torque_rear_Nm: float = 0.0):
        self.config, self.limits = config, limits
        self.backup = backup
        self.passthrough = passthrough_controller
        self.limp_torque_Nm = min(limp_torque_Nm, limits.max_motor_torque_Nm)
        rear = limits.rear_motor_torque_Nm
        self.limp_torque_rear_Nm = min(limp_torque_rear_Nm, rear[1]) if rear is not None else 0.0
        self._step_Nm = config.torque_rate_Nm_per_s * tick_s
        self.mode = MODE_INIT
        self._better = 0                      # consecutive cycles qualifying for a better tier
        self._last_torque: float | None = None
        self._blending = False
        self._last_rear: float | None = None
        self._blending_rear = False
        self.fallback_entries = 0             # entries into BACKUP or LIMP
        self.fault_counts = {f: 0 for f in FAULTS}
        self.ticks_in = {name: 0 for name in MODE_NAMES.values()}
        self.deepest = MODE_INIT

    def _faults(self, out: ControlOutput | None, h: Health) -> tuple[dict, bool]:
        c = self.limits
        f = dict.fromkeys(FAULTS, False)
        f[FAULT_RX_TIMEOUT] = h.rx_timeout
        f[FAULT_RX_E2E] = h.e2e_error
        f[FAULT_OVERRUN] = h.overrun_streak >= self.config.overrun_streak_limit
        f[FAULT_LOCKSTEP] = h.lockstep_fault
        f[FAULT_BUS] = h.bus_error
        f[FAULT_VEHICLE_FALLBACK] = h.vehicle_fallback
        f[FAULT_CONTROLLER] = h.controller_error is not None
        plan_ok = False
        if out is not None:
            finite = math.isfinite(out.motor_torque_Nm) and math.isfinite(out.brake_pressure_bar)
            in_range = finite and (c.min_motor_torque_Nm - 1e-6 <= out.motor_torque_Nm <= c.max_motor_torque_Nm + 1e-6
                                   and -1e-6 <= out.brake_pressure_bar <= c.max_brake_pressure_bar + 1e-6)
            rear = c.rear_motor_torque_Nm
            if rear is not None:
                in_range = in_range and math.isfinite(out.motor_torque_rear_Nm) \
                    and rear[0] - 1e-6 <= out.motor_torque_rear_Nm <= rear[1] + 1e-6
            f[FAULT_BAD_VALUE] = not in_range
            f[FAULT_SOLVER] = out.solver_status in (SOLVER_FAILED, SOLVER_FALLBACK)
            plan_ok = in_range and out.solver_status != SOLVER_FALLBACK
        return f, plan_ok

    def _candidate(self, h: Health, faults: dict, plan_ok: bool) -> tuple[int, str]:
        if self.passthrough:
            return MODE_PASSTHROUGH, ""
        if not (h.speed_known and h.position_known):
            return MODE_LIMP, "vehicle speed or position unknown"
        if h.controller_error is not None:
            return (MODE_BACKUP, f"controller raised: {h.controller_error}") if self.backup else \
                (MODE_LIMP, f"controller raised: {h.controller_error}")
        if not h.inputs_valid or not plan_ok:
            why = "inputs invalid" if not h.inputs_valid else \
                ("bad controller output" if faults[FAULT_BAD_VALUE] else "solver gave up")
            return (MODE_BACKUP, why) if self.backup else (MODE_LIMP, why)
        degraded = [name for name, on in ((FAULT_OVERRUN, faults[FAULT_OVERRUN]), (FAULT_BUS, h.bus_error),
                                          (FAULT_LOCKSTEP, h.lockstep_fault), (FAULT_SOLVER, faults[FAULT_SOLVER]),
                                          (FAULT_VEHICLE_FALLBACK, h.vehicle_fallback)) if on]
        if not h.inputs_fresh:
            degraded.insert(0, "inputs held")
        if degraded:
            return MODE_DEGRADED, ", ".join(degraded)
        return MODE_ACTIVE, ""

    def apply(self, out: ControlOutput | None, est: Estimate, driver: DriverDemand, health: Health) -> GateResult:
        c = self.limits
        faults, plan_ok = self._faults(out, health)
        for name, on in faults.items():
            self.fault_counts[name] += on
        cand, reason = self._candidate(health, faults, plan_ok)
        prev = self.mode
        if self.mode == MODE_INIT:
            if health.inputs_valid and health.speed_known or self.passthrough:
                self.mode = cand
        elif MODE_RANK[cand] > MODE_RANK[self.mode]:
            self.mode, self._better = cand, 0
        elif MODE_RANK[cand] < MODE_RANK[self.mode]:
            self._better += 1
            if self._better >= self.config.recovery_cycles:
                self.mode, self._better = cand, 0
        else:
            self._better = 0
        if self.mode != prev and self.mode in (MODE_BACKUP, MODE_LIMP) and prev != MODE_INIT:
            self.fallback_entries += 1
        if self.mode != MODE_INIT and (self.deepest == MODE_INIT or MODE_RANK[self.mode] > MODE_RANK[self.deepest]):
            self.deepest = self.mode
        self.ticks_in[MODE_NAMES[self.mode]] += 1

        driver_brake = driver.brake_pedal_pct * c.brake_bar_per_pedal_pct if driver.valid else 0.0
        mode = self.mode
        rear = 0.0
        if mode in (MODE_ACTIVE, MODE_PASSTHROUGH, MODE_DEGRADED) and out is not None:
            torque, brake, rear = out.motor_torque_Nm, out.brake_pressure_bar, out.motor_torque_rear_Nm
        elif mode == MODE_BACKUP:
            if c.rear_motor_torque_Nm is None:       # one motor
                torque, brake = self.backup.request(est, driver)
            else:
                (torque, rear), brake = self.backup.request_all(est, driver)
        else:   # LIMP / INIT: the driver's request, limited to a torque that is safe on ice (per motor)
            torque = min(driver.motor_torque_Nm if driver.valid else 0.0, self.limp_torque_Nm)
            rear = min(driver.motor_torque_rear_Nm if driver.valid else 0.0, self.limp_torque_rear_Nm)
            brake = driver_brake
        torque = _clip(torque, c.min_motor_torque_Nm, c.max_motor_torque_Nm, 0.0)
        brake = _clip(brake, 0.0, c.max_brake_pressure_bar, 0.0)
        torque = self._rate_limit(torque, mode)
        modified = abs(torque - driver.motor_torque_Nm) > 0.05 or abs(brake - driver_brake) > 0.05
        if c.rear_motor_torque_Nm is None:
            rear = 0.0
        else:
            rear = self._rate_limit_rear(_clip(rear, *c.rear_motor_torque_Nm, 0.0), mode)
            modified = modified or abs(rear - driver.motor_torque_rear_Nm) > 0.05
        return GateResult(torque, brake, mode, faults, modified, reason if MODE_RANK[mode] else "", rear)

    def _rate_limit(self, torque: float, mode: int) -> float:
        """Bumpless: in BACKUP and LIMP, and after them until the request has caught up."""
        torque, self._last_torque, self._blending = _bumpless(torque, mode, self._last_torque, self._blending,
                                                              self._step_Nm)
        return torque

    def _rate_limit_rear(self, torque: float, mode: int) -> float:
        """The rear motor's request (awd), limited the same way."""
        torque, self._last_rear, self._blending_rear = _bumpless(torque, mode, self._last_rear, self._blending_rear,
                                                                 self._step_Nm)
        return torque


def _bumpless(torque: float, mode: int, last: float | None, blending: bool, step_Nm: float):
    """(torque, new last, new blending): the request moves at most ``step_Nm`` per tick in BACKUP and
    LIMP, and after them until it has caught up."""
    limited = mode in (MODE_BACKUP, MODE_LIMP)
    if last is not None and (limited or blending):
        capped = min(max(torque, last - step_Nm), last + step_Nm)
        blending = limited or capped != torque
        torque = capped
    return torque, torque, blending
