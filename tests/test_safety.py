"""Safety gate and bad input in the closed loop: dropouts, corrupted frames, non-finite outputs."""
import math

import can
import numpy as np
import pytest

from hil_runtime.canio.protocol import Protocol
from hil_runtime.config.scenario import load_scenario
from hil_runtime.control.base import SOLVER_FALLBACK, SOLVER_OK, ControlOutput
from hil_runtime.estimation.estimate import DriverDemand
from hil_runtime.runtime.build import build_runtime
from hil_runtime.safety.gate import (FAULT_BAD_VALUE, FAULT_RX_E2E, FAULT_RX_TIMEOUT, FAULT_SOLVER, MODE_ACTIVE,
                                     MODE_FALLBACK, SafetyConfig, SafetyGate)
from sim_ecu.build import build_sim

CFG = SafetyConfig(min_motor_torque_Nm=-100, max_motor_torque_Nm=280, max_brake_pressure_bar=150,
                   fallback_max_motor_torque_Nm=150, recovery_ticks=5)
DRIVER = DriverDemand(motor_torque_Nm=250.0, brake_pedal_pct=0.0, valid=True)


def test_gate_never_passes_non_finite_or_out_of_range_values():
    gate = SafetyGate(CFG)
    for bad in (float("nan"), float("inf"), -float("inf"), 1e9):
        r = gate.apply(ControlOutput(motor_torque_Nm=bad, brake_pressure_bar=bad, solver_status=SOLVER_OK), DRIVER,
                       inputs_valid=True)
        assert math.isfinite(r.motor_torque_Nm) and math.isfinite(r.brake_pressure_bar)
        assert -100 <= r.motor_torque_Nm <= 150 and 0 <= r.brake_pressure_bar <= 150
        assert r.faults[FAULT_BAD_VALUE] and r.mode == MODE_FALLBACK
        assert r.motor_torque_Nm == 150.0          # the driver's 250 Nm, clipped to the fallback limit


def test_gate_falls_back_on_solver_fallback_and_recovers_after_clean_ticks():
    gate = SafetyGate(CFG)
    ok = ControlOutput(100.0, 0.0, SOLVER_OK)
    assert gate.apply(ok, DRIVER, inputs_valid=True).mode == MODE_ACTIVE
    r = gate.apply(ControlOutput(100.0, 0.0, SOLVER_FALLBACK), DRIVER, inputs_valid=True)
    assert r.faults[FAULT_SOLVER] and r.mode == MODE_FALLBACK
    modes = [gate.apply(ok, DRIVER, inputs_valid=True).mode for _ in range(6)]
    assert modes == [MODE_FALLBACK] * 4 + [MODE_ACTIVE] * 2       # recovery_ticks = 5
    assert gate.apply(ok, DRIVER, inputs_valid=True).motor_torque_Nm == 100.0


def run_with_faults(tmp_path, drop_ticks, corrupt_ticks, controller="passive"):
    """Lockstep run; frames of the wheel-speed and optical messages are dropped or corrupted on the way."""
    sc = load_scenario("mu_step", duration_s=3.0)
    p = Protocol.load()
    victims = {p["WHEEL_SPEEDS_FRONT"].frame_id, p["OPTICAL_SENSOR"].frame_id}
    with can.Bus(interface="virtual", channel=f"faults-{id(tmp_path)}") as sb, \
            can.Bus(interface="virtual", channel=f"faults-{id(tmp_path)}") as rb:
        rt = build_runtime(sc, controller, bus=rb)
        sim = build_sim(sc, bus=sb)
        for k in range(int(sc.duration_s / sc.tick_s)):
            sim.begin_tick(k)
            while (m := rb.recv(0.0)) is not None:
                if m.arbitration_id in victims and k in drop_ticks:
                    continue
                if m.arbitration_id in victims and k in corrupt_ticks:
                    data = bytearray(m.data)
                    data[3] ^= 0x40                    # a bit flip: the CRC no longer matches
                    m = can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False)
                rt.handle(m)
            sim.end_tick(k)
    return rt, sim


def test_dropout_and_corruption_put_the_runtime_in_fallback_and_it_recovers(tmp_path):
    rt, sim = run_with_faults(tmp_path, drop_ticks=set(range(100, 120)), corrupt_ticks={200})
    tr = rt.trace.arrays()
    t = tr["t_s"]
    mode = tr["mode"]
    # dropout from 1.00 s: invalid after the 50 ms timeout, fallback, back after frames return + recovery
    assert np.all(mode[(t > 1.06) & (t < 1.19)] == MODE_FALLBACK)
    assert np.all(mode[(t > 1.45) & (t < 1.99)] != MODE_FALLBACK)
    assert mode[(t >= 2.0) & (t < 2.02)].max() == MODE_FALLBACK   # the corrupted tick
    assert mode[-1] != MODE_FALLBACK
    h = rt.monitor.health
    assert h["WHEEL_SPEEDS_FRONT"].crc_errors == 1 and h["OPTICAL_SENSOR"].crc_errors == 1
    assert h["WHEEL_SPEEDS_FRONT"].timeouts == 1 and h["OPTICAL_SENSOR"].timeouts == 1
    assert rt.gate.fault_counts[FAULT_RX_TIMEOUT] > 0 and rt.gate.fault_counts[FAULT_RX_E2E] >= 1
    # in fallback the driver's request passes, clipped; everything sent was finite and in range
    fb = mode == MODE_FALLBACK
    assert np.allclose(tr["torque_request_Nm"][fb], np.minimum(tr["driver_torque_Nm"][fb], 280.0))
    assert np.all(np.isfinite(tr["torque_request_Nm"])) and np.all(np.isfinite(tr["brake_request_bar"]))
    assert sim.summary()["lost_acks"] == []


@pytest.mark.slow
def test_nmpc_run_survives_a_sensor_dropout(tmp_path):
    rt, _ = run_with_faults(tmp_path, drop_ticks=set(range(60, 70)), corrupt_ticks={150}, controller="pre_nmpc")
    tr = rt.trace.arrays()
    assert np.all(np.isfinite(tr["torque_request_Nm"]))
    assert tr["torque_request_Nm"].max() <= 280.0 and tr["torque_request_Nm"].min() >= 0.0
    assert tr["mode"][-1] == MODE_ACTIVE
