"""OEM checksums against opendbc itself: frames opendbc's CANPacker packs are accepted by our monitor and
corrupted ones are not, our codec's frames are byte for byte opendbc's and its CANParser accepts them.

Each family gets a small synthetic DBC in tmp_path whose file name carries the prefix opendbc's
``get_checksum_state`` keys on (``toyota_``, ``honda_``, ...), with CHECKSUM / COUNTER where that family
puts them (Motorola for the big-endian families); the interface map reads the same file. No mocks:
real cantools, real opendbc packer and parser, real files.
"""
import random
import sys
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
import yaml

pytest.importorskip("opendbc")

from opendbc.can.packer import CANPacker  # noqa: E402
from opendbc.can.parser import CANParser  # noqa: E402
from opendbc.car.volkswagen.mqbcan import VOLKSWAGEN_MQB_MEB_CONSTANTS  # noqa: E402

from hil_runtime.canio.monitor import ReceiveMonitor  # noqa: E402
from hil_runtime.canio.oem_checksums import OEM_KINDS  # noqa: E402
from hil_runtime.canio.oem_checksums import function as OEM_FUNCTION  # noqa: E402
from hil_runtime.config.loader import ConfigError  # noqa: E402
from hil_runtime.interface import load_interface  # noqa: E402
from hil_runtime.interface.inputs import Inputs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 40                 # more than 16: every 4-bit counter wraps twice
CYCLE_S = 0.01

HEADER = """VERSION ""


NS_ :

BS_:

BU_: CAR HIL

"""
FD_ATTRS = """
BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","reserved","reserved","reserved","reserved",\
"reserved","reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";
BA_DEF_DEF_ "VFrameFormat" "StandardCAN";
BA_ "VFrameFormat" BO_ {address} 14;
"""
# payload: a 12-bit scaled signal with an offset (mapped to motor_torque), a signed byte, a 16-bit word
LE_PAYLOAD = ((16, 12), (32, 8), (40, 16))          # Intel start bits (LSB), lengths
BE_PAYLOAD = ((7, 12), (23, 8), (31, 16))           # Motorola start bits (MSB), lengths
VW_MQB_ADDRESS = 0xAD                               # Getriebe_11: 16 different constants, one per counter value
VW_MQB_SAME_ADDRESS = 0x101                         # ESP_02: the same constant 0xAA for every counter value


@dataclass(frozen=True)
class Family:
    id: str
    kind: str
    dbc: str                  # file name: opendbc picks the algorithm from its prefix
    address: int
    length: int
    checksum: tuple           # (name, start bit, length, "@1" Intel or "@0" Motorola)
    counter: tuple | None     # (name, start bit, length, order)
    payload: tuple            # ((start bit, length), ...) in the checksum's byte order
    fd: bool = False

    @property
    def big_endian(self) -> bool:
        return self.checksum[3] == "@0"


def _le():
    return ("CHECKSUM", 0, 8, "@1"), ("COUNTER", 8, 4, "@1")


