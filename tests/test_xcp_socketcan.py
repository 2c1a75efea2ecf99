"""XCP on real SocketCAN (vcan0; `.ci/run` runs this in the vcan VM): pyXCP as the master in this
process, `hil run --xcp` with dt_nmpc and `hil sim` as two more processes on vcan0."""
import json
import logging
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_transports import vcan_reason

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.socketcan
def test_pyxcp_calibrates_a_running_dt_nmpc_over_vcan0(tmp_path):
    reason = vcan_reason()
    if reason:
        pytest.skip(reason)
    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master
    from pyxcp.types import XcpResponseError, XcpTimeoutError

    from hil_runtime.runtime.calibration import calibration_groups
    from hil_runtime.xcp import XcpConfig
    from hil_runtime.xcp.image import calibration_entries
    from hil_runtime.xcp.protection import hmac_key
    xcp = XcpConfig()
    key = bytes(range(16))
    env = {**os.environ, "HIL_XCP_KEY": key.hex()}
    a = next(e.address for e in calibration_entries(calibration_groups("dt_nmpc")) if e.name == "alpha_R_max_deg")
    hil = [sys.executable, "-m", "hil_runtime.cli"]
    bus = ["-i", "socketcan", "-c", "vcan0"]
    common = ["u_turn", *bus, "--duration-s", "2.0"]
    rt = subprocess.Popen(hil + ["run", *common, "--controller", "dt_nmpc", "--xcp", "--out", str(tmp_path / "rt"),
                                 "--save-cal", str(tmp_path / "end.cal.yaml")],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    app = create_application_from_config(
        {"Transport": {"CAN": {"interface": "socketcan", "channel": "vcan0", "can_id_master": xcp.request_id,
                               "can_id_slave": xcp.response_id}},
         "General": {"disable_error_handling": True, "seed_n_key_function": hmac_key(key)}},
        log_level=logging.WARNING)
    seen = {}
    with Master("can", config=app) as x:
        deadline = time.monotonic() + 120
        while True:                               # the runtime compiles / loads its solver first
            try:
                x.connect()
                break
            except XcpTimeoutError:
                assert time.monotonic() < deadline and rt.poll() is None, "no XCP slave on vcan0"
        x.getCommModeInfo()
        x.cond_unlock()                           # seed & key: pyXCP's own hook
        x.setMta(a)
        seen["before"] = struct.unpack("<d", x.fetch(8))[0]
        x.push(a, 0, struct.pack("<d", 3.0))
        with pytest.raises(XcpResponseError, match="ERR_OUT_OF_RANGE"):
            x.push(a, 0, struct.pack("<d", 45.0))
        x.setMta(a)
        seen["after"] = struct.unpack("<d", x.fetch(8))[0]
        x.disconnect()
    sim = subprocess.run(hil + ["sim", *common, "--out", str(tmp_path / "sim")], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    rt_out = rt.communicate(timeout=300)[0]
    assert sim.returncode == 0 and rt.returncode == 0, rt_out + sim.stdout + sim.stderr
    assert seen == {"before": 6.0, "after": 3.0}
    rs = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    cal = rs["calibration"]
    assert cal["changes"] == [[0.0, "alpha_R_max_deg", 6.0, 3.0]]     # staged before the first tick: taken at it
    assert cal["xcp"]["refused_writes"] == 1 and cal["values"]["alpha_R_max_deg"] == 3.0
    assert "alpha_R_max_deg: 3.0" in (tmp_path / "end.cal.yaml").read_text()
    assert "XCP on CAN, request 0x7F0, response 0x7F1" in rt_out
    assert "XCP: " in rt_out and "1 writes refused, 0 commands locked; calibration changes 1" in rt_out
