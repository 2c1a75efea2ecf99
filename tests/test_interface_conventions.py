"""Interface-map signal conventions of production DBCs, through the real codec, monitor and Inputs:
"no value" raw values (VAL_ SNA ...), validity flags, sign + magnitude, tables, scales and switches, unit
aliases and overrides, several DBC files with the default lockstep pair, and the non-strict DBC fallback.

Synthetic DBCs and maps are written into tmp_path; frames are encoded by cantools or by our codec and
checked by ``ReceiveMonitor`` over the map's own rules. No mocks.
"""
import importlib.util
import math
from pathlib import Path

import can
import cantools
import pytest
import yaml

from hil_runtime.canio.monitor import ReceiveMonitor
from hil_runtime.config.loader import ConfigError
from hil_runtime.interface import load_interface
from hil_runtime.interface.inputs import Inputs

R = 0.304                       # wheel radius [m]
CYCLE_S = 0.01
HEADER = """VERSION ""


NS_ :

BS_:

BU_: CAR HIL

"""

CAR = """
BO_ 256 PEDALS: 8 CAR
 SG_ PEDAL : 0|8@1+ (0.4,0) [0|102] "%" HIL
 SG_ TORQUE : 8|16@1- (0.5,0) [-16384|16383.5] "Nm" HIL
 SG_ STATE : 24|8@1+ (1,0) [0|255] "" HIL
 SG_ GEAR : 32|3@1+ (1,0) [0|7] "" HIL

BO_ 257 STEER: 8 CAR
 SG_ ANGLE : 0|16@1- (0.1,0) [-3276.8|3276.7] "deg" HIL
 SG_ QF : 16|2@1+ (1,0) [0|3] "" HIL
 SG_ ANGLE_MAG : 24|12@1+ (0.1,0) [0|409.5] "deg" HIL
 SG_ ANGLE_SIGN : 36|1@1+ (1,0) [0|1] "" HIL

BO_ 258 BRAKE: 8 CAR
 SG_ BRAKE_STATE : 0|2@1+ (1,0) [0|3] "" HIL
 SG_ ACCEL_PEDAL : 8|8@1+ (0.5,0) [0|100] "%" HIL

BO_ 259 WHEELS: 8 CAR
 SG_ WS_FL : 0|16@1+ (0.01,0) [0|655.35] "Unit_KiloMeterPerHour" HIL
 SG_ WS_FR : 16|16@1+ (0.01,0) [0|655.35] "mph" HIL
 SG_ PATCH_START : 32|16@1+ (1,0) [0|65535] "mm" HIL
 SG_ PATCH_LENGTH : 48|16@1+ (1,0) [0|65535] "Unit_MilliMeter" HIL

VAL_ 256 PEDAL 255 "SNA" 254 "FOO" ;
VAL_ 256 TORQUE -32768 "XYZ_SNA" ;
VAL_ 256 STATE 3 "SNAP" 4 "NOMINAL" ;
VAL_ 256 GEAR 0 "P" 1 "D" 7 "SNA_GEAR" ;
VAL_ 257 QF 0 "INVALID_QF" 1 "VALID" ;
VAL_ 258 BRAKE_STATE 0 "OFF" 1 "ON" 2 "INVALID" ;
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def car_dbc(tmp_path: Path) -> Path:
    return write(tmp_path, "car.dbc", HEADER + CAR)


def load_map(tmp_path: Path, inputs: dict, dbc="car.dbc", name: str = "map.yaml", **top) -> tuple:
    """(the Interface, the map path) of a map with ``inputs`` (cycle_s filled in) over ``dbc``."""
    if dbc == "car.dbc":
        car_dbc(tmp_path)
    spec = {"dbc": dbc, **top, "inputs": {m: {"cycle_s": CYCLE_S, **v} for m, v in inputs.items()}}
    path = write(tmp_path, name, yaml.safe_dump(spec, sort_keys=False))
    return load_interface(path, wheel_radius_m=R), path


def raw_frame(iface, message: str, raw: dict) -> can.Message:
    """A frame of ``message`` from raw signal values (unchecked: SNA raws may lie outside the DBC range)."""
    m = iface.protocol[message].message
    full = {s.name: 0 for s in m.signals} | raw
    return can.Message(arbitration_id=m.frame_id, data=m.encode(full, scaling=False, strict=False),
                       is_extended_id=False)


class Rx:
    """The runtime's receive side of a map: monitor, inputs, and a clock."""

    def __init__(self, iface):
        self.iface = iface
        self.monitor = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
        self.inputs = Inputs(iface, self.monitor)
        self.t = 0.0

    def take(self, msg: can.Message) -> bool:
        self.t += CYCLE_S
        return self.monitor.process(msg, self.t) is not None

    def raw(self, message: str, **raw) -> bool:
        return self.take(raw_frame(self.iface, message, raw))

    def health(self, message: str):
        return self.monitor.health[message]


