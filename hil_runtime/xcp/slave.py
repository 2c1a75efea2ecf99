"""The XCP slave's protocol layer (ASAM MCD-1 XCP 1.x): one command packet in, one response out.

Pure bytes in and out, no I/O: ``XcpServer`` carries the packets over CAN. The slave answers the
commands a calibration tool needs (connect, status, seed & key, memory upload/download through the
MTA, checksum) and dynamic DAQ with one event channel, "control tick"; every other command gets the
error packet ERR_CMD_UNKNOWN. Byte order Intel, address granularity BYTE, MAX_CTO = MAX_DTO = 8
(classic CAN), DTO identification field: absolute ODT number.

Protection (``XcpConfig.protected``): CAL/PAG (downloads) and DAQ (every DAQ command that changes the
configuration or starts/stops a list) are locked at every CONNECT and answer ERR_ACCESS_LOCKED until
UNLOCK (``protection``). CAN carries no sender identity, so one session is shared by whoever sends on
the request ID: a CONNECT while connected is answered (a master must be able to reconnect) but locks
every resource again, so another node takes over only with the key; DISCONNECT, which stops DAQ, is
refused (ERR_ACCESS_LOCKED) while DAQ runs and the DAQ resource is locked; a wrong key locks
everything again without disconnecting (the spec's disconnect would stop a running DAQ).
"""
from __future__ import annotations

import math
import struct
import threading
import zlib
from dataclasses import dataclass, field

from . import XcpConfig
from .image import EVENTS, ID_BASE, CalibrationError, MemoryImage, NotWholeValues, NotWritable
from .protection import RES_CALPAG, RES_DAQ, KeyAlgorithm, ResourceLock, hmac_key, required_key

PID_RES, PID_ERR = 0xFF, 0xFE
ERR = {"ERR_CMD_SYNCH": 0x00, "ERR_DAQ_ACTIVE": 0x11, "ERR_CMD_UNKNOWN": 0x20, "ERR_CMD_SYNTAX": 0x21,
       "ERR_OUT_OF_RANGE": 0x22, "ERR_WRITE_PROTECTED": 0x23, "ERR_ACCESS_DENIED": 0x24, "ERR_ACCESS_LOCKED": 0x25,
       "ERR_SEQUENCE": 0x29, "ERR_DAQ_CONFIG": 0x2A, "ERR_MEMORY_OVERFLOW": 0x30,
       "ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE": 0x33}
ERR_CMD_SYNCH, ERR_CMD_UNKNOWN, ERR_CMD_SYNTAX = ERR["ERR_CMD_SYNCH"], ERR["ERR_CMD_UNKNOWN"], ERR["ERR_CMD_SYNTAX"]
ERR_OUT_OF_RANGE, ERR_WRITE_PROTECTED, ERR_ACCESS_DENIED = (ERR["ERR_OUT_OF_RANGE"], ERR["ERR_WRITE_PROTECTED"],
                                                            ERR["ERR_ACCESS_DENIED"])
ERR_ACCESS_LOCKED, ERR_SEQUENCE, ERR_DAQ_ACTIVE = ERR["ERR_ACCESS_LOCKED"], ERR["ERR_SEQUENCE"], ERR["ERR_DAQ_ACTIVE"]
ERR_DAQ_CONFIG, ERR_MEMORY_OVERFLOW = ERR["ERR_DAQ_CONFIG"], ERR["ERR_MEMORY_OVERFLOW"]
ERR_TEMP_NOT_ACCESSIBLE = ERR["ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE"]

