"""Loading DBCs: several files in one Protocol, and the non-strict fallback for overlapping signals.

Real cantools loads of small DBC files written into tmp_path, and of opendbc's vw_mqb.dbc when opendbc
is installed.
"""
import importlib.util
import logging
from pathlib import Path

import pytest

from hil_runtime.canio.protocol import Protocol

HEADER = """VERSION ""

NS_ :

BS_:

BU_: SIM ECU
"""

SIM_TICK = """
BO_ 261 SIM_TICK: 8 SIM
 SG_ Tick : 0|32@1+ (1,0) [0|4294967295] "" ECU
 SG_ Speed : 32|16@1+ (0.01,0) [0|655.35] "km/h" ECU
"""

# a: cycle time default 10 ms, send types listed Cyclic first; b: default 100 ms, Event first
ATTRS_A = """
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;
BA_DEF_ BO_ "GenMsgSendType" ENUM "Cyclic","Event";
BA_DEF_DEF_ "GenMsgCycleTime" 10;
BA_DEF_DEF_ "GenMsgSendType" "Cyclic";
"""
ATTRS_B = """
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;
BA_DEF_ BO_ "GenMsgSendType" ENUM "Event","Cyclic";
BA_DEF_ BO_ "E2EDataID" INT -1 255;
BA_DEF_DEF_ "GenMsgCycleTime" 100;
BA_DEF_DEF_ "GenMsgSendType" "Cyclic";
BA_DEF_DEF_ "E2EDataID" -1;
"""


def write(tmp_path: Path, name: str, messages: str, attrs: str = "") -> Path:
    path = tmp_path / name
    path.write_text(HEADER + messages + attrs)
    return path


def two_files(tmp_path, b_messages: str, b_attrs: str = ATTRS_B) -> tuple[Path, Path]:
    a = write(tmp_path, "a.dbc", SIM_TICK + """
BO_ 262 A_ONLY: 2 SIM
 SG_ Value : 0|16@1+ (1,0) [0|65535] "" ECU
""", ATTRS_A)
    return a, write(tmp_path, "b.dbc", b_messages, b_attrs)


B_ONLY = """
BO_ 512 B_ONLY: 4 ECU
 SG_ Torque : 0|16@1- (0.1,0) [-3276.8|3276.7] "Nm" SIM
"""


def test_the_combined_protocol_has_the_messages_of_both_files_with_their_source(tmp_path):
    a, b = two_files(tmp_path, B_ONLY)
    p = Protocol.load_many([a, b])
    assert [m.name for m in p.messages] == ["SIM_TICK", "A_ONLY", "B_ONLY"]
    assert p["SIM_TICK"].source == p["A_ONLY"].source == str(a.resolve())
    assert p.by_id[0x200].source == str(b.resolve())
    assert p.paths == (str(a.resolve()), str(b.resolve()))
    assert p.path == f"{a.resolve()} + {b.resolve()}"
    assert p.db is Protocol.load(a).db                      # the first file's database
    assert Protocol.load_many([a, b]) is p                  # cached on the resolved paths
    assert p.warnings == ()


def test_one_path_is_exactly_protocol_load(tmp_path):
    a, _ = two_files(tmp_path, B_ONLY)
    p = Protocol.load_many([a])
    assert p is Protocol.load(a) and p is Protocol.load_many([str(a), a])
    assert p.path == str(a.resolve()) and p.paths == (p.path,)


def test_an_id_both_files_define_alike_is_kept_once_from_the_first_file(tmp_path):
    a, b = two_files(tmp_path, SIM_TICK + B_ONLY)
    p = Protocol.load_many([a, b])
    assert [m.name for m in p.messages].count("SIM_TICK") == 1
    assert p["SIM_TICK"].source == str(a.resolve())
    assert p["SIM_TICK"].cycle_time_s == pytest.approx(0.010)   # a's default, not b's


def test_an_id_the_files_define_apart_raises_naming_both_messages_and_files(tmp_path):
    a, b = two_files(tmp_path, """
BO_ 261 FOO: 4 ECU
 SG_ Bar : 0|8@1+ (1,0) [0|255] "" SIM
""")
    with pytest.raises(ValueError) as err:
        Protocol.load_many([a, b])
    msg = str(err.value)
    assert msg.startswith(f"0x105: SIM_TICK in {a.resolve()} and FOO in {b.resolve()} differ (length 8 vs 4)")
    assert "\n" not in msg


def test_a_signal_that_moved_is_a_different_layout(tmp_path):
    a, b = two_files(tmp_path, SIM_TICK.replace("32|16@1+ (0.01,0)", "32|16@1+ (0.1,0)"))
    with pytest.raises(ValueError, match=r"0x105: .*differ \(signal Speed: 32\|16@1\+ \(0.01,0\) vs "
                                         r"32\|16@1\+ \(0.1,0\)\)"):
        Protocol.load_many([a, b])


