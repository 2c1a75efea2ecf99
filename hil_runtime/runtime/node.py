"""The runtime node: receive -> estimate -> control -> safety gate -> transmit -> status -> record.

The pipeline is a list of scheduler tasks at integer multiples of the base tick. Two ways to drive it:
- lockstep: ``handle(msg)`` for every received frame; frames are buffered until the
  simulator's tick frame for k (the map's ``lockstep.tick``) arrives, then processed at t_k, tick k
  runs, the requests go out and the acknowledgement of k (``lockstep.ack``) follows. Results
  depend only on the frames, never on wall time. A duplicated or
  stale tick frame is ignored and counted; a gap is a lockstep fault (DEGRADED);
- real time: ``node.scheduler.run(...)`` on a ``RealtimeClock``; the receive task drains the
  bus without blocking.
Nothing in the loop may crash it: every task runs guarded (an exception becomes a fault and an
event, the controller one a BACKUP), bus errors on receive or send set FaultBusError, and a
frame that could not be sent is counted and not logged as sent.
The node never imports the simulator: it only sees CAN frames.
"""
from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field

import can

from ..canio.codec import EncodeError
from ..canio.monitor import E2EWindow, ReceiveMonitor
from ..canio.resilient import bus_stats
from ..canio.secoc import KEY_ENV, KEY_FILE_ENV
from ..control.base import SOLVER_NOT_RUN, ControlInput, Controller, ControlOutput
from ..control.registry import CONTROLLER_IDS  # the status ControllerId of each controller
from ..estimation.estimate import DriverDemand, Estimate
from ..estimation.estimator import Estimator
from ..interface import Interface
from ..interface.catalogue import MONITORED
from ..interface.inputs import Inputs
from ..nodeio import NodeWiring
from ..preview.friction import FrictionMap, FrictionPatch
from ..safety.gate import FAULTS, MODE_INIT, MODE_NAMES, MODE_RANK, Health, SafetyConfig, SafetyGate
from ..timing import LockstepClock, Scheduler
from .record import RecorderTick, tick_record
from .trace import Trace

log = logging.getLogger("hil_runtime.runtime")

BUSLOG_FLUSH_S = 0.1          # the bus log is flushed this often (what a killed process can lose)
# outputs only a second (rear) motor's request uses
REAR_OUTPUTS = frozenset(("torque_request_rear", "torque_request_rear_active"))

# the pipeline's task order within one tick (DESIGN §3.2)
RUNTIME_TASK_ORDER = ("receive", "estimate", "control", "safety", "transmit", "status", "record")
# tasks whose failure leaves the controller without a trustworthy input or output this tick
_CONTROL_PATH_TASKS = ("receive", "estimate", "control")


@dataclass
class RuntimeConfig:
    tick_s: float = 0.01
    control_period_ticks: int = 1
    lockstep: bool = True
    required_inputs: tuple[str, ...] = MONITORED    # logical inputs the controller cannot run without
    monitored_inputs: tuple[str, ...] = MONITORED   # held or invalid ones make DEGRADED
    timeout_factor: float | None = None       # None: the interface map's timeout per message
    e2e: E2EWindow = field(default_factory=E2EWindow)
    e2e_messages: dict = field(default_factory=dict)   # message -> E2EWindow
    bus_error_hold_s: float = 0.1             # FaultBusError stays set this long after a bus error (one status cycle)
    vehicle_fallback_grace_s: float = 0.1     # ignore the vehicle's FallbackActive this long after start
    v2x_patch_expiry_s: float = SafetyConfig.v2x_patch_expiry_s   # [s], 0: never (SafetyConfig)
    v2x_missing_after_s: float = 1.0          # no V2X patch by then: say so (event, summary) [s]