def send(iface, message: str, values: dict) -> can.Message:
    """The vehicle side: logical values -> DBC values (encode_values) -> our codec's frame."""
    return iface.codec().encode(message, iface.encode_values(message, values))


PEDALS = {"PEDALS": {"signals": {"brake_pedal": "PEDAL", "motor_torque": "TORQUE", "motor_fallback": "STATE"}}}


# ---------------------------------------------------------------------------- "no value" (VAL_ SNA ...)
def test_a_raw_value_named_sna_makes_the_frame_invalid_and_keeps_the_last_good_value(tmp_path):
    iface, _ = load_map(tmp_path, PEDALS)
    assert iface.inputs["brake_pedal"].invalid_values == pytest.approx((255 * 0.4,))
    assert iface.inputs["motor_torque"].invalid_values == (-32768 * 0.5,)       # XYZ_SNA: a suffix counts
    assert iface.inputs["motor_fallback"].invalid_values == ()                  # SNAP is no SNA
    rx = Rx(iface)
    assert rx.raw("PEDALS", PEDAL=100, TORQUE=200, STATE=3)                     # 40 %, 100 Nm
    assert rx.inputs.value("brake_pedal") == pytest.approx(40.0)
    assert rx.inputs.value("motor_fallback") == 3.0
    h = rx.health("PEDALS")
    assert (h.good, h.no_value) == (1, 0)

    assert not rx.raw("PEDALS", PEDAL=255, TORQUE=300, STATE=4)                 # PEDAL SNA: the whole frame
    assert (h.good, h.no_value, h.decode_errors) == (1, 1, 0)
    assert rx.monitor.last_reject == ("PEDALS", "no_value")
    assert rx.inputs.value("brake_pedal") == pytest.approx(40.0)                # the last good values stay
    assert rx.inputs.value("motor_torque") == pytest.approx(100.0)
    assert rx.inputs.value("motor_fallback") == 3.0

    assert not rx.raw("PEDALS", PEDAL=10, TORQUE=-32768)                        # XYZ_SNA
    assert (h.good, h.no_value) == (1, 2)
    assert rx.inputs.value("motor_torque") == pytest.approx(100.0)

    assert rx.raw("PEDALS", PEDAL=254, TORQUE=-32767, STATE=4)                  # FOO is no default name
    assert (h.good, h.no_value) == (2, 2)
    assert rx.inputs.value("brake_pedal") == pytest.approx(101.6)
    assert rx.inputs.value("motor_torque") == pytest.approx(-16383.5)


def test_a_prefix_name_counts_too(tmp_path):
    iface, _ = load_map(tmp_path, {"PEDALS": {"signals": {"gps_fix": "GEAR"}}})
    assert iface.inputs["gps_fix"].invalid_values == (7.0,)                      # SNA_GEAR
    rx = Rx(iface)
    assert rx.raw("PEDALS", GEAR=1) and not rx.raw("PEDALS", GEAR=7)
    assert rx.health("PEDALS").no_value == 1 and rx.inputs.value("gps_fix") == 1.0


def test_an_empty_invalid_list_disables_the_sna_convention(tmp_path):
    iface, _ = load_map(tmp_path, {"PEDALS": {"signals": {"brake_pedal": {"signal": "PEDAL", "invalid": []},
                                                          "motor_torque": "TORQUE"}}})
    assert iface.inputs["brake_pedal"].invalid_values == ()
    rx = Rx(iface)
    assert rx.raw("PEDALS", PEDAL=255, TORQUE=2)
    assert rx.inputs.value("brake_pedal") == pytest.approx(102.0)
    assert rx.health("PEDALS").no_value == 0
    assert not rx.raw("PEDALS", PEDAL=1, TORQUE=-32768)                         # the other signal keeps its SNA


def test_explicit_invalid_raw_values_replace_the_val_names(tmp_path):
    iface, _ = load_map(tmp_path, {"PEDALS": {"signals": {"brake_pedal": {"signal": "PEDAL", "invalid": [0, 250]}}}})
    assert iface.inputs["brake_pedal"].invalid_values == pytest.approx((0.0, 100.0))    # physical: raw x 0.4
    rx = Rx(iface)
    assert rx.raw("PEDALS", PEDAL=255)                                           # SNA no longer listed
    assert not rx.raw("PEDALS", PEDAL=0) and not rx.raw("PEDALS", PEDAL=250)
    assert rx.health("PEDALS").no_value == 2