FAMILIES = [
    Family("tesla", "tesla", "tesla_model3_party_test.dbc", 0x175, 8, ("TEST_Checksum", 56, 8, "@1"),
           ("TEST_Counter", 52, 4, "@1"), ((0, 12), (16, 8), (24, 16))),
    Family("toyota", "toyota", "toyota_test.dbc", 0x2E4, 8, ("CHECKSUM", 63, 8, "@0"), ("COUNTER", 6, 6, "@0"),
           ((15, 12), (31, 8), (39, 16))),
    Family("honda", "honda", "honda_test.dbc", 0xE4, 8, ("CHECKSUM", 59, 4, "@0"), ("COUNTER", 61, 2, "@0"),
           BE_PAYLOAD),
    Family("honda-5byte", "honda", "honda_short_test.dbc", 0x33D, 5, ("CHECKSUM", 35, 4, "@0"),
           ("COUNTER", 37, 2, "@0"), ((7, 12), (23, 8), (31, 2))),
    Family("hkg_can_fd", "hkg_can_fd", "hyundai_canfd_generated_test.dbc", 0x50, 8, ("CHECKSUM", 0, 16, "@1"),
           ("COUNTER", 16, 8, "@1"), ((24, 12), (40, 8), (48, 16))),
    Family("hkg_can_fd-32byte", "hkg_can_fd", "hyundai_canfd_generated_fd_test.dbc", 0x51, 32,
           ("CHECKSUM", 0, 16, "@1"), ("COUNTER", 16, 8, "@1"), ((24, 12), (40, 8), (200, 16)), fd=True),
    Family("vw_mqb", "vw_mqb", "vw_mqb_test.dbc", VW_MQB_ADDRESS, 8, *_le(), LE_PAYLOAD),
    Family("vw_mlb", "vw_mlb", "vw_mlb_test.dbc", 0x109, 8, *_le(), LE_PAYLOAD),    # ACC_01: MLB's XOR start value
    Family("xor", "xor", "vw_pq_test.dbc", 0x1A0, 8, *_le(), LE_PAYLOAD),
    Family("subaru", "subaru", "subaru_global_test.dbc", 0x119, 8, *_le(), LE_PAYLOAD),
    Family("chrysler", "chrysler", "chrysler_test.dbc", 0x292, 8, ("CHECKSUM", 63, 8, "@0"), ("COUNTER", 55, 4, "@0"),
           BE_PAYLOAD),
    Family("fca_giorgio", "fca_giorgio", "fca_giorgio_test.dbc", 0xDE, 8, ("CHECKSUM", 63, 8, "@0"),
           ("COUNTER", 51, 4, "@0"), BE_PAYLOAD),
    Family("body", "body", "comma_body_test.dbc", 0x250, 8, ("CHECKSUM", 63, 8, "@0"), ("COUNTER", 51, 4, "@0"),
           BE_PAYLOAD),
    Family("psa", "psa", "psa_test.dbc", 0x452, 8, ("CHECKSUM", 7, 4, "@0"), ("COUNTER", 3, 4, "@0"),
           ((15, 12), (31, 8), (39, 16))),
]
MSG = "TEST_MSG"
PAYLOAD_NAMES = ("VALUE_A", "VALUE_B", "VALUE_C")


def _sg(name: str, start: int, length: int, order: str, signed=False, scale=1.0, offset=0.0, unit="") -> str:
    lo = -(1 << (length - 1)) if signed else 0
    hi = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
    return (f' SG_ {name} : {start}|{length}{order}{"-" if signed else "+"} ({scale:g},{offset:g}) '
            f'[{lo * scale + offset:g}|{hi * scale + offset:g}] "{unit}" HIL\n')


def family_dbc(fam: Family, name: str = MSG) -> str:
    """The BO_ block of ``fam``'s test message."""
    order = fam.checksum[3]
    (a, la), (b, lb), (c, lc) = fam.payload
    lines = [f"BO_ {fam.address} {name}: {fam.length} CAR\n", _sg(*fam.checksum)]
    if fam.counter:
        lines.append(_sg(*fam.counter))
    lines += [_sg("VALUE_A", a, la, order, scale=0.5, offset=-500, unit="Nm"),
              _sg("VALUE_B", b, lb, order, signed=True),
              _sg("VALUE_C", c, lc, order)]
    return "".join(lines)


def write_dbc(tmp_path: Path, fam: Family) -> Path:
    path = tmp_path / fam.dbc
    path.write_text(HEADER + family_dbc(fam) + (FD_ATTRS.format(address=fam.address) if fam.fd else ""))
    return path


def write_map(tmp_path: Path, dbc: Path, protection: dict, message: str = MSG, name: str = "map.yaml") -> Path:
    """A map with one input, ``message`` (VALUE_A -> motor_torque), under ``protection``."""
    spec = {"dbc": str(dbc), "inputs": {message: {"cycle_s": CYCLE_S, "protection": protection,
                                                  "signals": {"motor_torque": "VALUE_A"}}}}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def oem_protection(fam: Family) -> dict:
    out = {"kind": fam.kind, "crc": fam.checksum[0]}
    if fam.counter:
        out["counter"] = fam.counter[0]
    return out


def payload_values(iface, rng: random.Random, n: int = N_FRAMES, message: str = MSG) -> list[dict]:
    """``n`` sets of physical values of the payload signals, each an exact raw value (random raws)."""
    sigs = [iface.protocol[message].message.get_signal_by_name(s) for s in PAYLOAD_NAMES]
    out = []
    for _ in range(n):
        values = {}
        for s in sigs:
            raw = rng.randrange(-(1 << (s.length - 1)), 1 << (s.length - 1)) if s.is_signed \
                else rng.randrange(0, 1 << s.length)
            values[s.name] = raw * s.scale + s.offset
        out.append(values)
    return out


