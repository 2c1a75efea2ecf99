"""`hil sim` + `hil run` as two processes over udp_multicast inside a private network namespace."""
import json
import sys

import numpy as np
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.runtime.trace import load_trace
from hil_runtime.session import run_lockstep
from netns import netns_available, run_in_netns

pytestmark = pytest.mark.netns
BUS = "-i udp_multicast -c 239.74.163.2"


@pytest.fixture(autouse=True)
def _need_netns():
    reason = netns_available()
    if reason:
        pytest.skip(reason)


def hil(args: str) -> str:
    return f"{sys.executable} -m hil_runtime.cli {args}"


def test_two_process_lockstep_is_bit_identical_to_one_process(tmp_path):
    script = (f"{hil(f'run mu_step --controller passive {BUS} --duration-s 2 --out {tmp_path}/rt')} > {tmp_path}/rt.txt 2>&1 & "
              f"{hil(f'sim mu_step {BUS} --duration-s 2 --out {tmp_path}/sim')} > {tmp_path}/sim.txt 2>&1; wait")
    r = run_in_netns(script, timeout_s=300)
    assert r.returncode == 0, (tmp_path / "rt.txt").read_text() + (tmp_path / "sim.txt").read_text()
    one = run_lockstep(load_scenario("mu_step", duration_s=2.0), "passive", tmp_path / "one")
    assert (tmp_path / "one" / "bus.log").read_bytes() == (tmp_path / "rt" / "bus.log").read_bytes()
    for mine, other in ((one.runtime, load_trace(tmp_path / "rt" / "runtime_trace.npz")),
                        (one.truth, load_trace(tmp_path / "sim" / "truth_trace.npz"))):
        assert mine.keys() == other.keys()
        for k in mine:
            assert np.array_equal(mine[k], other[k], equal_nan=True), k
    assert json.loads((tmp_path / "sim" / "sim_summary.json").read_text())["lost_acks"] == []


@pytest.mark.slow
def test_realtime_two_processes_run_30_s_and_report_timing(tmp_path):
    script = (f"{hil(f'run mu_step --controller passive --realtime {BUS} --duration-s 30 --out {tmp_path}/rt')} "
              f"> {tmp_path}/rt.txt 2>&1 & "
              f"{hil(f'sim mu_step --realtime {BUS} --duration-s 30 --out {tmp_path}/sim')} > {tmp_path}/sim.txt 2>&1; wait")
    r = run_in_netns(script, timeout_s=120)
    out = (tmp_path / "rt.txt").read_text()
    assert r.returncode == 0, out + (tmp_path / "sim.txt").read_text()
    summary = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    assert summary["ticks"] > 2500                       # ~3000 ticks of 10 ms, minus skipped ones
    assert summary["frames_rx"] > 20000
    timing = summary["timing"]
    assert np.isfinite(timing["slack_median_us"]) and np.isfinite(timing["slack_p99_us"])
    assert "slack" in out and "overruns" in out          # the printed timing table
    assert "message validity" in out and "WHEEL_SPEEDS_FRONT" in out
