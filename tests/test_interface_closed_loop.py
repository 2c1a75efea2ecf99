"""Both nodes over another vehicle's layout: mu_step with pre_nmpc and u_turn with dt_nmpc in lockstep over
configs/interfaces/example_vehicle.yaml give the results of the default map, within its coarser quantisation.

The example DBC quantises the wheel speeds at 0.02 km/h (0.0183 rad/s at R = 0.304 m; the project's DBC:
0.01 rad/s), the driver and motor torques at 0.25 Nm (0.1 Nm) and the optical velocity at 0.02 km/h
(0.005 m/s), so the runs are not bit-identical; every protection differs too (profile 5, alive counters).
"""
import math

import can
import pytest
from cantools.autosar.end_to_end import check_profile5_crc

from hil_runtime.config.scenario import load_scenario
from hil_runtime.interface import load_interface
from hil_runtime.harness.lockstep import run_lockstep_many

pytestmark = pytest.mark.slow
MAPS = (None, "example_vehicle")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("maps")
    plan = [(load_scenario(sc, perfect_sensors=True), ctrl, out / f"{sc}_{m or 'default'}", {"interface": m})
            for sc, ctrl in (("mu_step", "pre_nmpc"), ("u_turn", "dt_nmpc")) for m in MAPS]
    done = run_lockstep_many(plan, jobs=2)
    return {(p[0].name, p[3]["interface"]): r for p, (r, _) in zip(plan, done)}


def _clean(res):
    rt = res.summary["runtime"]
    assert rt["frames_rejected"] == 0 and rt["encode_errors"] == 0 and rt["tx_errors"] == 0, rt
    assert {m for m, n in rt["ticks_in_mode"].items() if n} == {"INIT", "ACTIVE"}, rt["ticks_in_mode"]
    assert rt["ticks_in_mode"]["INIT"] <= 2
    assert res.summary["sim"]["fallback_entries"] == {"torque": 0, "brake": 0}


def _pair(runs, scenario):
    """(default-map run, example-map run) of ``scenario``, both checked clean."""
    a, b = runs[scenario, None], runs[scenario, "example_vehicle"]
    for r in (a, b):
        _clean(r)
    return a, b


def test_mu_step_pre_nmpc_over_the_example_layout_matches_the_default_map(runs):
    a, b = _pair(runs, "mu_step")
    ma, mb = a.summary["metrics"], b.summary["metrics"]
    print({k: (ma[k], mb[k]) for k in ("peak_front_slip", "peak_front_slip_after_drop", "distance_3s_m",
                                         "final_speed_mps", "mean_motor_torque_Nm", "t_torque_cut_s")})
    assert abs(ma["peak_front_slip"] - mb["peak_front_slip"]) < 0.01
    assert abs(ma["peak_front_slip_after_drop"] - mb["peak_front_slip_after_drop"]) < 0.005
    assert mb["peak_front_slip_after_drop"] < 0.04                 # still the pre-emptive result
    assert abs(ma["distance_3s_m"] - mb["distance_3s_m"]) < 0.02 * ma["distance_3s_m"]
    assert abs(ma["final_speed_mps"] - mb["final_speed_mps"]) < 0.01 * ma["final_speed_mps"]
    assert abs(ma["t_torque_cut_s"] - mb["t_torque_cut_s"]) <= 0.02 + 1e-9
    # before the loops drift apart, the decoded wheel speeds differ by at most the two resolutions
    step = 0.02 / 3.6 / 0.304 + 0.01
    wa, wb = a.runtime["wheel_speed_FL_rad_s"][:5], b.runtime["wheel_speed_FL_rad_s"][:5]
    assert max(abs(x - y) for x, y in zip(wa, wb)) <= step


def test_u_turn_dt_nmpc_over_the_example_layout_matches_the_default_map(runs):
    a, b = _pair(runs, "u_turn")
    ma, mb = a.summary["metrics"], b.summary["metrics"]
    print({k: (ma[k], mb[k]) for k in ("entry_speed_mps", "max_abs_beta_deg", "max_abs_alpha_R_deg",
                                         "max_lateral_deviation_m", "intervention_time_s")})
    assert mb["cones_hit"] == 0 and not mb["left_lane"]
    assert abs(ma["entry_speed_mps"] - mb["entry_speed_mps"]) < 0.01
    assert abs(ma["max_abs_beta_deg"] - mb["max_abs_beta_deg"]) < 0.05       # signs: a clockwise yaw rate in the DBC
    assert abs(ma["max_abs_alpha_R_deg"] - mb["max_abs_alpha_R_deg"]) < 0.1
    assert abs(ma["max_lateral_deviation_m"] - mb["max_lateral_deviation_m"]) < 0.01
    assert abs(ma["intervention_time_s"] - mb["intervention_time_s"]) <= 0.05


def test_the_example_run_speaks_only_the_example_layout_with_its_protections(runs):
    res = runs["u_turn", "example_vehicle"]
    iface = load_interface("example_vehicle", wheel_radius_m=0.304)
    ids = {m.frame_id for m in iface.protocol.messages}
    cmd = iface.messages["RCP_MOT_CMD"]
    seen, counters = set(), []
    for m in can.LogReader(str(res.files["bus_log"])):
        seen.add(m.arbitration_id)
        if m.arbitration_id == cmd.frame_id:
            assert check_profile5_crc(bytes(m.data), cmd.protection.data_id)
            counters.append(cmd.protection.counter_bits.read(m.data))
    assert seen <= ids and {iface.messages[n].frame_id for n in ("WHL_SPD", "VEH_DYN", "RCP_SYNC_TICK")} <= seen
    assert counters[:300] == [k % 256 for k in range(300)]
    assert all(math.isfinite(v) for v in res.runtime["torque_request_Nm"])