CMD = {"CONNECT": 0xFF, "DISCONNECT": 0xFE, "GET_STATUS": 0xFD, "SYNCH": 0xFC, "GET_COMM_MODE_INFO": 0xFB,
       "GET_ID": 0xFA, "GET_SEED": 0xF8, "UNLOCK": 0xF7, "SET_MTA": 0xF6, "UPLOAD": 0xF5, "SHORT_UPLOAD": 0xF4,
       "BUILD_CHECKSUM": 0xF3, "DOWNLOAD": 0xF0, "DOWNLOAD_NEXT": 0xEF, "SHORT_DOWNLOAD": 0xED, "SET_DAQ_PTR": 0xE2,
       "WRITE_DAQ": 0xE1, "SET_DAQ_LIST_MODE": 0xE0,
       "START_STOP_DAQ_LIST": 0xDE, "START_STOP_SYNCH": 0xDD, "GET_DAQ_PROCESSOR_INFO": 0xDA,
       "GET_DAQ_RESOLUTION_INFO": 0xD9, "GET_DAQ_EVENT_INFO": 0xD7, "FREE_DAQ": 0xD6, "ALLOC_DAQ": 0xD5,
       "ALLOC_ODT": 0xD4, "ALLOC_ODT_ENTRY": 0xD3}
# the resource each protected command needs (the rest are open: connect, status, seed & key, uploads, info)
NEEDS = {**{CMD[c]: RES_CALPAG for c in ("DOWNLOAD", "DOWNLOAD_NEXT", "SHORT_DOWNLOAD")},
         **{CMD[c]: RES_DAQ for c in ("SET_DAQ_PTR", "WRITE_DAQ", "SET_DAQ_LIST_MODE", "START_STOP_DAQ_LIST",
                                      "START_STOP_SYNCH", "FREE_DAQ", "ALLOC_DAQ", "ALLOC_ODT", "ALLOC_ODT_ENTRY")}}
MAX_CTO = MAX_DTO = 8
MAX_BS = 8                        # master block mode: DOWNLOAD + DOWNLOAD_NEXT packets per block
CHECKSUM_CRC32 = 0x09
STOP, START, SELECT = 0, 1, 2       # START_STOP_DAQ_LIST / START_STOP_SYNCH actions
MAX_ODT_ENTRIES = 7               # per ODT (one byte each at least: MAX_DTO - 1 payload bytes)
MAX_DAQ = 16                      # dynamic DAQ lists ALLOC_DAQ grants


def max_odts(budget_frames_per_s: float, event_rate_hz: float) -> int:
    """The most ODTs (one DTO frame each per event) that keep the DAQ within ``budget_frames_per_s``
    when every list samples the one event at ``event_rate_hz`` with prescaler 1; at most 0xFC PIDs."""
    return max(0, min(0xFC, math.floor(budget_frames_per_s / event_rate_hz + 1e-9)))


@dataclass
class DaqList:
    odts: list[list[tuple[int, int, int]]] = field(default_factory=list)  # per ODT: (segment, offset, size)
    event: int = 0
    prescaler: int = 1
    selected: bool = False
    running: bool = False
    first_pid: int = 0
    _count: int = 0
    _plan: list | None = None        # per ODT: (PID byte, [(segment, start, stop)]), built when started