def frame(address: int, data) -> can.Message:
    return can.Message(arbitration_id=address, data=bytes(data), is_extended_id=False)


def flipped(data, bit: tuple[int, int]) -> bytes:
    byte, pos = bit
    out = bytearray(data)
    out[byte] ^= 1 << pos
    return bytes(out)


def bit_of(fam: Family, start: int) -> tuple[int, int]:
    """(byte, bit) of a signal's DBC start bit: its LSB (Intel) or MSB (Motorola), in either case one of its bits."""
    assert start < 8 * fam.length
    return start // 8, start % 8


@pytest.fixture(params=FAMILIES, ids=[f.id for f in FAMILIES])
def family(request, tmp_path):
    fam = request.param
    dbc = write_dbc(tmp_path, fam)
    iface = load_interface(write_map(tmp_path, dbc, oem_protection(fam)))
    return fam, dbc, iface


def test_the_families_cover_every_oem_kind_in_both_byte_orders():
    assert {f.kind for f in FAMILIES} == set(OEM_KINDS)
    big = {f.kind for f in FAMILIES if f.big_endian}
    assert {"toyota", "honda", "chrysler", "fca_giorgio", "body", "psa"} <= big
    assert {f.kind for f in FAMILIES if not f.big_endian} >= {"tesla", "vw_mqb", "hkg_can_fd", "subaru"}
    assert len(set(VOLKSWAGEN_MQB_MEB_CONSTANTS[VW_MQB_ADDRESS])) == 16


def test_a_family_dbc_gets_opendbcs_algorithm_and_our_map_resolves_it(family):
    fam, dbc, iface = family
    packer = CANPacker(str(dbc))
    sig = packer.dbc.name_to_msg[MSG].sigs[fam.checksum[0]]
    assert sig.calc_checksum is not None                   # the file name prefix picked the family
    p = iface.messages[MSG].protection
    assert p.kind == fam.kind and p.crc_signal == fam.checksum[0] and p.has_crc
    assert p.checksum is sig.calc_checksum                 # opendbc's own function, not a copy
    assert (p.checksum_sig.start_bit, p.checksum_sig.lsb, p.checksum_sig.msb, p.checksum_sig.size,
            p.checksum_sig.is_little_endian) == (sig.start_bit, sig.lsb, sig.msb, sig.size, sig.is_little_endian)
    if fam.counter:
        assert p.counter_signal == fam.counter[0] and p.counter_modulo == 1 << fam.counter[2]


def test_opendbc_packed_frames_are_accepted_and_a_flipped_bit_is_a_crc_error(family):
    fam, dbc, iface = family
    packer = CANPacker(str(dbc))
    values = payload_values(iface, random.Random(fam.id))
    packed = [bytes(packer.make_can_msg(MSG, 0, v)[1]) for v in values]
    assert len(set(packed)) == len(packed)
    if fam.counter:   # the packer's own counter moved on every frame
        counters = [iface.protocol[MSG].message.decode(p, decode_choices=False)[fam.counter[0]] for p in packed]
        assert counters == [i % (1 << fam.counter[2]) for i in range(N_FRAMES)]

    mon = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    inputs = Inputs(iface, mon)
    for i, (data, v) in enumerate(zip(packed, values)):
        assert mon.process(frame(fam.address, data), i * CYCLE_S) is not None, (i, data.hex())
        assert inputs.value("motor_torque") == pytest.approx(v["VALUE_A"])
    h = mon.health[MSG]
    assert (h.good, h.crc_errors, h.no_value, h.decode_errors, h.counter_errors) == (N_FRAMES, 0, 0, 0, 0)
    assert h.valid

    for what, bit in (("payload", bit_of(fam, fam.payload[2][0])), ("checksum", bit_of(fam, fam.checksum[1]))):
        bad = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
        for i, data in enumerate(packed):
            assert bad.process(frame(fam.address, flipped(data, bit)), i * CYCLE_S) is None, (what, i)
            assert bad.last_reject == (MSG, "crc_error")
        hb = bad.health[MSG]
        assert (hb.crc_errors, hb.good) == (N_FRAMES, 0), what
        assert not hb.valid


