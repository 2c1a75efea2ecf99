"""Fail-operational rules through the real bus path: lockstep sync faults, a bus that fails and comes
back, the simulated ECU integrating missed real-time ticks, every exit writing the run, and the
`hil faults` matrices (issue 11's numbers)."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import can
import numpy as np
import pytest

from hil_runtime.canio.buslog import BusLog
from hil_runtime.canio.codec import Codec
from hil_runtime.interface import load_interface
from hil_runtime.canio.resilient import ResilientBus
from hil_runtime.config.scenario import load_scenario
from hil_runtime.studies.fault_matrix import bad_frames_sent, load_fault_set, run_fault_set, unexpected
from hil_runtime.nodeio import RunEnd, exit_code, run_loop
from hil_runtime.plan import NodeWiring, resolve
from hil_runtime.runtime.build import build_runtime
from hil_runtime.runtime.node import RuntimeConfig
from hil_runtime.safety.gate import FAULTS, MODE_NAMES, SafetyConfig
from sim_ecu.build import build_sim

ROOT = Path(__file__).resolve().parents[1]
BUS_BIT = 1 << FAULTS.index("bus_error")
LOCKSTEP_BIT = 1 << FAULTS.index("lockstep")


def hil(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hil_runtime.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, **kw)


def test_duplicated_and_stale_sim_ticks_are_ignored_and_counted(virtual_bus_pair, lockstep_run, protocol, scenario):
    sc = scenario("mu_step", duration_s=0.5)
    codec = Codec(protocol)
    with can.Bus(interface="virtual", channel=virtual_bus_pair.channel) as evil:
        plan = resolve(sc, "passive")
        rt = build_runtime(plan, NodeWiring(bus=virtual_bus_pair.runtime))
        sim = build_sim(plan.sim, NodeWiring(bus=virtual_bus_pair.sim))

        def inject(k):
            if k in (20, 30):          # SIM_TICK of the tick before, again (duplicate), and an old one (stale)
                evil.send(codec.encode("SIM_TICK", {"TickIndex": k - 1, "SimTime": 0.0}))
                evil.send(codec.encode("SIM_TICK", {"TickIndex": 3, "SimTime": 0.0}))

        lockstep_run(sim, rt, virtual_bus_pair.runtime, range(50), before_rx=inject)
        s = rt.summary()
    assert s["duplicate_ticks"] == 4 and s["lockstep_gaps"] == 0 and s["ticks"] == 50
    assert sim.summary()["lost_acks"] == []


def test_a_bus_that_fails_and_returns_is_a_bus_fault_not_a_crash(tmp_path, lockstep_run):
    """The runtime's interface closes under it: its sends fail (counted, not logged as sent,
    FaultBusError), the bus is reopened by itself and the run goes on."""
    sc = replace(load_scenario("mu_step", duration_s=1.0), lockstep_ack_timeout_s=0.05)
    ch = f"flaky-{id(tmp_path)}"
    opened = []

    def opener():
        opened.append(can.Bus(interface="virtual", channel=ch))
        return opened[-1]

    log = BusLog(tmp_path / "bus.log")
    with can.Bus(interface="virtual", channel=ch) as sb:
        rb = ResilientBus(opener, retry_s=0.0)
        plan = resolve(sc, "pre_nmpc")
        rt = build_runtime(plan, NodeWiring(bus=rb, buslog=log))
        sim = build_sim(plan.sim, NodeWiring(bus=sb))

        def cut_at_40(k, frames):
            if k == 40:
                rb.bus.shutdown()             # the interface is gone before the runtime answers
            return frames

        lockstep_run(sim, rt, rb, range(100), frames=cut_at_40)
        rb.shutdown()
    log.close()
    s = rt.summary()
    tr = rt.trace.arrays()
    assert s["tx_errors"] >= 1 and rb.reopens >= 1 and s["bus_failures"] >= 1
    bits, mode = tr["fault_bits"].astype(int), [MODE_NAMES[int(m)] for m in tr["mode"]]
    flagged = np.flatnonzero(bits & BUS_BIT)
    hold = round(RuntimeConfig.bus_error_hold_s / sc.tick_s)        # the bit stays this long after the error
    assert flagged.tolist() == list(range(41, 41 + hold + 1)) and np.all(bits[flagged] == BUS_BIT)
    assert {mode[k] for k in flagged} == {"DEGRADED"}                # its mode: the controller still runs
    back = int(flagged[-1]) + 1                                      # ACTIVE after the recovery cycles
    recovery = SafetyConfig.recovery_cycles
    assert mode[back:back + recovery - 1] == ["DEGRADED"] * (recovery - 1)
    assert set(mode[back + recovery - 1:]) == {"ACTIVE"}
    assert s["deepest_mode"] == "DEGRADED" and set(mode[5:41]) == {"ACTIVE"}
    logged_tx = sum(1 for m in can.LogReader(str(tmp_path / "bus.log")) if not m.is_rx)
    assert logged_tx == s["frames_tx"]                # a frame that failed is not in the log as sent
    assert bad_frames_sent(tmp_path / "bus.log", load_interface()) == 0


def test_realtime_sim_integrates_the_ticks_it_missed(tmp_path):
    sc = load_scenario("mu_step", duration_s=1.0)
    with can.Bus(interface="virtual", channel=f"rt-{id(tmp_path)}") as sb:
        sim = build_sim(resolve(sc).sim, NodeWiring(bus=sb, lockstep=False))
        for k in (0, 1, 2, 7, 8, 20):            # the scheduler skipped 3-6 and 9-19
            sim.begin_tick(k)
            sim.end_tick(k)
        sim.finish(30)
    assert sim.plant.t_s == pytest.approx(30 * sc.tick_s)
    assert sim.counters.missed_ticks == 30 - 6 and sim.counters.ticks == 6


@pytest.mark.slow
def test_run_without_a_simulator_says_what_it_waits_for_and_gives_up(tmp_path):
    r = hil("run", "mu_step", "--controller", "passive", "-i", "virtual", "-c", f"nobody-{id(tmp_path)}",
            "--wait-s", "1", "--out", str(tmp_path), timeout=120)
    assert "waiting for tick 0 (SIM_TICK) from the simulator" in r.stdout
    assert r.returncode == 1, r.stdout + r.stderr
    summary = json.loads((tmp_path / "run_summary.json").read_text())
    assert "no SIM_TICK from a simulator" in summary["exit_reason"] and summary["ticks"] == 0
    assert (tmp_path / "bus.log").exists() and (tmp_path / "runtime_trace.arrows").exists()
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("sig, reason", [(signal.SIGTERM, "terminated: SIGTERM"),
                                         (signal.SIGINT, "interrupted: SIGINT")])
def test_a_signal_ends_the_loop_at_its_next_check_not_inside_a_call(sig, reason):
    """The signal arrives inside the body (here: while a lock is held, as inside a bus call); the
    iteration finishes, the loop stops at its next check; a second signal of the kind stops at once."""
    end, lock, finished = RunEnd(), threading.Lock(), []
    with run_loop(end):
        for i in range(5):
            end.check()
            with lock:
                os.kill(os.getpid(), sig)
                time.sleep(0.01)              # the handler runs here; it must not raise here
                finished.append(i)
    assert finished == [0] and str(end) == reason and exit_code(end) in (130, 143) and not lock.locked()
    again = RunEnd()
    with run_loop(again):
        os.kill(os.getpid(), sig)
        os.kill(os.getpid(), sig)             # asked twice: out at once
        time.sleep(0.5)
        pytest.fail("a second signal did not stop the loop")
    assert str(again) == reason


@pytest.mark.slow
def test_sigint_ends_the_demo_with_its_files_written_and_exit_130(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "hil_runtime.cli", "demo", "mu_step", "--controller", "passive",
                          "--no-baseline", "--duration-s", "300", "--out", str(tmp_path)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / "bus.log").exists() or (tmp_path / "bus.log").stat().st_size < 200_000:
        assert time.monotonic() < deadline and p.poll() is None, p.communicate()
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, out + err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_reason"] == "interrupted: SIGINT"
    assert 0 < summary["runtime"]["ticks"] < 30000
    n = sum(1 for _ in can.LogReader(str(tmp_path / "bus.log")))
    assert n > 1000                                       # the bus log is complete and readable
    from rerun.chunk import RrdReader
    entities = {c.entity_path for c in RrdReader(str(tmp_path / "recording.rrd")).stream().to_chunks()}
    assert any(e.startswith("/runtime/") for e in entities) and "Traceback" not in err


# the requirements the matrices check besides each row's stated expectation (configs/faults/*.yaml `expect:`)
PEAK_SLIP_MAX = 0.05        # pre_nmpc's must-show: peak slip after the mu drop < 0.05, under every tolerable fault
V_OVER_VMAX_MAX_MPS = 0.05  # dt_nmpc: V at or below V_max (16) in the curve (measured -0.02; fixed before: +0.2)
STEP_MAX_NM = SafetyConfig.torque_rate_Nm_per_s * 0.01   # bumpless: 20 Nm per 10 ms tick into and out of BACKUP / LIMP


def check_rows(rows, fs):
    """Every row as its set file states (detection, deepest tier, first flag, ticks to ACTIVE), and the
    rules for all: no crash, nothing bad on the bus; returns the deepest tiers seen."""
    stated = {r.name: r.expect for r in load_fault_set(fs).rows}
    assert [r["name"] for r in rows] == list(stated) and all(stated.values())
    for r in rows:
        assert unexpected(r, stated[r["name"]]) == [] and r["unexpected"] == [], (r["name"], r["unexpected"])
        assert not r["crash"] and r["bad_frames_sent"] == 0, r
    return {r["deepest_tier"] for r in rows}


@pytest.mark.slow
@pytest.mark.parametrize("fault_set", ["mu_step_pre_nmpc", "mu_step_rwd_pre_nmpc"])
def test_fault_matrix_traction_mu_step_pre_nmpc(tmp_path, fault_set):
    """The front-driven TELL EV, and the rear-driven Model 3 with the faults on its driven wheels' frame:
    every row within the same bounds (the rwd set states the fwd set's expectations)."""
    rows = run_fault_set(fault_set, tmp_path, progress=lambda *a: None, jobs=2)
    assert check_rows(rows, fault_set) >= {"ACTIVE", "DEGRADED", "BACKUP"}
    assert (tmp_path / "faults.md").exists() and (tmp_path / "faults.csv").exists()
    assert "| as expected |" in (tmp_path / "faults.md").read_text()
    by = {r["name"]: r for r in rows}
    assert by["passive (no fault)"]["peak_slip"] > 0.6
    assert by["foreign traffic 1000 frames/s (whole run)"]["requests_equal_clean"] is True
    for r in rows:
        if r["controller"] == "pre_nmpc":
            assert r["peak_slip"] < PEAK_SLIP_MAX, (r["name"], r["peak_slip"])
        if r["deepest_tier"] == "BACKUP":     # rate-limited into, in and out of BACKUP
            assert r["max_step_at_change_Nm"] <= STEP_MAX_NM + 1e-6, (r["name"], r["max_step_at_change_Nm"])


@pytest.mark.slow
def test_fault_matrix_braking_u_turn_dt_nmpc_stays_in_the_lane_through_every_tier(tmp_path):
    rows = run_fault_set("u_turn_dt_nmpc", tmp_path, progress=lambda *a: None, jobs=2)
    assert check_rows(rows, "u_turn_dt_nmpc") == {"ACTIVE", "BACKUP", "LIMP"}
    limp = next(r for r in rows if r["name"] == "all sensors silent 0.3 s (LIMP)")
    assert limp["deepest_tier"] == "LIMP" and limp["ticks_in_mode"]["LIMP"] > 0
    for r in rows:
        assert r["left_lane"] is False, r
        assert r["max_V_minus_Vmax_mps"] <= V_OVER_VMAX_MAX_MPS, (r["name"], r["max_V_minus_Vmax_mps"])


@pytest.mark.slow
def test_runs_at_a_time_do_not_change_the_table(tmp_path):
    """`hil faults -j 2` (worker processes) gives the table of `-j 1`, wall times aside."""
    fs = tmp_path / "tiny.yaml"
    fs.write_text("scenario: mu_step\ncontroller: passive\nduration_s: 0.5\nstart_s: 0.2\nrows:\n"
                  "  - {name: clean, faults: []}\n"
                  "  - {name: drop, faults: [{type: drop, message: WHEEL_SPEEDS_FRONT, rate: 0.3, seed: 2}]}\n"
                  "  - {name: silence, faults: [{type: silence, message: IMU_ACCEL, end_s: 0.3}]}\n")
    one = run_fault_set(fs, tmp_path / "one", progress=lambda *a: None, jobs=1)
    two = run_fault_set(fs, tmp_path / "two", progress=lambda *a: None, jobs=2)

    def table(rows):       # NaN-safe, without the wall time
        return [json.dumps({k: v for k, v in r.items() if k != "wall_s"}, sort_keys=True, default=str) for r in rows]
    assert table(one) == table(two)
    assert [r["name"] for r in two] == ["clean", "drop", "silence"] and two[1]["detected"]


def test_fault_set_errors_name_the_file_and_key(tmp_path):
    from hil_runtime.config.loader import ConfigError
    from hil_runtime.studies.fault_matrix import load_fault_set
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: mu_step\ncontroller: pre_nmpc\nrows: [{name: a, faults: []}]\nquick: [b]\n")
    with pytest.raises(ConfigError, match=r"bad.yaml.*quick\[0\].*no row named 'b'"):
        load_fault_set(bad)
    sc = replace(load_scenario("mu_step", duration_s=0.1), faults=[{"type": "dorp", "message": "WHEEL_SPEEDS_FRONT"}])
    with pytest.raises(ConfigError, match="faults\\[0\\].type.*drop"):
        build_runtime(resolve(sc, "passive"), NodeWiring())


@pytest.mark.slow
@pytest.mark.parametrize("sig, code, reason", [(signal.SIGINT, 130, "interrupted: SIGINT"),
                                               (signal.SIGTERM, 143, "terminated: SIGTERM")])
def test_a_signal_while_hil_run_waits_writes_the_run_with_its_exit_code(tmp_path, sig, code, reason):
    p = subprocess.Popen([sys.executable, "-m", "hil_runtime.cli", "run", "mu_step", "--controller", "passive",
                          "-i", "virtual", "-c", f"alone-{id(tmp_path)}", "--out", str(tmp_path)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = ""
    while "waiting for tick 0" not in line:
        line = p.stdout.readline()
        assert line or p.poll() is None, p.communicate()
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == code, out + err
    assert json.loads((tmp_path / "run_summary.json").read_text())["exit_reason"] == reason
    assert "Traceback" not in err
