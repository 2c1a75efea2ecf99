"""The ASAM MCD-2 MC (A2L, ASAP2 1.71) description of the XCP-on-CAN slave for one controller.

A pure text generator over the image's entries (``image.calibration_entries``/``measurement_entries``):
CHARACTERISTICs (float64 VALUEs in the calibration segment, limits = the tunable range), MEASUREMENTs
(float32 in the measurement segment) and the IF_DATA XCP of ``slave`` (protocol layer, dynamic DAQ
with the event "control tick", CAN identifiers), preceded by the A2ML that declares the IF_DATA used.
"""
from __future__ import annotations

import re

from .. import __version__
from . import XcpConfig
from .image import CAL_BASE, EVENTS, ID_BASE, MEAS_BASE, CalEntry, MeasEntry
from .protection import ALGORITHM_NAME
from .slave import CHECKSUM_CRC32, CMD, MAX_BS, MAX_CTO, MAX_DAQ, MAX_DTO, max_odts

MANDATORY_CMDS = ("CONNECT", "DISCONNECT", "GET_STATUS", "SYNCH")
TIMEOUTS_MS = (1000,) * 7       # T1..T7 [ms]
EVENT_CYCLE_MS = 10             # the runtime's tick (GET_DAQ_EVENT_INFO: 10 x 1 ms)
MEAS_LIMIT = 1e9                # MEASUREMENT lower/upper limit (float32 values, NaN where not known)
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_.\[\]]*")
CHECKSUM_TYPES = {"XCP_ADD_11": 1, "XCP_ADD_12": 2, "XCP_ADD_14": 3, "XCP_ADD_22": 4, "XCP_ADD_24": 5, "XCP_ADD_44": 6,
                  "XCP_CRC_16": 7, "XCP_CRC_16_CITT": 8, "XCP_CRC_32": 9, "XCP_USER_DEFINED": 255}

