"""The runtime node: receive -> estimate -> control -> safety gate -> transmit -> status -> record.

The pipeline is a list of scheduler tasks (receive, estimate, control, safety, transmit,
status, record) at integer multiples of the base tick. Two ways to drive it:
- lockstep: ``handle(msg)`` for every received frame; frames are buffered until the
  simulator's SIM_TICK(k) arrives, then processed at t_k, tick k runs, the requests go out and
  RUNTIME_ACK(k) follows. Results depend only on the frames, never on wall time;
- real time: ``node.scheduler.run(...)`` on a ``RealtimeClock``; the receive task drains the
  bus without blocking.
The node never imports the simulator: it only sees CAN frames.
"""
from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field

import can

from ..canio.buslog import BusLog
from ..canio.codec import Codec
from ..canio.monitor import ReceiveMonitor
from ..canio.protocol import Protocol
from ..control.base import SOLVER_NOT_RUN, ControlInput, ControlOutput, Controller
from ..estimation.estimator import Estimator
from ..preview.friction import FrictionMap, FrictionPatch
from ..safety.gate import FAULTS, MODE_NAMES, SafetyGate
from ..timing import LockstepClock, Scheduler
from .trace import Trace

log = logging.getLogger("hil_runtime.runtime")

CONTROLLER_IDS = {"passive": 0, "nmpc": 1, "pre_nmpc": 2, "dt_nmpc": 3}
REQUIRED_INPUTS = ("WHEEL_SPEEDS_FRONT", "WHEEL_SPEEDS_REAR", "IMU_ACCEL", "IMU_RATES", "OPTICAL_SENSOR",
                   "DRIVER_DEMAND", "MOTOR_STATUS", "BRAKE_STATUS")


@dataclass
class RuntimeConfig:
    tick_s: float = 0.01
    control_period_ticks: int = 1
    lockstep: bool = True
    required_inputs: tuple[str, ...] = REQUIRED_INPUTS
    timeout_factor: float | None = None       # None: the DBC's TimeoutFactor per message
    recovery_frames: int = 2


@dataclass
class TickCounters:
    ticks: int = 0
    frames_rx: int = 0
    frames_tx: int = 0
    tx_errors: int = 0
    lockstep_gaps: int = 0
    solver_failures: int = 0
    mode_changes: list = field(default_factory=list)   # (t_s, mode name)


