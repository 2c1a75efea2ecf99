"""Interface maps: resolution and its errors, units, bit positions in both byte orders, protections of
another layout (profile 5, counter only) through the real codec and monitor, `hil interface check`,
and no name of the project's DBC left in the runtime or simulator code outside the default map."""
import ast
import math
import random
from pathlib import Path

import can
import pytest
from cantools.autosar.end_to_end import check_profile5_crc

from hil_runtime.canio.monitor import ReceiveMonitor
from hil_runtime.canio.protection import signal_bits
from hil_runtime.cli import main
from hil_runtime.config.loader import ConfigError
from hil_runtime.interface import load_interface
from hil_runtime.interface.units import factor

ROOT = Path(__file__).resolve().parents[1]
R = 0.304                                   # tell_ev wheel radius [m]
EX = load_interface("example_vehicle", wheel_radius_m=R)
DEFAULT = load_interface(wheel_radius_m=R)


def test_units_convert_with_their_factors_and_refuse_other_dimensions():
    assert factor("km/h", "m/s") == pytest.approx(1 / 3.6)
    assert factor("km/h", "rad/s", wheel_radius_m=0.3) == pytest.approx(1 / 3.6 / 0.3)
    assert factor("rpm", "rad/s") == pytest.approx(2 * math.pi / 60)
    assert factor("deg/s", "rad/s") == pytest.approx(math.pi / 180)
    assert factor("kPa", "bar") == pytest.approx(0.01)
    assert factor("m/s²", "m/s^2") == 1.0 and factor("°/s", "deg/s") == 1.0
    with pytest.raises(ValueError, match="'km/h' \\(speed\\) does not convert to 'rad' \\(angle\\)"):
        factor("km/h", "rad")
    with pytest.raises(ValueError, match="unknown unit 'furlong'"):
        factor("furlong", "m")


@pytest.mark.parametrize("iface", [DEFAULT, EX], ids=["hil_vehicle", "example_vehicle"])
def test_signal_bits_read_and_write_what_cantools_decodes_in_both_byte_orders(iface):
    rng = random.Random(3)
    for msg in iface.protocol.db.messages:
        for _ in range(20):
            data = bytearray(rng.getrandbits(8) for _ in range(msg.length))
            raw = msg.decode(bytes(data), decode_choices=False, scaling=False)
            for sig in msg.signals:
                bits = signal_bits(sig, msg.length)
                value = bits.read(data) if not sig.is_signed else None
                if value is not None:
                    assert value == raw[sig.name], (msg.name, sig.name)
                new = rng.getrandbits(sig.length)
                copy = bytearray(data)
                bits.write(copy, new)
                again = msg.decode(bytes(copy), decode_choices=False, scaling=False)
                want = new - (1 << sig.length) if sig.is_signed and new >> (sig.length - 1) else new
                assert again[sig.name] == want, (msg.name, sig.name)
                assert all(again[o.name] == raw[o.name] for o in msg.signals
                           if o.name != sig.name and not _overlap(o, sig, msg.length))


def _overlap(a, b, n):
    ba, bb = signal_bits(a, n), signal_bits(b, n)
    return (ba.big_endian == bb.big_endian and (ba.mask << ba.shift) & (bb.mask << bb.shift)) or \
        ba.big_endian != bb.big_endian


def test_example_map_resolves_units_signs_constants_and_protections():
    ws = EX.inputs["wheel_speed_fl"]
    assert (ws.message, ws.signal, ws.unit) == ("WHL_SPD", "WHL_SPD_FL", "km/h")
    assert ws.to_runtime(36.0) == pytest.approx(10.0 / R)              # 36 km/h -> 10 m/s -> rad/s
    assert EX.inputs["yaw_rate"].to_runtime(10.0) == pytest.approx(-math.radians(10.0))   # clockwise DBC
    assert EX.inputs["accel_x"].to_runtime(0.5) == pytest.approx(0.5 * 9.81)
    assert EX.inputs["brake_pressure"].to_runtime(1500.0) == pytest.approx(15.0)
    assert EX.inputs["motor_speed"].to_runtime(100.0) == pytest.approx(100.0 * 60 / (2 * math.pi))
    cmd = EX.messages["RCP_MOT_CMD"]
    assert cmd.constants == {"RCP_CtrlMode": 2, "RCP_GearLimit": 1, "RCP_TrqRateLim": 20000}
    assert (cmd.protection.kind, cmd.protection.data_id, cmd.protection.counter_modulo) == ("e2e_profile5", 4662, 256)
    assert EX.messages["WHL_SPD"].protection.kind == "counter" and EX.messages["WHL_SPD"].timeout_s == 0.05
    assert EX.messages["DRV_INPUT"].timeout_s == 0.1 and EX.messages["V2X_MU"].timeout_s is None
    assert {m.name for m in EX.sent_by_runtime()} == {"RCP_MOT_CMD", "RCP_BRK_CMD", "RCP_STATUS", "RCP_SYNC_ACK"}


