"""A real closed-loop run recorded with `--rerun save`: the .rrd read back holds the run's own numbers,
and every view of the default blueprints shows entities that the recording of its scenario holds."""
import numpy as np
import pytest
from rerun.chunk import RrdReader

from hil_runtime.config.scenario import load_scenario
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.recorder.blueprint import make_blueprint, view_queries
from hil_runtime.harness.lockstep import run_lockstep
from test_recorder import read_rrd


def _scalars(ent):
    vals = ent.get("Scalars:scalars")
    return np.array([v[0] if isinstance(v, list) else v for v in vals], dtype=float)


def test_recording_of_a_run_matches_its_traces(tmp_path):
    sc = load_scenario("mu_step", duration_s=2.0)
    res = run_lockstep(resolve(sc, "passive"), tmp_path, RunOptions(rerun="save"))
    rrd = res.files["recording"]
    recordings, ents = read_rrd(rrd)
    assert len(recordings) == 1                               # runtime and truth in one recording
    for path in ("/runtime/est/slip/FR", "/truth/slip/FR", "/runtime/act/torque_request_Nm",
                 "/runtime/rx/WHEEL_SPEEDS_FRONT/WheelSpeedFL", "/runtime/monitor/valid/OPTICAL_SENSOR",
                 "/world/car", "/world/car_trail", "/world/track/lanes", "/world/friction", "/runtime/mode",
                 "/gps/car", "/runtime/est/beta_deg", "/truth/alpha_R_deg", "/runtime/timing/tick_exec_ms"):
        assert any(e == path or e.startswith(path + "/") for e in ents), path
    truth_fr = _scalars(ents["/truth/slip/FR"])
    assert truth_fr.size == res.truth["slip_ratio_FR"].size
    assert truth_fr.max() == res.truth["slip_ratio_FR"].max()         # the summary's peak slip, bit for bit
    est_v = _scalars(ents["/runtime/est/speed/V_mps"])
    assert np.array_equal(est_v, res.runtime["speed_mps"])
    req = _scalars(ents["/runtime/act/torque_request_Nm"])
    assert np.array_equal(req, res.runtime["torque_request_Nm"])
    assert all(set(e) - {"static", "rows"} for e in ents.values())   # every entity has data
    for path, e in ents.items():                                      # every sample on sim_time, no wall clock
        assert e["static"] or "sim_time" in e, path
        assert "wall_time" not in e, path
    np.testing.assert_allclose(_scalars(ents["/truth/beta_deg"]), np.degrees(res.truth["sideslip_rad"]))
    # the runtime's V2X map under its front axle against the road under the front wheels: nominal 1.0 until
    # the gateway's patches say otherwise, then the drop within a few ticks of the wheels' (GPS, sensor lag)
    mu_map, mu_road = _scalars(ents["/runtime/v2x/mu_front"]), _scalars(ents["/truth/mu/FL"])
    assert mu_map.size == mu_road.size == res.runtime["t_s"].size
    assert mu_map[0] == 1.0 and mu_map.min() == pytest.approx(0.3) and mu_road.min() == pytest.approx(0.3)
    assert abs(int(np.argmax(mu_map < 0.5)) - int(np.argmax(mu_road < 0.5))) <= 5


def _missing_views(rrd, blueprint) -> list[str]:
    """Views whose origin or entity filters match nothing in the recording ``rrd``."""
    ents = {c.entity_path for c in RrdReader(rrd).stream().to_chunks()}

    def found(path: str) -> bool:
        if path.endswith("/**"):
            base = path[:-3].rstrip("/")
            return not base or any(e == base or e.startswith(base + "/") for e in ents)
        return path in ents

    missing = []
    for name, origin, filters in view_queries(blueprint):
        if origin != "/" and not found(origin.rstrip("/") + "/**"):
            missing.append(f"{name}: origin {origin}")
        missing += [f"{name}: {f}" for f in filters if f.startswith("+") and not found(f.split(maxsplit=1)[1])]
    return missing


@pytest.mark.parametrize("scenario, kind", [("mu_step", "traction"), ("u_turn", "braking")])
def test_every_blueprint_view_shows_logged_entities(tmp_path, scenario, kind):
    """Both default blueprints (passive) against short recordings of their scenarios; the saved file is
    the optimised one (one chunk per entity and column set) and carries the blueprint it was made with."""
    sc = load_scenario(scenario, duration_s=0.5)
    assert sc.kind == kind
    res = run_lockstep(resolve(sc, "passive"), tmp_path, RunOptions(rerun="save"))
    rrd = res.files["recording"]
    bp = make_blueprint(kind, controller="passive")
    views = view_queries(bp)
    assert len(views) >= 8 and all(filters for _, _, filters in views)
    assert _missing_views(rrd, bp) == []
    assert len(RrdReader(rrd).blueprints()) == 1
    chunks = [c.entity_path for c in RrdReader(rrd).stream().to_chunks() if not c.is_static]
    assert chunks.count("/runtime/est/slip/FL") == 1 and chunks.count("/truth/speed/V_mps") == 1
    # a view pointing at something never logged is reported
    assert _missing_views(rrd, make_blueprint(kind, controller="passive",
                                              contents={"timing": ["+ /runtime/timing/nothing"]}))


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:RRD file has no footer")   # polled while the client still writes
def test_served_run_reaches_a_second_client(tmp_path):
    """`--rerun serve`: a second client (the rerun binary saving the stream) gets the whole run."""
    import signal
    import subprocess
    import time

    from hil_runtime.recorder import rerun_binary
    from test_recorder import free_port

    gport = free_port()
    res = run_lockstep(resolve(load_scenario("mu_step", duration_s=1.0), "passive"), tmp_path,
                       RunOptions(rerun=f"serve-grpc {gport}"))
    out = tmp_path / "client.rrd"
    client = subprocess.Popen([rerun_binary(), res.recorder.rec.grpc_url, "--save", str(out),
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
            except (RuntimeError, ValueError):  # not there yet, or too short to be an RRD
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
    _, saved = read_rrd(tmp_path / "recording.rrd")                  # serve also saved the run (closed: optimised)
    assert np.array_equal(_scalars(saved["/runtime/act/torque_request_Nm"]), res.runtime["torque_request_Nm"])