# the part of the ASAM XCP 1.0 A2ML (XCP_common, XCP_on_CAN) this file's IF_DATA uses
_A2ML = """\
    /begin A2ML
      struct Protocol_Layer {
        uint; uint; uint; uint; uint; uint; uint; uint;   /* version, T1..T7 [ms] */
        uchar; uint;                                       /* MAX_CTO, MAX_DTO */
        enum { "BYTE_ORDER_MSB_LAST" = 0, "BYTE_ORDER_MSB_FIRST" = 1 };
        enum { "ADDRESS_GRANULARITY_BYTE" = 1, "ADDRESS_GRANULARITY_WORD" = 2, "ADDRESS_GRANULARITY_DWORD" = 4 };
        taggedstruct {
          ("OPTIONAL_CMD" enum { %(cmds)s })*;
          "COMMUNICATION_MODE_SUPPORTED" taggedunion {
            "BLOCK" taggedstruct { "SLAVE"; "MASTER" struct { uchar; uchar; }; };   /* MAX_BS, MIN_ST */
            "INTERLEAVED" uchar;
          };
          "SEED_AND_KEY_EXTERNAL_FUNCTION" char[256];         /* the seed & key algorithm */
        };
      };
      struct Segment {
        uchar; uchar; uchar; uchar; uchar;   /* number, pages, address extension, compression, encryption */
        taggedstruct {
          block "CHECKSUM" struct {
            enum { %(checksums)s };
            taggedstruct { "MAX_BLOCK_SIZE" ulong; "EXTERNAL_FUNCTION" char[256]; };
          };
          (block "PAGE" struct {
            uchar;
            enum { "ECU_ACCESS_NOT_ALLOWED" = 0, "ECU_ACCESS_WITHOUT_XCP_ONLY" = 1, "ECU_ACCESS_WITH_XCP_ONLY" = 2,
                   "ECU_ACCESS_DONT_CARE" = 3 };
            enum { "XCP_READ_ACCESS_NOT_ALLOWED" = 0, "XCP_READ_ACCESS_WITHOUT_ECU_ONLY" = 1,
                   "XCP_READ_ACCESS_WITH_ECU_ONLY" = 2, "XCP_READ_ACCESS_DONT_CARE" = 3 };
            enum { "XCP_WRITE_ACCESS_NOT_ALLOWED" = 0, "XCP_WRITE_ACCESS_WITHOUT_ECU_ONLY" = 1,
                   "XCP_WRITE_ACCESS_WITH_ECU_ONLY" = 2, "XCP_WRITE_ACCESS_DONT_CARE" = 3 };
            taggedstruct { "INIT_SEGMENT" uchar; };
          })*;
        };
      };
      struct Daq {
        enum { "STATIC" = 0, "DYNAMIC" = 1 };
        uint; uint; uchar;                    /* MAX_DAQ, MAX_EVENT_CHANNEL, MIN_DAQ */
        enum { "OPTIMISATION_TYPE_DEFAULT" = 0, "OPTIMISATION_TYPE_ODT_TYPE_16" = 1,
               "OPTIMISATION_TYPE_ODT_TYPE_32" = 2, "OPTIMISATION_TYPE_ODT_TYPE_64" = 3,
               "OPTIMISATION_TYPE_ODT_TYPE_ALIGNMENT" = 4, "OPTIMISATION_TYPE_MAX_ENTRY_SIZE" = 5 };
        enum { "ADDRESS_EXTENSION_FREE" = 0, "ADDRESS_EXTENSION_ODT" = 1, "ADDRESS_EXTENSION_DAQ" = 3 };
        enum { "IDENTIFICATION_FIELD_TYPE_ABSOLUTE" = 0, "IDENTIFICATION_FIELD_TYPE_RELATIVE_BYTE" = 1,
               "IDENTIFICATION_FIELD_TYPE_RELATIVE_WORD" = 2, "IDENTIFICATION_FIELD_TYPE_RELATIVE_WORD_ALIGNED" = 3 };
        enum { "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE" = 1, "GRANULARITY_ODT_ENTRY_SIZE_DAQ_WORD" = 2,
               "GRANULARITY_ODT_ENTRY_SIZE_DAQ_DWORD" = 4, "GRANULARITY_ODT_ENTRY_SIZE_DAQ_DLONG" = 8 };
        uchar;                                /* MAX_ODT_ENTRY_SIZE_DAQ */
        enum { "NO_OVERLOAD_INDICATION" = 0, "OVERLOAD_INDICATION_PID" = 1, "OVERLOAD_INDICATION_EVENT" = 2 };
        taggedstruct {
          "PRESCALER_SUPPORTED";
          "RESUME_SUPPORTED";
          (block "EVENT" struct {
            char[101]; char[9]; uint;         /* name, short name, channel */
            enum { "DAQ" = 1, "STIM" = 2, "DAQ_STIM" = 3 };
            uchar; uchar; uchar; uchar;       /* MAX_DAQ_LIST, TIME_CYCLE, TIME_UNIT, PRIORITY */
          })*;
        };
      };
      struct CAN_Parameters {
        uint;                                 /* XCP on CAN version */
        taggedstruct {
          "CAN_ID_BROADCAST" ulong; "CAN_ID_MASTER" ulong; "CAN_ID_SLAVE" ulong; "BAUDRATE" ulong;
          "SAMPLE_POINT" uchar; "SAMPLE_RATE" enum { "SINGLE" = 1, "TRIPLE" = 3 }; "BTL_CYCLES" uchar; "SJW" uchar;
          "SYNC_EDGE" enum { "SINGLE" = 1, "DUAL" = 2 }; "MAX_DLC_REQUIRED";
        };
      };
      taggedstruct Common_Parameters {
        block "PROTOCOL_LAYER" struct Protocol_Layer;
        block "SEGMENT" struct Segment;
        block "DAQ" struct Daq;
      };
      block "IF_DATA" taggedunion if_data {
        "XCP" struct {
          taggedstruct Common_Parameters;
          taggedstruct {
            block "XCP_ON_CAN" struct {
              struct CAN_Parameters;
              taggedstruct Common_Parameters;
            };
          };
        };
      };
    /end A2ML"""


def ident(name: str) -> str:
    """``name`` if it is an A2L identifier, else ValueError (the image's names are the A2L's)."""
    if not _IDENT.fullmatch(name):
        raise ValueError(f"{name!r}: not an A2L identifier ([A-Za-z_][A-Za-z0-9_.[]]*)")
    return name