def test_one_message_name_on_two_ids_raises_naming_both_files(tmp_path):
    a, b = two_files(tmp_path, SIM_TICK.replace("BO_ 261", "BO_ 263"))
    with pytest.raises(ValueError) as err:
        Protocol.load_many([a, b])
    msg = str(err.value)
    assert msg.startswith("SIM_TICK: 0x105 in ") and "0x107" in msg
    assert str(a.resolve()) in msg and str(b.resolve()) in msg


def test_attributes_are_read_with_the_definitions_of_the_messages_own_file(tmp_path):
    a, b = two_files(tmp_path, B_ONLY + """
BO_ 513 B_EVENT: 1 ECU
 SG_ Flag : 0|1@1+ (1,0) [0|1] "" SIM
""", ATTRS_B + """BA_ "GenMsgSendType" BO_ 513 0;
BA_ "E2EDataID" BO_ 512 7;
""")
    p = Protocol.load_many([a, b])
    assert p["A_ONLY"].cycle_time_s == pytest.approx(0.010) and p["B_ONLY"].cycle_time_s == pytest.approx(0.100)
    assert p["B_EVENT"].send_type == "Event"             # index 0 of b's enum (a's index 0 is Cyclic)
    assert p["A_ONLY"].send_type == p["B_ONLY"].send_type == "Cyclic"
    assert p["B_ONLY"].e2e_data_id == 7 and p["A_ONLY"].e2e_data_id is None


def test_no_file_given_raises():
    with pytest.raises(ValueError, match="no DBC file"):
        Protocol.load_many([])


OVERLAPS = """
BO_ 300 OVL: 8 SIM
 SG_ IntelA : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ IntelB : 4|8@1+ (1,0) [0|255] "" ECU
 SG_ MotoA : 23|8@0+ (1,0) [0|255] "" ECU
 SG_ MotoB : 19|8@0+ (1,0) [0|255] "" ECU
 SG_ Free : 48|8@1+ (1,0) [0|255] "" ECU

BO_ 301 MUX: 4 SIM
 SG_ Sel M : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ One m1 : 8|16@1+ (1,0) [0|65535] "" ECU
 SG_ Two m2 : 8|16@1+ (1,0) [0|65535] "" ECU
 SG_ AlsoOne m1 : 16|8@1+ (1,0) [0|255] "" ECU

BO_ 302 SHORT: 2 SIM
 SG_ TooLong : 8|16@1+ (1,0) [0|65535] "" ECU
"""


def test_a_file_that_fails_the_strict_check_loads_non_strict_with_one_warning_per_problem(tmp_path, caplog):
    path = write(tmp_path, "overlaps.dbc", OVERLAPS)
    with caplog.at_level(logging.WARNING, logger="hil_runtime.canio.protocol"):
        p = Protocol.load(path)
    where = str(path.resolve())
    assert p.warnings == (
        f"{where}: OVL (0x12C): signals IntelA and IntelB overlap (bits 4-7)",
        f"{where}: OVL (0x12C): signals MotoA and MotoB overlap (bits 16-19)",   # MSB first: 23-16; 19-16, 31-28
        f"{where}: MUX (0x12D): signals One and AlsoOne overlap (bits 16-23)",  # m2 Two: never with m1
        f"{where}: SHORT (0x12E): signal TooLong does not fit in 2 bytes (bits 16-23)")
    assert [m.name for m in p.messages] == ["OVL", "MUX", "SHORT"]
    [record] = [r for r in caplog.records if r.name == "hil_runtime.canio.protocol"]
    assert record.getMessage() == (f"{where}: loaded non-strict: 3 overlapping signal pairs and 1 signals past "
                                   "the frame end in 3 messages")


def test_a_file_that_passes_the_strict_check_has_no_warnings(tmp_path):
    assert Protocol.load(write(tmp_path, "clean.dbc", SIM_TICK)).warnings == ()


def test_a_syntax_error_still_raises_naming_the_path(tmp_path):
    path = write(tmp_path, "broken.dbc", SIM_TICK + "\nBO_ 1275 2017_5: 8 XXX\n")
    with pytest.raises(ValueError, match=f"^{path.resolve()}: cannot load DBC: "):
        Protocol.load(path)


def test_a_missing_file_is_still_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        Protocol.load(tmp_path / "absent.dbc")


def _opendbc_file(name: str) -> Path:
    spec = importlib.util.find_spec("opendbc")
    if spec is None:
        pytest.skip("opendbc is not installed")
    return Path(spec.submodule_search_locations[0]) / "dbc" / name


def test_opendbc_vw_mqb_loads_non_strict_and_names_the_pla_01_overlaps():
    p = Protocol.load(_opendbc_file("vw_mqb.dbc"))
    assert len(p.messages) > 100 and "PLA_01" in p.by_name
    pla = [w for w in p.warnings if "PLA_01 (0x130)" in w]
    assert any("PLA_Bremsmoment" in w and "PLA_Bremsverzoegerung" in w and "bits 36-42" in w for w in pla)
    assert all(" PLA_01 " in w for w in p.warnings)       # the file's only overlaps
