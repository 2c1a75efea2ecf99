"""`hil sim` + `hil run` as two processes over udp_multicast inside a private network namespace."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from netns import run_in_netns

from hil_runtime.config.scenario import load_scenario
from hil_runtime.runtime.trace import load_trace
from hil_runtime.safety.gate import FAULTS, MODE_NAMES, SafetyConfig
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.harness.lockstep import run_lockstep

pytestmark = pytest.mark.netns
BUS = "-i udp_multicast -c 239.74.163.2"
KEY = "00112233445566778899aabbccddeeff"      # the V2X SecOC key of both processes (so the map gets through)
OVERRUN_BIT = 1 << FAULTS.index("overrun")


def hil(args: str) -> str:
    return f"HIL_V2X_KEY={KEY} {sys.executable} -m hil_runtime.cli {args}"


@pytest.mark.slow
def test_two_process_lockstep_is_bit_identical_to_one_process(tmp_path):
    script = (
              f"{hil(f'run mu_step --controller passive {BUS} --duration-s 2 --out {tmp_path}/rt')} "
              f"> {tmp_path}/rt.txt 2>&1 & "
              f"{hil(f'sim mu_step {BUS} --duration-s 2 --out {tmp_path}/sim')} > {tmp_path}/sim.txt 2>&1; wait")
    r = run_in_netns(script, timeout_s=300)
    assert r.returncode == 0, (tmp_path / "rt.txt").read_text() + (tmp_path / "sim.txt").read_text()
    one = run_lockstep(resolve(load_scenario("mu_step", duration_s=2.0), "passive"), tmp_path / "one",
                       RunOptions(secoc_key=bytes.fromhex(KEY)))
    assert (tmp_path / "one" / "bus.log").read_bytes() == (tmp_path / "rt" / "bus.log").read_bytes()
    for mine, other in ((one.runtime, load_trace(tmp_path / "rt" / "runtime_trace.arrows")),
                        (one.truth, load_trace(tmp_path / "sim" / "truth_trace.arrows"))):
        assert mine.keys() == other.keys()
        for k in mine:
            assert np.array_equal(mine[k], other[k], equal_nan=True), k
    assert json.loads((tmp_path / "sim" / "sim_summary.json").read_text())["lost_acks"] == []


@pytest.mark.slow
def test_realtime_two_processes_run_and_report_timing(tmp_path):
    """The runtime 10 s in real time, the simulated car started first (real time has no start handshake:
    on a slow host, e.g. the vcan VM, a process can take longer to start than the other's run) and stopped
    with SIGTERM once the runtime is done. Only what holds under any load is asserted: every tick of the
    runtime's schedule ran or was skipped once, the plant kept the time of its ticks, the runtime got the
    car's frames and none was bad, the timing table was printed (its figures are the host's: `hil bench`)."""
    script = (f"{hil(f'sim mu_step --realtime {BUS} --duration-s 120 --out {tmp_path}/sim')} "
              f"> {tmp_path}/sim.txt 2>&1 & sim=$!; "
              f"until grep -q 'hil sim:' {tmp_path}/sim.txt; do sleep 0.1; done; "
              f"{hil(f'run mu_step --controller passive --realtime {BUS} --duration-s 10 --out {tmp_path}/rt')} "
              f"> {tmp_path}/rt.txt 2>&1; kill -TERM $sim; wait")
    r = run_in_netns(script, timeout_s=300)
    out = (tmp_path / "rt.txt").read_text()
    assert r.returncode == 0, out + (tmp_path / "sim.txt").read_text()
    summary = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    sim = json.loads((tmp_path / "sim" / "sim_summary.json").read_text())
    timing = summary["timing"]
    assert summary["exit_reason"] == "completed" and sim["exit_reason"] == "terminated: SIGTERM"
    assert timing["ticks"] + timing["skipped_ticks"] == 1000 and summary["ticks"] == timing["ticks"]
    assert sim["sim_time_s"] == pytest.approx(0.01 * (sim["ticks"] + sim["missed_ticks"]))
    assert 0 < summary["frames_rx"] <= sim["frames_tx"] and summary["frames_rejected"] == 0
    assert np.isfinite(timing["slack_median_us"]) and np.isfinite(timing["slack_p99_us"])
    assert "slack" in out and "overruns" in out          # the printed timing table
    assert "message validity" in out and "WHEEL_SPEEDS_FRONT" in out


@pytest.mark.slow
def test_realtime_overrun_burst_degrades_and_the_plant_keeps_wall_time(tmp_path):
    """An artificial overrun burst in the runtime (35 ms per 10 ms tick for 3 s of its clock, while the
    simulated car drives onto mu 0.3): the overrun streak alone makes DEGRADED (deeper tiers only where the
    busy simulator's frames really went missing), never the driver's torque; the simulated car integrates
    the time that passed, missed ticks included. The exact streak rule on an injected clock:
    tests/test_degraded_causes.py; here only what holds under any load."""
    scenario = tmp_path / "mu_step_overrun.yaml"
    scenario.write_text((Path(__file__).resolve().parents[1] / "configs" / "scenarios" / "mu_step.yaml").read_text()
                        + "faults:\n  - {type: overrun, start_s: 6.0, end_s: 9.0, extra_s: 0.025}\n")
    # real time has no start handshake: the runtime first, the car once the runtime is up (it then
    # drives ~3 s before the burst on the runtime's clock)
    script = (f"{hil(f'run {scenario} --realtime {BUS} --duration-s 14 --controller pre_nmpc --out {tmp_path}/rt')} "
              f"> {tmp_path}/rt.txt 2>&1 & "
              f"until grep -q 'hil run:' {tmp_path}/rt.txt; do sleep 0.1; done; "
              f"{hil(f'sim {scenario} --realtime {BUS} --duration-s 10 --out {tmp_path}/sim')} "
              f"> {tmp_path}/sim.txt 2>&1; "
              "wait")
    r = run_in_netns(script, timeout_s=300)
    out = (tmp_path / "rt.txt").read_text() + (tmp_path / "sim.txt").read_text()
    assert r.returncode == 0, out
    rs = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    ss = json.loads((tmp_path / "sim" / "sim_summary.json").read_text())
    tr = load_trace(tmp_path / "rt" / "runtime_trace.arrows")
    burst = (tr["t_s"] >= 6.0) & (tr["t_s"] < 9.0)
    # each tick that ran in the burst waited 25 ms of a 10 ms tick: an overrun, however loaded the host
    assert rs["overruns"] >= np.count_nonzero(burst) >= 3 and rs["fault_ticks"]["overrun"] > 0, rs
    bits = tr["fault_bits"].astype(int)
    mode = [MODE_NAMES[int(m)] for m in tr["mode"]]
    only_overrun = bits == OVERRUN_BIT
    # a tick whose only fault is the overrun streak (and whose two ticks before had no other fault:
    # not still recovering from e.g. frames the busy simulator did not send) is DEGRADED, never worse
    settled = [k for k in np.flatnonzero(burst & only_overrun) if k >= 2 and not np.any(bits[k - 2:k] & ~OVERRUN_BIT)]
    # (how many such ticks there are depends on the host's load: none on a host loaded 17-fold here)
    assert {mode[k] for k in settled} <= {"DEGRADED"}, [(tr["t_s"][k], mode[k]) for k in settled]
    streaked = np.flatnonzero(burst)[SafetyConfig.overrun_streak_limit:]   # from the burst's 3rd overrun in a row on
    assert "ACTIVE" not in {mode[k] for k in streaked}                    # never full function
    low = burst & (tr["mu_here"] < 0.5)          # the car on mu 0.3 (if it got there yet: when the car's process
    #                                              started depends on the host's load)
    assert np.all(tr["torque_request_Nm"][low] < 0.8 * tr["driver_torque_Nm"][low])   # still cutting, not the driver's
    assert ss["sim_time_s"] == pytest.approx(10.0)             # plant time = the wall time that passed
    assert ss["ticks"] + ss["missed_ticks"] == 1000


@pytest.mark.slow
def test_hil_run_without_a_key_says_no_v2x_map_arrived_and_what_it_means(tmp_path):
    """Neither process has a V2X key: the gateway is off and the runtime could authenticate no patch.
    `hil run` warns at the start, and its summary and last lines say that no map arrived and why."""
    bare = f"env -u HIL_V2X_KEY -u HIL_V2X_KEY_FILE {sys.executable} -m hil_runtime.cli"
    script = (f"{bare} run mu_step --controller pre_nmpc {BUS} --duration-s 1.5 --out {tmp_path}/rt "
              f"> {tmp_path}/rt.txt 2>&1 & "
              f"{bare} sim mu_step {BUS} --duration-s 1.5 --out {tmp_path}/sim > {tmp_path}/sim.txt 2>&1; wait")
    r = run_in_netns(script, timeout_s=300)
    out = (tmp_path / "rt.txt").read_text()
    assert r.returncode == 0, out + (tmp_path / "sim.txt").read_text()
    summary = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    assert summary["v2x"]["patches_rx"] == 0
    missing = summary["v2x"]["missing"]
    assert missing.startswith("no V2X friction map arrived: no key is set ($HIL_V2X_KEY or $HIL_V2X_KEY_FILE)")
    assert "pre_nmpc cannot pre-empt" in missing and "hil key new" in missing
    assert "hil run: warning: no V2X key" in out and f"V2X: {missing}" in out
    assert [e for e in summary["events"] if e[2] == missing][0][0] == pytest.approx(1.0)   # said once, at 1 s