def string(text: str) -> str:
    """An A2L string literal: one line, ASCII, backslashes and quotes escaped."""
    text = " ".join(str(text).split()).encode("ascii", "replace").decode()
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def compu_names(units) -> dict[str, str]:
    """Unit -> COMPU_METHOD name (CM_m_per_s, CM_none for "-" ...), unique."""
    out: dict[str, str] = {}
    for unit in dict.fromkeys(units):
        base = "none" if unit in ("", "-") else re.sub(r"\W", "_", unit.replace("/", "_per_").replace("%", "pct"))
        name, n = f"CM_{base}", 1
        while name in out.values():
            n += 1
            name = f"CM_{base}_{n}"
        out[unit] = name
    return out


def _enum(values: dict[str, int]) -> str:
    return ", ".join(f'"{name}" = {code}' for name, code in values.items())


def _if_data_xcp(xcp: XcpConfig, bitrate_bps: int) -> list[str]:
    optional = [c for c in CMD if c not in MANDATORY_CMDS]
    events = [f'        /begin EVENT {string(e)} {string(e.split()[-1][:8])} {i} DAQ 1 {EVENT_CYCLE_MS} 6 0 /end EVENT'
              for i, e in enumerate(EVENTS)]                                       # TIME_UNIT 6 = 1 ms
    return ["    /begin IF_DATA XCP",
            "      /begin PROTOCOL_LAYER",
            f"        0x0100 {' '.join(map(str, TIMEOUTS_MS))} {MAX_CTO} {MAX_DTO}"
            " BYTE_ORDER_MSB_LAST ADDRESS_GRANULARITY_BYTE",
            *(f"        OPTIONAL_CMD {c}" for c in optional),
            f"        COMMUNICATION_MODE_SUPPORTED BLOCK MASTER {MAX_BS} 0",          # master block mode, MIN_ST 0
            *([f"        SEED_AND_KEY_EXTERNAL_FUNCTION {string(ALGORITHM_NAME)}",
               "        /* CAL/PAG and DAQ locked at CONNECT: GET_SEED/UNLOCK, key = HMAC-SHA256(secret, resource"
               " byte + seed)[:16]; the secret is not in this file */"] if xcp.protected else []),
            "      /end PROTOCOL_LAYER",
            "      /begin DAQ",
            f"        DYNAMIC {MAX_DAQ} {len(EVENTS)} 0 OPTIMISATION_TYPE_DEFAULT ADDRESS_EXTENSION_FREE"
            f" IDENTIFICATION_FIELD_TYPE_ABSOLUTE GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE {MAX_DTO - 1}"
            " NO_OVERLOAD_INDICATION",
            f"        /* DTO budget {xcp.dto_budget_frames_per_s:g} frames/s: at most "
            f"{max_odts(xcp.dto_budget_frames_per_s, 1000 / EVENT_CYCLE_MS)} ODTs in all (ALLOC_ODT beyond: "
            "ERR_MEMORY_OVERFLOW) */",
            *events,
            "      /end DAQ",
            "      /begin XCP_ON_CAN",
            f"        0x0100 CAN_ID_MASTER 0x{xcp.request_id:X} CAN_ID_SLAVE 0x{xcp.response_id:X}"
            f" BAUDRATE {bitrate_bps}",
            "      /end XCP_ON_CAN",
            "    /end IF_DATA"]