class RuntimeNode:
    def __init__(self, protocol: Protocol, bus: can.BusABC | None, estimator: Estimator, controller: Controller,
                 gate: SafetyGate, friction: FrictionMap | None = None, config: RuntimeConfig | None = None,
                 buslog: BusLog | None = None, recorder=None, gear_ratio: float = 1.0, clock=None):
        self.protocol = protocol
        self.bus = bus
        self.codec = Codec(protocol)
        self.config = cfg = config or RuntimeConfig()
        self.monitor = ReceiveMonitor(protocol, node="HIL_RUNTIME", timeout_factor=cfg.timeout_factor,
                                      recovery_frames=cfg.recovery_frames)
        self.estimator = estimator
        self.controller = controller
        self.gate = gate
        self.friction = friction
        self.buslog = buslog
        self.recorder = recorder
        self.gear_ratio = gear_ratio
        self.trace = Trace()
        self.counters = TickCounters()
        self.status_period_ticks = max(1, round(protocol["RUNTIME_STATUS"].cycle_time_s / cfg.tick_s))
        self._tx_periods = {name: max(1, round(protocol[name].cycle_time_s / cfg.tick_s))
                            for name in ("MOTOR_TORQUE_REQUEST", "BRAKE_PRESSURE_REQUEST")}
        self._pending: list[can.Message] = []
        self._own_ids = {m.frame_id for m in protocol.sent_by("HIL_RUNTIME")}
        self._last_tick: int | None = None
        self._rejected_before = 0
        self._frames_this_tick = 0
        self._last_out = ControlOutput(0.0, 0.0, SOLVER_NOT_RUN)
        self._last_gate = None
        self._mode = None
        self.overrun_count = 0
        self.overrun_streak = 0
        self.lockstep_fault = False
        self.solver_time_s = 0.0
        self.tick_exec: deque[float] = deque(maxlen=100_000)   # wall time per tick [s], bounded
        self.last_tx: dict[str, dict] = {}        # message -> values last sent (for the recorder)
        self.last_slack_s = float("nan")          # real time: the scheduler's slack of the last tick
        self._est = self._driver = None
        self._tick_frame = None
        self._inputs_valid = False
        self._w0 = 0.0
        # lockstep: a LockstepClock driven by SIM_TICK frames; real time: a RealtimeClock
        self.scheduler = self._make_scheduler(clock)

    # ---------------------------------------------------------------- lockstep entry
    def handle(self, msg: can.Message) -> int | None:
        """Feed one received frame (lockstep). Returns the tick index when a tick ran."""
        if msg.arbitration_id in self._own_ids:
            return None   # our own frames echoed back (udp_multicast loops them back)
        if msg.arbitration_id == self.protocol["SIM_TICK"].frame_id and not msg.is_error_frame and len(msg.data) == 8:
            _, values = self.codec.decode(msg)
            k = int(values["TickIndex"])
            if self._last_tick is not None and k != self._last_tick + 1:
                self.counters.lockstep_gaps += 1
                self.lockstep_fault = True
                log.error("lockstep: expected SIM_TICK %d, got %d", self._last_tick + 1, k)
            t = k * self.config.tick_s
            self._tick_frame = msg      # logged by the receive task after the frames it releases
            self.run_tick(k)
            self.send("RUNTIME_ACK", {"TickIndex": k, "AckStatus": self.gate.mode,
                                      "FramesReceived": min(self._frames_this_tick, 65535)}, t)
            self._frames_this_tick = 0
            return k
        self._pending.append(msg)
        return None

    # ---------------------------------------------------------------- real-time entry
    def drain(self, now_s: float, max_frames: int = 1000) -> None:
        """Receive everything waiting on the bus without blocking (real time)."""
        for _ in range(max_frames):
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            if msg.arbitration_id not in self._own_ids:
                self._receive_one(msg, now_s)

    # ---------------------------------------------------------------- pipeline
    def _receive_one(self, msg: can.Message, t: float) -> None:
        self._log_rx(msg, t)
        frame = self.monitor.process(msg, t)
        if frame is None:
            return
        self._frames_this_tick += 1
        self.counters.frames_rx += 1
        if frame.name == "V2X_FRICTION_PATCH" and self.friction is not None:
            v = frame.values
            patch = FrictionPatch(int(v["PatchId"]), v["StartDistance"], v["PatchLength"], v["Mu"])
            self.friction.apply_patch(patch)
            log.info("V2X friction patch %d: mu %.2f over [%.1f, %.1f) m", patch.patch_id, patch.mu,
                     patch.start_m, patch.start_m + patch.length_m)
            if self.recorder:
                self.recorder.text(t, "runtime/events", f"V2X patch {patch.patch_id}: mu {patch.mu:.2f} "
                                   f"from {patch.start_m:.1f} m for {patch.length_m:.1f} m", level="INFO")

    def run_tick(self, k: int) -> None:
        """Run tick k now (lockstep): the scheduler's tasks in their fixed order."""
        self.scheduler.run_tick(k)

    def _make_scheduler(self, clock) -> Scheduler:
        """The pipeline as scheduler tasks, in the order of DESIGN §3.2 (integer-multiple periods)."""
        cfg = self.config
        sched = Scheduler(clock or LockstepClock(cfg.tick_s))
        sched.add_task("receive", self._task_receive)
        sched.add_task("estimate", self._task_estimate)
        sched.add_task("control", self._task_control, period_ticks=cfg.control_period_ticks)
        sched.add_task("safety", self._task_safety)
        sched.add_task("transmit", self._task_transmit)
        sched.add_task("status", self._task_status, period_ticks=self.status_period_ticks)
        sched.add_task("record", self._task_record)
        return sched

    # -- the tasks ------------------------------------------------------------------------
    def _task_receive(self, k: int, t: float) -> None:
        self._w0 = time.perf_counter()
        if self.config.lockstep:
            for m in self._pending:
                self._receive_one(m, t)
            self._pending.clear()
            if self._tick_frame is not None:
                self._log_rx(self._tick_frame, t)
                self._tick_frame = None
        else:
            self.drain(t)
            stats = self.scheduler.stats
            self.overrun_count = stats.overruns
            self.overrun_streak = stats.consecutive_overruns
            self.last_slack_s = stats.slack_us.last * 1e-6 if stats.slack_us.count else float("nan")

    def _task_estimate(self, k: int, t: float) -> None:
        cfg = self.config
        mon = self.monitor
        mon.update(t)
        # after skipped ticks (real-time overruns) the estimator integrates over the real gap
        dt = cfg.tick_s * (k - self._last_tick) if self._last_tick is not None and k > self._last_tick else cfg.tick_s
        self._est, self._driver = self.estimator.update(t, dt, mon)
        self._inputs_valid = all(mon.health[n].valid for n in cfg.required_inputs if n in mon.health)

    def _task_control(self, k: int, t: float) -> None:
        w1 = time.perf_counter()
        driver = self._driver
        out = self.controller.step(ControlInput(t_s=t, estimate=self._est, driver=driver,
                                                driver_wheel_torque_Nm=driver.motor_torque_Nm * self.gear_ratio))
        self.solver_time_s = time.perf_counter() - w1
        if out.solver_status >= 2 and self._inputs_valid:   # not the "no valid inputs" pass-through
            self.counters.solver_failures += 1
        self._last_out = out

    def _task_safety(self, k: int, t: float) -> None:
        mon = self.monitor
        rejected = mon.rejected
        e2e_errors, self._rejected_before = rejected - self._rejected_before, rejected
        res = self.gate.apply(self._last_out, self._driver, inputs_valid=self._inputs_valid, e2e_errors=e2e_errors,
                              overrun_streak=self.overrun_streak, lockstep_fault=self.lockstep_fault)
        self.lockstep_fault = False
        self._last_gate = res
        if res.mode != self._mode:
            self._mode = res.mode
            self.counters.mode_changes.append((t, MODE_NAMES[res.mode]))
            active = [f for f, on in res.faults.items() if on]
            msg = f"mode {MODE_NAMES[res.mode]}" + (f" (faults: {', '.join(active)})" if active else "")
            log.info("t=%.2f s: %s", t, msg)
            if self.recorder:
                self.recorder.state(t, "runtime/mode", MODE_NAMES[res.mode])
                self.recorder.text(t, "runtime/events", msg, level="WARN" if active else "INFO")

    def _task_transmit(self, k: int, t: float) -> None:
        res = self._last_gate
        if k % self._tx_periods["MOTOR_TORQUE_REQUEST"] == 0:
            self.send("MOTOR_TORQUE_REQUEST", {"TorqueRequestActive": int(res.modified),
                                               "TorqueRequest": round(res.motor_torque_Nm, 1)}, t)
        if k % self._tx_periods["BRAKE_PRESSURE_REQUEST"] == 0:
            self.send("BRAKE_PRESSURE_REQUEST", {"PressureRequestActive": int(res.brake_pressure_bar > 0),
                                                 "PressureRequest": round(res.brake_pressure_bar, 2)}, t)

    def _task_status(self, k: int, t: float) -> None:
        self._send_status(t, self._last_out, self._last_gate)
        if self.buslog:
            self.buslog.flush()

    def _task_record(self, k: int, t: float) -> None:
        self.counters.ticks += 1
        self._last_tick = k
        self._record(k, t, self._est, self._driver, self._last_out, self._last_gate)
        self.tick_exec.append(time.perf_counter() - self._w0)

    def _send_status(self, t, out: ControlOutput, res) -> None:
        # wall-clock figures are not put on the bus in lockstep: they would break bit-identical runs
        solver_us = 0 if self.config.lockstep else min(65535, int(self.solver_time_s * 1e6))
        values = {"Mode": res.mode, "SolverTime": solver_us, "SolverStatus": out.solver_status,
                  "ControllerId": CONTROLLER_IDS.get(self.controller.name, 15),
                  "OverrunCount": min(self.overrun_count, 65535)}
        values.update({f: int(res.faults[f]) for f in FAULTS})
        self.send("RUNTIME_STATUS", values, t)

    def send(self, name: str, values: dict, t: float) -> None:
        msg = self.codec.encode(name, values, timestamp=t)
        self.last_tx[name] = values
        if self.bus is not None:
            try:
                self.bus.send(msg)
                self.counters.frames_tx += 1
            except can.CanError as exc:
                self.counters.tx_errors += 1
                log.warning("send %s failed: %s", name, exc)
        if self.buslog:
            self.buslog.write(msg, t, rx=False)

    def _log_rx(self, msg, t) -> None:
        if self.buslog:
            self.buslog.write(msg, t, rx=True)

    def _record(self, k, t, est, driver, out: ControlOutput, res) -> None:
        row = {"tick": k, "t_s": t, "speed_mps": est.speed_mps, "distance_m": est.distance_m}
        for i, w in enumerate(("FL", "FR", "RL", "RR")):
            row[f"slip_ratio_{w}"] = est.slip_ratio[i]
            row[f"wheel_speed_{w}_rad_s"] = est.wheel_speed_rad_s[i]
        row.update(yaw_rate_rad_s=est.yaw_rate_rad_s, sideslip_rad=est.sideslip_rad, ax_mps2=est.ax_mps2,
                   ay_mps2=est.ay_mps2, road_wheel_angle_rad=est.road_wheel_angle_rad,
                   motor_torque_actual_Nm=est.motor_torque_Nm, brake_pressure_actual_bar=est.brake_pressure_bar,
                   driver_torque_Nm=driver.motor_torque_Nm, driver_brake_pedal_pct=driver.brake_pedal_pct,
                   controller_torque_Nm=out.motor_torque_Nm if math.isfinite(out.motor_torque_Nm) else float("nan"),
                   controller_brake_bar=out.brake_pressure_bar if math.isfinite(out.brake_pressure_bar) else float("nan"),
                   torque_request_Nm=res.motor_torque_Nm, brake_request_bar=res.brake_pressure_bar,
                   mode=res.mode, solver_status=out.solver_status, inputs_valid=all(est.valid.values()),
                   mu_here=float(self.friction.mu_at(est.distance_m)[0]) if self.friction else float("nan"))
        for key, value in out.info.items():
            row[f"info_{key}"] = value
        self.trace.append(row)
        if self.recorder:
            self.recorder.runtime_tick(self, t, est, driver, out, res, row)

    # ---------------------------------------------------------------- summary
    def summary(self) -> dict:
        t = self.monitor.totals()
        return {"ticks": self.counters.ticks, "frames_rx": self.counters.frames_rx,
                "frames_tx": self.counters.frames_tx, "frames_rejected": self.monitor.rejected,
                "rx": t, "solver_failures": self.counters.solver_failures,
                "fallback_entries": self.gate.fallback_entries, "lockstep_gaps": self.counters.lockstep_gaps,
                "mode_changes": list(self.counters.mode_changes), "overruns": self.overrun_count,
                "invalid_transitions": {h.name: h.invalid_transitions for h in self.monitor.health.values()}}
