"""The simulated vehicle ECU: a CAN node that only talks through the frames of an interface map.

It speaks the vehicle's side of the map: it sends the runtime's inputs and receives its outputs.
Each base tick k (t_k = k * tick):
1. the driver model acts on the true state at t_k;
2. the input frames due at t_k (their cycle times) are sent, then, in lockstep, the tick frame k;
3. lockstep: it reads frames until the acknowledgement of k arrives (a lost or late one is
   reported with its tick index); real time: it takes whatever requests have arrived;
4. the motor follows the torque request and the brakes the pressure request; when a request
   frame is missing or invalid longer than its timeout the ECU follows the driver's
   demand instead (as a vehicle gateway would), says so and counts it; a dual-motor (awd) car's
   rear motor does the same with ``torque_request_rear`` and the driver's rear demand (key "torque_rear");
5. the plant integrates to t_{k+1}. In real time a tick the scheduler skipped (overrun) is still
   integrated, with the requests held, before the next one: simulated time equals wall time.
It also plays the V2X gateway (``v2x_gateway``: the road's map as patches, with rate, latency,
loss and map errors) and sends the scenario's scripted patches at their times. Sensor frames
of a group with a dropout this tick are not sent (``sensors``).
A send that fails (interface down) is counted and not logged as sent; the node keeps ticking.
"""
from __future__ import annotations

import bisect
import logging
import math
import time
from dataclasses import dataclass, field

import can
import numpy as np

from hil_runtime.canio.monitor import E2EWindow, ReceiveMonitor
from hil_runtime.canio.resilient import bus_stats
from hil_runtime.faults.inject import FaultyBus
from hil_runtime.nodeio import READY_TICK, NodeWiring
from hil_runtime.nodeio.trace import Trace
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.scenario_parts import SimPlan

from .driver import Driver, DriverObservation
from .plant.vehicle_plant import VehiclePlant
from .sensors import GROUP_OF, SENSOR_INPUTS, Sensors

log = logging.getLogger("sim_ecu")
RT_DRAIN_MAX_FRAMES = 1000     # real time: frames read per tick at most (as the runtime's drain)
V2X_INPUTS = ("v2x_patch_id", "v2x_start", "v2x_length", "v2x_mu")
# truth trace columns per wheel (FL, FR, RL, RR), in the order _record writes them
_WHEEL_COLUMNS = tuple((f"wheel_speed_{w}_rad_s", f"slip_ratio_{w}", f"slip_angle_{w}_rad", f"mu_{w}",
                        f"wheel_load_{w}_N") for w in ("FL", "FR", "RL", "RR"))


@dataclass
class SimCounters:
    ticks: int = 0
    frames_tx: int = 0
    tx_errors: int = 0
    missed_ticks: int = 0                              # real time: ticks integrated without running
    dropouts: int = 0                                  # sensor frames not sent (sensor dropouts)
    lost_acks: list = field(default_factory=list)      # tick indices without an acknowledgement
    late_acks: list = field(default_factory=list)      # (expected tick, received tick)
    fallback_entries: dict = field(default_factory=lambda: {"torque": 0, "brake": 0})
    fallback_ticks: dict = field(default_factory=lambda: {"torque": 0, "brake": 0})


def constant_mu(segments) -> float | None:
    """The one mu [-] of a base friction map made of ``segments`` ([(start_m, mu), ...]; none: FrictionMap's
    default 1.0) when it is the same on every segment, else None."""
    mus = {float(mu) for _, mu in segments} if segments else {1.0}
    return mus.pop() if len(mus) == 1 else None