def test_invalid_names_change_which_val_names_mean_no_value(tmp_path):
    iface, _ = load_map(tmp_path, PEDALS, invalid_names=["foo"])                # case-insensitive
    assert iface.inputs["brake_pedal"].invalid_values == pytest.approx((254 * 0.4,))
    assert iface.inputs["motor_torque"].invalid_values == ()                    # XYZ_SNA: SNA is no longer a name
    rx = Rx(iface)
    assert rx.raw("PEDALS", PEDAL=255, TORQUE=-32768)
    assert not rx.raw("PEDALS", PEDAL=254, TORQUE=2)
    assert rx.health("PEDALS").no_value == 1
    assert rx.inputs.value("brake_pedal") == pytest.approx(102.0)


def test_the_sender_never_encodes_a_no_value_raw_and_its_frames_are_accepted(tmp_path):
    iface, _ = load_map(tmp_path, PEDALS)
    rx = Rx(iface)
    for pedal in (0.0, 12.4, 100.0):
        assert rx.take(send(iface, "PEDALS", {"brake_pedal": pedal, "motor_torque": -7.5, "motor_fallback": 1}))
        assert rx.inputs.value("brake_pedal") == pytest.approx(pedal)
        assert rx.inputs.value("motor_torque") == pytest.approx(-7.5)
    assert rx.health("PEDALS").good == 3


# ---------------------------------------------------------------------------- validity flags
VALID = {"STEER": {"signals": {"steering_wheel_angle": {"signal": "ANGLE", "valid": {"signal": "QF", "values": [1]}}}}}


def test_a_validity_flag_that_is_not_set_makes_the_frame_invalid(tmp_path):
    iface, _ = load_map(tmp_path, VALID)
    rx = Rx(iface)
    assert rx.raw("STEER", ANGLE=123, QF=1)
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(12.3)
    for qf in (0, 2, 3):
        assert not rx.raw("STEER", ANGLE=-50, QF=qf), qf
    h = rx.health("STEER")
    assert (h.good, h.no_value) == (1, 3)
    assert rx.monitor.last_reject == ("STEER", "invalid_flag")
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(12.3)
    assert rx.raw("STEER", ANGLE=-50, QF=1)
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(-5.0)


def test_several_valid_values_and_the_sender_sets_the_flag_itself(tmp_path):
    iface, _ = load_map(tmp_path, {"STEER": {"signals": {"steering_wheel_angle": {
        "signal": "ANGLE", "valid": {"signal": "QF", "values": [2, 1]}}}}})
    assert iface.messages["STEER"].constants["QF"] == 2                         # the first valid value
    assert "QF" not in iface.encode_values("STEER", {"steering_wheel_angle": 30.0})
    msg = send(iface, "STEER", {"steering_wheel_angle": 30.0})
    decoded = iface.protocol["STEER"].message.decode(msg.data, decode_choices=False)
    assert decoded["QF"] == 2 and decoded["ANGLE"] == pytest.approx(30.0)
    rx = Rx(iface)
    assert rx.take(msg) and rx.raw("STEER", ANGLE=10, QF=1) and not rx.raw("STEER", ANGLE=10, QF=3)
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(1.0)


def test_the_sender_sets_a_validity_flag_to_valid(tmp_path):
    iface, _ = load_map(tmp_path, VALID)
    msg = send(iface, "STEER", {"steering_wheel_angle": -45.5})
    assert iface.protocol["STEER"].message.decode(msg.data, decode_choices=False)["QF"] == 1
    rx = Rx(iface)
    assert rx.take(msg)
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(-45.5)


def test_a_validity_flag_that_is_not_in_the_message_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, {"STEER": {"signals": {"steering_wheel_angle": {"signal": "ANGLE",
                                                                          "valid": {"signal": "QFF"}}}}})
    assert err.value.path == "inputs.STEER.signals.steering_wheel_angle.valid.signal"
    assert "did you mean 'QF'" in err.value.message


@pytest.mark.parametrize("signals, key", [
    pytest.param({"steering_wheel_angle": {"signal": "ANGLE", "valid": {"signal": "QF", "values": [5]}}},
                 "steering_wheel_angle.valid.values", id="valid-values"),
    pytest.param({"steering_wheel_angle": {"signal": "ANGLE_MAG", "sign": {"signal": "ANGLE_SIGN", "negative": 2}}},
                 "steering_wheel_angle.sign.negative", id="sign-negative"),
    pytest.param({"brake_pedal": {"signal": "QF", "switch": {"raw": 7, "value": 100}}}, "brake_pedal.switch.raw",
                 id="switch-raw"),
])
def test_a_flag_value_its_dbc_signal_cannot_carry_is_a_config_error(tmp_path, signals, key):
    """QF is 2 bit [0, 3], ANGLE_SIGN 1 bit: such a map could never see a valid frame, nor send one
    (the codec's EncodeError at the first frame); like a constant out of range, refused at start-up."""
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, {"STEER": {"signals": signals}})
    assert err.value.path == f"inputs.STEER.signals.{key}", str(err.value)


