"""`hil sim` + `hil run` as two processes over udp_multicast inside a private network namespace."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from netns import netns_available, run_in_netns

from hil_runtime.config.scenario import load_scenario
from hil_runtime.runtime.trace import load_trace
from hil_runtime.safety.gate import FAULTS, MODE_NAMES
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.harness.lockstep import run_lockstep

pytestmark = pytest.mark.netns
BUS = "-i udp_multicast -c 239.74.163.2"
KEY = "00112233445566778899aabbccddeeff"      # the V2X SecOC key of both processes (so the map gets through)
OVERRUN_BIT = 1 << FAULTS.index("overrun")


@pytest.fixture(autouse=True)
def _need_netns():
    reason = netns_available()
    if reason:
        pytest.skip(reason)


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
def test_realtime_two_processes_run_30_s_and_report_timing(tmp_path):
    script = (f"{hil(f'run mu_step --controller passive --realtime {BUS} --duration-s 30 --out {tmp_path}/rt')} "
              f"> {tmp_path}/rt.txt 2>&1 & "
              f"{hil(f'sim mu_step --realtime {BUS} --duration-s 30 --out {tmp_path}/sim')} "
              f"> {tmp_path}/sim.txt 2>&1; wait")
    r = run_in_netns(script, timeout_s=120)
    out = (tmp_path / "rt.txt").read_text()
    assert r.returncode == 0, out + (tmp_path / "sim.txt").read_text()
    summary = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    assert summary["ticks"] > 2500                       # ~3000 ticks of 10 ms, minus skipped ones
    sim = json.loads((tmp_path / "sim" / "sim_summary.json").read_text())
    # the simulator sends fewer when it misses ticks on a busy machine
    assert summary["frames_rx"] > 10000
    assert summary["frames_rx"] >= 0.95 * sim["frames_tx"]   # ... but what it sent arrived and was good
    timing = summary["timing"]
    assert np.isfinite(timing["slack_median_us"]) and np.isfinite(timing["slack_p99_us"])
    assert "slack" in out and "overruns" in out          # the printed timing table
    assert "message validity" in out and "WHEEL_SPEEDS_FRONT" in out


@pytest.mark.slow
def test_realtime_overrun_burst_degrades_and_the_plant_keeps_wall_time(tmp_path):
    """An artificial overrun burst in the runtime (35 ms per 10 ms tick for 3 s of its clock, while the
    simulated car drives onto mu 0.3): the overrun streak alone makes DEGRADED (deeper tiers only where the
    busy simulator's frames really went missing), never the driver's torque; the simulated car integrates
    the time that passed, missed ticks included."""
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
    assert rs["overruns"] >= 5 and rs["fault_ticks"]["overrun"] > 0, rs
    tr = load_trace(tmp_path / "rt" / "runtime_trace.arrows")
    burst = (tr["t_s"] >= 6.0) & (tr["t_s"] < 9.0)
    bits = tr["fault_bits"].astype(int)
    mode = [MODE_NAMES[int(m)] for m in tr["mode"]]
    only_overrun = bits == OVERRUN_BIT
    # a tick whose only fault is the overrun streak (and whose two ticks before had no other fault:
    # not still recovering from e.g. frames the busy simulator did not send) is DEGRADED, never worse
    settled = [k for k in np.flatnonzero(burst & only_overrun) if k >= 2 and not np.any(bits[k - 2:k] & ~OVERRUN_BIT)]
    assert settled and {mode[k] for k in settled} == {"DEGRADED"}, [(tr["t_s"][k], mode[k]) for k in settled]
    low = burst & (tr["mu_here"] < 0.5)          # the car on mu 0.3 (when it got there depends on its start)
    assert low.sum() > 50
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
