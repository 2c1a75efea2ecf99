"""DBC, codec and E2E: every message round-trips; bad values are refused with clear errors."""
import random

import pytest

from hil_runtime.canio.codec import EncodeError
from hil_runtime.canio.e2e import Profile2Crc, crc_cantools
from hil_runtime.canio.protocol import bus_load, format_report
from hil_runtime.interface import load_interface

IFACE = load_interface()            # the default map of dbc/hil_vehicle.dbc
PROTOCOL = IFACE.protocol


def payload(spec):
    return IFACE.messages[spec.name].payload_signals


def random_values(spec, rng):
    vals = {}
    for s in payload(spec):
        if s.choices:
            vals[s.name] = rng.choice(sorted(s.choices))
        else:
            vals[s.name] = rng.uniform(s.minimum, s.maximum)
    return vals


@pytest.mark.parametrize("name", [m.name for m in PROTOCOL.messages])
def test_every_message_round_trips_within_one_resolution_step(name):
    rng = random.Random(name)
    codec = IFACE.codec(secoc_key=bytes(range(16)))        # the V2X patch is SecOC-authenticated
    spec = PROTOCOL[name]
    cases = [random_values(spec, rng) for _ in range(50)]
    cases.append({s.name: s.minimum for s in payload(spec)})
    cases.append({s.name: s.maximum for s in payload(spec)})
    fd = name == "V2X_FRICTION_PATCH"                         # the one CAN FD frame: 16 bytes
    for values in cases:
        msg = codec.encode(name, values)
        assert msg.arbitration_id == spec.frame_id and msg.is_fd == fd
        assert msg.dlc == len(msg.data) == (16 if fd else 8)
        decoded = spec.message.decode(bytes(msg.data), decode_choices=False)
        for s in payload(spec):
            assert abs(decoded[s.name] - values[s.name]) <= s.scale * (1 + 1e-9), (name, s.name)


def test_protected_frames_carry_counter_and_cantools_crc():
    codec = IFACE.codec()
    spec = PROTOCOL["WHEEL_SPEEDS_FRONT"]
    for k in range(20):
        data = codec.encode_payload(spec.name, {"WheelSpeedFL": 1.0 * k, "WheelSpeedFR": 2.0})
        assert data[1] & 0x0F == k % 16
        assert data[0] == crc_cantools(data, spec.e2e_data_id)


def test_every_safety_relevant_frame_is_protected_with_a_unique_data_id():
    """E2E profile 2 on every cyclic frame, SecOC on the V2X patch (which anyone on the bus could send)."""
    protected = [m for m in IFACE.messages.values() if m.protection.kind in ("e2e_profile2", "secoc")]
    assert [m.name for m in protected if m.protection.kind == "secoc"] == ["V2X_FRICTION_PATCH"]
    ids = [m.protection.data_id for m in protected]
    assert len(ids) == len(set(ids)) and ids == [m.spec.e2e_data_id for m in protected]   # the DBC's E2EDataID
    for m in PROTOCOL.messages:
        if m.send_type != "LockstepOnly":
            assert m.name in {p.name for p in protected}, m.name


@pytest.mark.parametrize("signal,value,text", [
    ("WheelSpeedFL", 1000.0, "WHEEL_SPEEDS_FRONT.WheelSpeedFL: 1000 outside the DBC range"),
    ("WheelSpeedFL", float("nan"), "WHEEL_SPEEDS_FRONT.WheelSpeedFL: non-finite value"),
    ("WheelSpeedFR", float("inf"), "WHEEL_SPEEDS_FRONT.WheelSpeedFR: non-finite value"),
    ("WheelSpeedFR", "fast", "WHEEL_SPEEDS_FRONT.WheelSpeedFR: expected a number"),
])
def test_bad_values_are_rejected_naming_message_and_signal(signal, value, text):
    codec = IFACE.codec()
    values = {"WheelSpeedFL": 0.0, "WheelSpeedFR": 0.0, signal: value}
    with pytest.raises(EncodeError, match=text.replace("(", r"\(").replace(".", r"\.")):
        codec.encode("WHEEL_SPEEDS_FRONT", values)


def test_missing_and_unknown_signals_are_rejected():
    codec = IFACE.codec()
    with pytest.raises(EncodeError, match=r"MOTOR_TORQUE_REQUEST\.TorqueRequest: missing value"):
        codec.encode("MOTOR_TORQUE_REQUEST", {"TorqueRequestActive": 1})
    with pytest.raises(EncodeError, match=r"MOTOR_TORQUE_REQUEST\.Torque: no such signal"):
        codec.encode("MOTOR_TORQUE_REQUEST", {"TorqueRequestActive": 1, "TorqueRequest": 1.0, "Torque": 2})
    with pytest.raises(KeyError, match="no message named 'NOPE'"):
        codec.encode("NOPE", {})


def test_fast_crc_equals_cantools_on_every_byte_position_and_random_payloads():
    rng = random.Random(7)
    for spec in [m for m in PROTOCOL.messages if m.e2e_data_id is not None]:
        fast = Profile2Crc(spec.e2e_data_id)
        for pos in range(1, 8):
            for v in range(256):
                p = bytearray(8)
                p[pos] = v
                assert fast(p) == crc_cantools(p, spec.e2e_data_id)
        for _ in range(500):
            p = bytes(rng.getrandbits(8) for _ in range(8))
            assert fast(p) == crc_cantools(p, spec.e2e_data_id)


def test_wheel_speed_resolution_resolves_slip_of_0_005_at_10_kmh():
    # slip 0.005 at 10 km/h is a tangential speed difference of 0.0139 m/s; at R = 0.32 m that is 0.043 rad/s
    spec = PROTOCOL["WHEEL_SPEEDS_FRONT"]
    res = {s.name: s.scale for s in spec.signals}["WheelSpeedFL"]
    assert res * 0.32 < 0.005 * (10 / 3.6) / 2   # at least two steps per 0.005 of slip


def test_bus_load_under_40_percent_and_report_lists_everything():
    lines, total = bus_load(PROTOCOL, 500_000)
    assert 0.2 < total < 0.40       # incl. the two awd-only rear-motor frames (10 ms each: 5.4 %; one motor: 30.8 %)
    rear_motor = ("MOTOR_STATUS_REAR", "MOTOR_TORQUE_REQUEST_REAR")
    assert sum(line.bits_per_s for line in lines if line.name not in rear_motor) / 500_000 < 0.35
    # 8-byte standard frame, worst-case stuffing: 135 bits; the 16-byte CAN FD V2X patch: 227 bits
    assert {line.bits for line in lines if line.name != "V2X_FRICTION_PATCH"} == {135}
    assert {line.bits for line in lines if line.name == "V2X_FRICTION_PATCH"} == {227}
    report = format_report(PROTOCOL)
    for m in PROTOCOL.messages:
        assert m.name in report and f"0x{m.frame_id:03X}" in report
        for s in m.signals:
            assert s.name in report
    assert f"{100 * total:.1f} %" in report


def test_every_periodic_frame_has_a_cycle_time_and_units():
    for m in PROTOCOL.messages:
        if m.send_type in ("Cyclic", "LockstepOnly"):
            assert m.cycle_time_s and m.cycle_time_s > 0, m.name
        for s in payload(m):
            if s.choices is None and s.length > 1 and s.name not in ("TickIndex", "Satellites", "PatchId",
                                                                     "OverrunCount", "FramesReceived", "HDOP", "Mu",
                                                                     "AckStatus"):
                assert s.unit, f"{m.name}.{s.name} has no unit"