# ---------------------------------------------------------------------------- sign + magnitude
@pytest.mark.parametrize("negative", [1, 0])
def test_a_sign_signal_gives_the_magnitude_its_sign_both_ways(tmp_path, negative):
    iface, _ = load_map(tmp_path, {"STEER": {"signals": {"steering_wheel_angle": {
        "signal": "ANGLE_MAG", "sign": {"signal": "ANGLE_SIGN", "negative": negative}}}}})
    b = iface.inputs["steering_wheel_angle"]
    positive = 1 - negative
    assert b.to_runtime(5.0, {"ANGLE_SIGN": negative}) == pytest.approx(-5.0)
    assert b.to_runtime(5.0, {"ANGLE_SIGN": positive}) == pytest.approx(5.0)
    assert iface.encode_values("STEER", {"steering_wheel_angle": -5.0}) == \
        pytest.approx({"ANGLE_MAG": 5.0, "ANGLE_SIGN": negative})
    assert iface.encode_values("STEER", {"steering_wheel_angle": 5.0}) == \
        pytest.approx({"ANGLE_MAG": 5.0, "ANGLE_SIGN": positive})
    rx = Rx(iface)
    assert rx.raw("STEER", ANGLE_MAG=50, ANGLE_SIGN=negative)
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(-5.0)
    assert rx.raw("STEER", ANGLE_MAG=50, ANGLE_SIGN=positive)
    assert rx.inputs.value("steering_wheel_angle") == pytest.approx(5.0)
    for value in (-5.0, 5.0, -123.4, 0.0, 409.5, -409.5):                       # codec -> monitor -> Inputs
        msg = send(iface, "STEER", {"steering_wheel_angle": value})
        decoded = iface.protocol["STEER"].message.decode(msg.data, decode_choices=False)
        assert decoded["ANGLE_MAG"] == pytest.approx(abs(value))
        assert rx.take(msg) and rx.inputs.value("steering_wheel_angle") == pytest.approx(value), value


def test_a_sign_signal_that_is_already_mapped_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, {"STEER": {"signals": {
            "steering_wheel_angle": {"signal": "ANGLE_MAG", "sign": {"signal": "ANGLE_SIGN"}},
            "motor_fallback": "ANGLE_SIGN"}}})
    assert err.value.path == "inputs.STEER.signals.motor_fallback.signal"


# ---------------------------------------------------------------------------- table, scale, switch
def _pedal(tmp_path, **conversion):
    iface, _ = load_map(tmp_path, {"BRAKE": {"signals": {"driver_torque": {"signal": "ACCEL_PEDAL", **conversion}}}})
    return iface


def test_a_table_maps_pedal_percent_to_torque_and_back(tmp_path):
    iface = _pedal(tmp_path, table=[[0, 0], [100, 280]])
    b = iface.inputs["driver_torque"]
    assert b.to_runtime(50.0) == pytest.approx(140.0) and b.to_runtime(100.0) == pytest.approx(280.0)
    assert b.to_dbc(140.0) == pytest.approx(50.0)
    assert iface.encode_values("BRAKE", {"driver_torque": 140.0}) == pytest.approx({"ACCEL_PEDAL": 50.0})
    assert not iface.warnings                                                   # covers the DBC range
    rx = Rx(iface)
    assert rx.raw("BRAKE", ACCEL_PEDAL=100)                                     # 50 %
    assert rx.inputs.value("driver_torque") == pytest.approx(140.0)
    assert rx.take(send(iface, "BRAKE", {"driver_torque": 70.0}))
    assert rx.inputs.value("driver_torque") == pytest.approx(70.0)


def test_a_falling_three_point_table_interpolates_and_inverts(tmp_path):
    iface = _pedal(tmp_path, table=[[0, 300], [20, 250], [100, 0]])
    b = iface.inputs["driver_torque"]
    assert b.to_runtime(10.0) == pytest.approx(275.0) and b.to_runtime(60.0) == pytest.approx(125.0)
    assert b.to_dbc(125.0) == pytest.approx(60.0) and b.to_dbc(275.0) == pytest.approx(10.0)
    rx = Rx(iface)
    assert rx.take(send(iface, "BRAKE", {"driver_torque": 125.0}))
    assert rx.inputs.value("driver_torque") == pytest.approx(125.0)


