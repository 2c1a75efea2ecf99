"""A second production car, from another checksum family: the VW MQB map (opendbc's vw_mqb.dbc, unmodified and
loaded non-strict, + dbc/vw_mqb_hil_addon.dbc). It loads with the PLA_01 overlap warnings and VW's
sign + magnitude pairs, closes the loop like the project's own protocol, and the car's frames on the bus carry
what opendbc's CANParser checks (VW's AUTOSAR profile-2 CRC with opendbc's DataIDLists, counters) and decodes;
a negative yaw rate and steering angle of the simulator's truth come out with the VZ (sign) bit set."""
import dataclasses
import math

import can
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.interface import vehicle_interface
from hil_runtime.nodeio.trace import load_trace
from hil_runtime.plan import resolve
from hil_runtime.scenario_parts import scenario_vehicle
from hil_runtime.harness.lockstep import run_lockstep

pytest.importorskip("opendbc.can", reason="the opendbc extra is not installed (Python 3.11-3.12)")
VW = "vw_mqb"                                   # opendbc's DBC name (its VW MQB checksum applies)
CAR_MESSAGES = ("ESP_19", "ESP_02", "LWI_01", "Motor_20", "ESP_05", "Motor_11")
CHECKED = ("ESP_02", "LWI_01", "Motor_20", "ESP_05")   # CHECKSUM / COUNTER signals: opendbc verifies both
# ESP_19 has neither; Motor_11's are named Motor_11_CRC / _BZ, which opendbc's parser does not check


def _vw(scenario="mu_step"):
    return vehicle_interface("vw_mqb", None, scenario_vehicle(load_scenario(scenario)))


def _frames(log, ids):
    return [m for m in can.LogReader(str(log)) if m.arbitration_id in ids]


def _feed(parser, frames):
    """One update() with every frame, each at its own time (ns, from 1 s on)."""
    t0 = frames[0].timestamp
    return parser.update([(int((f.timestamp - t0 + 1) * 1e9), [(f.arbitration_id, bytes(f.data), 0)])
                          for f in frames])


def test_the_map_loads_non_strict_with_vws_sign_and_qualifier_bits():
    from opendbc.can.dbc import DBC
    iface = _vw()
    assert any("PLA_01" in w and "overlap" in w for w in iface.warnings), iface.warnings
    yaw, steer = iface.inputs["yaw_rate"], iface.inputs["steering_wheel_angle"]
    assert (yaw.message, yaw.signal, yaw.sign_signal, yaw.sign_negative) == \
        ("ESP_02", "ESP_Gierrate", "ESP_VZ_Gierrate", 1.0)
    assert (steer.message, steer.signal, steer.sign_signal, steer.sign_negative) == \
        ("LWI_01", "LWI_Lenkradwinkel", "LWI_VZ_Lenkradwinkel", 1.0)
    assert (yaw.valid_signal, yaw.valid_values) == ("ESP_QBit_Gierrate", (0.0,))       # QBit set: substitute
    assert (steer.valid_signal, steer.valid_values) == ("LWI_QBit_Lenkradwinkel", (0.0,))
    # the pair both ways: 10 deg/s with VZ = 1 is -10 deg/s; a negative value sets VZ and sends the magnitude
    assert yaw.to_runtime(10.0, {"ESP_VZ_Gierrate": 1.0}) == pytest.approx(-math.radians(10.0))
    assert yaw.to_runtime(10.0, {"ESP_VZ_Gierrate": 0.0}) == pytest.approx(math.radians(10.0))
    out = iface.encode_values("ESP_02", {"yaw_rate": -0.2})
    assert out["ESP_VZ_Gierrate"] == 1 and out["ESP_Gierrate"] == pytest.approx(math.degrees(0.2))
    out = iface.encode_values("LWI_01", {"steering_wheel_angle": -45.0})
    assert out["LWI_VZ_Lenkradwinkel"] == 1 and out["LWI_Lenkradwinkel"] == pytest.approx(45.0)
    for name in CHECKED:                          # opendbc's volkswagen_mqb_meb_checksum, its DataIDList
        assert iface.messages[name].protection.kind == "vw_mqb", name
    assert iface.messages["Motor_11"].protection.kind == "counter"     # 0xA7: no DataIDList in opendbc
    assert iface.messages["ESP_19"].protection.kind == "none"
    addon = [m for m in iface.messages.values() if m.spec.source.endswith("vw_mqb_hil_addon.dbc")]
    assert len(addon) == 10 and all(m.protection.kind in ("e2e_profile2", "secoc") for m in addon)
    taken = set(DBC(VW).addr_to_msg) | {1, 2, 0x7F0, 0x7F1}     # the car, the lockstep pair, XCP
    assert not {m.frame_id for m in addon} & taken


@pytest.fixture(scope="module")
def vw_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("vw_mqb")
    sc = load_scenario("mu_step")
    return (run_lockstep(resolve(sc, "pre_nmpc", interface="vw_mqb"), out / "vw"),
            run_lockstep(resolve(sc, "pre_nmpc"), out / "default"))


@pytest.mark.slow
def test_the_vw_map_closes_the_loop_like_the_default_protocol(vw_runs):
    vw, default = vw_runs
    m, d = vw.summary["metrics"], default.summary["metrics"]
    assert m["peak_front_slip_after_drop"] == pytest.approx(d["peak_front_slip_after_drop"], abs=0.005)
    assert m["peak_front_slip_after_drop"] < 0.05
    assert vw.summary["runtime"]["frames_rejected"] == 0