class XcpSlave:
    """Protocol state of one slave over ``image``; ``request`` and ``daq_packets`` may run on
    different threads (one lock). ``cfg``: protection, DTO budget and the write speed limit;
    ``key``: the secret of the default algorithm (default: the environment's; needed when protected);
    ``algorithm``: another ``(resource, seed) -> key``; ``event_rate_hz``: event 0's rate (1 / tick)."""

    def __init__(self, image: MemoryImage, cfg: XcpConfig = XcpConfig(), *, key: bytes | None = None,
                 algorithm: KeyAlgorithm | None = None, event_rate_hz: float = 100.0, on_connect=None):
        self.image, self.cfg = image, cfg
        self.on_connect = on_connect            # called at CONNECT (e.g. to refresh the measurements)
        if cfg.protected and algorithm is None:
            algorithm = hmac_key(required_key(key))
        self.access = ResourceLock(algorithm if cfg.protected else None)
        self.max_odts = max_odts(cfg.dto_budget_frames_per_s, event_rate_hz)
        self.event_rate_hz = event_rate_hz
        self.connected = False
        self.mta = 0
        self.daq: list[DaqList] = []
        self.ptr: tuple[int, int, int] | None = None
        self.refused = 0                      # calibration writes refused (range, partial, locked, state)
        self.locked_refusals = 0              # commands refused with ERR_ACCESS_LOCKED
        self._block: tuple[int, int, bytearray] | None = None   # master block: (address, length, bytes so far)
        self._discard = 0                     # bytes of a refused block still to come (not answered)
        self._lock = threading.Lock()
        self._handlers = {code: getattr(self, "_" + name.lower()) for name, code in CMD.items()}

    # -- commands ------------------------------------------------------------------------------
    def request(self, cmd: bytes) -> bytes | None:
        """The response packet to one command packet (None: no response, e.g. not connected)."""
        if not cmd:
            return None
        code = cmd[0]
        with self._lock:
            if not self.connected and code != CMD["CONNECT"]:
                return None                    # a slave not connected stays silent
            handler = self._handlers.get(code)
            if handler is None:
                return _err(ERR_CMD_UNKNOWN)
            if code in (CMD["DOWNLOAD"], CMD["DOWNLOAD_NEXT"]) and self._discard and len(cmd) > 1 \
                    and cmd[1] == self._discard:
                self._discard = max(0, self._discard - (MAX_CTO - 2))
                return None                    # the rest of a block already answered with an error
            self._discard = 0
            if self._block is not None and code not in (CMD["DOWNLOAD"], CMD["DOWNLOAD_NEXT"]):
                self._block = None             # another command: the open block is dropped, nothing written
            if code in NEEDS and self.access.is_locked(NEEDS[code]):
                self.locked_refusals += 1
                if NEEDS[code] == RES_CALPAG:
                    self.refused += 1
                    self._abort_block(cmd)
                return _err(ERR_ACCESS_LOCKED)
            try:
                return handler(cmd)
            except (struct.error, IndexError):
                self._block = None
                return _err(ERR_CMD_SYNTAX)

    def _abort_block(self, cmd: bytes) -> None:
        """A download refused before its block ended: its remaining DOWNLOAD_NEXT packets get no answer
        (the master reads the one error this packet got)."""
        self._block = None
        n = cmd[1] if len(cmd) > 1 else 0
        self._discard = n - (MAX_CTO - 2) if n > MAX_CTO - 2 else 0

    def _connect(self, c):
        if self.on_connect is not None:
            self.on_connect()
        self.connected = True
        self.access.lock_all()                 # every CONNECT: the resources need the key again
        self._block = None
        resource = RES_CALPAG | RES_DAQ
        comm_basic = 0x80                      # OPTIONAL (GET_COMM_MODE_INFO); Intel, BYTE granularity
        return struct.pack("<BBBBHBB", PID_RES, resource, comm_basic, MAX_CTO, MAX_DTO, 1, 1)

    def _disconnect(self, c):
        if self.access.is_locked(RES_DAQ) and any(d.running for d in self.daq):
            self.locked_refusals += 1
            return _err(ERR_ACCESS_LOCKED)     # it would stop a DAQ the key's holder started
        self.connected = False
        self._stop_all()
        self.access.lock_all()
        return bytes([PID_RES])

    def _get_status(self, c):
        daq_running = any(d.running for d in self.daq)
        return struct.pack("<BBBBH", PID_RES, 0x40 if daq_running else 0x00, self.access.locked, 0, 0)

    def _synch(self, c):
        return _err(ERR_CMD_SYNCH)

    def _get_comm_mode_info(self, c):
        # COMM_MODE_OPTIONAL: MASTER_BLOCK_MODE; MAX_BS packets, MIN_ST 0, no queue; driver version 1.0
        return struct.pack("<BBBBBBBB", PID_RES, 0, 0x01, 0, MAX_BS, 0, 0, 0x10)

    def _get_id(self, c):
        self.mta = ID_BASE
        return struct.pack("<BBHI", PID_RES, 0, 0, len(self.image.ident))

    def _get_seed(self, c):
        got = self.access.get_seed(c[1], c[2])
        if isinstance(got, str):
            return _err(ERR[got])
        remaining, part = got
        return bytes([PID_RES, remaining]) + part

    def _unlock(self, c):
        got = self.access.unlock(c[1], bytes(c[2:]))
        if isinstance(got, str):
            return _err(ERR[got])
        return bytes([PID_RES, got])

    def _set_mta(self, c):
        self.mta = struct.unpack_from("<I", c, 4)[0]
        return bytes([PID_RES])

    def _read(self, address: int, n: int):
        if n > MAX_CTO - 1:
            return None, _err(ERR_OUT_OF_RANGE)
        try:
            return self.image.read(address, n), None
        except CalibrationError:
            return None, _err(ERR_ACCESS_DENIED)

    def _upload(self, c):
        data, err = self._read(self.mta, c[1])
        if err:
            return err
        self.mta += c[1]
        return bytes([PID_RES]) + data

    def _short_upload(self, c):
        data, err = self._read(struct.unpack_from("<I", c, 4)[0], c[1])
        return err or bytes([PID_RES]) + data

    def _build_checksum(self, c):
        size = struct.unpack_from("<I", c, 4)[0]
        try:
            block = self.image.read(self.mta, size)
        except CalibrationError:
            return _err(ERR_ACCESS_DENIED)
        self.mta += size
        return struct.pack("<BBHI", PID_RES, CHECKSUM_CRC32, 0, zlib.crc32(block))

    def write_refusal(self, address: int, data: bytes) -> int | None:
        """The error code a calibration write of ``data`` at ``address`` gets, or None once it is
        written (whole values, all in range, in a state that allows writes) and staged."""
        limit = self.cfg.write_max_speed_mps
        if limit is not None and not abs(self.image.value("est_speed_mps")) <= limit:
            return ERR_TEMP_NOT_ACCESSIBLE             # not in this state (speed above the limit, or unknown)
        try:
            self.image.write(address, data)
        except NotWritable:
            return ERR_WRITE_PROTECTED
        except NotWholeValues:
            return ERR_ACCESS_DENIED
        except CalibrationError:
            return ERR_OUT_OF_RANGE
        return None

    def _write(self, address: int, data: bytes):
        code = self.write_refusal(address, data)
        if code is not None:
            self.refused += 1
            return _err(code)
        self.mta = address + len(data)
        return bytes([PID_RES])

    def _download(self, c):
        """DOWNLOAD: n bytes at the MTA; n beyond one packet starts a master block (DOWNLOAD_NEXT
        carries the rest). The bytes are collected and written at once when the last one arrives:
        only the block's last packet, or a sequence error, is answered. A DOWNLOAD whose length is
        exactly what an open block still expects continues it: pyXCP 0.29's ``push`` sends the last
        packet of a 7-11 byte block (one float64: 6 + 2 bytes) as DOWNLOAD instead of DOWNLOAD_NEXT."""
        n = c[1]
        if self._block is not None and n == self._block[1] - len(self._block[2]):
            return self._download_part(c)
        if n > MAX_BS * (MAX_CTO - 2) or n == 0:
            self._block = None
            return _err(ERR_OUT_OF_RANGE)
        self._block = (self.mta, n, bytearray())
        return self._download_part(c)

    def _download_next(self, c):
        if self._block is None or c[1] != self._block[1] - len(self._block[2]):
            self._abort_block(c)
            return _err(ERR_SEQUENCE)
        return self._download_part(c)

    def _download_part(self, c):
        address, n, got = self._block
        k = min(n - len(got), MAX_CTO - 2)
        if len(c) < 2 + k:
            self._block = None
            return _err(ERR_CMD_SYNTAX)
        got += c[2:2 + k]
        if len(got) < n:
            return None
        self._block = None
        return self._write(address, bytes(got))

    def _short_download(self, c):
        n = c[1]
        if len(c) < 8 + n:
            return _err(ERR_OUT_OF_RANGE)      # classic CAN: no room for data after the header
        return self._write(struct.unpack_from("<I", c, 4)[0], bytes(c[8:8 + n]))

    # -- DAQ configuration ------------------------------------------------------------------------
    def _get_daq_processor_info(self, c):
        props = 0x01                           # DAQ_CONFIG_TYPE dynamic; no prescaler/resume/timestamp
        return struct.pack("<BBHHBB", PID_RES, props, len(self.daq), len(EVENTS), 0, 0x00)

    def _get_daq_resolution_info(self, c):
        return struct.pack("<BBBBBBH", PID_RES, 1, MAX_DTO - 1, 1, 0, 0, 0)

    def _get_daq_event_info(self, c):
        ev = struct.unpack_from("<H", c, 2)[0]
        if ev >= len(EVENTS):
            return _err(ERR_OUT_OF_RANGE)
        name = EVENTS[ev].encode()
        self.mta = self.image.event_name_address(ev)
        # properties DAQ, 1 list max, name length, cycle 10 ms (unit 1 ms = 6), priority 0
        return struct.pack("<BBBBBBB", PID_RES, 0x04, 1, len(name), 10, 6, 0)

    def _free_daq(self, c):
        self._stop_all()
        self.daq, self.ptr = [], None
        return bytes([PID_RES])

    def _alloc_daq(self, c):
        if any(d.running for d in self.daq):
            return _err(ERR_DAQ_ACTIVE)
        n = struct.unpack_from("<H", c, 2)[0]
        if self.daq or n > MAX_DAQ:
            return _err(ERR_SEQUENCE if self.daq else ERR_MEMORY_OVERFLOW)
        self.daq = [DaqList() for _ in range(n)]
        return bytes([PID_RES])

    def _alloc_odt(self, c):
        daq, n = struct.unpack_from("<HB", c, 2)
        if daq >= len(self.daq) or self.daq[daq].odts:
            return _err(ERR_OUT_OF_RANGE if daq >= len(self.daq) else ERR_SEQUENCE)
        if sum(len(d.odts) for d in self.daq) + n > self.max_odts:   # the DTO budget (and PIDs 0..0xFB)
            return _err(ERR_MEMORY_OVERFLOW)
        self.daq[daq].odts = [[] for _ in range(n)]
        self._number_pids()
        for d in self.daq:
            d._plan = None
        return bytes([PID_RES])

    def _alloc_odt_entry(self, c):
        daq, odt, n = struct.unpack_from("<HBB", c, 2)
        if daq >= len(self.daq) or odt >= len(self.daq[daq].odts):
            return _err(ERR_OUT_OF_RANGE)
        if n > MAX_ODT_ENTRIES:
            return _err(ERR_MEMORY_OVERFLOW)
        self.daq[daq].odts[odt] = [(0, 0, 0)] * n
        return bytes([PID_RES])

    def _set_daq_ptr(self, c):
        daq, odt, entry = struct.unpack_from("<HBB", c, 2)
        if daq >= len(self.daq) or odt >= len(self.daq[daq].odts) or entry >= len(self.daq[daq].odts[odt]):
            return _err(ERR_OUT_OF_RANGE)
        if self.daq[daq].running:
            return _err(ERR_DAQ_ACTIVE)
        self.ptr = (daq, odt, entry)
        return bytes([PID_RES])

    def _write_daq(self, c):
        bit, size, _ext, address = struct.unpack_from("<BBBI", c, 1)
        if self.ptr is None:
            return _err(ERR_SEQUENCE)
        daq, odt, entry = self.ptr
        entries = self.daq[daq].odts[odt]
        if entry >= len(entries):
            return _err(ERR_OUT_OF_RANGE)
        where = self.image.locate(address, size) if size else None
        if bit != 0xFF or where is None:
            return _err(ERR_OUT_OF_RANGE)
        used = sum(e[2] for i, e in enumerate(entries) if i != entry)
        if used + size > MAX_DTO - 1:
            return _err(ERR_DAQ_CONFIG)        # the ODT's entries must fit one DTO
        entries[entry] = (*where, size)
        self.daq[daq]._plan = None
        self.ptr = (daq, odt, entry + 1)
        return bytes([PID_RES])

    def _set_daq_list_mode(self, c):
        mode, daq, event, prescaler, _prio = struct.unpack_from("<BHHBB", c, 1)
        if daq >= len(self.daq) or event >= len(EVENTS) or prescaler < 1:
            return _err(ERR_OUT_OF_RANGE)
        if mode & 0x02 or mode & 0x20 or mode & 0x10:    # STIM / PID_OFF / timestamp: not supported
            return _err(ERR_OUT_OF_RANGE)
        d = self.daq[daq]
        d.event, d.prescaler = event, prescaler
        return bytes([PID_RES])

    def _start_stop_daq_list(self, c):
        action, daq = struct.unpack_from("<BH", c, 1)
        if daq >= len(self.daq) or action not in (STOP, START, SELECT):
            return _err(ERR_OUT_OF_RANGE)
        d = self.daq[daq]
        if action == STOP:
            d.running = False
        elif action == START:
            d.running, d._count = True, 0
        else:
            d.selected = True
        return struct.pack("<BB", PID_RES, d.first_pid)

    def _start_stop_synch(self, c):
        action = c[1]                          # 0 stop all, 1 start selected, 2 stop selected
        if action == STOP:
            self._stop_all()
        elif action in (START, SELECT):
            for d in self.daq:
                if d.selected:
                    d.running, d._count = action == START, 0
                    d.selected = False
        else:
            return _err(ERR_OUT_OF_RANGE)
        return bytes([PID_RES])

    def _stop_all(self):
        for d in self.daq:
            d.running = d.selected = False

    def _number_pids(self):
        pid = 0
        for d in self.daq:
            d.first_pid = pid
            pid += len(d.odts)

    # -- DAQ transmission ---------------------------------------------------------------------------
    def sample(self, event: int = 0) -> dict[int, bytes] | None:
        """The image at event ``event`` (a snapshot), or None when no running DAQ list samples it."""
        with self._lock:
            if not self.connected or not any(d.running and d.event == event for d in self.daq):
                return None
        return self.image.snapshot()

    def daq_packets(self, event: int = 0, mem: dict[int, bytes] | None = None) -> list[bytes]:
        """The DTO packets of one occurrence of event ``event``, from ``mem`` (a ``sample``; default:
        the image now). Call once per occurrence, in order (prescalers count them)."""
        out = []
        with self._lock:
            if not self.connected or not any(d.running for d in self.daq):
                return out
            mem = mem if mem is not None else self.image.snapshot()
            for d in self.daq:
                if not d.running or d.event != event:
                    continue
                d._count += 1
                if d._count < d.prescaler:
                    continue
                d._count = 0
                if d._plan is None:
                    d._plan = [(bytes([d.first_pid + i]), [(b, o, o + s) for b, o, s in entries if s])
                               for i, entries in enumerate(d.odts)]
                for pid, parts in d._plan:
                    if len(parts) == 1:
                        b, lo, hi = parts[0]
                        out.append(pid + mem[b][lo:hi])
                    else:
                        out.append(pid + b"".join([mem[b][lo:hi] for b, lo, hi in parts]))
        return out


def _err(code: int) -> bytes:
    return bytes([PID_ERR, code])


__all__ = ["XcpSlave", "CMD", "ERR", "EVENTS", "MAX_CTO", "MAX_DTO", "MAX_DAQ", "NEEDS", "ERR_OUT_OF_RANGE",
           "ERR_CMD_UNKNOWN", "ERR_ACCESS_DENIED", "ERR_ACCESS_LOCKED", "ERR_WRITE_PROTECTED", "max_odts"]