def test_our_codec_packs_opendbcs_bytes_and_opendbcs_parser_accepts_them(family):
    fam, dbc, iface = family
    packer = CANPacker(str(dbc))
    codec = iface.codec()
    values = payload_values(iface, random.Random(fam.id + "codec"))
    ours = []
    for v in values:
        msg = codec.encode(MSG, v)
        theirs = bytes(packer.make_can_msg(MSG, 0, v)[1])
        assert bytes(msg.data) == theirs, (len(ours), bytes(msg.data).hex(), theirs.hex())
        assert msg.arbitration_id == fam.address and msg.dlc == fam.length and msg.is_fd == fam.fd
        ours.append(bytes(msg.data))

    parser = CANParser(str(dbc), [(MSG, 1 / CYCLE_S)], 0)
    for i, (data, v) in enumerate(zip(ours, values)):
        t_ns = int(i * CYCLE_S * 1e9)
        assert parser.update([(t_ns, [(fam.address, data, 0)])]) == {fam.address}, (i, data.hex())
        for name in PAYLOAD_NAMES:
            assert parser.vl[MSG][name] == pytest.approx(v[name]), (i, name)
    assert parser.can_valid

    # the parser does check: the same frames with one payload bit flipped are refused
    strict = CANParser(str(dbc), [(MSG, 1 / CYCLE_S)], 0)
    bit = bit_of(fam, fam.payload[2][0])
    for i, data in enumerate(ours):
        assert strict.update([(int(i * CYCLE_S * 1e9), [(fam.address, flipped(data, bit), 0)])]) == set()

    # and our monitor takes our own frames
    mon = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i, data in enumerate(ours):
        assert mon.process(frame(fam.address, data), i * CYCLE_S) is not None
    assert (mon.health[MSG].good, mon.health[MSG].crc_errors) == (N_FRAMES, 0)


# where an algorithm reads the checksum's own bits (it skips only its fixed place), a checksum elsewhere can never
# verify: the map must refuse it at start-up, as it refuses a profile CRC outside byte 0
MISPLACED = [
    Family("toyota-byte0", "toyota", "toyota_misplaced.dbc", 0x300, 8, ("CHECKSUM", 7, 8, "@0"), None,
           ((15, 12), (31, 8), (39, 16))),
    Family("honda-byte0", "honda", "honda_misplaced.dbc", 0x300, 8, ("CHECKSUM", 3, 4, "@0"), None,
           ((15, 12), (31, 8), (39, 16))),
    Family("chrysler-byte0", "chrysler", "chrysler_misplaced.dbc", 0x300, 8, ("CHECKSUM", 7, 8, "@0"), None,
           ((15, 12), (31, 8), (39, 16))),
    Family("subaru-byte7", "subaru", "subaru_global_misplaced.dbc", 0x300, 8, ("CHECKSUM", 56, 8, "@1"), None,
           ((0, 12), (16, 8), (24, 16))),
    Family("vw_mqb-byte7", "vw_mqb", "vw_mqb_misplaced.dbc", 0x300, 8, ("CHECKSUM", 56, 8, "@1"), None,
           ((0, 12), (16, 8), (24, 16))),
    Family("hkg_can_fd-byte6", "hkg_can_fd", "hyundai_canfd_generated_misplaced.dbc", 0x300, 8,
           ("CHECKSUM", 48, 16, "@1"), None, ((0, 12), (16, 8), (24, 16))),
]
ANYWHERE = [   # algorithms that skip the checksum's byte (or nibble) wherever the DBC puts it
    Family("tesla-byte0", "tesla", "tesla_model3_party_anywhere.dbc", 0x300, 8, ("TEST_Checksum", 0, 8, "@1"), None,
           ((8, 12), (24, 8), (32, 16))),
    Family("xor-byte7", "xor", "vw_pq_anywhere.dbc", 0x300, 8, ("CHECKSUM", 56, 8, "@1"), None,
           ((0, 12), (16, 8), (24, 16))),
    Family("psa-byte3", "psa", "psa_anywhere.dbc", 0x300, 8, ("CHECKSUM", 31, 4, "@0"), None,
           ((7, 12), (23, 4), (39, 16))),
]