@pytest.mark.slow
def test_the_vw_map_stays_active(vw_runs):
    """ESP_02 (a_x) at MQB's 50 Hz is valid a tick after the 100 Hz frames: the traction NMPC's load transfer
    then takes the motor's measured torque, not the driver's undelivered demand (which made two QPs fail)."""
    vw, _ = vw_runs
    rt = vw.summary["runtime"]
    assert rt["deepest_mode"] == "ACTIVE" and rt["solver_failures"] == 0


@pytest.mark.slow
def test_the_cars_frames_carry_opendbcs_checksums_and_decode_in_its_parser(vw_runs):
    """opendbc's CANParser takes every car frame of the run (each of the checked messages passed its
    checksum and counter: one value per frame) and decodes what the project's codec encoded; a frame with a
    flipped CRC bit is dropped (the check is real)."""
    from opendbc.can import CANParser
    vw, _ = vw_runs
    iface = _vw()
    ids = {iface.messages[n].frame_id: n for n in CAR_MESSAGES}
    frames = _frames(vw.files["bus_log"], ids)
    assert {ids[f.arbitration_id] for f in frames} == set(CAR_MESSAGES)
    parser = CANParser(VW, [(n, 0) for n in CAR_MESSAGES], 0)
    _feed(parser, frames)
    assert parser.can_valid
    for name in CAR_MESSAGES:
        sent = [f for f in frames if ids[f.arbitration_id] == name]
        assert len(parser.vl_all[name]["CHECKSUM" if name in CHECKED else next(iter(parser.vl[name]))]) == \
            len(sent), name                           # every frame accepted
        last = iface.protocol.by_name[name].message.decode(bytes(sent[-1].data), decode_choices=False)
        for sig, value in last.items():               # opendbc decodes what the project's codec encoded
            assert parser.vl[name][sig] == pytest.approx(value, abs=1e-9), (name, sig)
    speeds = parser.vl_all["ESP_19"]["ESP_VL_Radgeschw_02"]
    assert 4.0 < speeds[0] < 6.0 and max(speeds) > 25.0      # km/h: 5 km/h start, ~30 km/h at the end
    bad = [f for f in frames if ids[f.arbitration_id] == "ESP_02"]
    data = bytearray(bad[100].data)
    data[0] ^= 0x01                                 # CHECKSUM is byte 0
    bad[100] = can.Message(timestamp=bad[100].timestamp, arbitration_id=bad[100].arbitration_id, data=data)
    parser = CANParser(VW, [("ESP_02", 0)], 0)
    _feed(parser, bad)
    assert len(parser.vl_all["ESP_02"]["CHECKSUM"]) == len(bad) - 1


@pytest.mark.slow
def test_a_negative_yaw_rate_and_steering_angle_set_the_vz_bits_end_to_end(tmp_path):
    """ISO 3888-2 with the passive controller (the driver steers left and right, the car spins out to
    -1.4 rad/s): opendbc reads ESP_VZ_Gierrate = 1 (LWI_VZ_Lenkradwinkel = 1) where the simulator's truth is
    negative, 0 where positive, the magnitude matches, and the runtime decodes the pair back to the sign."""
    from opendbc.can import CANParser
    sc = dataclasses.replace(load_scenario("iso3888_2"), duration_s=6.0)
    run = run_lockstep(resolve(sc, "passive", interface="vw_mqb"), tmp_path / "iso")
    assert run.summary["runtime"]["frames_rejected"] == 0
    truth, rt = load_trace(run.files["truth_trace"]), load_trace(run.files["runtime_trace"])
    iface = _vw("iso3888_2")
    ratio = scenario_vehicle(sc).steering.ratio
    ids = {iface.messages[n].frame_id: n for n in ("ESP_02", "LWI_01")}
    frames = _frames(run.files["bus_log"], ids)
    parser = CANParser(VW, [(n, 0) for n in ids.values()], 0)
    checked = {"ESP_02": [0, 0], "LWI_01": [0, 0]}          # [negative, positive] frames compared
    for f in frames:
        name = ids[f.arbitration_id]
        assert parser.update([(int(f.timestamp * 1e9) + 1, [(f.arbitration_id, bytes(f.data), 0)])]), name
        k = int(round(f.timestamp / sc.tick_s))        # the frame's tick (the log's clock: simulated time)
        assert truth["t_s"][k] == pytest.approx(f.timestamp)
        if name == "ESP_02":                           # the IMU reports the state of the tick before
            if k == 0:
                continue
            true, tol = math.degrees(truth["yaw_rate_rad_s"][k - 1]), 0.5      # deg/s: 0.01 + sensor noise
            vz, mag = "ESP_VZ_Gierrate", "ESP_Gierrate"
        else:                                          # the driver's steering-wheel angle of this tick
            true, tol = math.degrees(truth["road_wheel_angle_rad"][k]) * ratio, 0.1   # deg: LWI's 0.1
            vz, mag = "LWI_VZ_Lenkradwinkel", "LWI_Lenkradwinkel"
        if abs(true) < 1.0:                               # [deg/s, deg] near zero noise may flip the sign
            continue
        assert parser.vl[name][vz] == (1.0 if true < 0 else 0.0), (name, f.timestamp, true)
        assert parser.vl[name][mag] == pytest.approx(abs(true), abs=tol), (name, f.timestamp)
        checked[name][0 if true < 0 else 1] += 1
    assert parser.can_valid
    assert min(checked["ESP_02"]) > 10 and min(checked["LWI_01"]) > 10, checked
    right = truth["yaw_rate_rad_s"] < -0.1                # the runtime's decoded yaw rate: the sign comes back
    assert right.sum() > 20 and (rt["yaw_rate_rad_s"][right] < 0).all()
    assert (rt["road_wheel_angle_rad"][truth["road_wheel_angle_rad"] < -0.02] < 0).all()
