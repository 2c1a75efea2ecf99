"""Receive monitor: AUTOSAR E2E check results, the E2E state machine with its window, timeouts,
repeats, lost frames, unknown IDs, error frames, out-of-range values (real frames from the codec)."""
import can
import pytest

from hil_runtime.canio.e2e import crc_cantools
from hil_runtime.canio.monitor import (E2E_OK, E2E_OK_SOME_LOST, E2E_REPEATED, E2E_WRONG_SEQUENCE, SM_INVALID,
                                       SM_NODATA, SM_VALID, E2EWindow, ReceiveMonitor)
from hil_runtime.interface import load_interface

IFACE = load_interface()            # the default map of dbc/hil_vehicle.dbc
P = IFACE.protocol
RULES = IFACE.rx_rules("runtime")
NAME = "WHEEL_SPEEDS_FRONT"


def only(*names):
    return {n: RULES[n] for n in names}


def wheel_frame(codec, k, counter=None):
    return codec.encode(NAME, {"WheelSpeedFL": 1.0, "WheelSpeedFR": 1.0 + 0.01 * k}, counter=counter)


def corrupt(msg):
    data = bytearray(msg.data)
    data[3] ^= 0x40          # a bit flip: the CRC no longer matches
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)


def feed(mon, msgs, t0=0.0, dt=0.01):
    """Process frames one per cycle; returns the validity after each."""
    out = []
    for i, m in enumerate(msgs):
        t = t0 + i * dt
        mon.process(m, t)
        mon.update(t)
        out.append(mon.valid(NAME))
    return out


def test_timeout_is_a_multiple_of_the_dbc_cycle_time_and_configurable():
    mon = ReceiveMonitor(P, RULES)
    assert mon.health[NAME].timeout_s == pytest.approx(5 * 0.010)
    assert mon.health["GPS_LATITUDE"].timeout_s == pytest.approx(5 * 0.100)
    assert mon.health["V2X_FRICTION_PATCH"].timeout_s is None          # event frame
    assert ReceiveMonitor(P, RULES, timeout_factor=10).health["DRIVER_DEMAND"].timeout_s == pytest.approx(0.2)


def test_nodata_after_timeout_and_valid_again_two_frames_after_they_return():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, only(NAME))
    assert feed(mon, [wheel_frame(codec, k) for k in range(5)]) == [False, True, True, True, True]
    h = mon.health[NAME]
    last = h.last_valid_s
    assert mon.update(last + 0.05) is True     # exactly at the timeout: still valid
    assert h.held(last + 0.05)                 # ... but its values are held, not fresh
    assert mon.update(last + 0.0501) is False  # past it: no data
    assert h.state == SM_NODATA and h.timeouts == 1
    # frames return with a counter that moved on during the outage: resynchronised, not an error
    codec._counters[NAME] = 13
    assert feed(mon, [wheel_frame(codec, k) for k in range(3)], t0=last + 1.0) == [False, True, True]
    assert h.counter_errors == 0 and h.lost == 0


def test_one_crc_error_is_tolerated_a_burst_is_not_and_recovery_needs_clean_frames():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, only(NAME))
    h = mon.health[NAME]
    feed(mon, [wheel_frame(codec, k) for k in range(6)])
    one = feed(mon, [corrupt(wheel_frame(codec, 6))] + [wheel_frame(codec, k) for k in range(7, 10)], t0=0.06)
    assert one == [True] * 4 and h.crc_errors == 1
    assert h.counter_errors == 0                    # the first good frame after the bad one is accepted
    burst = [corrupt(wheel_frame(codec, k)) for k in range(10, 13)] + [wheel_frame(codec, k) for k in range(13, 18)]
    v = feed(mon, burst, t0=0.10)
    assert v[:2] == [True, False]                   # invalid at the second error in the window of 4
    assert v[2:5] == [False, False, False] and v[5:] == [True, True, True]   # valid at the third clean frame
    assert h.crc_errors == 4 and h.counter_errors == 0 and h.invalid_transitions == 1


def test_repeated_frame_is_discarded_not_an_error():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, only(NAME))
    feed(mon, [wheel_frame(codec, k) for k in range(3)])
    h = mon.health[NAME]
    dup = wheel_frame(codec, 3)
    assert mon.process(dup, 0.03) is not None
    values = dict(h.values)
    assert mon.process(dup, 0.035) is None          # the same frame again
    assert h.last_status == E2E_REPEATED and h.repeated == 1 and h.rejected == 0
    assert h.values == values and h.valid
    assert mon.process(wheel_frame(codec, 4), 0.04) is not None and h.last_status == E2E_OK