@dataclass
class TickCounters:
    ticks: int = 0
    frames_rx: int = 0
    frames_tx: int = 0
    tx_errors: int = 0
    encode_errors: int = 0
    lockstep_gaps: int = 0
    duplicate_ticks: int = 0
    task_errors: int = 0
    solver_failures: int = 0
    v2x_patches: int = 0                                # authentic V2X patch frames received
    v2x_expired: int = 0                                # patches forgotten (not refreshed in time)
    mode_changes: list = field(default_factory=list)   # (t_s, mode name, reason), the first 1000
    mode_changes_total: int = 0                         # all of them
    events: list = field(default_factory=list)         # (t_s, level, text), the first 1000
    events_total: int = 0                               # all of them


@dataclass
class Pipeline:
    """The runtime's stages between receive and transmit: estimator, controller (wrapped by its faults), safety
    gate, and the friction map the V2X patches update; ``gear_ratio`` converts motor and wheel speeds."""
    estimator: Estimator
    controller: Controller
    gate: SafetyGate
    friction: FrictionMap | None = None
    gear_ratio: float = 1.0


class RuntimeNode:
    def __init__(self, iface: Interface, pipeline: Pipeline, config: RuntimeConfig | None = None,
                 wiring: NodeWiring | None = None, secoc_key: bytes | None = None):
        wiring = wiring or NodeWiring()
        self.iface = iface
        self.protocol = protocol = iface.protocol
        self.bus = wiring.bus
        self.codec = iface.codec(secoc_key)
        self.config = cfg = config or RuntimeConfig()
        self.monitor = ReceiveMonitor(protocol, iface.rx_rules("runtime"), timeout_factor=cfg.timeout_factor,
                                      window=cfg.e2e, windows=cfg.e2e_messages, secoc_key=secoc_key)
        self.inputs = Inputs(iface, self.monitor)
        self.estimator, self.controller, self.gate = pipeline.estimator, pipeline.controller, pipeline.gate
        self.friction, self.gear_ratio = pipeline.friction, pipeline.gear_ratio
        self.buslog, self.recorder = wiring.buslog, wiring.recorder
        self._index_interface(iface, cfg, secoc_key)
        self.trace = Trace()
        self.counters = TickCounters()
        self.status_period_ticks = max(1, round(BUSLOG_FLUSH_S / cfg.tick_s))
        self._reset_tick_state()
        self.health = Health()
        self.live = None                          # LiveCalibration (attach_calibration)
        # lockstep: a LockstepClock driven by SIM_TICK frames; real time: a RealtimeClock
        self.scheduler = self._make_scheduler(wiring.clock)

    def _index_interface(self, iface: Interface, cfg: RuntimeConfig, secoc_key: bytes | None) -> None:
        """What the hot path looks up once: required and watched messages, the output frames and their
        periods, the lockstep pair, the V2X message."""
        # logical inputs -> the messages whose health counts (an unmapped input is simply absent)
        self._required = tuple(dict.fromkeys(iface.inputs[n].message for n in cfg.required_inputs
                                             if n in iface.inputs))
        self._watched = tuple(dict.fromkeys(iface.inputs[n].message for n in cfg.monitored_inputs
                                            if n in iface.inputs))
        self._fallback_flags = tuple(n for n in ("motor_fallback", "brake_fallback", "motor_fallback_rear")
                                     if n in iface.inputs)
        self._v2x = iface.message_of("v2x_patch_id")
        # the map comes only over V2X (no a-priori map): a run where none arrives says so and why
        self.v2x_expected = self._v2x is not None and self.friction is not None and not self.friction.a_priori
        self.v2x_keyless = self._v2x is not None and secoc_key is None and \
            iface.messages[self._v2x].protection.kind == "secoc"
        self._v2x_said = False
        # per message: its counter and CRC signals (not payload, e.g. for the recorder)
        self.protection_signals = {n: m.protection.own_signals for n, m in iface.messages.items()}
        # output messages: (name, period in ticks, the logical outputs they carry)
        # (a one-motor vehicle does not send a message that carries only the rear motor's request)
        self._rear = self.gate.limits.rear_motor_torque_Nm is not None
        self._tx = [(m.name, max(1, round(m.cycle_s / cfg.tick_s)), tuple(b.logical for b in m.bindings))
                    for m in iface.messages.values() if m.role == "output"
                    and (self._rear or not set(b.logical for b in m.bindings) <= REAR_OUTPUTS)]
        self._sat = {n: iface.limits(n) for n in ("solver_time", "overrun_count", "controller_id")
                     if n in iface.outputs}
        if cfg.lockstep and iface.tick is None:
            raise ValueError(f"{iface.source}: no lockstep: section (tick and ack messages); "
                             "lockstep runs need one, real-time runs do not")
        # the tick frame's tick_index binding, looked up once (every tick frame needs it)
        self._tick_index = next((b for b in iface.tick.bindings if b.logical == "tick_index"), None) \
            if iface.tick else None
        self._sim_tick_id = iface.tick.frame_id if iface.tick else None
        self._tick_length = iface.tick.spec.length if iface.tick else None
        self._own_ids = {m.frame_id for m in iface.sent_by_runtime()}

    def _reset_tick_state(self) -> None:
        """The state carried from tick to tick: the last tick, outputs, mode and errors, the timing figures."""
        self._pending: list[can.Message] = []
        self._last_tick: int | None = None
        self._frames_this_tick = 0
        self._last_out = ControlOutput(0.0, 0.0, SOLVER_NOT_RUN)
        self._last_gate = None
        self._mode = None
        self._controller_error: str | None = None
        self._last_event, self._event_repeats = "", 0
        self._task_error: str | None = None
        self._reset_controller = False
        self._bus_errors_seen = 0
        self._bus_error_until = -math.inf
        self._error_frames_seen = 0
        self.overrun_count = 0
        self.overrun_streak = 0
        self.lockstep_fault = False
        self.solver_time_s = 0.0
        self.tick_exec: deque[float] = deque(maxlen=1_000)   # wall time per tick [s], the last 1000
        self.last_tx: dict[str, dict] = {}        # message -> values last sent (for the recorder)
        self.last_slack_s = float("nan")          # real time: the scheduler's slack of the last tick
        self._est, self._driver = Estimate(), DriverDemand()
        self._tick_frame = None
        self._w0 = 0.0

    def attach_calibration(self, live, ignore_ids=()) -> None:
        """Live calibration (``runtime.calibration.LiveCalibration``); ``ignore_ids``: frames not
        for the pipeline (the XCP server's, which it receives on a bus of its own)."""
        self.live = live
        self._own_ids = self._own_ids | set(ignore_ids)

    # ---------------------------------------------------------------- lockstep entry
    def handle(self, msg: can.Message) -> int | None:
        """Feed one received frame (lockstep). Returns the tick index when a tick ran."""
        if msg.arbitration_id in self._own_ids:
            return None   # our own frames echoed back (udp_multicast loops them back)
        if msg.arbitration_id == self._sim_tick_id and not msg.is_error_frame and len(msg.data) == self._tick_length:
            b = self._tick_index
            k = int(round(b.to_runtime(self.codec.decode(msg)[1][b.signal])))
            last = self._last_tick
            if last is not None and k <= last:
                self.counters.duplicate_ticks += 1          # duplicated or stale: ignored
                self._event(last * self.config.tick_s, "WARN",
                            f"lockstep: SIM_TICK {k} again after tick {last}: ignored")
                return None
            if last is not None and k != last + 1:
                self.counters.lockstep_gaps += 1
                self.lockstep_fault = True
                self._event(k * self.config.tick_s, "ERROR", f"lockstep: expected SIM_TICK {last + 1}, got {k}")
            t = k * self.config.tick_s
            self._tick_frame = msg      # logged by the receive task after the frames it releases
            self.run_tick(k)
            self.send_ack(k, t)
            self._frames_this_tick = 0
            return k
        self._pending.append(msg)
        return None

    # ---------------------------------------------------------------- real-time entry
    def drain(self, now_s: float, max_frames: int = 1000) -> None:
        """Receive everything waiting on the bus without blocking (real time)."""
        for _ in range(max_frames):
            try:
                msg = self.bus.recv(0.0)
            except (can.CanError, OSError) as exc:     # a plain python-can bus (ResilientBus absorbs these)
                self._bus_error(now_s, f"receive failed: {exc}")
                break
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
        if frame.name == self._v2x and self.friction is not None:
            inp = self.inputs.value
            patch = FrictionPatch(int(round(inp("v2x_patch_id"))), inp("v2x_start"), inp("v2x_length"), inp("v2x_mu"))
            self.counters.v2x_patches += 1
            old = self.friction.patch(patch.patch_id)
            self.friction.apply_patch(patch, t)
            if patch.length_m <= 0.0:
                if old is not None:
                    self._event(t, "INFO", f"V2X patch {patch.patch_id} removed")
            elif old is None or (old.start_m, old.mu) != (patch.start_m, patch.mu):   # re-sent or longer: no event
                self._event(t, "INFO", f"V2X patch {patch.patch_id}: mu {patch.mu:.2f} from {patch.start_m:.1f} m "
                                       f"for {patch.length_m:.1f} m")

    def run_tick(self, k: int) -> None:
        """Run tick k now (lockstep): the scheduler's tasks in their fixed order."""
        self.scheduler.run_tick(k)

    def _make_scheduler(self, clock) -> Scheduler:
        """The pipeline as scheduler tasks, in the order of DESIGN §3.2 (integer-multiple periods)."""
        cfg = self.config
        sched = Scheduler(clock or LockstepClock(cfg.tick_s), on_error=self._on_task_error)
        sched.add_task("receive", self._task_receive)
        sched.add_task("estimate", self._task_estimate)
        sched.add_task("control", self._task_control, period_ticks=cfg.control_period_ticks)
        sched.add_task("safety", self._task_safety)
        sched.add_task("transmit", self._task_transmit)
        sched.add_task("status", self._task_status, period_ticks=self.status_period_ticks)
        sched.add_task("record", self._task_record)
        sched.set_order(RUNTIME_TASK_ORDER)
        return sched

    def _on_task_error(self, task: str, k: int, exc: Exception) -> None:
        self.counters.task_errors += 1
        text = f"task {task} failed at tick {k}: {type(exc).__name__}: {exc}"
        log.error("%s", text, exc_info=log.isEnabledFor(logging.DEBUG))
        self._event(k * self.config.tick_s, "ERROR", text)
        if task in _CONTROL_PATH_TASKS:
            self._task_error = text
            self._reset_controller = True

    # -- the tasks ------------------------------------------------------------------------
    def _task_receive(self, k: int, t: float) -> None:
        self._w0 = time.perf_counter()
        self._task_error = None
        if self.live is not None:
            self.live.at_tick(k, t, self._event)        # staged calibration: taken at the tick boundary
        if self.config.lockstep:
            pending, self._pending = self._pending, []
            for m in pending:
                self._receive_one(m, t)
            if self._tick_frame is not None:
                self._log_rx(self._tick_frame, t)
                self._tick_frame = None
        else:
            self.drain(t)
            stats = self.scheduler.stats
            self.overrun_count = stats.overruns
            self.overrun_streak = stats.consecutive_overruns
            self.last_slack_s = stats.slack_us.last * 1e-6 if stats.slack_us.count else float("nan")
        bus = bus_stats(self.bus)
        if bus.failures != self._bus_errors_seen:
            self._bus_errors_seen = bus.failures
            self._bus_error(t, f"bus: {bus.last_error}")
        if self.monitor.error_frames != self._error_frames_seen:
            self._error_frames_seen = self.monitor.error_frames
            self._bus_error(t, None)
        if self.friction is not None and self.config.v2x_patch_expiry_s > 0:
            for i in self.friction.expire(t, self.config.v2x_patch_expiry_s):
                self.counters.v2x_expired += 1
                self._event(t, "WARN", f"V2X patch {i} expired: not received for {self.config.v2x_patch_expiry_s:g} s")

    def _task_estimate(self, k: int, t: float) -> None:
        cfg = self.config
        mon = self.monitor
        mon.update(t)
        # after skipped ticks (real-time overruns) the estimator integrates over the real gap
        dt = cfg.tick_s * (k - self._last_tick) if self._last_tick is not None and k > self._last_tick else cfg.tick_s
        self._est, self._driver = self.estimator.update(t, dt, self.inputs)
        self.health = self._health(t)

    def _health(self, t: float) -> Health:
        mon, cfg, inp = self.monitor.health, self.config, self.inputs
        req = [mon[n] for n in self._required]
        watched = [mon[n] for n in self._watched]
        est = self._est
        vehicle_fallback = False
        if self.gate.mode != MODE_INIT and t >= cfg.vehicle_fallback_grace_s:
            vehicle_fallback = any(inp.health(n).valid and inp.value(n) >= 1 for n in self._fallback_flags)
        return Health(
            inputs_valid=all(h.valid for h in req),
            inputs_fresh=all(h.valid and not h.held(t) for h in watched),
            speed_known=est.is_valid("speed_mps"), position_known=est.is_valid("distance_m"),
            rx_timeout=any(not h.valid for h in req),
            e2e_error=any(h.errors_in_window > 0 for h in req),
            bus_error=t <= self._bus_error_until, overrun_streak=self.overrun_streak,
            lockstep_fault=self.lockstep_fault, vehicle_fallback=vehicle_fallback)

    def _task_control(self, k: int, t: float) -> None:
        w1 = time.perf_counter()
        if self._reset_controller and self._task_error is None:
            self._reset_controller = False
            self.controller.reset()             # cold start after an exception in the control path
        self._controller_error = None
        try:
            last = self._last_gate
            sent = last.motor_torque_Nm if last is not None else None
            sent_rear = last.motor_torque_rear_Nm if last is not None and self._rear else None
            out = self.controller.step(ControlInput(t_s=t, estimate=self._est, driver=self._driver,
                                                    last_request_Nm=sent, last_request_rear_Nm=sent_rear))
        except Exception as exc:  # noqa: BLE001 - the controller must not take the loop down
            out = None
            self._controller_error = f"{type(exc).__name__}: {exc}"
            self._reset_controller = True
            self._event(t, "ERROR", f"controller {self.controller.name} raised: {self._controller_error}")
        self.solver_time_s = time.perf_counter() - w1
        if out is not None and out.solver_status >= 2 and self.health.inputs_valid:
            self.counters.solver_failures += 1
        self._last_out = out

    def _task_safety(self, k: int, t: float) -> None:
        h = self.health
        h.controller_error = self._controller_error or self._task_error
        h.lockstep_fault = self.lockstep_fault
        res = self.gate.apply(self._last_out, self._est, self._driver, h)
        self.lockstep_fault = False
        self._last_gate = res
        if res.mode != self._mode:
            first = self._mode is None
            self._mode = res.mode
            self.counters.mode_changes_total += 1
            if len(self.counters.mode_changes) < 1000:       # bounded: a flapping input over hours
                self.counters.mode_changes.append((t, MODE_NAMES[res.mode], res.reason))
            msg = f"mode {MODE_NAMES[res.mode]}" + (f" ({res.reason})" if res.reason else "")
            level = "INFO" if first or MODE_RANK[res.mode] == 0 or res.mode == MODE_INIT else "WARN"
            self._event(t, level, msg)
            if self.recorder:
                self.recorder.state(t, "runtime/mode", MODE_NAMES[res.mode])

    def _task_transmit(self, k: int, t: float) -> None:
        """Every output message due at tick k, from the logical outputs it carries."""
        values = None
        for name, period, _ in self._tx:
            if k % period == 0:
                if values is None:
                    values = self._outputs(self._last_out, self._last_gate)
                self.send(name, self.iface.encode_values(name, values), t)
        if self.live is not None:
            self.live.after_transmit(k, self._est, self._driver, self._last_out, self._last_gate)

    def _task_status(self, k: int, t: float) -> None:
        if self.buslog:
            self.buslog.flush()
        if not self._v2x_said and t >= self.config.v2x_missing_after_s:
            self._v2x_said = True                # asked once: a map that arrives later needs no event
            missing = self.v2x_missing()
            if missing is not None:
                self._event(t, "WARN", missing)

    def v2x_missing(self) -> str | None:
        """Why no V2X friction map arrived and what the controller does without one; None if one did
        (or the run does not expect one: an a-priori map, or no V2X message in the interface)."""
        if not self.v2x_expected or self.counters.v2x_patches:
            return None
        why = (f"no key is set (${KEY_ENV} or ${KEY_FILE_ENV}), so every SecOC-authenticated patch is refused; "
               "give `hil sim` and `hil run` the same key (`hil key new FILE` writes one)") if self.v2x_keyless \
            else "no authentic patch came (the simulator's V2X gateway off, another key, or no gateway on this bus)"
        return (f"no V2X friction map arrived: {why}. The controller sees the nominal mu 1.0 everywhere: "
                "no friction preview (pre_nmpc cannot pre-empt a low-mu patch) and no map for the backup's cap")

    def _task_record(self, k: int, t: float) -> None:
        self.counters.ticks += 1
        self._last_tick = k
        self._record(k, t, self._est, self._driver, self._last_out, self._last_gate)
        self.tick_exec.append(time.perf_counter() - self._w0)
        if self.live is not None:
            self.live.end_of_tick()      # the DAQ thread sends while this thread waits for the next tick

    def _outputs(self, out: ControlOutput | None, res) -> dict:
        """The logical outputs of this tick (runtime units); counts saturate at their signal's maximum."""
        # wall-clock figures are not put on the bus in lockstep: they would break bit-identical runs
        sat = self._sat
        solver_us = 0 if self.config.lockstep or "solver_time" not in sat else \
            min(sat["solver_time"][1], int(self.solver_time_s * 1e6))
        values = {"torque_request": res.motor_torque_Nm, "torque_request_active": int(res.modified),
                  "brake_request": res.brake_pressure_bar, "brake_request_active": int(res.brake_pressure_bar > 0),
                  "mode": res.mode, "solver_time": solver_us,
                  "solver_status": out.solver_status if out is not None else SOLVER_NOT_RUN,
                  "controller_id": CONTROLLER_IDS.get(self.controller.name, 15),
                  "overrun_count": min(self.overrun_count, sat.get("overrun_count", (0, 4095))[1])}
        values.update({f"fault_{f}": int(res.faults[f]) for f in FAULTS})
        if self._rear:
            values.update(torque_request_rear=res.motor_torque_rear_Nm, torque_request_rear_active=int(res.modified))
        return values

    def send_ack(self, k: int, t: float) -> bool:
        """The lockstep acknowledgement of tick k (``k = READY_TICK``: up and waiting)."""
        lim = self.iface.limits("frames_received")[1]
        values = {"tick_index": k, "ack_status": self.gate.mode, "frames_received": min(self._frames_this_tick, lim)}
        return self.send(self.iface.ack.name, self.iface.encode_values(self.iface.ack.name, values), t)

    def send(self, name: str, values: dict, t: float) -> bool:
        """Encode and send; False (counted, not logged as sent, FaultBusError) when it failed."""
        try:
            msg = self.codec.encode(name, values, timestamp=t)
        except EncodeError as exc:          # never sends an out-of-range or non-finite value
            self.counters.encode_errors += 1
            self._event(t, "ERROR", f"not sent: {exc}")
            return False
        self.last_tx[name] = values
        if self.bus is not None:
            try:
                self.bus.send(msg)
            except (can.CanError, OSError) as exc:
                self.counters.tx_errors += 1
                self._bus_error(t, f"send {name} failed: {exc}")
                return False
            self.counters.frames_tx += 1
        if self.buslog:
            self.buslog.write(msg, t, rx=False)
        return True

    def _bus_error(self, t: float, text: str | None) -> None:
        if t > self._bus_error_until and text:
            self._event(t, "WARN", text)
        self._bus_error_until = t + self.config.bus_error_hold_s

    def _event(self, t: float, level: str, text: str) -> None:
        if text == self._last_event:          # the same event tick after tick: once, until something changes
            self._event_repeats += 1
            return
        if self._event_repeats:
            n, self._event_repeats = self._event_repeats, 0
            self._event(t, "INFO", f"(the event before repeated {n} more times)")
        self._last_event = text
        (log.info if level == "INFO" else log.warning)("t=%.2f s: %s", t, text)
        self.counters.events_total += 1
        if len(self.counters.events) < 1000:
            self.counters.events.append((round(t, 6), level, text))
        if self.recorder:
            self.recorder.text(t, "runtime/events", text, level=level)

    def _log_rx(self, msg, t) -> None:
        if self.buslog:
            self.buslog.write(msg, t, rx=True)

    def _record(self, k, t, est, driver, out: ControlOutput | None, res) -> None:
        mu_here = self.friction.mu_at1(est.distance_m) if self.friction else float("nan")
        row = tick_record(k, t, est, driver, out, res, self.health.inputs_fresh, mu_here, rear=self._rear)
        self.trace.append(row)
        if self.recorder:   # what the recorder shows: values and read-only references, nothing of the node
            out = out or self._empty_out
            mon, te = self.monitor, self.tick_exec
            self.recorder.runtime_tick(RecorderTick(
                t, row, est.valid, res.faults, out.info, out.prediction, driver.motor_torque_Nm,
                self.solver_time_s, self.last_slack_s, te[-1] if te else None, self.overrun_count,
                mon.all_valid, mon.rejected, mon.totals(), mon.health, self.last_tx, self.friction))

    _empty_out = ControlOutput(float("nan"), float("nan"), SOLVER_NOT_RUN)

    # ---------------------------------------------------------------- summary
    def summary(self, list_max: int | None = None) -> dict:
        """The node's counters and lists; ``list_max``: keep only the first that many mode changes and events
        (the live summary, built in the loop twice a second: the full lists, up to 1000 each, at the exit)."""
        t = self.monitor.totals()
        c = self.counters
        paths = self.protocol.paths
        return {"interface_map": self.iface.source, "dbc": paths[0] if len(paths) == 1 else list(paths),
                "ticks": c.ticks, "frames_rx": c.frames_rx, "frames_tx": c.frames_tx,
                "frames_rejected": self.monitor.rejected, "tx_errors": c.tx_errors,
                "encode_errors": c.encode_errors, "task_errors": c.task_errors,
                "rx": t, "solver_failures": c.solver_failures,
                "fallback_entries": self.gate.fallback_entries, "lockstep_gaps": c.lockstep_gaps,
                "duplicate_ticks": c.duplicate_ticks, "mode_changes": c.mode_changes[:list_max],
                "mode_changes_total": c.mode_changes_total,
                "ticks_in_mode": dict(self.gate.ticks_in), "deepest_mode": MODE_NAMES[self.gate.deepest],
                "fault_ticks": dict(self.gate.fault_counts), "overruns": self.overrun_count,
                "bus_failures": (bus := bus_stats(self.bus)).failures, "bus_reopens": bus.reopens,
                "events": c.events[:list_max], "events_total": c.events_total,
                "v2x": {"patches_rx": c.v2x_patches, "expired": c.v2x_expired,
                        "known": len(self.friction.patches) if self.friction is not None else 0,
                        **({"missing": missing} if (missing := self.v2x_missing()) else {})},
                **({"calibration": self.live.summary()} if self.live is not None else {}),
                **({"solver": solver.describe()} if (solver := getattr(self.controller, "solver", None)) is not None
                   and hasattr(solver, "describe") else {}),
                "invalid_transitions": {h.name: h.invalid_transitions for h in self.monitor.health.values()}}