@pytest.mark.parametrize("fam", MISPLACED, ids=[f.id for f in MISPLACED])
def test_an_oem_checksum_where_its_algorithm_cannot_verify_it_is_refused(tmp_path, fam):
    path = write_map(tmp_path, write_dbc(tmp_path, fam), oem_protection(fam))
    try:
        iface = load_interface(path)
    except ConfigError as err:
        assert err.path == f"inputs.{MSG}.protection.crc", str(err)
        return
    codec, mon = iface.codec(), ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i, v in enumerate(payload_values(iface, random.Random(fam.id), n=10)):
        mon.process(frame(fam.address, codec.encode(MSG, v).data), i * CYCLE_S)
    pytest.fail(f"{fam.kind} with {fam.checksum[0]} at start bit {fam.checksum[1]} loads, and the map's own frames "
                f"are rejected: good {mon.health[MSG].good}, crc_errors {mon.health[MSG].crc_errors}")


@pytest.mark.parametrize("fam", ANYWHERE, ids=[f.id for f in ANYWHERE])
def test_an_oem_checksum_that_skips_its_own_byte_works_anywhere(tmp_path, fam):
    dbc = write_dbc(tmp_path, fam)
    iface = load_interface(write_map(tmp_path, dbc, oem_protection(fam)))
    codec, mon, packer = iface.codec(), ReceiveMonitor(iface.protocol, iface.rx_rules("runtime")), CANPacker(str(dbc))
    for i, v in enumerate(payload_values(iface, random.Random(fam.id), n=10)):
        data = bytes(codec.encode(MSG, v).data)
        assert data == bytes(packer.make_can_msg(MSG, 0, v)[1])
        assert mon.process(frame(fam.address, data), i * CYCLE_S) is not None
    assert mon.health[MSG].good == 10


def test_a_29_bit_frame_is_checksummed_with_the_id_on_the_bus(tmp_path):
    """Toyota's sum includes the ID's bytes. opendbc keeps the DBC's extended-frame flag (bit 31) in its address
    and so its CANPacker sums 0x98 where the bus carries 0x18; our codec uses the 29-bit ID the frame is sent with."""
    bus_id = 0x18DAB0F1
    fam = Family("toyota-ext", "toyota", "toyota_extended.dbc", bus_id | 0x80000000, 8, ("CHECKSUM", 63, 8, "@0"),
                 ("COUNTER", 6, 6, "@0"), ((15, 12), (31, 8), (39, 16)))
    dbc = write_dbc(tmp_path, fam)
    iface = load_interface(write_map(tmp_path, dbc, oem_protection(fam)))
    assert iface.messages[MSG].frame_id == bus_id
    packer = CANPacker(str(dbc))
    fn, sig = OEM_FUNCTION("toyota"), packer.dbc.name_to_msg[MSG].sigs["CHECKSUM"]
    codec, mon = iface.codec(), ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i, v in enumerate(payload_values(iface, random.Random("ext"), n=10)):
        msg = codec.encode(MSG, v)
        assert msg.arbitration_id == bus_id and msg.is_extended_id
        assert msg.data[7] == fn(bus_id, sig, bytearray(msg.data))
        assert mon.process(msg, i * CYCLE_S) is not None
        theirs = packer.make_can_msg(MSG, 0, v)[1]
        assert bytes(msg.data[:7]) == theirs[:7] and (theirs[7] - msg.data[7]) % 256 == 0x80


# ---------------------------------------------------------------------------- AUTOSAR profile 2 = VW MQB
VW = next(f for f in FAMILIES if f.kind == "vw_mqb")


def _vw_dbc(tmp_path: Path) -> Path:
    """vw_mqb_*.dbc with the 16-constant message and the one-constant message (CRC byte 0, counter byte 1)."""
    same = Family("vw_mqb_same", "vw_mqb", VW.dbc, VW_MQB_SAME_ADDRESS, 8, *_le(), LE_PAYLOAD)
    path = tmp_path / VW.dbc
    path.write_text(HEADER + family_dbc(VW) + "\n" + family_dbc(same, "SAME_MSG"))
    return path


def _p2_map(tmp_path, dbc, name, message, **protection) -> Path:
    return write_map(tmp_path, dbc, {"kind": "e2e_profile2", "counter": "COUNTER", "crc": "CHECKSUM", **protection},
                     message=message, name=name)