class WheelFriction:
    """Road mu per wheel: each wheel centre projected onto the path, then mu(s) from the map.

    ``constant_mu``: the map's one mu (see ``constant_mu``) when it has the same mu everywhere; while the
    map is unpatched (its ``version`` unchanged) every wheel gets it without projecting (mu(s) is that
    value for every s, NaN included).

    A wheel is projected again only once it may have reached an edge of the map: after a projection at
    s with lateral offset d, the projection moves at most |dp| / (1 - kappa_max |d|) along the path for
    a displacement dp, so while the wheel stays within (distance from s to the nearest edge) x
    (1 - kappa_max |d|) of where it was projected (less 10 % and 1 um), mu(s) is unchanged: the same mu
    as projecting (only off-path wheels, kappa_max |d| >= 0.5, are projected every call)."""

    def __init__(self, friction: FrictionMap, path, constant_mu: float | None = None):
        self.friction = friction
        self.path = path
        self._hints = [None] * 4
        self._constant = constant_mu
        self._version = friction.version
        self._kappa_max = float(np.max(np.abs(path.curvature_1pm))) if len(path.curvature_1pm) else 0.0
        self._edges_version = None
        self._edges: list[float] = []
        self._held = [None] * 4         # per wheel: (x, y, squared radius it may move within [m^2], mu)

    def _room_m(self, s: float, lateral_m: float) -> float:
        """How far [m] the wheel may move from where it projected to s before mu(s) can change."""
        kd = self._kappa_max * abs(lateral_m)
        if not kd < 0.5:
            return 0.0
        edges = self._edges
        i = bisect.bisect_left(edges, s)
        near = min((abs(edges[j] - s) for j in (i - 1, i) if 0 <= j < len(edges)), default=math.inf)
        return max(0.0, 0.9 * near * (1.0 - kd) - 1e-6)       # margins for the projection's rounding

    def __call__(self, wheel_xy: np.ndarray) -> np.ndarray:
        """(4,) mu of the wheels at ``wheel_xy`` (4, 2) [m]; each projection starts from the wheel's last one."""
        fm = self.friction
        if self._constant is not None and fm.version == self._version:
            return np.full(4, self._constant)
        if self._edges_version != fm.version:
            self._edges = fm.pieces()[0].tolist()
            self._edges_version = fm.version
            self._held = [None] * 4
        hints, held, project, mu_at1 = self._hints, self._held, self.path.project, fm.mu_at1
        mu = []
        for i, (x, y) in enumerate(wheel_xy.tolist()):
            h = held[i]
            if h is not None and (x - h[0]) ** 2 + (y - h[1]) ** 2 < h[2]:
                mu.append(h[3])
                continue
            s, lateral, _ = project(x, y, s_hint=hints[i])
            hints[i] = s
            m = mu_at1(s)
            room = self._room_m(s, lateral)
            held[i] = (x, y, room * room, m) if room > 0.0 else None
            mu.append(m)
        return np.array(mu)


@dataclass
class SimParts:
    """The simulated vehicle's models: driver, plant, sensors and the V2X gateway (None: no broadcast)."""
    driver: Driver
    plant: VehiclePlant
    sensors: Sensors
    gateway: object = None                  # sim_ecu.v2x_gateway.V2XGateway or None


