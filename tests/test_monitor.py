"""Receive monitor: timeouts, recovery, error frames, non-finite / out-of-range values."""
import can
import pytest

from hil_runtime.canio.codec import Codec
from hil_runtime.canio.monitor import ReceiveMonitor
from hil_runtime.canio.protocol import Protocol

P = Protocol.load()


def wheel_frame(codec, k):
    return codec.encode("WHEEL_SPEEDS_FRONT", {"WheelSpeedFL": 1.0, "WheelSpeedFR": 1.0 + 0.01 * k})


def test_timeout_is_a_multiple_of_the_dbc_cycle_time_and_configurable():
    mon = ReceiveMonitor(P)
    assert mon.health["WHEEL_SPEEDS_FRONT"].timeout_s == pytest.approx(5 * 0.010)
    assert mon.health["GPS_LATITUDE"].timeout_s == pytest.approx(5 * 0.100)
    assert mon.health["V2X_FRICTION_PATCH"].timeout_s is None          # event frame
    assert ReceiveMonitor(P, timeout_factor=10).health["DRIVER_DEMAND"].timeout_s == pytest.approx(0.2)


def test_invalid_after_timeout_and_valid_again_when_frames_return():
    codec = Codec(P)
    mon = ReceiveMonitor(P, expected=["WHEEL_SPEEDS_FRONT"], recovery_frames=2)
    t = 0.0
    for k in range(5):
        mon.process(wheel_frame(codec, k), t)
        assert mon.update(t) == (k >= 1)       # valid after two good frames
        t += 0.01
    h = mon.health["WHEEL_SPEEDS_FRONT"]
    last = h.last_valid_s
    assert mon.update(last + 0.05) is True     # exactly at the timeout: still valid
    assert mon.update(last + 0.0501) is False  # past it: invalid
    assert h.timeouts == 1
    # frames return (the counter jumped during the outage: resynchronised, not an error)
    codec._counters["WHEEL_SPEEDS_FRONT"] = 13
    for k in range(10, 12):
        t = last + 1.0 + 0.01 * k
        mon.process(wheel_frame(codec, k), t)
    assert mon.update(t) is True and h.counter_errors == 0


def test_error_frames_are_counted_not_fatal():
    mon = ReceiveMonitor(P, expected=["WHEEL_SPEEDS_FRONT"])
    err = can.Message(is_error_frame=True, arbitration_id=0x20000004, data=bytes(8))
    assert mon.process(err, 0.0) is None
    assert mon.totals()["error_frames"] == 1 and mon.totals()["unknown_ids"] == 0


def test_out_of_range_raw_value_is_a_decode_error():
    mon = ReceiveMonitor(P, expected=["V2X_FRICTION_PATCH"])
    codec = Codec(P)
    good = bytearray(codec.encode_payload("V2X_FRICTION_PATCH",
                                          {"PatchId": 1, "StartDistance": 10, "PatchLength": 5, "Mu": 0.3}))
    assert mon.process(can.Message(arbitration_id=0x200, data=good, is_extended_id=False), 0.0) is not None
    bad = bytearray(good)
    bad[7] = 250            # Mu = 2.5, above the DBC maximum 1.5
    bad[1] = (bad[1] & 0xF0) | 1
    from hil_runtime.canio.e2e import crc_cantools
    bad[0] = crc_cantools(bad, P["V2X_FRICTION_PATCH"].e2e_data_id)
    assert mon.process(can.Message(arbitration_id=0x200, data=bad, is_extended_id=False), 0.01) is None
    assert mon.health["V2X_FRICTION_PATCH"].decode_errors == 1


def test_repeated_counter_is_rejected():
    codec = Codec(P)
    mon = ReceiveMonitor(P, expected=["WHEEL_SPEEDS_FRONT"])
    m = wheel_frame(codec, 0)
    assert mon.process(m, 0.0) is not None
    assert mon.process(m, 0.01) is None               # frozen sender: same counter again
    assert mon.health["WHEEL_SPEEDS_FRONT"].counter_errors == 1


def test_frames_of_other_nodes_are_ignored_not_unknown():
    codec = Codec(P)
    mon = ReceiveMonitor(P)        # the runtime's view: it does not receive its own requests
    mon.process(codec.encode("MOTOR_TORQUE_REQUEST", {"TorqueRequestActive": 0, "TorqueRequest": 5}), 0.0)
    assert mon.ignored == 1 and mon.unknown_ids == 0