def test_profile2_with_the_data_id_list_is_opendbcs_vw_mqb_checksum_on_every_counter_value(tmp_path):
    dbc = _vw_dbc(tmp_path)
    constants = VOLKSWAGEN_MQB_MEB_CONSTANTS[VW_MQB_ADDRESS]
    p2 = load_interface(_p2_map(tmp_path, dbc, "p2.yaml", MSG, data_id_list=list(constants)))
    prot = p2.messages[MSG].protection
    assert (prot.kind, prot.data_id_list) == ("e2e_profile2", tuple(constants))
    packer = CANPacker(str(dbc))
    codec = p2.codec()
    values = payload_values(p2, random.Random("p2"), n=48)
    packed, ours = [], []
    for v in values:
        packed.append(bytes(packer.make_can_msg(MSG, 0, v)[1]))
        ours.append(bytes(codec.encode(MSG, v).data))
    assert ours == packed                              # every counter value 0..15, three times
    assert {p[1] & 0x0F for p in packed} == set(range(16))

    mon = ReceiveMonitor(p2.protocol, p2.rx_rules("runtime"))
    parser = CANParser(str(dbc), [(MSG, 1 / CYCLE_S)], 0)
    for i, data in enumerate(packed):
        assert mon.process(frame(VW_MQB_ADDRESS, data), i * CYCLE_S) is not None, i
        assert parser.update([(int(i * CYCLE_S * 1e9), [(VW_MQB_ADDRESS, data, 0)])]) == {VW_MQB_ADDRESS}
    assert (mon.health[MSG].good, mon.health[MSG].crc_errors) == (48, 0) and parser.can_valid

    # the list matters: one data ID for every counter value accepts only the frames of that counter value
    one = load_interface(_p2_map(tmp_path, dbc, "one.yaml", MSG, data_id=constants[0]))
    check = one.messages[MSG].protection.crc_checker()
    assert [check(data) for data in packed] == [data[1] & 0x0F == 0 for data in packed]


def test_profile2_single_data_id_equals_a_one_entry_list_and_opendbc(tmp_path):
    dbc = _vw_dbc(tmp_path)
    (const,) = set(VOLKSWAGEN_MQB_MEB_CONSTANTS[VW_MQB_SAME_ADDRESS])
    single = load_interface(_p2_map(tmp_path, dbc, "single.yaml", "SAME_MSG", data_id=const))
    listed = load_interface(_p2_map(tmp_path, dbc, "listed.yaml", "SAME_MSG", data_id_list=[const]))
    assert single.messages["SAME_MSG"].protection.data_id == listed.messages["SAME_MSG"].protection.data_id == const
    packer = CANPacker(str(dbc))
    values = payload_values(single, random.Random("single"), n=20, message="SAME_MSG")
    a, b = single.codec(), listed.codec()
    frames_a = [bytes(a.encode("SAME_MSG", v).data) for v in values]
    frames_b = [bytes(b.encode("SAME_MSG", v).data) for v in values]
    frames_o = [bytes(packer.make_can_msg("SAME_MSG", 0, v)[1]) for v in values]
    assert frames_a == frames_b == frames_o
    for iface, data_set in ((single, frames_b), (listed, frames_a)):     # each accepts the other's frames
        mon = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
        for i, data in enumerate(data_set):
            assert mon.process(frame(VW_MQB_SAME_ADDRESS, data), i * CYCLE_S) is not None
        assert mon.health["SAME_MSG"].good == 20


@pytest.mark.parametrize("ids, text", [
    (list(range(15)), "expected 1 or 16 data IDs"),
    (list(range(17)), "expected 1 or 16 data IDs"),
    ([], "expected 1 or 16 data IDs"),
    ([0] * 15 + [256], "0..255"),
])
def test_profile2_data_id_list_of_the_wrong_length_is_a_config_error(tmp_path, ids, text):
    path = _p2_map(tmp_path, _vw_dbc(tmp_path), "bad.yaml", MSG, data_id_list=ids)
    with pytest.raises(ConfigError) as err:
        load_interface(path)
    assert err.value.path == f"inputs.{MSG}.protection.data_id_list"
    assert text in err.value.message and str(path) in str(err.value)


def test_a_data_id_list_on_another_kind_is_a_config_error(tmp_path):
    path = write_map(tmp_path, _vw_dbc(tmp_path), {"kind": "vw_mqb", "counter": "COUNTER", "crc": "CHECKSUM",
                                                   "data_id_list": [1] * 16})
    with pytest.raises(ConfigError) as err:
        load_interface(path)
    assert err.value.path == f"inputs.{MSG}.protection.data_id_list"