def test_a_table_short_of_the_dbc_range_warns(tmp_path):
    iface = _pedal(tmp_path, table=[[0, 0], [50, 140]])
    (warning,) = iface.warnings
    assert "ACCEL_PEDAL" in warning and "0..50" in warning and "[0, 100]" in warning
    assert iface.inputs["driver_torque"].to_runtime(80.0) == pytest.approx(140.0)      # held at the end


@pytest.mark.parametrize("table, text", [
    ([[0, 0], [50, 300], [100, 280]], "strictly monotone"),
    ([[0, 0], [100, 280], [50, 140]], "must increase strictly"),
    ([[0, 0], [0, 280]], "must increase strictly"),
    ([[0, 0]], "at least two"),
])
def test_a_table_that_is_not_monotone_is_a_config_error_naming_the_key(tmp_path, table, text):
    with pytest.raises(ConfigError) as err:
        _pedal(tmp_path, table=table)
    assert err.value.path == "inputs.BRAKE.signals.driver_torque.table"
    assert text in err.value.message
    assert str(tmp_path / "map.yaml") in str(err.value)


def test_a_scale_states_the_conversion_itself(tmp_path):
    iface = _pedal(tmp_path, scale=2.8)
    assert iface.inputs["driver_torque"].to_runtime(50.0) == pytest.approx(140.0)
    assert iface.encode_values("BRAKE", {"driver_torque": 140.0}) == pytest.approx({"ACCEL_PEDAL": 50.0})
    rx = Rx(iface)
    assert rx.raw("BRAKE", ACCEL_PEDAL=100)
    assert rx.inputs.value("driver_torque") == pytest.approx(140.0)


def test_without_a_conversion_percent_does_not_convert_to_torque(tmp_path):
    with pytest.raises(ConfigError) as err:
        _pedal(tmp_path)
    assert err.value.path == "inputs.BRAKE.signals.driver_torque.unit"
    assert "scale: or table:" in err.value.message


@pytest.mark.parametrize("conversion, key", [
    ({"scale": 2.8, "table": [[0, 0], [100, 280]]}, "table"),
    ({"scale": 2.8, "switch": {"raw": 1}}, "switch"),
    ({"table": [[0, 0], [100, 280]], "switch": {"raw": 1}}, "switch"),
    ({"scale": 0}, "scale"),
])
def test_two_conversions_or_a_zero_scale_is_a_config_error(tmp_path, conversion, key):
    with pytest.raises(ConfigError) as err:
        _pedal(tmp_path, **conversion)
    assert err.value.path == f"inputs.BRAKE.signals.driver_torque.{key}"


GEAR = 10.0


@pytest.mark.parametrize("logical, signal, conversion, raw, expected, key", [
    # a pedal table in wheel Nm: the motor gets 1 / gear ratio of it (as scale: does, 2.8 x 50 / 10 = 14)
    pytest.param("driver_torque", "ACCEL_PEDAL", {"table": [[0, 0], [100, 280]], "at": "wheel"}, 50.0, 140.0 / GEAR,
                 "at", id="table+at"),
    pytest.param("driver_torque", "ACCEL_PEDAL", {"scale": 2.8, "at": "wheel"}, 50.0, 140.0 / GEAR, "at",
                 id="scale+at"),
    # offset: added to the raw value before conversion (scale: 2.8 x (50 + 10) = 168)
    pytest.param("driver_torque", "ACCEL_PEDAL", {"table": [[0, 0], [100, 280]], "offset": 10}, 50.0, 168.0,
                 "offset", id="table+offset"),
    pytest.param("driver_torque", "ACCEL_PEDAL", {"scale": 2.8, "offset": 10}, 50.0, 168.0, "offset",
                 id="scale+offset"),
    # sign: -1 turns the runtime's direction (a table takes it: -140)
    pytest.param("driver_torque", "ACCEL_PEDAL", {"table": [[0, 0], [100, 280]], "sign": -1}, 50.0, -140.0, "sign",
                 id="table+sign"),
    pytest.param("brake_pedal", "BRAKE_STATE", {"switch": {"raw": 1, "value": 100}, "sign": -1}, 1.0, -100.0, "sign",
                 id="switch+sign"),
])
def test_a_table_or_switch_applies_or_refuses_at_offset_and_sign(tmp_path, logical, signal, conversion, raw,
                                                                  expected, key):
    """A key the map gives is never dropped silently: the conversion honours it, or the map is refused there."""
    car_dbc(tmp_path)
    spec = {"dbc": "car.dbc", "inputs": {"BRAKE": {"cycle_s": CYCLE_S,
                                                   "signals": {logical: {"signal": signal, **conversion}}}}}
    path = write(tmp_path, "map.yaml", yaml.safe_dump(spec))
    try:
        iface = load_interface(path, wheel_radius_m=R, gear_ratio=GEAR)
    except ConfigError as err:
        assert err.path == f"inputs.BRAKE.signals.{logical}.{key}", str(err)
        return
    got = iface.inputs[logical].to_runtime(raw)
    assert got == pytest.approx(expected), f"{conversion}: {key} ignored, {raw} reads {got}"


