"""A production car's DBC, unmodified: the Tesla Model 3 map (opendbc's tesla_model3_party.dbc + the hil add-on)
closes the loop like the project's own protocol, its frames carry the checksums and counters opendbc computes,
and a log in the car's layout (no lockstep frames, other ECUs' traffic) replays ACTIVE; corrupted wheel-speed
checksums are counted and degrade the runtime."""
import json
import random

import can
import pytest

from hil_runtime.cli import main
from hil_runtime.config.scenario import load_scenario
from hil_runtime.interface import vehicle_interface
from hil_runtime.plan import resolve
from hil_runtime.scenario_parts import scenario_vehicle
from hil_runtime.harness.lockstep import run_lockstep

opendbc_can = pytest.importorskip("opendbc.can", reason="the opendbc extra is not installed (Python 3.11-3.12)")
TESLA = "tesla_model3_party"
CAR_MESSAGES = ("ESP_wheelSpeeds", "DI_torque", "DI_systemStatus")      # the car's own, Tesla-checksummed frames
ADDON_MESSAGES = ("HIL_imu", "HIL_optical", "HIL_gnssStatus", "HIL_brakeStatus", "HIL_torqueRequest",
                  "HIL_brakeRequest", "HIL_status")


@pytest.fixture(scope="module")
def tesla_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("tesla")
    sc = load_scenario("mu_step")
    return (run_lockstep(resolve(sc, "pre_nmpc", interface="tesla_model3"), out / "tesla"),
            run_lockstep(resolve(sc, "pre_nmpc"), out / "default"))


@pytest.mark.slow
def test_the_tesla_map_closes_the_loop_like_the_default_protocol(tesla_runs):
    tesla, default = tesla_runs
    m, d = tesla.summary["metrics"], default.summary["metrics"]
    assert m["peak_front_slip_after_drop"] == pytest.approx(d["peak_front_slip_after_drop"], abs=0.005)
    assert m["peak_front_slip_after_drop"] < 0.05
    rt = tesla.summary["runtime"]
    assert rt["frames_rejected"] == 0 and rt["deepest_mode"] == "ACTIVE" and rt["solver_failures"] == 0


def _tesla():
    return vehicle_interface("tesla_model3", None, scenario_vehicle(load_scenario("mu_step")))


def _frames(log, ids):
    return [m for m in can.LogReader(str(log)) if m.arbitration_id in ids]


@pytest.mark.slow
def test_the_cars_checksums_are_opendbcs_and_its_parser_takes_both_nodes_frames(tesla_runs):
    """Every car and add-on frame on the bus carries the checksum and counter opendbc's CANPacker computes
    (re-packed from its own decoded values), and opendbc's CANParser reads the simulator's and the runtime's
    frames as valid."""
    from opendbc.can import CANPacker, CANParser
    tesla, _ = tesla_runs
    iface = _tesla()
    addon = str(iface.protocol.by_name["HIL_imu"].source)
    names = {TESLA: CAR_MESSAGES, addon: ADDON_MESSAGES}
    log = tesla.files["bus_log"]
    for dbc, msgs in names.items():
        packer = CANPacker(dbc)
        ids = {iface.messages[n].frame_id: n for n in msgs}
        frames = _frames(log, ids)
        assert {ids[f.arbitration_id] for f in frames} == set(msgs)
        for f in frames[:400]:
            spec = iface.protocol.by_id[f.arbitration_id]
            values = spec.message.decode(bytes(f.data), decode_choices=False)
            counter_sig = iface.messages[spec.name].protection.counter_signal
            packer.counters[f.arbitration_id] = int(values[counter_sig])   # pack with the frame's own counter
            values = {k: v for k, v in values.items() if k != counter_sig}
            assert bytes(packer.pack(f.arbitration_id, values)) == bytes(f.data), spec.name
        parser = CANParser(dbc, [(n, 0) for n in msgs], 0)
        t0 = frames[0].timestamp
        parser.update([(int((f.timestamp - t0 + 1) * 1e9), [(f.arbitration_id, bytes(f.data), 0)]) for f in frames])
        assert parser.can_valid, dbc
        for n in msgs:
            assert parser.vl[n], n                 # decoded: every message passed checksum and counter


def _car_log(src, dst, corrupt_share=0.0, seed=3):
    """``src`` as a car would record it: no lockstep frames and none of the runtime's, plus other ECUs'
    traffic (Tesla frames opendbc packs, and IDs of no DBC); ``corrupt_share`` of the wheel-speed frames
    with one checksum bit flipped."""
    from opendbc.can import CANPacker
    iface = _tesla()
    drop = {m.frame_id for m in iface.sent_by_runtime()} | {iface.tick.frame_id}
    wheel = iface.messages["ESP_wheelSpeeds"].frame_id
    packer, rng = CANPacker(TESLA), random.Random(seed)
    corrupted = 0
    with can.Logger(str(dst)) as out:
        for m in can.LogReader(str(src)):
            if m.arbitration_id in drop:
                continue
            if m.arbitration_id == wheel and rng.random() < corrupt_share:
                data = bytearray(m.data)
                data[7] ^= 0x01                       # ESP_wheelSpeedsChecksum sits in byte 7
                m = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=data, is_rx=m.is_rx)
                corrupted += 1
            out.on_message_received(m)
            if m.arbitration_id == wheel:           # other ECUs of the car, at the wheel-speed rate
                for name, values in (("EPAS3S_sysStatus", {"EPAS3S_internalSAS": 1.5}),
                                     ("DAS_status", {"DAS_autopilotHandsOnState": 1})):
                    addr, data, _ = packer.make_can_msg(name, 0, values)
                    out.on_message_received(can.Message(timestamp=m.timestamp, arbitration_id=addr, data=data))
                out.on_message_received(can.Message(timestamp=m.timestamp, arbitration_id=0x5F0, data=bytes(8)))
    return corrupted


@pytest.mark.slow
def test_a_log_in_the_cars_layout_replays_active_and_corrupt_checksums_degrade(tesla_runs, tmp_path):
    tesla, _ = tesla_runs
    src = tesla.files["bus_log"]
    clean, bad = src.parent / "car_clean.log", src.parent / "car_corrupt.log"     # beside the run's v2x_key.hex
    _car_log(src, clean)
    corrupted = _car_log(src, bad, corrupt_share=0.10)
    assert corrupted > 20
    for log, out in ((clean, tmp_path / "clean"), (bad, tmp_path / "bad")):
        assert main(["replay", str(log), "--map", "tesla_model3", "--scenario", "mu_step", "--controller",
                     "pre_nmpc", "--out", str(out)]) in (0, 1)
    ok = json.loads((tmp_path / "clean" / "run_summary.json").read_text())
    assert ok["frames_rejected"] == 0 and ok["deepest_mode"] == "ACTIVE"
    assert ok["rx"]["unknown_ids"] > 300                       # other ECUs' traffic: counted, never a fault
    hurt = json.loads((tmp_path / "bad" / "run_summary.json").read_text())
    assert hurt["rx"]["crc_errors"] == corrupted
    assert hurt["deepest_mode"] in ("DEGRADED", "BACKUP")       # degraded, not INIT
    assert hurt["ticks_in_mode"].get("INIT", 0) == ok["ticks_in_mode"].get("INIT", 0)