# ---------------------------------------------------------------------------- kind python
CHECKSUM_MODULE = '''
def seal(frame_id, sig, data):
    """Byte sum with the frame ID, skipping the checksum's byte, plus 0x5A (not any OEM's)."""
    skip = sig.start_bit // 8
    return (0x5A + frame_id + sum(b for i, b in enumerate(data) if i != skip)) & 0xFF

NOT_CALLABLE = 3
'''


def _python_map(tmp_path, monkeypatch, function: str | None, module: str) -> Path:
    """A map of kind python over the vw_mqb layout; ``module`` written to tmp_path and importable (this test only)."""
    (tmp_path / f"{module}.py").write_text(CHECKSUM_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(sys.modules, module, None)       # restored (removed) after the test ...
    del sys.modules[module]                              # ... and imported from this tmp_path now
    dbc = write_dbc(tmp_path, VW)
    prot = {"kind": "python", "counter": "COUNTER", "crc": "CHECKSUM"}
    if function is not None:
        prot["function"] = function
    return write_map(tmp_path, dbc, prot)


def test_kind_python_seals_and_checks_frames_with_the_users_function(tmp_path, monkeypatch):
    iface = load_interface(_python_map(tmp_path, monkeypatch, "hil_test_chk_seal:seal", "hil_test_chk_seal"))
    prot = iface.messages[MSG].protection
    assert prot.kind == "python" and prot.checksum.__name__ == "seal"
    codec = iface.codec()
    values = payload_values(iface, random.Random("python"), n=20)
    sent = [bytes(codec.encode(MSG, v).data) for v in values]
    for i, data in enumerate(sent):
        assert data[0] == (0x5A + VW.address + sum(data[1:])) & 0xFF, i      # the function's checksum in byte 0
        assert data[1] & 0x0F == i % 16                                       # and the counter
    mon = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i, data in enumerate(sent):
        assert mon.process(frame(VW.address, data), i * CYCLE_S) is not None
    bad = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i, data in enumerate(sent):
        assert bad.process(frame(VW.address, flipped(data, (5, 3))), i * CYCLE_S) is None
    assert (mon.health[MSG].good, mon.health[MSG].crc_errors) == (20, 0)
    assert (bad.health[MSG].good, bad.health[MSG].crc_errors) == (0, 20)
    # opendbc's vw_mqb algorithm is another one: its frames are crc errors here
    packer = CANPacker(str(tmp_path / VW.dbc))
    other = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i, v in enumerate(values):
        other.process(frame(VW.address, packer.make_can_msg(MSG, 0, v)[1]), i * CYCLE_S)
    assert other.health[MSG].crc_errors == 20


@pytest.mark.parametrize("function", ["hil_test_chk_bad", "hil_test_chk_bad:", ":seal", "hil_test_no_such_module:seal",
                                      "hil_test_chk_bad:missing", "hil_test_chk_bad:NOT_CALLABLE", None])
def test_kind_python_with_a_bad_function_is_a_config_error_naming_the_key(tmp_path, monkeypatch, function):
    path = _python_map(tmp_path, monkeypatch, function, "hil_test_chk_bad")
    with pytest.raises(ConfigError) as err:
        load_interface(path)
    assert err.value.path == f"inputs.{MSG}.protection.function", str(err.value)
    assert str(path) in str(err.value)


def test_a_function_on_an_oem_kind_is_a_config_error(tmp_path):
    path = write_map(tmp_path, write_dbc(tmp_path, VW), {"kind": "vw_mqb", "counter": "COUNTER", "crc": "CHECKSUM",
                                                         "function": "os:getcwd"})
    with pytest.raises(ConfigError) as err:
        load_interface(path)
    assert err.value.path == f"inputs.{MSG}.protection.function"


# ---------------------------------------------------------------------------- the real Tesla map
TESLA_MAP = ROOT / "configs" / "interfaces" / "tesla_model3.yaml"
R, GEAR = 0.304, 7.9377
TESLA_FRAMES = {           # message -> a few value sets (physical)
    "ESP_wheelSpeeds": [{"ESP_wheelSpeedFrL": 36.0 + i, "ESP_wheelSpeedFrR": 36.04 + i, "ESP_wheelSpeedReL": 35.2,
                         "ESP_wheelSpeedReR": 0.4 * i} for i in range(20)],
    "DI_torque": [{"DI_torqueActual": -200.0 + 30 * i, "DI_axleSpeed": 100.5 + i, "DI_torqueCommand": 50.0}
                  for i in range(20)],
    "DI_systemStatus": [{"DI_accelPedalPos": 0.4 * (5 * i), "DI_brakePedalState": i % 2, "DI_systemState": 3,
                         "DI_gear": 4} for i in range(20)],
}


def _tesla_packed() -> dict[str, list[tuple[int, bytes]]]:
    packer = CANPacker("tesla_model3_party")
    return {name: [packer.make_can_msg(name, 0, v)[:2] for v in vals] for name, vals in TESLA_FRAMES.items()}


def _feed(iface, packed) -> ReceiveMonitor:
    mon = ReceiveMonitor(iface.protocol, iface.rx_rules("runtime"))
    for i in range(20):
        for name in packed:
            addr, data = packed[name][i]
            mon.process(frame(addr, data), i * CYCLE_S)
    return mon


def test_the_tesla_map_accepts_frames_opendbc_packs_for_the_car():
    iface = load_interface(TESLA_MAP, wheel_radius_m=R, gear_ratio=GEAR)
    packed = _tesla_packed()
    mon = _feed(iface, packed)
    for name in TESLA_FRAMES:
        h = mon.health[name]
        assert (h.good, h.crc_errors, h.no_value, h.decode_errors, h.counter_errors) == (20, 0, 0, 0, 0), name
        assert iface.messages[name].protection.kind == "tesla"
    inputs = Inputs(iface, mon)
    assert inputs.value("wheel_speed_fl") == pytest.approx((36.0 + 19) / 3.6 / R, rel=1e-3)
    assert inputs.value("wheel_speed_rr") == pytest.approx(0.4 * 19 / 3.6 / R, rel=1e-3)
    assert inputs.value("motor_torque") == pytest.approx(-200.0 + 30 * 19)
    assert inputs.value("motor_speed") == pytest.approx((100.5 + 19) * GEAR)       # axle RPM x gear ratio = rpm
    assert inputs.value("driver_torque") == pytest.approx(0.4 * 5 * 19 / 100 * 280)
    assert inputs.value("brake_pedal") == 100.0                                    # 19 % 2 = 1: ON
    # our codec on the same map sends what opendbc packs (vehicle side of a HIL run)
    codec = iface.codec()
    for name, vals in TESLA_FRAMES.items():
        for v, (_, theirs) in zip(vals, packed[name]):
            assert bytes(codec.encode(name, v).data) == theirs, name


def test_profile2_put_on_a_tesla_frame_loads_but_rejects_the_cars_frames(tmp_path):
    spec = yaml.safe_load(TESLA_MAP.read_text())
    spec["inputs"]["DI_torque"]["protection"] = {"kind": "e2e_profile2", "crc": "DI_torqueChecksum",
                                                 "counter": "DI_torqueCounter", "data_id": 0}
    path = tmp_path / "tesla_p2.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    iface = load_interface(path, wheel_radius_m=R, gear_ratio=GEAR)     # the layout fits profile 2: it loads
    assert iface.messages["DI_torque"].protection.kind == "e2e_profile2"
    mon = _feed(iface, _tesla_packed())
    assert (mon.health["DI_torque"].crc_errors, mon.health["DI_torque"].good) == (20, 0)
    assert not mon.health["DI_torque"].valid
    for name in ("ESP_wheelSpeeds", "DI_systemStatus"):                # the other frames are unaffected
        assert (mon.health[name].good, mon.health[name].crc_errors) == (20, 0)


# ---------------------------------------------------------------------------- unknown kinds
@pytest.mark.parametrize("given, suggested", [
    ("tesla_checksum", "tesla"),            # opendbc's function name for the kind
    ("toyota_checksum", "toyota"),
    ("tesl", "tesla"),
    ("e2e_profile_2", "e2e_profile2"),
    ("vw_mqbb", "vw_mqb"),
])
def test_an_unknown_kind_is_a_config_error_with_did_you_mean(tmp_path, given, suggested):
    path = write_map(tmp_path, write_dbc(tmp_path, VW), {"kind": given, "counter": "COUNTER", "crc": "CHECKSUM"})
    with pytest.raises(ConfigError) as err:
        load_interface(path)
    assert err.value.path == f"inputs.{MSG}.protection.kind"
    assert f"did you mean {suggested!r}" in err.value.message, err.value.message
    assert str(path) in str(err.value)