def test_a_switch_reads_a_two_state_signal(tmp_path):
    iface, _ = load_map(tmp_path, {"BRAKE": {"signals": {"brake_pedal": {
        "signal": "BRAKE_STATE", "switch": {"raw": 1, "value": 100}}}}})
    b = iface.inputs["brake_pedal"]
    assert (b.to_runtime(1.0), b.to_runtime(0.0)) == (100.0, 0.0)
    assert iface.encode_values("BRAKE", {"brake_pedal": 30.0}) == {"BRAKE_STATE": 1}
    assert iface.encode_values("BRAKE", {"brake_pedal": 0.0}) == {"BRAKE_STATE": 0}
    rx = Rx(iface)
    assert rx.raw("BRAKE", BRAKE_STATE=1) and rx.inputs.value("brake_pedal") == 100.0
    assert rx.raw("BRAKE", BRAKE_STATE=0) and rx.inputs.value("brake_pedal") == 0.0
    assert not rx.raw("BRAKE", BRAKE_STATE=2)                                   # VAL_ 2 "INVALID": no value
    assert rx.health("BRAKE").no_value == 1 and rx.inputs.value("brake_pedal") == 0.0
    msg = send(iface, "BRAKE", {"brake_pedal": 30.0})                           # any value > 0: on
    assert iface.protocol["BRAKE"].message.decode(msg.data, decode_choices=False)["BRAKE_STATE"] == 1
    assert rx.take(msg) and rx.inputs.value("brake_pedal") == 100.0


def test_a_switch_on_raw_zero_inverts(tmp_path):
    iface, _ = load_map(tmp_path, {"BRAKE": {"signals": {"brake_pedal": {
        "signal": "BRAKE_STATE", "switch": {"raw": 0, "value": 100}, "invalid": []}}}})
    assert iface.encode_values("BRAKE", {"brake_pedal": 50.0}) == {"BRAKE_STATE": 0}
    assert iface.encode_values("BRAKE", {"brake_pedal": 0.0}) == {"BRAKE_STATE": 1}
    rx = Rx(iface)
    assert rx.raw("BRAKE", BRAKE_STATE=0) and rx.inputs.value("brake_pedal") == 100.0
    assert rx.raw("BRAKE", BRAKE_STATE=1) and rx.inputs.value("brake_pedal") == 0.0


# ---------------------------------------------------------------------------- units
def test_dbc_unit_aliases_convert(tmp_path):
    iface, _ = load_map(tmp_path, {"WHEELS": {"signals": {"wheel_speed_fl": "WS_FL", "v2x_start": "PATCH_START",
                                                          "v2x_length": "PATCH_LENGTH"}}})
    assert not iface.warnings
    assert iface.inputs["wheel_speed_fl"].unit == "km/h"                        # Unit_KiloMeterPerHour
    assert iface.inputs["v2x_start"].unit == "mm" and iface.inputs["v2x_length"].unit == "mm"
    rx = Rx(iface)
    assert rx.raw("WHEELS", WS_FL=3600, PATCH_START=12500, PATCH_LENGTH=800)
    assert rx.inputs.value("wheel_speed_fl") == pytest.approx(10.0 / R)          # 36 km/h = 10 m/s
    assert rx.inputs.value("v2x_start") == pytest.approx(12.5)
    assert rx.inputs.value("v2x_length") == pytest.approx(0.8)


def test_a_map_unit_overrides_the_dbc_unit_with_a_warning(tmp_path):
    iface, path = load_map(tmp_path, {"WHEELS": {"signals": {"wheel_speed_fr": {"signal": "WS_FR", "unit": "km/h"}}}})
    (warning,) = iface.warnings
    assert "WS_FR" in warning and "'mph'" in warning and "'km/h'" in warning and str(path) in warning
    rx = Rx(iface)
    assert rx.raw("WHEELS", WS_FR=3600)
    assert rx.inputs.value("wheel_speed_fr") == pytest.approx(10.0 / R)          # as km/h, not 36 mph
    assert not math.isclose(rx.inputs.value("wheel_speed_fr"), 36 * 0.44704 / R)