def test_lost_frames_by_the_counter():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, only(NAME))
    h = mon.health[NAME]
    feed(mon, [wheel_frame(codec, k, counter=k) for k in range(4)])
    mon.process(wheel_frame(codec, 5, counter=5), 0.05)           # 3 -> 5: one lost
    assert h.last_status == E2E_OK_SOME_LOST and h.lost == 1 and h.valid
    mon.process(wheel_frame(codec, 9, counter=9), 0.09)           # 5 -> 9: three lost, too many
    assert h.last_status == E2E_WRONG_SEQUENCE and h.counter_errors == 1 and h.valid
    assert h.values["WheelSpeedFR"] == pytest.approx(1.09)        # its data is still taken
    assert h.errors_in_window == 0                                # and it is no error in the window


def test_out_of_range_value_counts_for_the_window_and_keeps_the_counter():
    mon = ReceiveMonitor(P, only("MOTOR_STATUS"))
    codec = IFACE.codec()
    frame = lambda tq, c: codec.encode("MOTOR_STATUS", {"FallbackActive": 0, "MotorTorqueActual": tq,
                                                        "MotorSpeed": 100}, counter=c)
    assert mon.process(frame(30.0, 0), 0.0) is not None
    bad = bytearray(frame(30.0, 1).data)
    bad[2], bad[3] = 0x50, 0x46        # MotorTorqueActual 1800 Nm, above the DBC maximum 400; CRC and counter valid
    bad[0] = crc_cantools(bad, IFACE.messages["MOTOR_STATUS"].protection.data_id)
    assert mon.process(can.Message(arbitration_id=0x150, data=bad, is_extended_id=False), 0.01) is None
    h = mon.health["MOTOR_STATUS"]
    assert h.decode_errors == 1 and h.errors_in_window == 1
    assert mon.process(frame(40.0, 2), 0.02) is not None and h.last_status == E2E_OK   # counter 1 -> 2


def test_unknown_ids_and_error_frames_are_counted_never_a_fault():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, only(NAME))
    foreign = can.Message(arbitration_id=0x7E5, data=bytes(8), is_extended_id=False)
    err = can.Message(is_error_frame=True, arbitration_id=0x20000004, data=bytes(8))
    validity = []
    for k in range(30):
        for _ in range(10):
            assert mon.process(foreign, 0.01 * k) is None
        mon.process(err, 0.01 * k)
        mon.process(wheel_frame(codec, k), 0.01 * k)
        mon.update(0.01 * k)
        validity.append(mon.valid(NAME))
    assert validity == [False] + [True] * 29
    t = mon.totals()
    assert t["unknown_ids"] == 300 and t["error_frames"] == 30 and mon.rejected == 0


def test_frames_of_other_nodes_are_ignored_not_unknown():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, RULES)        # the runtime's view: it does not receive its own requests
    mon.process(codec.encode("MOTOR_TORQUE_REQUEST", {"TorqueRequestActive": 0, "TorqueRequest": 5}), 0.0)
    assert mon.ignored == 1 and mon.unknown_ids == 0


def test_window_thresholds_per_message():
    codec = IFACE.codec()
    strict = E2EWindow(window_size=4, max_error_valid=0)
    mon = ReceiveMonitor(P, only(NAME, "WHEEL_SPEEDS_REAR"), windows={NAME: strict})
    feed(mon, [wheel_frame(codec, k) for k in range(4)])
    mon.process(corrupt(wheel_frame(codec, 4)), 0.04)
    assert mon.health[NAME].state == SM_INVALID              # no error tolerated for this one
    assert mon.health["WHEEL_SPEEDS_REAR"].window is not mon.health[NAME].window
    with pytest.raises(KeyError, match="GPS_NOPE"):
        ReceiveMonitor(P, only(NAME), windows={"GPS_NOPE": strict})
    assert E2EWindow(window_size=2, min_ok_valid=3).validate()[0] == "min_ok_valid"


def test_state_valid_means_valid():
    codec = IFACE.codec()
    mon = ReceiveMonitor(P, only(NAME))
    feed(mon, [wheel_frame(codec, k) for k in range(2)])
    assert mon.health[NAME].state == SM_VALID
