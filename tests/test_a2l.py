"""`hil a2l`: the A2L of the XCP-on-CAN slave loads in pya2ldb without a diagnostic (its C++ parser's
warnings and errors, its Python loggers', its validator's) and describes exactly the slave's memory image.

pya2ldb's parser reports a malformed keyword on stdout (spdlog) and goes on, so the captured output
is searched; the databases are in memory (no .a2ldb file is written anywhere).
"""
from __future__ import annotations

import logging
import re

import pytest
from pya2l import import_a2l, model
from pya2l.api.validate import Validator

from hil_runtime.cli import main
from hil_runtime.cli.xcp import write_a2l
from hil_runtime.runtime.calibration import calibration_groups
from hil_runtime.xcp import XcpConfig
from hil_runtime.xcp.a2l import a2l_text, string
from hil_runtime.xcp.image import CAL_BASE, EVENTS, ID_BASE, MEAS_BASE, calibration_entries, measurement_entries
from hil_runtime.xcp.slave import MAX_BS

DIAGNOSTIC = re.compile(r"^.*\[(?:warning|error|critical)\].*$", re.MULTILINE)   # spdlog's "[a2lparser] [error] ..."


@pytest.fixture
def opened():
    """The pya2ldb sessions a test opens, closed in the test's own thread (their SQLite connection is
    thread-bound: left to the garbage collector, one is closed later from whatever thread runs then)."""
    sessions: list = []
    yield sessions
    for session in sessions:
        session.close()