def a2l_text(controller: str, calibration: list[CalEntry], measurements: list[MeasEntry], xcp: XcpConfig,
             bitrate_bps: int = 500_000) -> str:
    """The A2L of the slave serving ``controller``'s image (``calibration``, ``measurements``);
    ``bitrate_bps`` [bit/s] is the CAN bit rate written to XCP_ON_CAN."""
    units = compu_names([*(e.tunable.unit for e in calibration), *(m.unit for m in measurements)])
    ident(controller)
    epk = f"hil_runtime {controller}"                  # the node's GET_ID identification, at ID_BASE
    checksum = next(name for name, code in CHECKSUM_TYPES.items() if code == CHECKSUM_CRC32)
    cal_size = sum(e.size for e in calibration)
    meas_size = sum(m.size for m in measurements)
    out = ["ASAP2_VERSION 1 71",
           f"/begin PROJECT hil_runtime {string('hil_runtime: CAN hardware-in-the-loop runtime')}",
           f"  /begin HEADER {string('XCP on CAN slave of the runtime node (hil a2l)')}",
           f"    VERSION {string(__version__)}",
           "  /end HEADER",
           f"  /begin MODULE {controller} {string(f'the runtime node with controller {controller}')}",
           _A2ML % {"cmds": _enum({c: code for c, code in CMD.items() if c not in MANDATORY_CMDS}),
                    "checksums": _enum(CHECKSUM_TYPES)},
           f"    /begin MOD_PAR {string('hil_runtime memory image')}",
           f"      ADDR_EPK 0x{ID_BASE:X}",
           f"      EPK {string(epk)}"]
    if calibration:
        out += [f"      /begin MEMORY_SEGMENT calibration {string('tunable values, float64')} DATA RAM INTERN"
                f" 0x{CAL_BASE:X} {cal_size} -1 -1 -1 -1 -1",
                "        /begin IF_DATA XCP",
                "          /begin SEGMENT 0 1 0 0 0",
                f"            /begin CHECKSUM {checksum} /end CHECKSUM",
                "            /begin PAGE 0 ECU_ACCESS_DONT_CARE XCP_READ_ACCESS_DONT_CARE"
                " XCP_WRITE_ACCESS_WITH_ECU_ONLY /end PAGE",
                "          /end SEGMENT",
                "        /end IF_DATA",
                "      /end MEMORY_SEGMENT"]
    out += [f"      /begin MEMORY_SEGMENT measurement {string('measured values, float32')} VARIABLES RAM INTERN"
            f" 0x{MEAS_BASE:X} {meas_size} -1 -1 -1 -1 -1 /end MEMORY_SEGMENT",
            "    /end MOD_PAR",
            '    /begin MOD_COMMON ""',
            "      BYTE_ORDER MSB_LAST",
            *(f"      ALIGNMENT_{a} 1" for a in ("BYTE", "WORD", "LONG", "INT64", "FLOAT32_IEEE", "FLOAT64_IEEE")),
            "    /end MOD_COMMON",
            *_if_data_xcp(xcp, bitrate_bps)]
    out += [f'    /begin COMPU_METHOD {cm} {string(f"identity [{u}]")} RAT_FUNC "%12.6" {string(u)}'
            " COEFFS 0 1 0 0 0 1 /end COMPU_METHOD" for u, cm in units.items()]
    out += ['    /begin RECORD_LAYOUT RL_FLOAT64 FNC_VALUES 1 FLOAT64_IEEE COLUMN_DIR DIRECT /end RECORD_LAYOUT']
    for e in calibration:
        t = e.tunable
        out += [f"    /begin CHARACTERISTIC {ident(e.name)} {string(t.doc or e.name)}",
                f"      VALUE 0x{e.address:X} RL_FLOAT64 0 {units[t.unit]} {t.minimum!r} {t.maximum!r}",
                "    /end CHARACTERISTIC"]
    for m in measurements:
        out += [f"    /begin MEASUREMENT {ident(m.name)} {string(m.doc or m.name)}",
                f"      FLOAT32_IEEE {units[m.unit]} 0 0 {-MEAS_LIMIT:g} {MEAS_LIMIT:g}",
                f"      ECU_ADDRESS 0x{m.address:X}",
                "    /end MEASUREMENT"]
    for group in dict.fromkeys(e.group for e in calibration):
        names = " ".join(e.name for e in calibration if e.group == group)
        out += [f"    /begin GROUP {ident(group)} {string(f'{group} calibration values')} ROOT",
                f"      /begin REF_CHARACTERISTIC {names} /end REF_CHARACTERISTIC",
                "    /end GROUP"]
    out += [f"    /begin GROUP measurements {string('values the node measures every tick')} ROOT",
            f"      /begin REF_MEASUREMENT {' '.join(m.name for m in measurements)} /end REF_MEASUREMENT",
            "    /end GROUP",
            "  /end MODULE",
            "/end PROJECT"]
    return "\n".join(out) + "\n"


__all__ = ["a2l_text", "ident", "string", "compu_names"]