def test_the_unit_override_warning_names_the_signals_key(tmp_path):
    iface, path = load_map(tmp_path, {"WHEELS": {"signals": {"wheel_speed_fr": {"signal": "WS_FR", "unit": "km/h"}}}})
    (warning,) = iface.warnings
    assert warning.startswith(f"{path}: inputs.WHEELS.signals.wheel_speed_fr.unit: "), warning


def test_the_map_unit_equal_to_the_dbc_unit_or_an_alias_of_it_gives_no_warning(tmp_path):
    iface, _ = load_map(tmp_path, {"WHEELS": {"signals": {"wheel_speed_fl": {"signal": "WS_FL", "unit": "kph"},
                                                          "wheel_speed_fr": {"signal": "WS_FR", "unit": "MPH"}}}})
    assert iface.warnings == ()
    assert iface.inputs["wheel_speed_fr"].to_runtime(36.0) == pytest.approx(36 * 0.44704 / R)


def test_a_unit_that_does_not_convert_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, {"WHEELS": {"signals": {"v2x_start": {"signal": "WS_FL"}}}})
    assert err.value.path == "inputs.WHEELS.signals.v2x_start.unit"
    assert "km/h" in err.value.message


# ---------------------------------------------------------------------------- several DBC files, lockstep
A_DBC = """
BO_ 300 A_WHEELS: 8 CAR
 SG_ A_FL : 0|16@1+ (0.01,0) [0|655.35] "km/h" HIL
 SG_ A_FR : 16|16@1+ (0.01,0) [0|655.35] "km/h" HIL

BO_ 310 SHARED: 2 CAR
 SG_ S : 0|16@1+ (1,0) [0|65535] "" HIL
"""
B_DBC = """
BO_ 301 B_IMU: 8 CAR
 SG_ B_AX : 0|16@1- (0.001,0) [-32.768|32.767] "m/s^2" HIL
 SG_ B_YAW : 16|16@1- (0.01,0) [-327.68|327.67] "deg/s" HIL

BO_ 310 SHARED: 2 CAR
 SG_ S : 0|16@1+ (1,0) [0|65535] "" HIL
"""
B_CLASH = """
BO_ 301 B_IMU: 8 CAR
 SG_ B_AX : 0|16@1- (0.001,0) [-32.768|32.767] "m/s^2" HIL

BO_ 310 OTHER_SHARED: 4 CAR
 SG_ T : 0|32@1+ (1,0) [0|4294967295] "" HIL
"""
TWO = {"A_WHEELS": {"signals": {"wheel_speed_fl": "A_FL", "wheel_speed_fr": "A_FR"}},
       "B_IMU": {"signals": {"accel_x": "B_AX", "yaw_rate": "B_YAW"}}}


def test_a_map_over_two_dbc_files_maps_messages_of_both_and_gets_the_lockstep_pair(tmp_path):
    write(tmp_path, "a.dbc", HEADER + A_DBC)
    write(tmp_path, "b.dbc", HEADER + B_DBC)
    iface, _ = load_map(tmp_path, {**TWO, "SHARED": {"signals": {"motor_fallback": "S"}}}, dbc=["a.dbc", "b.dbc"])
    assert iface.messages["A_WHEELS"].spec.source.endswith("a.dbc")
    assert iface.messages["B_IMU"].spec.source.endswith("b.dbc")
    assert iface.tick.name == "SIM_TICK" and iface.ack.name == "RUNTIME_ACK"      # dbc/hil_lockstep.dbc
    assert iface.tick.frame_id == 1 and iface.messages["SIM_TICK"].role == "tick"
    assert any(p.endswith("hil_lockstep.dbc") for p in iface.protocol.paths)
    rx = Rx(iface)
    assert rx.take(send(iface, "A_WHEELS", {"wheel_speed_fl": 10.0, "wheel_speed_fr": 11.0}))
    assert rx.take(send(iface, "B_IMU", {"accel_x": -2.5, "yaw_rate": 0.5}))
    assert rx.inputs.value("wheel_speed_fr") == pytest.approx(11.0, abs=0.01 / 3.6 / R)
    assert rx.inputs.value("accel_x") == pytest.approx(-2.5)
    assert rx.inputs.value("yaw_rate") == pytest.approx(0.5, abs=0.01 * math.pi / 180)


def test_one_id_with_two_layouts_in_two_files_is_a_config_error_naming_both(tmp_path):
    a = write(tmp_path, "a.dbc", HEADER + A_DBC)
    b = write(tmp_path, "b.dbc", HEADER + B_CLASH)
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, TWO | {"B_IMU": {"signals": {"accel_x": "B_AX"}}}, dbc=["a.dbc", "b.dbc"])
    assert err.value.path == "dbc"
    text = err.value.message
    assert str(a.resolve()) in text and str(b.resolve()) in text, text
    assert "0x136" in text and "SHARED" in text and "OTHER_SHARED" in text


