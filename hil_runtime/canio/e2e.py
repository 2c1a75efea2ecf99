"""AUTOSAR E2E profile 2 on 8-byte frames: CRC8 in byte 0, 4-bit alive counter in byte 1.

The CRC is cantools' (``cantools.autosar.end_to_end.compute_profile2_crc``): CRC-8/AUTOSAR
(0x2F) over bytes 1..7 plus the data ID byte. On the receive path every frame is checked, so
speed matters: that CRC is affine over GF(2) for a fixed length, i.e.
``crc(p) = crc(0) ^ T1[p1] ^ ... ^ T7[p7]``. ``Profile2Crc`` builds the seven 256-entry
tables at start-up by calling cantools' own function (no hand-written polynomial or table)
and then needs seven lookups per frame. ``tests/test_codec.py`` proves it equals cantools on
every byte position and on random payloads.
"""
from __future__ import annotations

from cantools.autosar.end_to_end import compute_profile2_crc

FRAME_LEN = 8
COUNTER_MODULO = 16


def crc_cantools(payload: bytes, data_id: int) -> int:
    """Profile-2 CRC of an 8-byte payload, straight from cantools."""
    return compute_profile2_crc(bytes(payload), data_id)


class Profile2Crc:
    """Fast profile-2 CRC for one data ID, tabulated from cantools at construction."""

    _tables: list[list[int]] | None = None  # shared, independent of the data ID

    def __init__(self, data_id: int):
        self.data_id = int(data_id)
        zero = bytes(FRAME_LEN)
        self.base = crc_cantools(zero, self.data_id)
        if Profile2Crc._tables is None:
            Profile2Crc._tables = self._build_tables()
        t = Profile2Crc._tables
        self._t1, self._t2, self._t3, self._t4, self._t5, self._t6, self._t7 = t

    @staticmethod
    def _build_tables() -> list[list[int]]:
        zero_crc = crc_cantools(bytes(FRAME_LEN), 0)
        tables = []
        for pos in range(1, FRAME_LEN):
            row = []
            for v in range(256):
                p = bytearray(FRAME_LEN)
                p[pos] = v
                row.append(crc_cantools(p, 0) ^ zero_crc)
            tables.append(row)
        return tables

    def __call__(self, p) -> int:
        return (self.base ^ self._t1[p[1]] ^ self._t2[p[2]] ^ self._t3[p[3]] ^ self._t4[p[4]]
                ^ self._t5[p[5]] ^ self._t6[p[6]] ^ self._t7[p[7]])
