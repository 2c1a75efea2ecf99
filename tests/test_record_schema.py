"""The runtime's per-tick record is one schema (runtime.record.COLUMNS) for the trace and the recording,
and the scenario's GPS origin is the local frame of both nodes."""
import numpy as np
import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.runtime.record import COLUMNS
from hil_runtime.plan import resolve
from hil_runtime.harness.lockstep import run_lockstep


@pytest.mark.parametrize("origin", [(51.2426, -0.5895), (-33.8568, 151.2153)])
def test_a_scenario_gps_origin_moves_both_nodes_frames(scenario, tmp_path, origin):
    sc = scenario("u_turn", duration_s=1.0, gps_origin_deg=origin, perfect_sensors=True)   # no GPS latency
    res = run_lockstep(resolve(sc, "passive"), tmp_path)
    rt, tr = res.runtime, res.truth
    assert [c for c in rt if not c.startswith("info_")] == list(COLUMNS)   # the trace is the schema
    n = min(len(rt["tick"]), len(tr["tick"]))
    new_fix = np.flatnonzero(np.diff(rt["x_m"][:n]) != 0) + 1       # ticks where a GPS fix arrived
    assert len(new_fix) >= 5
    err = np.hypot(rt["x_m"][new_fix] - tr["x_m"][new_fix], rt["y_m"][new_fix] - tr["y_m"][new_fix])
    assert np.max(err) < 0.2, np.max(err)          # a fix is at most a tick old: < 0.1 m at ~8 m/s
    assert np.max(np.abs(rt["distance_m"][:n] - tr["distance_m"][:n])[new_fix[0]:]) < 0.5


def test_a_gps_origin_off_the_globe_is_named(scenario):
    with pytest.raises(ConfigError, match=r"u_turn.yaml: gps_origin_deg: expected \(lat in \(-90, 90\)"):
        scenario("u_turn", gps_origin_deg=(95.0, 0.0))
