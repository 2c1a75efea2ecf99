"""A real closed-loop run recorded with `--rerun save`: the .rrd read back holds the run's own numbers."""
import numpy as np
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.session import run_lockstep
from test_recorder import read_rrd


def _scalars(ent):
    vals = ent.get("Scalars:scalars")
    return np.array([v[0] if isinstance(v, list) else v for v in vals], dtype=float)


def test_recording_of_a_run_matches_its_traces(tmp_path):
    sc = load_scenario("mu_step", duration_s=2.0)
    res = run_lockstep(sc, "passive", tmp_path, rerun="save")
    rrd = res.files["recording"]
    recordings, ents = read_rrd(rrd)
    assert len(recordings) == 1                               # runtime and truth in one recording
    for path in ("/runtime/est/slip/FR", "/truth/slip/FR", "/runtime/act/torque_request_Nm",
                 "/runtime/rx/WHEEL_SPEEDS_FRONT/WheelSpeedFL", "/runtime/monitor/valid/OPTICAL_SENSOR",
                 "/world/car", "/world/track/lanes", "/world/friction", "/runtime/mode", "/gps/car"):
        assert any(e == path or e.startswith(path + "/") for e in ents), path
    truth_fr = _scalars(ents["/truth/slip/FR"])
    assert truth_fr.size == res.truth["slip_ratio_FR"].size
    assert truth_fr.max() == res.truth["slip_ratio_FR"].max()         # the summary's peak slip, bit for bit
    est_v = _scalars(ents["/runtime/est/speed/V_mps"])
    assert np.array_equal(est_v, res.runtime["speed_mps"])
    req = _scalars(ents["/runtime/act/torque_request_Nm"])
    assert np.array_equal(req, res.runtime["torque_request_Nm"])


@pytest.mark.filterwarnings("ignore:RRD file has no footer")   # polled while the client still writes
def test_served_run_reaches_a_second_client(tmp_path):
    """`--rerun serve`: a second client (the rerun binary saving the stream) gets the whole run."""
    import signal
    import subprocess
    import time

    from hil_runtime.recorder import rerun_binary
    from test_recorder import free_port

    gport = free_port()
    res = run_lockstep(load_scenario("mu_step", duration_s=1.0), "passive", tmp_path,
                       rerun=f"serve-grpc {gport}")
    out = tmp_path / "client.rrd"
    client = subprocess.Popen([rerun_binary(), f"rerun+http://127.0.0.1:{gport}/proxy", "--save", str(out),
                               "--bind", "127.0.0.1", "--port", str(free_port())],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    n = res.truth["slip_ratio_FR"].size
    ents = {}
    try:
        res.recorder.rec.flush()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            try:
                _, ents = read_rrd(out)
                if ents.get("/truth/slip/FR", {}).get("rows", 0) >= n:
                    break
            except Exception:  # still being written
                pass
            time.sleep(0.2)
    finally:
        client.send_signal(signal.SIGINT)
        try:
            client.wait(timeout=10)
        except subprocess.TimeoutExpired:
            client.kill()
        res.recorder.close()
    _, ents = read_rrd(out)
    assert _scalars(ents["/truth/slip/FR"]).max() == res.truth["slip_ratio_FR"].max()
    assert np.array_equal(_scalars(ents["/runtime/act/torque_request_Nm"]), res.runtime["torque_request_Nm"])