class SimEcu:
    def __init__(self, plan: SimPlan, parts: SimParts, wiring: NodeWiring, secoc_key: bytes | None = None):
        self.iface = iface = plan.interface
        self.protocol = iface.protocol
        self.bus = bus = wiring.bus
        self.codec = iface.codec(secoc_key)     # the V2X gateway's patches are SecOC-authenticated
        self.scenario = scenario = plan.scenario
        self.vehicle = plan.plant_vehicle
        self.track = plan.track
        self.driver, self.plant, self.sensors, self.gateway = parts.driver, parts.plant, parts.sensors, parts.gateway
        self.lockstep = lockstep = wiring.lockstep
        self.buslog = wiring.buslog
        self.recorder = wiring.recorder
        self.tick_s = scenario.tick_s
        # the vehicle follows a request from its first good frame on (a gateway, not a safety ECU)
        self.monitor = ReceiveMonitor(self.protocol, iface.rx_rules("vehicle"),
                                      window=E2EWindow(min_ok_init=1, min_ok_invalid=1))
        if lockstep and iface.tick is None:
            raise ValueError(f"{iface.source}: no lockstep: section (tick and ack messages); "
                             "lockstep runs need one, real-time runs do not")
        inputs = [m for m in iface.messages.values() if m.role == "input"]
        # cyclic input frames: (name, period in ticks, sensor group or None, the logical inputs they carry)
        self._cyclic = [(m.name, max(1, round(m.cycle_s / self.tick_s)),
                         next((GROUP_OF[b.logical] for b in m.bindings if b.logical in GROUP_OF), None),
                         tuple((b.logical, self._input_reader(b.logical)) for b in m.bindings))
                        for m in inputs if m.cycle_s]
        self._v2x = next((m.name for m in inputs if not m.cycle_s and any(b.logical in V2X_INPUTS
                                                                           for b in m.bindings)), None)
        self.counters = SimCounters()
        self.trace = Trace()
        self._own_ids = {m.frame_id for m in iface.sent_by_vehicle()}
        self._patches = sorted(scenario.v2x_patches, key=lambda p: p.t_s)
        self._fallback = {"torque": False, "brake": False}
        self.awd = self.vehicle.drivetrain == "awd"
        if self.awd:                         # the rear motor's own request, fallback and counters
            self._fallback["torque_rear"] = False
            self.counters.fallback_entries["torque_rear"] = self.counters.fallback_ticks["torque_rear"] = 0
        self._cmd = None
        self._applied = (0.0, 0.0, 0.0)      # (torque Nm, brake bar, road-wheel angle rad[, awd: rear torque Nm])
        self._last_k: int | None = None
        self._on_tick = bus.on_tick if isinstance(bus, FaultyBus) else None  # the fault bus wants the tick time
        self.ack_timeout_s = scenario.lockstep_ack_timeout_s

    # ------------------------------------------------------------------ one tick
    def begin_tick(self, k: int) -> None:
        """Driver, sensor frames due at t_k, V2X patches, and (lockstep) SIM_TICK(k)."""
        t = k * self.tick_s
        if self._last_k is not None and k > self._last_k + 1:
            missed = k - self._last_k - 1        # real time: ticks the scheduler skipped still pass
            self.counters.missed_ticks += missed
            for _ in range(missed):
                self.plant.advance(self.tick_s, *self._applied)
        self._last_k = k
        if self._on_tick is not None:         # injected traffic and released delayed frames
            for m in self._on_tick(t) or ():
                self._log(m, t, rx=False)
        truth = self.plant.truth
        obs = DriverObservation(truth.x_m, truth.y_m, truth.yaw_rad, truth.speed_mps, truth.yaw_rate_rad_s)
        self._cmd = cmd = self.driver.step(t, self.tick_s, obs)
        sensors = self.sensors
        sensors.observe(truth)
        for name, period, group, logicals in self._cyclic:
            if k % period == 0:
                if group is not None and sensors.dropped(group):
                    self.counters.dropouts += 1
                    continue
                values = {n: read(truth, cmd) for n, read in logicals}
                self.send(name, self.iface.encode_values(name, values, saturate=True), t)
        if self.gateway is not None and self._v2x is not None:
            for values in self.gateway.due(k, cmd.s_m):
                self.send(self._v2x, self.iface.encode_values(self._v2x, values, saturate=True), t)
        while self._patches and self._patches[0].t_s <= t + 1e-9:
            p = self._patches.pop(0)
            if self._v2x is not None:
                values = {"v2x_patch_id": p.patch_id, "v2x_start": p.start_m, "v2x_length": p.length_m, "v2x_mu": p.mu}
                self.send(self._v2x, self.iface.encode_values(self._v2x, values), t)
        if self.lockstep:
            tick = self.iface.tick.name
            self.send(tick, self.iface.encode_values(tick, {"tick_index": k, "sim_time": round(t, 6)},
                                                     saturate=True), t)

    def _input_reader(self, name: str):
        """One logical input as the vehicle measures it (runtime units): a function (truth, driver command) -> value.
        A name the vehicle cannot send raises KeyError when it is read."""
        if name in SENSOR_INPUTS:
            sensor = self.sensors.reader(name)
            return lambda truth, cmd: sensor(truth)
        readers = {
            "driver_torque": lambda truth, cmd: cmd.motor_torque_Nm,
            "brake_pedal": lambda truth, cmd: cmd.brake_pedal_pct,
            "steering_wheel_angle": lambda truth, cmd: cmd.steering_wheel_angle_deg,
            "motor_torque": lambda truth, cmd: truth.motor_torque_Nm,
            "motor_speed": lambda truth, cmd: truth.motor_speed_rpm,
            "brake_pressure": lambda truth, cmd: truth.brake_pressure_bar,
            "motor_fallback": lambda truth, cmd: int(self._fallback["torque"]),
            "brake_fallback": lambda truth, cmd: int(self._fallback["brake"]),
            "driver_torque_rear": lambda truth, cmd: cmd.motor_torque_rear_Nm,
            "motor_torque_rear": lambda truth, cmd: truth.motor_torque_rear_Nm,
            "motor_speed_rear": lambda truth, cmd: truth.motor_speed_rear_rpm,
            "motor_fallback_rear": lambda truth, cmd: int(self._fallback.get("torque_rear", False)),
        }
        if name in readers:
            return readers[name]

        def unknown(truth, cmd):
            raise KeyError(f"{self.iface.source}: the simulated vehicle cannot send {name} cyclically")
        return unknown

    def end_tick(self, k: int, frames: list[can.Message] | None = None) -> None:
        """Collect the runtime's requests for tick k (lockstep: until RUNTIME_ACK(k)), apply, integrate."""
        t = k * self.tick_s
        if frames is not None:
            keep = self.bus.keep_received if isinstance(self.bus, FaultyBus) else None
            for m in frames:
                if keep is None or keep(m):
                    self._receive(m, t, k)
        elif self.lockstep:
            self._await_ack(k, t)
        else:
            for _ in range(RT_DRAIN_MAX_FRAMES):          # bounded: a busy bus cannot hold the tick here
                if (m := self.bus.recv(0.0)) is None:
                    break
                self._receive(m, t, k)
        self.monitor.update(t)
        cmd = self._cmd
        torque = self._choose("torque", "torque_request", cmd.motor_torque_Nm, t)
        driver_brake = cmd.brake_pedal_pct * self.vehicle.brakes.max_pressure_bar / 100.0
        brake = self._choose("brake", "brake_request", driver_brake, t)
        self._applied = (torque, brake, cmd.road_wheel_angle_rad)
        if self.awd:
            rear = self._choose("torque_rear", "torque_request_rear", cmd.motor_torque_rear_Nm, t)
            self._applied += (rear,)
        self._record(k, t, cmd, self._applied)
        self.plant.advance(self.tick_s, *self._applied)
        self.counters.ticks += 1

    def finish(self, n_ticks: int) -> None:
        """Real time: integrate the ticks up to ``n_ticks`` that the scheduler skipped at the end."""
        if self._last_k is not None and self._last_k + 1 < n_ticks:
            missed = n_ticks - self._last_k - 1
            self.counters.missed_ticks += missed
            for _ in range(missed):
                self.plant.advance(self.tick_s, *self._applied)
            self._last_k = n_ticks - 1

    def _await_ack(self, k: int, t: float) -> None:
        ack = self.iface.ack
        ack_id = ack.frame_id
        index = next(b for b in ack.bindings if b.logical == "tick_index")
        deadline = time.monotonic() + self.ack_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.counters.lost_acks.append(k)
                if self.recorder:
                    self.recorder.text(t, "truth/log", f"no RUNTIME_ACK for tick {k}", level="ERROR")
                log.error("lockstep: no RUNTIME_ACK for tick %d within %.1f s; continuing without the "
                          "runtime's requests for this tick", k, self.ack_timeout_s)
                return
            m = self.bus.recv(remaining)
            if m is None:
                continue
            if m.arbitration_id == ack_id:
                acked = int(round(index.to_runtime(self.codec.decode(m)[1][index.signal])))
                if acked == READY_TICK:   # the runtime's start-up "ready" frame, still in flight: not logged
                    continue
                self._log(m, t, rx=True)
                if acked == k:
                    return
                self.counters.late_acks.append((k, acked))
                log.error("lockstep: late RUNTIME_ACK for tick %d while waiting for tick %d", acked, k)
                continue
            self._receive(m, t, k)

    def _receive(self, m: can.Message, t: float, k: int) -> None:
        if m.arbitration_id in self._own_ids:
            return   # our own frames echoed back (udp_multicast loops them back)
        self._log(m, t, rx=True)
        self.monitor.process(m, t)

    def _choose(self, key: str, logical: str, driver_value: float, t: float) -> float:
        b = self.iface.outputs.get(logical)
        h = self.monitor.health[b.message] if b is not None else None
        msg = b.message if b is not None else f"{logical} (not mapped)"
        fallback = h is None or not h.valid
        if fallback != self._fallback[key]:
            self._fallback[key] = fallback
            if fallback:
                self.counters.fallback_entries[key] += 1
                text = f"{msg} missing or invalid: following the driver's demand"
                if self.counters.ticks > 2:
                    log.warning("t=%.2f s: %s", t, text)
            else:
                text = f"{msg} valid again: following the runtime"
                log.info("t=%.2f s: %s", t, text)
            if self.recorder:
                self.recorder.text(t, "truth/log", text, level="WARN" if fallback else "INFO")
        if fallback:
            self.counters.fallback_ticks[key] += 1
            return driver_value
        return b.to_runtime(h.values[b.signal], h.values)

    # ------------------------------------------------------------------ I/O
    def send(self, name: str, values: dict, t: float) -> None:
        msg = self.codec.encode(name, values, timestamp=t)
        sent = [msg]
        if self.bus is not None:
            try:
                result = self.bus.send(msg)
            except (can.CanError, OSError) as exc:
                self.counters.tx_errors += 1
                if self.counters.tx_errors in (1, 10, 100) or self.counters.tx_errors % 1000 == 0:
                    log.warning("t=%.2f s: send %s failed (%d so far): %s", t, name, self.counters.tx_errors, exc)
                return
            if isinstance(result, list):      # a fault-injecting bus says what really went out
                sent = result
        self.counters.frames_tx += 1
        for m in sent:
            self._log(m, t, rx=False)

    def _log(self, msg, t, rx) -> None:
        if self.buslog:
            self.buslog.write(msg, t, rx)

    def _record(self, k, t, cmd, applied: tuple) -> None:
        tr = self.plant.truth
        torque, brake = applied[0], applied[1]
        row = {"tick": k, "t_s": t, "x_m": tr.x_m, "y_m": tr.y_m, "yaw_rad": tr.yaw_rad, "vx_mps": tr.vx_mps,
               "vy_mps": tr.vy_mps, "speed_mps": tr.speed_mps, "sideslip_rad": tr.sideslip_rad,
               "yaw_rate_rad_s": tr.yaw_rate_rad_s, "ax_mps2": tr.ax_mps2, "ay_mps2": tr.ay_mps2,
               "distance_m": tr.distance_m}
        for keys, ws, sr, sa, mu, fz in zip(_WHEEL_COLUMNS, tr.wheel_speed_rad_s, tr.slip_ratio, tr.slip_angle_rad,
                                             tr.mu, tr.wheel_load_N):
            row[keys[0]], row[keys[1]], row[keys[2]], row[keys[3]], row[keys[4]] = ws, sr, sa, mu, fz
        b = self.vehicle.chassis.cog_to_rear_axle_m
        row["rear_axle_slip_angle_rad"] = -math.atan2(tr.vy_mps - b * tr.yaw_rate_rad_s, max(abs(tr.vx_mps), 0.1))
        row.update(motor_torque_Nm=tr.motor_torque_Nm, motor_speed_rpm=tr.motor_speed_rpm,
                   brake_pressure_bar=tr.brake_pressure_bar, torque_applied_request_Nm=torque,
                   brake_applied_request_bar=brake, driver_torque_Nm=cmd.motor_torque_Nm,
                   driver_brake_pedal_pct=cmd.brake_pedal_pct, road_wheel_angle_rad=cmd.road_wheel_angle_rad,
                   path_s_m=cmd.s_m, lateral_error_m=cmd.lateral_error_m, speed_ref_mps=cmd.speed_ref_mps,
                   fallback_torque=self._fallback["torque"], fallback_brake=self._fallback["brake"])
        if self.awd:                       # the rear motor (awd only: the one-motor traces stay as they are)
            row.update(motor_torque_rear_Nm=tr.motor_torque_rear_Nm, motor_speed_rear_rpm=tr.motor_speed_rear_rpm,
                       torque_applied_request_rear_Nm=applied[3], driver_torque_rear_Nm=cmd.motor_torque_rear_Nm,
                       fallback_torque_rear=self._fallback["torque_rear"])
        self.trace.append(row)
        if self.recorder:
            self.recorder.truth_tick(t, row)

    def summary(self) -> dict:
        c = self.counters
        return {"ticks": c.ticks, "frames_tx": c.frames_tx, "tx_errors": c.tx_errors, "missed_ticks": c.missed_ticks,
                "bus_failures": bus_stats(self.bus).failures, "lost_acks": list(c.lost_acks),
                "late_acks": list(c.late_acks), "fallback_entries": dict(c.fallback_entries),
                "fallback_ticks": dict(c.fallback_ticks), "rx": self.monitor.totals(), "sensor_dropouts": c.dropouts,
                "v2x_gateway": self.gateway.summary() if self.gateway is not None else None,
                "faults": self.bus.summary() if isinstance(self.bus, FaultyBus) else {}}