def test_profile5_command_frames_carry_cantools_crc_counter_and_constants():
    codec = EX.codec()
    for k in range(300):
        values = EX.encode_values("RCP_MOT_CMD", {"torque_request": -100.25 + k, "torque_request_active": 1})
        msg = codec.encode("RCP_MOT_CMD", values)
        assert check_profile5_crc(bytes(msg.data), 4662)
        dec = EX.protocol["RCP_MOT_CMD"].message.decode(bytes(msg.data), decode_choices=False)
        assert dec["RCP_MOT_Cnt"] == k % 256 and dec["RCP_TrqReq"] == pytest.approx(-100.25 + k)
        assert (dec["RCP_CtrlMode"], dec["RCP_GearLimit"], dec["RCP_TrqRateLim"]) == (2, 1, 20000)


def test_monitor_checks_profile5_crc_and_alive_counters_of_the_example_layout():
    codec = EX.codec()
    mon = ReceiveMonitor(EX.protocol, EX.rx_rules("runtime"))

    def dyn(k):
        return codec.encode("VEH_DYN", EX.encode_values("VEH_DYN", {"accel_x": 1.0, "accel_y": 0.0,
                                                                    "yaw_rate": 0.1}), timestamp=k)
    for k in range(3):
        assert mon.process(dyn(k), 0.01 * k) is not None
    assert mon.valid("VEH_DYN") and mon.health["VEH_DYN"].values["YawRateCW"] == pytest.approx(-5.73, abs=0.01)
    bad = dyn(3)
    flipped = bytearray(bad.data)
    flipped[5] ^= 0x10                      # a payload bit: the profile-5 CRC no longer matches
    assert mon.process(can.Message(arbitration_id=bad.arbitration_id, data=flipped, is_extended_id=False), 0.03) is None
    assert mon.health["VEH_DYN"].crc_errors == 1 and mon.last_reject == ("VEH_DYN", "crc_error")
    # counter-only protection: a jump of the 4-bit alive counter is a WRONG_SEQUENCE, a repeat is discarded
    ws = lambda c: codec.encode("WHL_SPD", EX.encode_values("WHL_SPD", {f"wheel_speed_{w}": 10.0 for w in
                                                                        ("fl", "fr", "rl", "rr")}), counter=c)
    for i, c in enumerate((0, 1, 2, 2, 9)):
        mon.process(ws(c), 0.01 * i)
    h = mon.health["WHL_SPD"]
    assert (h.good, h.repeated, h.counter_errors) == (3, 1, 1)
    assert h.values["WHL_SPD_FL"] == pytest.approx(10.0 * R * 3.6, abs=0.02)    # km/h, one 0.02 step


def _map(tmp_path, edit) -> str:
    text = (ROOT / "configs/interfaces/example_vehicle.yaml").read_text()
    text = text.replace("dbc: example_vehicle.dbc", f"dbc: {ROOT / 'dbc/example_vehicle.dbc'}")
    old, new = edit
    assert old in text
    p = tmp_path / "my_vehicle.yaml"
    p.write_text(text.replace(old, new))
    return str(p)