def load(path, capfd, caplog, opened):
    """(pya2ldb session of ``path``, every diagnostic of the import and the validator)."""
    capfd.readouterr()
    with caplog.at_level(logging.WARNING, logger="pya2l"):
        session = import_a2l(str(path), in_memory=True, progress_bar=False, loglevel="WARN")
        opened.append(session)
        session.setup_ifdata_parser(loglevel="WARN")
    out, err = capfd.readouterr()
    problems = DIAGNOSTIC.findall(out + err)
    problems += [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    problems += [m.text for m in Validator(session)()]
    return session, problems


def if_data(session, sections) -> dict:
    """The one IF_DATA XCP of ``sections``, parsed by pya2ldb against the file's A2ML."""
    parsed = session.parse_ifdata(sections)
    assert len(parsed) == len(sections) == 1, f"IF_DATA not parsed: {[s.raw for s in sections]}"
    return {k: v for part in parsed[0]["XCP"] for k, v in part.items()}


@pytest.mark.parametrize("controller", ["dt_nmpc", "pre_nmpc"])
def test_the_a2l_loads_cleanly_and_matches_the_image(controller, tmp_path, capfd, caplog, opened):
    path, n_cal, n_meas = write_a2l(controller, tmp_path / f"{controller}.a2l")
    session, problems = load(path, capfd, caplog, opened)
    assert problems == []
    module = session.query(model.Module).one()
    assert module.name == controller

    cal = calibration_entries(calibration_groups(controller))
    assert n_cal == len(cal) > 0
    assert [c.name for c in module.characteristic] == [e.name for e in cal]
    compu = {cm.name: cm for cm in module.compu_method}
    for c, e in zip(module.characteristic, cal):
        t = e.tunable
        assert (c.type, c.address, c.deposit, c.maxDiff) == ("VALUE", e.address, "RL_FLOAT64", 0)
        assert (c.lowerLimit, c.upperLimit) == (t.minimum, t.maximum)
        assert c.longIdentifier == string(t.doc)[1:-1]
        cm = compu[c.conversion]
        assert (cm.conversionType, cm.unit) == ("RAT_FUNC", t.unit)
        assert [cm.coeffs.a, cm.coeffs.b, cm.coeffs.c, cm.coeffs.d, cm.coeffs.e, cm.coeffs.f] == [0, 1, 0, 0, 0, 1]
    (layout,) = module.record_layout
    assert (layout.name, layout.fnc_values.datatype) == ("RL_FLOAT64", "FLOAT64_IEEE")

    meas = measurement_entries()
    assert n_meas == len(meas)
    assert [(m.name, m.ecu_address.address) for m in module.measurement] == [(e.name, e.address) for e in meas]
    for m, e in zip(module.measurement, meas):
        assert (m.datatype, compu[m.conversion].unit, m.resolution, m.accuracy) == ("FLOAT32_IEEE", e.unit, 0, 0)

    assert module.mod_common.byte_order.byteOrder == "MSB_LAST"
    par = module.mod_par
    assert (par.epk.identifier, par.addr_epk[0].address) == (f"hil_runtime {controller}", ID_BASE)
    segs = {s.name: s for s in par.memory_segment}
    assert (segs["calibration"].address, segs["calibration"].size) == (CAL_BASE, 8 * len(cal))
    assert (segs["measurement"].address, segs["measurement"].size) == (MEAS_BASE, 4 * len(meas))
    assert if_data(session, segs["calibration"].if_data)["SEGMENT"][5]["CHECKSUM"] == ["XCP_CRC_32"]

    xcp = if_data(session, module.if_data)
    assert xcp["PROTOCOL_LAYER"][0] == 0x0100
    assert xcp["PROTOCOL_LAYER"][8:12] == [8, 8, "BYTE_ORDER_MSB_LAST", "ADDRESS_GRANULARITY_BYTE"]
    assert {"BUILD_CHECKSUM", "ALLOC_DAQ"} <= set(xcp["PROTOCOL_LAYER"][12]["OPTIONAL_CMD"])
    assert xcp["PROTOCOL_LAYER"][12]["COMMUNICATION_MODE_SUPPORTED"] == {"BLOCK": {"MASTER": [MAX_BS, 0]}}
    assert {"GET_SEED", "UNLOCK"} <= set(xcp["PROTOCOL_LAYER"][12]["OPTIONAL_CMD"])      # seed & key
    assert "hil_xcp_hmac_sha256" in str(xcp["PROTOCOL_LAYER"][12]["SEED_AND_KEY_EXTERNAL_FUNCTION"])
    daq = xcp["DAQ"]
    assert (daq[0], daq[6], daq[8]) == ("DYNAMIC", "IDENTIFICATION_FIELD_TYPE_ABSOLUTE", 7)
    assert daq[10]["EVENT"] == [[EVENTS[0], "tick", 0, "DAQ", 1, 10, 6, 0]]   # channel 0, cycle 10 x 1 ms
    (version, can_params), = xcp["XCP_ON_CAN"]
    assert version == 0x0100
    assert can_params == {"CAN_ID_MASTER": 0x7F0, "CAN_ID_SLAVE": 0x7F1, "BAUDRATE": 500_000}
    assert not list(tmp_path.glob("*.a2ldb"))


def test_a_malformed_a2l_is_reported(tmp_path, capfd, caplog, opened):
    """The check above sees pya2ldb's diagnostics: a CHARACTERISTIC without its limits is one."""
    text = a2l_text("dt_nmpc", calibration_entries(calibration_groups("dt_nmpc")), measurement_entries(), XcpConfig())
    broken = re.sub(r"(VALUE 0x10000 RL_FLOAT64 0 \w+) \S+ \S+", r"\1", text, count=1)
    assert broken != text
    (tmp_path / "broken.a2l").write_text(broken)
    _, problems = load(tmp_path / "broken.a2l", capfd, caplog, opened)
    assert any("CHARACTERISTIC" in p for p in problems), problems


def test_hil_a2l_writes_the_file_and_prints_the_summary(tmp_path, capsys, monkeypatch):
    out = tmp_path / "cal" / "x.a2l"
    assert main(["a2l", "--controller", "dt_nmpc", "--out", str(out)]) == 0
    n = len(calibration_entries(calibration_groups("dt_nmpc")))
    assert capsys.readouterr().out.splitlines() == [
        str(out), f"{n} CHARACTERISTICs, {len(measurement_entries())} MEASUREMENTs, CAN 0x7F0/0x7F1"]
    assert out.read_text() == a2l_text("dt_nmpc", calibration_entries(calibration_groups("dt_nmpc")),
                                       measurement_entries(), XcpConfig())
    monkeypatch.setenv("HIL_RUNS_DIR", str(tmp_path / "runs"))   # default --out: the runs folder
    assert main(["a2l", "--controller", "pre_nmpc"]) == 0
    written = tmp_path / "runs" / "pre_nmpc.a2l"
    assert written.exists() and capsys.readouterr().out.startswith(f"{written}\n")
