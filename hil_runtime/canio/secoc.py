"""AUTOSAR SecOC on CAN frames: a truncated freshness value and a truncated AES-128-CMAC.

The frame layout and the authenticated data are cantools' (``cantools.autosar.secoc``): the
payload bytes, then the ``freshness_tx_bits`` least significant bits of the freshness value, then
the ``mac_bits`` most significant bits of the MAC over (16-bit data ID, payload, full freshness
value). The CMAC is the ``cryptography`` package's. Freshness: the sender counts up one per frame
(32 bits); the receiver rebuilds the full value from its last accepted one and the truncated bits
and accepts a frame only with a valid MAC for a value above the last (a replayed or old frame has
a valid MAC for a value at or below it: counted apart from forged ones).

Keys are 128-bit, from ``$HIL_V2X_KEY`` (32 hex digits) or the file named by ``$HIL_V2X_KEY_FILE``
(the hex digits, or 16 raw bytes); never in the repository. One-process runs (``hil demo``,
``run_lockstep``, the tests) make a throw-away key per run when neither is set.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from cantools.autosar.secoc import apply_authenticator
from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics
from cantools.database.can.formats.arxml.secoc_properties import AutosarSecOCProperties
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

KEY_ENV, KEY_FILE_ENV = "HIL_V2X_KEY", "HIL_V2X_KEY_FILE"
FRESHNESS_BITS = 32                   # the full freshness value (a counter) in the authenticated data
KEY_BYTES = 16                        # AES-128


class SecOCKeyError(ValueError):
    """A SecOC key that cannot be used: names where it came from."""


def parse_key(text: str | bytes, where: str) -> bytes:
    """A 128-bit key from 32 hex digits (str or bytes) or 16 raw bytes; the error names ``where``."""
    if isinstance(text, bytes) and len(text) == KEY_BYTES:
        return text
    s = text.decode("ascii", "replace") if isinstance(text, bytes) else text
    s = s.strip()
    try:
        key = bytes.fromhex(s)
    except ValueError:
        raise SecOCKeyError(f"{where}: expected 32 hex digits (a 128-bit AES key)") from None
    if len(key) != KEY_BYTES:
        raise SecOCKeyError(f"{where}: {len(key) * 8}-bit key, expected 128 bits (32 hex digits)")
    return key


def key_from_environment() -> bytes | None:
    """The key of ``$HIL_V2X_KEY`` or ``$HIL_V2X_KEY_FILE``, else None."""
    if os.environ.get(KEY_ENV):
        return parse_key(os.environ[KEY_ENV], f"${KEY_ENV}")
    path = os.environ.get(KEY_FILE_ENV)
    if path:
        try:
            return parse_key(Path(path).read_bytes(), f"${KEY_FILE_ENV} = {path}")
        except OSError as exc:
            raise SecOCKeyError(f"${KEY_FILE_ENV} = {path}: {exc.strerror}") from None
    return None


RUN_KEY_FILE = "v2x_key.hex"           # a run folder's key (a throw-away key: the replay of its log needs it)


def write_run_key(run_dir: str | Path, key: bytes) -> Path:
    """``key`` as hex in ``run_dir/v2x_key.hex``, readable by the owner only."""
    p = Path(run_dir) / RUN_KEY_FILE
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return p


def run_key_beside(log: str | Path) -> bytes | None:
    """The key of the run folder a bus log lies in (``v2x_key.hex``), else None."""
    p = Path(log).parent / RUN_KEY_FILE
    return parse_key(p.read_text(), str(p)) if p.exists() else None


def throwaway_key() -> bytes:
    """A random key for one run (both nodes in one process get it; nothing is stored)."""
    return os.urandom(KEY_BYTES)


def cmac_authenticator(key: bytes):
    """cantools' authenticator callback: (message, authenticated data, freshness) -> AES-CMAC (16 bytes)."""
    base = CMAC(algorithms.AES(key))          # keyed once; each MAC starts from a copy (cheaper than keying each MAC)

    def authenticate(_dbmsg, auth_data, _freshness) -> bytes:
        c = base.copy()
        c.update(bytes(auth_data))
        return c.finalize()
    return authenticate


