"""Every cause of DEGRADED through the real bus path, one test each: the mode it gives (DEGRADED, not
ACTIVE and not deeper), its fault bit, and the recovery to ACTIVE after ``recovery_cycles`` (2) clean
cycles. The vehicle's FallbackActive (the simulated ECU loses our requests), a lockstep gap (a SIM_TICK
lost on the bus), an overrun streak (real-time scheduler on an injected clock); a bus error (the interface
closed under the runtime) is test_fault_tolerance.py's, with its mode and recovery; an input held within
its window and one failed solve are rows of the fault matrices and of test_safety.py."""
from dataclasses import replace

import numpy as np
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.plan import NodeWiring, resolve
from hil_runtime.runtime.build import build_runtime
from hil_runtime.runtime.node import RUNTIME_TASK_ORDER
from hil_runtime.safety.gate import FAULTS, MODE_ACTIVE, MODE_DEGRADED, MODE_NAMES, SafetyConfig
from hil_runtime.timing import RealtimeClock
from sim_ecu.build import build_sim

RECOVERY = SafetyConfig.recovery_cycles          # clean cycles before a better tier (2)


def bit(name: str) -> int:
    return 1 << FAULTS.index(name)


def names(modes) -> list[str]:
    return [MODE_NAMES[int(m)] for m in modes]


def test_vehicle_fallback_flag_degrades_and_recovers(tmp_path):
    """The runtime's torque requests are lost for 0.2 s (request_drop 100 %, before the mu drop): the
    simulated ECU times them out, follows the driver and says so in FallbackActive; the runtime reads it."""
    sc = replace(load_scenario("mu_step", duration_s=0.9),
                 faults=[{"type": "request_drop", "message": "MOTOR_TORQUE_REQUEST", "rate": 1.0,
                          "start_s": 0.4, "end_s": 0.6}])
    r = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path)
    tr = r.runtime
    mode, bits, t = tr["mode"].astype(int), tr["fault_bits"].astype(int), tr["t_s"]
    flagged = np.flatnonzero(bits & bit("vehicle_fallback"))
    assert flagged.size and 0.4 < t[flagged[0]] < 0.5                 # after the ECU's request timeout
    assert set(names(mode[flagged])) == {"DEGRADED"}                  # the controller still runs
    assert np.all(bits[flagged] == bit("vehicle_fallback"))           # this cause alone
    assert set(names(mode[t < 0.4][5:])) == {"ACTIVE"}
    back = flagged[-1] + 1
    assert names(mode[back:back + RECOVERY - 1]) == ["DEGRADED"] * (RECOVERY - 1)   # clean, not yet enough
    assert set(names(mode[back + RECOVERY - 1:])) == {"ACTIVE"}
    assert r.summary["sim"]["fallback_entries"]["torque"] == 1
    assert r.summary["runtime"]["deepest_mode"] == "DEGRADED"


def test_a_lost_sim_tick_is_a_lockstep_gap_that_degrades_once(virtual_bus_pair, lockstep_run, scenario):
    """SIM_TICK 40 never reaches the runtime (the sim's frames of that tick are lost on the way): tick 41
    is a gap, DEGRADED with the lockstep bit for that tick, ACTIVE after the recovery cycles."""
    sc = replace(scenario("mu_step", duration_s=0.7), lockstep_ack_timeout_s=0.02)
    plan = resolve(sc, "pre_nmpc")
    rt = build_runtime(plan, NodeWiring(bus=virtual_bus_pair.runtime))
    sim = build_sim(plan.sim, NodeWiring(bus=virtual_bus_pair.sim))
    lockstep_run(sim, rt, virtual_bus_pair.runtime, range(70), frames=lambda k, frames: [] if k == 40 else frames)
    tr = rt.trace.arrays()
    tick, mode, bits = tr["tick"].astype(int), tr["mode"].astype(int), tr["fault_bits"].astype(int)
    assert 40 not in tick and rt.summary()["lockstep_gaps"] == 1
    at = {int(k): i for i, k in enumerate(tick)}
    assert bits[at[41]] & bit("lockstep") and MODE_NAMES[mode[at[41]]] == "DEGRADED"
    assert np.flatnonzero(bits & bit("lockstep")).tolist() == [at[41]]
    assert names(mode[at[42]:at[42] + RECOVERY - 1]) == ["DEGRADED"] * (RECOVERY - 1)
    assert set(names(mode[at[41] + RECOVERY:])) == {"ACTIVE"} and set(names(mode[at[10]:at[39] + 1])) == {"ACTIVE"}
    assert [m for m in rt.summary()["mode_changes"] if "lockstep" in m[2]]


class FakeTime:
    """An injected monotonic clock: reads cost 1 us, sleep advances exactly, ``spend(s)`` is work."""

    def __init__(self):
        self.ns = 10**9

    def monotonic_ns(self) -> int:
        self.ns += 1000
        return self.ns

    def sleep(self, s: float) -> None:
        self.ns += round(s * 1e9)

    spend = sleep