def test_a_clash_between_two_car_files_does_not_suggest_a_lockstep_section(tmp_path):
    write(tmp_path, "a.dbc", HEADER + A_DBC)
    write(tmp_path, "b.dbc", HEADER + B_CLASH)
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, {"A_WHEELS": TWO["A_WHEELS"]}, dbc=["a.dbc", "b.dbc"])
    assert "lockstep" not in err.value.message, err.value.message     # neither file has the lockstep pair's IDs


def test_a_car_dbc_whose_id_clashes_with_the_lockstep_pair_suggests_a_lockstep_section(tmp_path):
    write(tmp_path, "car1.dbc", HEADER + A_DBC + """
BO_ 1 CAR_STATUS: 8 CAR
 SG_ STATUS : 0|8@1+ (1,0) [0|255] "" HIL
""")
    with pytest.raises(ConfigError) as err:
        load_map(tmp_path, {"A_WHEELS": TWO["A_WHEELS"]}, dbc="car1.dbc")
    assert err.value.path == "dbc"
    assert "0x1" in err.value.message and "SIM_TICK" in err.value.message and "CAR_STATUS" in err.value.message
    assert "lockstep: section" in err.value.message


def test_with_a_lockstep_section_the_default_pair_is_not_added(tmp_path):
    write(tmp_path, "car1.dbc", HEADER + A_DBC + """
BO_ 1 CAR_STATUS: 8 CAR
 SG_ STATUS : 0|8@1+ (1,0) [0|255] "" HIL

BO_ 1000 MY_TICK: 8 CAR
 SG_ N : 0|32@1+ (1,0) [0|4294967295] "" HIL
 SG_ T : 32|32@1+ (0.001,0) [0|4294967.295] "s" HIL

BO_ 1001 MY_ACK: 8 HIL
 SG_ N : 0|32@1+ (1,0) [0|4294967295] "" CAR
 SG_ ST : 32|8@1+ (1,0) [0|255] "" CAR
 SG_ FR : 40|16@1+ (1,0) [0|65535] "" CAR
""")
    lockstep = {"tick": {"message": "MY_TICK", "cycle_s": 0.01, "signals": {"tick_index": "N", "sim_time": "T"}},
                "ack": {"message": "MY_ACK", "cycle_s": 0.01,
                        "signals": {"tick_index": "N", "ack_status": "ST", "frames_received": "FR"}}}
    iface, _ = load_map(tmp_path, {"A_WHEELS": TWO["A_WHEELS"]}, dbc="car1.dbc", lockstep=lockstep)
    assert (iface.tick.name, iface.ack.name) == ("MY_TICK", "MY_ACK")
    assert "SIM_TICK" not in iface.protocol.by_name and iface.protocol.by_id[1].name == "CAR_STATUS"


# ---------------------------------------------------------------------------- non-strict DBC fallback
@pytest.mark.skipif(importlib.util.find_spec("opendbc") is None, reason="needs the opendbc package")
def test_a_map_over_opendbcs_vw_mqb_loads_non_strict_and_warns_of_the_overlap(tmp_path):
    iface, _ = load_map(tmp_path, {"ESP_19": {"signals": {"wheel_speed_fl": "ESP_VL_Radgeschw_02",
                                                          "wheel_speed_rr": "ESP_HR_Radgeschw_02"}}},
                        dbc="opendbc:vw_mqb.dbc")
    pla = [w for w in iface.warnings if "PLA_01" in w]
    assert pla and all("overlap" in w for w in pla)
    assert any("PLA_Bremsmoment" in w and "PLA_Bremsverzoegerung" in w for w in pla)
    assert iface.inputs["wheel_speed_fl"].unit == "km/h"                        # Unit_KiloMeterPerHour
    assert iface.tick.name == "SIM_TICK"
    # real frames of the car's ESP_19 as cantools encodes them over the same file
    db = cantools.database.load_file(iface.messages["ESP_19"].spec.source, strict=False)
    m = db.get_message_by_name("ESP_19")
    data = m.encode({"ESP_HL_Radgeschw_02": 0, "ESP_HR_Radgeschw_02": 18.0, "ESP_VL_Radgeschw_02": 36.0,
                     "ESP_VR_Radgeschw_02": 0})
    rx = Rx(iface)
    assert rx.take(can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False))
    assert rx.inputs.value("wheel_speed_fl") == pytest.approx(10.0 / R)
    assert rx.inputs.value("wheel_speed_rr") == pytest.approx(5.0 / R)