@pytest.mark.parametrize("edit,key,text", [
    (("signal: WHL_SPD_FR,", "signal: WHL_SPD_FX,"), "inputs.WHL_SPD.signals.wheel_speed_fr.signal",
     "no signal 'WHL_SPD_FX' in message WHL_SPD of .*example_vehicle.dbc \\(did you mean 'WHL_SPD_FR'\\?\\)"),
    (("optical_vy: OPT_Vy, optical_sideslip: OPT_Beta", "optical_sideslip: OPT_Vy"),
     "inputs.OPT_SENSOR.signals.optical_sideslip.unit",
     "'km/h' \\(speed\\) does not convert to 'rad' \\(angle\\)"),
    (("      wheel_speed_rr: {signal: WHL_SPD_RR, unit: km/h}\n", ""), "inputs",
     "controller pre_nmpc needs wheel_speed_rr, which the map does not bind"),
    (("RCP_CtrlMode: 2", "RCP_CtrlMode: 9"), "outputs.RCP_MOT_CMD.constants.RCP_CtrlMode", "DBC range \\[0, 7\\]"),
    (("crc: VEH_DYN_CRC", "crc: VEH_DYN_Cnt"), "inputs.VEH_DYN.protection", "VEH_DYN_Cnt is already used|puts the CRC"),
])
def test_interface_check_rejects_a_bad_map_in_one_line_naming_the_key(tmp_path, capsys, edit, key, text):
    path = _map(tmp_path, edit)
    assert main(["interface", "check", path, "--controller", "pre_nmpc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"hil: error: {path}: {key}") and len(err.splitlines()) == 1, err
    import re
    assert re.search(text, err), err


def test_interface_check_prints_the_resolved_table(capsys):
    assert main(["interface", "check", "example_vehicle"]) == 0
    out = capsys.readouterr().out
    assert "wheel_speed_fl           <- WHL_SPD_FL             [km/h] x 0.913743 = [rad/s]" in out
    assert "torque_request           -> RCP_TrqReq" in out and "RCP_TrqRateLim         = 20000" in out
    assert "controller dt_nmpc: ok" in out and "lockstep: tick RCP_SYNC_TICK, ack RCP_SYNC_ACK" in out


def test_an_output_range_the_dbc_cannot_carry_is_refused(tmp_path):
    from hil_runtime.config.scenario import load_scenario
    from hil_runtime.plan import NodeWiring, resolve
    from hil_runtime.runtime.build import build_runtime
    path = _map(tmp_path, ("torque_request: RCP_TrqReq,", "torque_request: {signal: RCP_GearLimit, unit: Nm},"))
    Path(path).write_text(Path(path).read_text().replace("RCP_GearLimit: 1, ", ""))
    load_interface(path, wheel_radius_m=R)       # resolves: the unit is declared where the DBC has none
    with pytest.raises(ConfigError, match="outputs.RCP_MOT_CMD.signals.torque_request: RCP_MOT_CMD.RCP_GearLimit "
                                          "carries \\[0, 15\\] Nm, but the runtime sends \\[-"):
        build_runtime(resolve(load_scenario("mu_step"), "passive", interface=path), NodeWiring())


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """String constants of a module that are not docstrings, f-string parts included."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


def test_a_map_unit_overrides_the_dbcs_with_a_warning(tmp_path):
    """An OEM DBC's unit string may be wrong: the map's ``unit:`` wins, and the interface says so."""
    path = _map(tmp_path, ("accel_x: {signal: LongAccel, unit: g}", "accel_x: {signal: LongAccel, unit: m/s^2}"))
    iface = load_interface(path, wheel_radius_m=R)
    assert iface.inputs["accel_x"].scale == pytest.approx(1.0)              # taken as m/s^2, not g
    assert any("inputs.VEH_DYN.accel_x" not in w and "VEH_DYN.LongAccel" in w and "'m/s^2' overrides 'g'" in w
               for w in iface.warnings), iface.warnings


def test_no_message_or_signal_name_of_the_project_dbc_is_left_in_runtime_or_simulator_code():
    """Every string literal (not docstrings) of hil_runtime/ and sim_ecu/ against the DBC's message,
    signal and node names: the default map is the one place that names them."""
    names = {m.name for m in DEFAULT.protocol.messages} | {s.name for m in DEFAULT.protocol.messages
                                                          for s in m.signals}
    names |= {n.name for n in DEFAULT.protocol.db.nodes}
    hits = [f"{path.relative_to(ROOT)}:{line}: {text!r}"
            for pkg in ("hil_runtime", "sim_ecu") for path in sorted((ROOT / pkg).rglob("*.py"))
            for line, text in _code_strings(path) if text in names]
    assert not hits, "\n".join(hits)


def test_a_value_taken_at_the_other_shaft_converts_through_the_gear_ratio(tmp_path):
    path = _map(tmp_path, ("motor_speed: MOT_Spd}", "motor_speed: {signal: MOT_Spd, at: wheel}}"))
    iface = load_interface(path, wheel_radius_m=R, gear_ratio=9.0)
    assert iface.inputs["motor_speed"].to_runtime(10.0) == pytest.approx(10.0 * 60 / (2 * math.pi) * 9.0)
    with pytest.raises(ConfigError, match="motor_speed.at: converting between motor and wheel needs the vehicle's "
                                          "gear ratio"):
        load_interface(path, wheel_radius_m=R)
    axle = _map(tmp_path, ("torque_request: RCP_TrqReq,", "torque_request: {signal: RCP_TrqReq, at: wheel},"))
    b = load_interface(axle, wheel_radius_m=R, gear_ratio=9.0).outputs["torque_request"]
    assert b.to_dbc(10.0) == pytest.approx(90.0)          # 10 Nm at the motor is 90 Nm at the axle