def test_an_overrun_streak_alone_degrades_and_recovers_on_an_injected_clock(scenario):
    """The runtime in real-time mode on a RealtimeClock whose time is injected, the simulated ECU on
    the same bus in the same loop: ticks 50-55 each take 11 ms of a 10 ms tick ("late" policy: no tick
    is skipped, so no input goes stale). The third overrun in a row makes DEGRADED (overrun bit only),
    the first tick on time ends the streak, ACTIVE after the recovery cycles. Counts are exact: the
    clock is the test's."""
    import can
    sc = scenario("mu_step", duration_s=1.0)
    plan = resolve(sc, "pre_nmpc")
    ft = FakeTime()
    clock = RealtimeClock(sc.tick_s, overrun_policy="late", monotonic_ns=ft.monotonic_ns, sleep=ft.sleep)
    ch = f"overrun-{id(ft)}"
    with can.Bus(interface="virtual", channel=ch) as rb, can.Bus(interface="virtual", channel=ch) as sb:
        rt = build_runtime(plan, NodeWiring(bus=rb, clock=clock, lockstep=False))
        sim = build_sim(plan.sim, NodeWiring(bus=sb, lockstep=False))
        slow = range(50, 56)
        sched = rt.scheduler
        sched.add_task("sim_begin", lambda k, t: sim.begin_tick(k))
        sched.add_task("work", lambda k, t: ft.spend(0.011) if k in slow else None)
        sched.add_task("sim_end", lambda k, t: sim.end_tick(k))
        sched.set_order(("sim_begin", *RUNTIME_TASK_ORDER, "work", "sim_end"))
        sched.run(duration_s=sc.duration_s, catch_sigint=False)
    tr = rt.trace.arrays()
    tick, mode, bits = tr["tick"].astype(int), tr["mode"].astype(int), tr["fault_bits"].astype(int)
    assert tick.tolist() == list(range(100)) and sched.stats.skipped_ticks == 0
    assert rt.summary()["overruns"] == len(slow) and sched.stats.max_consecutive_overruns == len(slow)
    limit = SafetyConfig.overrun_streak_limit                       # 3: the streak is read at the next tick
    flagged = np.flatnonzero(bits & bit("overrun")).tolist()
    assert flagged == list(range(slow[0] + limit, slow[-1] + 2))    # ticks 53-56
    assert np.all(bits[flagged] == bit("overrun")) and set(names(mode[flagged])) == {"DEGRADED"}
    assert set(names(mode[10:flagged[0]])) == {"ACTIVE"}
    back = flagged[-1] + 1
    assert names(mode[back:back + RECOVERY - 1]) == ["DEGRADED"] * (RECOVERY - 1)   # clean, not yet enough
    assert set(names(mode[back + RECOVERY - 1:])) == {"ACTIVE"}
    assert rt.summary()["deepest_mode"] == "DEGRADED"


@pytest.mark.parametrize("cause", ["overrun", "bus_error", "lockstep", "vehicle_fallback"])
def test_each_degraded_cause_alone_gives_degraded_in_the_gate(cause):
    """The gate's rule for each cause (the closed loops above and in test_fault_tolerance.py show that
    the runtime sets it): DEGRADED, the controller's request sent unchanged, ACTIVE after the recovery."""
    from hil_runtime.control.base import SOLVER_OK, ControlOutput
    from hil_runtime.estimation.estimate import DriverDemand, Estimate
    from hil_runtime.safety.gate import ActuatorLimits, Health, SafetyGate
    g = SafetyGate(SafetyConfig(), ActuatorLimits(-100, 280, 150, 1.5), tick_s=0.01, limp_torque_Nm=30.0,
                   backup=None)
    ok = dict(inputs_valid=True, inputs_fresh=True, speed_known=True, position_known=True)
    field = {"overrun": ("overrun_streak", SafetyConfig.overrun_streak_limit), "bus_error": ("bus_error", True),
             "lockstep": ("lockstep_fault", True), "vehicle_fallback": ("vehicle_fallback", True)}[cause]
    out, e, d = ControlOutput(120.0, 0.0, SOLVER_OK), Estimate(), DriverDemand(250.0, 0.0, True)
    assert g.apply(out, e, d, Health(**ok)).mode == MODE_ACTIVE
    r = g.apply(out, e, d, Health(**ok, **{field[0]: field[1]}))
    assert r.mode == MODE_DEGRADED and r.faults[cause] and r.motor_torque_Nm == 120.0 and cause in r.reason
    assert [g.apply(out, e, d, Health(**ok)).mode for _ in range(RECOVERY + 1)] == [MODE_DEGRADED] * (RECOVERY - 1) \
        + [MODE_ACTIVE] * 2