def _authenticated(message, authenticate):
    """data, full freshness -> the frame with freshness and MAC, as ``cantools.autosar.secoc.apply_authenticator``
    lays it out. Byte-aligned layouts (all of this project's) are packed with bytes operations: cantools
    compiles a bitstruct format per call (twice per frame); other layouts go through cantools."""
    p = message.autosar.secoc
    n_fv, n_mac, P = p.freshness_tx_bit_length, p.auth_tx_bit_length, p.payload_length
    if n_fv % 8 or n_mac % 8 or p.freshness_bit_length % 8:
        return lambda data, fv: bytes(apply_authenticator(data, message, authenticate, fv))
    head, fv_bytes, tail = p.data_id.to_bytes(2, "big"), p.freshness_bit_length // 8, P + (n_fv + n_mac) // 8
    mask = (1 << n_fv) - 1

    def seal(data: bytes, fv: int) -> bytes:
        mac = authenticate(message, head + data[:P] + fv.to_bytes(fv_bytes, "big"), fv)
        return data[:P] + (fv & mask).to_bytes(n_fv // 8, "big") + mac[:n_mac // 8] + data[tail:]
    return seal


def attach_properties(message, data_id: int, layout: tuple[int, int, int]) -> None:
    """Give a cantools message the SecOC properties cantools' functions read (a DBC has no SecOC
    section); ``layout``: (payload bytes, truncated freshness bits, truncated MAC bits)."""
    payload_bytes, freshness_tx_bits, mac_bits = layout
    spec = message.autosar or AutosarMessageSpecifics()
    spec._secoc = AutosarSecOCProperties(auth_algorithm_name="AES-CMAC-128", freshness_algorithm_name="counter",
                                         payload_length=payload_bytes, data_id=data_id, auth_tx_bit_length=mac_bits,
                                         freshness_bit_length=FRESHNESS_BITS, freshness_tx_bit_length=freshness_tx_bits)
    message.autosar = spec


@dataclass
class SecOCCounts:
    """Frames refused by the receiver, by reason."""
    accepted: int = 0
    bad_mac: int = 0                  # forged, corrupted or another key
    stale: int = 0                    # a valid MAC for a freshness value at or below the last accepted: a replay


@dataclass
class SecOCSender:
    """Authenticates frames of one message: ``seal(data)`` fills freshness and MAC, counting up."""
    message: object                   # cantools message with SecOC properties (``attach_properties``)
    key: bytes
    freshness: int = 0

    def __post_init__(self):
        self._seal = _authenticated(self.message, cmac_authenticator(self.key))

    def seal(self, data: bytes | bytearray, freshness: int | None = None) -> bytes:
        """``data`` with the freshness value (the next count, or ``freshness``) and the MAC written."""
        if freshness is None:
            self.freshness = (self.freshness + 1) % (1 << FRESHNESS_BITS)
            freshness = self.freshness
        return self._seal(bytes(data), freshness)


@dataclass
class SecOCReceiver:
    """Checks frames of one message: ``check(data)`` -> "ok", "bad_mac" or "stale"."""
    message: object
    key: bytes
    last: int = 0                     # the last accepted full freshness value (0: none yet)
    counts: SecOCCounts = field(default_factory=SecOCCounts)

    def __post_init__(self):
        self._seal = _authenticated(self.message, cmac_authenticator(self.key))
        p = self.message.autosar.secoc
        self._n = p.freshness_tx_bit_length
        self._payload = p.payload_length

    def _truncated(self, data: bytes) -> int:
        start = 8 * self._payload
        word = int.from_bytes(data, "big")
        return (word >> (8 * len(data) - start - self._n)) & ((1 << self._n) - 1)

    def _valid(self, data: bytes, freshness: int) -> bool:
        return self._seal(data, freshness) == data

    def check(self, data: bytes | bytearray) -> str:
        data = bytes(data)
        t, step = self._truncated(data), 1 << self._n
        base = self.last - self.last % step
        fresh = base + t if base + t > self.last else base + step + t      # the next value with these bits
        if self._valid(data, fresh):
            self.last = fresh
            self.counts.accepted += 1
            return "ok"
        old = fresh - step                                                  # the same bits, at or below last
        if old >= 0 and self._valid(data, old):
            self.counts.stale += 1
            return "stale"
        self.counts.bad_mac += 1
        return "bad_mac"


__all__ = ["FRESHNESS_BITS", "KEY_ENV", "KEY_FILE_ENV", "RUN_KEY_FILE", "SecOCCounts", "SecOCKeyError",
           "SecOCReceiver", "SecOCSender", "attach_properties", "cmac_authenticator", "key_from_environment",
           "parse_key", "run_key_beside", "throwaway_key", "write_run_key"]
