"""On real SocketCAN (vcan0; `.ci/run` runs this in the vcan VM): `ip link set vcan0 down` for 0.5 s
(the simulated ECU's interface_down fault) during a two-process lockstep run. Neither process
crashes, FaultBusError is reported, both recover, all files are written."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_transports import vcan_reason

from hil_runtime.runtime.trace import load_trace
from hil_runtime.safety.gate import FAULTS

ROOT = Path(__file__).resolve().parents[1]
BUS_BIT = 1 << FAULTS.index("bus_error")


@pytest.mark.socketcan
def test_vcan0_down_for_half_a_second_degrades_and_both_processes_recover(tmp_path):
    reason = vcan_reason()
    if reason:
        pytest.skip(reason)
    scenario = tmp_path / "mu_step_ifdown.yaml"
    scenario.write_text((ROOT / "configs" / "scenarios" / "mu_step.yaml").read_text()
                        + "lockstep_ack_timeout_s: 0.2\n"
                        + "faults:\n  - {type: interface_down, channel: vcan0, start_s: 1.5, duration_s: 0.5}\n")
    hil = [sys.executable, "-m", "hil_runtime.cli"]
    bus = ["-i", "socketcan", "-c", "vcan0"]
    rt = subprocess.Popen(hil + ["run", str(scenario), *bus, "--controller", "passive", "--out", str(tmp_path / "rt")],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sim = subprocess.run(hil + ["sim", str(scenario), *bus, "--out", str(tmp_path / "sim")], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    rt_out = rt.communicate(timeout=120)[0]
    assert sim.returncode == 0 and rt.returncode == 0, rt_out + sim.stdout + sim.stderr
    assert "Traceback" not in rt_out + sim.stderr
    rs = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    ss = json.loads((tmp_path / "sim" / "sim_summary.json").read_text())
    assert rs["exit_reason"] == "completed" and ss["exit_reason"] == "completed"
    assert rs["fault_ticks"]["bus_error"] > 0 and rs["bus_failures"] > 0, rs
    assert ss["tx_errors"] > 0 and ss["bus_failures"] > 0, ss
    assert [v["type"] for v in ss["faults"]["faults"].values()] == ["interface_down"]
    assert "down for 0.5 s" in ss["faults"]["events"][0]["text"], ss["faults"]
    tr = load_trace(tmp_path / "rt" / "runtime_trace.arrows")
    valid = tr["inputs_valid"] == 1
    bus_fault = (tr["fault_bits"].astype(int) & BUS_BIT) != 0
    t_fault = tr["t_s"][bus_fault]
    assert valid[tr["t_s"] < t_fault.min()][-20:].all()       # heard the car before the interface went down
    assert valid[tr["t_s"] > t_fault.max() + 0.5].all()       # and again after it came back (GPS: 2 x 100 ms)
    truth = load_trace(tmp_path / "sim" / "truth_trace.arrows")
    assert not truth["fallback_torque"][truth["t_s"] > 3.0].any()       # the car follows the runtime again
    assert ss["ticks"] == 400 and rs["ticks"] >= 390
    for f in ("rt/bus.log", "rt/runtime_trace.arrows", "sim/sim_bus.log", "sim/truth_trace.arrows"):
        assert (tmp_path / f).stat().st_size > 0, f
