"""Per-message protection of a frame: alive counter and CRC, at the positions of DBC signals.

Kinds: ``none``; ``counter`` (an alive counter signal, no CRC); ``e2e_profile2`` (AUTOSAR E2E
profile 2: CRC-8/AUTOSAR of bytes 1..n plus an 8-bit data ID, in byte 0); ``e2e_profile5``
(profile 5: CRC-16/AUTOSAR of bytes 2..n plus a 16-bit data ID, in bytes 0..1 little-endian);
``secoc`` (AUTOSAR SecOC: truncated freshness value and MAC after the payload, ``secoc.py``; the
codec and the monitor apply it, as it needs the key and the freshness state); the OEM checksums of
production cars as opendbc names and computes them (``oem_checksums.py``: tesla, toyota, honda,
vw_mqb, ...) and ``python`` (a user's function), at the DBC's own checksum signal wherever it sits.
The E2E CRCs are cantools' (``cantools.autosar.end_to_end``), which fixes where they sit (offset 0),
so a map whose CRC signal is elsewhere is refused at start-up. Profile 2 takes its data ID from a
DataIDList indexed by the counter (one entry: the same data ID for every counter value). Counters
sit wherever the DBC puts them: ``signal_bits`` reads and writes a signal's raw bits in either byte
order (cantools decodes whole messages only; the counter is needed before decoding, and written
after encoding).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc

from .e2e import Profile2Crc

from .oem_checksums import OEM_KINDS

KINDS = ("none", "counter", "e2e_profile2", "e2e_profile5", "secoc", *OEM_KINDS, "python")
CHECKSUM_KINDS = (*OEM_KINDS, "python")      # a checksum function over the frame, at the DBC's checksum signal
CRC_LAYOUT = {"e2e_profile2": (0, 8), "e2e_profile5": (0, 16)}   # (Intel start bit, length) cantools assumes


@dataclass(frozen=True)
class SignalBits:
    """Where a signal's raw value sits in a frame of ``frame_bytes`` bytes."""
    shift: int          # right shift of the frame read as one big-endian (Motorola) or little-endian integer
    mask: int
    big_endian: bool
    frame_bytes: int

    def read(self, data) -> int:
        word = int.from_bytes(bytes(data[:self.frame_bytes]), "big" if self.big_endian else "little")
        return (word >> self.shift) & self.mask

    @cached_property
    def _byte(self) -> tuple[int, int] | None:
        """(byte index, bit offset in it) when the signal lies within one byte, else None."""
        off = self.shift % 8
        if off + self.mask.bit_length() <= 8:
            return (self.shift // 8 if not self.big_endian else self.frame_bytes - 1 - self.shift // 8), off
        return None

    def reader(self):
        """``read`` as a function; one byte lookup when the signal lies within one byte (hot path)."""
        if self._byte is not None:
            (i, off), mask = self._byte, self.mask
            return lambda d: (d[i] >> off) & mask
        return self.read

    def write(self, data: bytearray, raw: int) -> None:
        if self._byte is not None:        # within one byte: the same bits as the whole-word path below
            i, off = self._byte
            data[i] = (data[i] & ~(self.mask << off) & 0xFF) | ((raw & self.mask) << off)
            return
        order = "big" if self.big_endian else "little"
        word = int.from_bytes(bytes(data[:self.frame_bytes]), order)
        word = (word & ~(self.mask << self.shift)) | ((raw & self.mask) << self.shift)
        data[:self.frame_bytes] = word.to_bytes(self.frame_bytes, order)


def signal_bits(signal, frame_bytes: int) -> SignalBits:
    """Bit position of a cantools signal (DBC start-bit convention for both byte orders)."""
    n = signal.length
    if signal.byte_order == "little_endian":
        return SignalBits(signal.start, (1 << n) - 1, False, frame_bytes)
    # Motorola: the DBC start bit is the MSB, numbered byte*8 + bit-in-byte (bit 7 = MSB of the byte)
    msb_index = 8 * (signal.start // 8) + (7 - signal.start % 8)       # from the frame's first bit
    return SignalBits(8 * frame_bytes - msb_index - n, (1 << n) - 1, True, frame_bytes)


@dataclass(frozen=True)
class Protection:
    kind: str = "none"
    counter_signal: str | None = None
    crc_signal: str | None = None
    data_id: int | None = None
    counter_modulo: int = 16
    counter_bits: SignalBits | None = None
    frame_bytes: int = 8
    freshness_signal: str | None = None      # secoc: the truncated freshness value's signal
    mac_signal: str | None = None            # secoc: the truncated MAC's signal
    secoc_layout: tuple[int, int, int] | None = None   # secoc: (payload bytes, freshness bits, MAC bits)
    data_id_list: tuple[int, ...] | None = None  # e2e_profile2: the data ID per counter value (1 or 16 entries)
    frame_id: int = 0                           # checksum kinds: the arbitration ID the function may include
    checksum: Callable | None = field(default=None, compare=False)   # checksum kinds: (id, sig, data) -> int
    checksum_sig: object = field(default=None, compare=False)        # the checksum signal as opendbc describes it
    checksum_bits: SignalBits | None = None     # checksum kinds: where the checksum sits

    @property
    def has_counter(self) -> bool:
        return self.counter_signal is not None

    @property
    def has_crc(self) -> bool:
        return self.kind in CRC_LAYOUT or self.checksum is not None

    @cached_property
    def own_signals(self) -> tuple[str, ...]:
        """Signals this protection writes (not payload)."""
        return tuple(s for s in (self.counter_signal, self.crc_signal, self.freshness_signal, self.mac_signal) if s)

    def counter_reader(self):
        """A function data -> raw counter value (None without a counter)."""
        return self.counter_bits.reader() if self.counter_bits is not None else None

    def expected_checksum(self, data) -> int:
        """The checksum or CRC this protection computes for ``data`` (the frame as received or encoded)."""
        if self.checksum is not None:
            return self.checksum(self.frame_id, self.checksum_sig, bytearray(data)) & self.checksum_bits.mask
        if self.kind == "e2e_profile2":
            data_id = self._p2_data_id(data)
            return _p2(data_id)(data) if self.frame_bytes == 8 else _p2_slow(data, data_id)
        if self.kind == "e2e_profile5":
            return compute_profile5_crc(bytes(data), self.data_id)
        raise ValueError(f"protection {self.kind} has no checksum")

    def found_checksum(self, data) -> int:
        """The checksum or CRC a frame carries."""
        if self.checksum_bits is not None:
            return self.checksum_bits.read(data)
        return data[0] if self.kind == "e2e_profile2" else data[0] | (data[1] << 8)

    def _p2_data_id(self, data) -> int:
        ids = self.data_id_list
        return self.data_id if not ids or len(ids) == 1 else ids[self.counter_bits.read(data) % len(ids)]

    def crc_checker(self):
        """A function data -> bool (CRC matches); None without a CRC."""
        if self.checksum is not None:
            fn, sig, fid, read, mask = self.checksum, self.checksum_sig, self.frame_id, \
                self.checksum_bits.reader(), self.checksum_bits.mask
            return lambda d: (fn(fid, sig, bytearray(d)) & mask) == read(d)
        if self.kind == "e2e_profile2":
            if self.frame_bytes != 8:
                return lambda d: _p2_slow(d, self._p2_data_id(d)) == d[0]
            crcs = [_p2(i) for i in (self.data_id_list or (self.data_id,))]
            if len(crcs) == 1:                                  # one data ID for every counter value
                crc = crcs[0]
                return lambda d: crc(d) == d[0]
            counter, n = self.counter_bits.reader(), len(crcs)
            return lambda d: crcs[counter(d) % n](d) == d[0]
        if self.kind == "e2e_profile5":
            return lambda d: compute_profile5_crc(bytes(d), self.data_id) == (d[0] | (d[1] << 8))
        return None

    def seal(self, data: bytearray, counter: int | None) -> bytearray:
        """Write the counter (if given) and then the CRC into an encoded frame, in place."""
        if counter is not None and self.counter_bits is not None:
            self.counter_bits.write(data, counter % self.counter_modulo)
        if self.checksum is not None:
            self.checksum_bits.write(data, self.expected_checksum(data))
        elif self.kind == "e2e_profile2":
            data[0] = self.expected_checksum(data)
        elif self.kind == "e2e_profile5":
            crc = compute_profile5_crc(bytes(data), self.data_id)
            data[0], data[1] = crc & 0xFF, crc >> 8
        return data


NONE = Protection()
_P2: dict[int, Profile2Crc] = {}


def _p2(data_id: int) -> Profile2Crc:
    crc = _P2.get(data_id)
    if crc is None:
        crc = _P2[data_id] = Profile2Crc(data_id)
    return crc


def _p2_slow(data, data_id: int) -> int:
    return compute_profile2_crc(bytes(data), data_id)
