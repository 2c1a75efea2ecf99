"""XCP resource protection (seed & key, ASAM MCD-1 XCP 1.x): GET_SEED / UNLOCK for CAL/PAG and DAQ.

Both resources are locked at CONNECT. A master asks for a seed per resource (GET_SEED, a fresh random
seed each time), computes the key and sends it (UNLOCK); a right key unlocks that resource for the
session, a wrong one locks every resource again. The key algorithm is pluggable (any
``(resource, seed) -> key`` callable: pyXCP's ``seed_n_key_function`` has the same signature); the
default is HMAC-SHA256 over (resource byte, seed) with a 128-bit secret, truncated to ``KEY_BYTES``.
The secret comes from ``$HIL_XCP_KEY`` (32 hex digits) or the file ``$HIL_XCP_KEY_FILE`` names (the
format of ``hil key new FILE``), never from the A2L or the repository.
"""
from __future__ import annotations

import hashlib
import hmac
import os
from pathlib import Path
from typing import Callable

from ..canio.secoc import SecOCKeyError, parse_key

KEY_ENV, KEY_FILE_ENV = "HIL_XCP_KEY", "HIL_XCP_KEY_FILE"
RES_CALPAG, RES_DAQ = 0x01, 0x04          # GET_STATUS / UNLOCK resource bits
PROTECTED = RES_CALPAG | RES_DAQ          # the resources this slave has and protects
SEED_BYTES = 12                           # two GET_SEED answers on classic CAN (6 seed bytes each)
KEY_BYTES = 16                            # three UNLOCK packets
SEED_PART = 6                             # seed/key bytes per CAN packet (MAX_CTO 8 - PID/command - length)
ALGORITHM_NAME = "hil_xcp_hmac_sha256"    # the A2L's SEED_AND_KEY_EXTERNAL_FUNCTION (names the algorithm)

KeyAlgorithm = Callable[[int, bytes], bytes]


class XcpKeyError(ValueError):
    """No usable XCP key: names where it was looked for."""


def hmac_key(secret: bytes) -> KeyAlgorithm:
    """The default algorithm: key = HMAC-SHA256(secret, resource byte + seed)[:KEY_BYTES]."""
    def key(resource: int, seed: bytes) -> bytes:
        return hmac.new(secret, bytes([resource]) + bytes(seed), hashlib.sha256).digest()[:KEY_BYTES]
    return key


def key_from_environment() -> bytes | None:
    """The 128-bit secret of ``$HIL_XCP_KEY`` or ``$HIL_XCP_KEY_FILE``, else None."""
    try:
        if os.environ.get(KEY_ENV):
            return parse_key(os.environ[KEY_ENV], f"${KEY_ENV}")
        path = os.environ.get(KEY_FILE_ENV)
        if not path:
            return None
        try:
            return parse_key(Path(path).read_bytes(), f"${KEY_FILE_ENV} = {path}")
        except OSError as exc:
            raise XcpKeyError(f"${KEY_FILE_ENV} = {path}: {exc.strerror}") from None
    except SecOCKeyError as exc:
        raise XcpKeyError(str(exc)) from None


def required_key(secret: bytes | None) -> bytes:
    """``secret``, else the environment's, else XcpKeyError saying how to give one."""
    secret = secret or key_from_environment()
    if secret is None:
        raise XcpKeyError(f"XCP is protected (seed & key) and no key is set: ${KEY_FILE_ENV} names a key file "
                          f"(`hil key new FILE` writes one) or ${KEY_ENV} holds 32 hex digits; "
                          "--xcp-unprotected serves XCP without protection")
    return secret


class ResourceLock:
    """The seed & key state of one session: locked resources, the seed being sent, the key being received.
    ``algorithm`` None: nothing is protected."""

    def __init__(self, algorithm: KeyAlgorithm | None):
        self.algorithm = algorithm
        self.locked = PROTECTED if algorithm else 0
        self.failed_unlocks = 0
        self._reset()

    def _reset(self) -> None:
        self._resource = 0
        self._seed = b""
        self._sent = 0                     # seed bytes sent so far
        self._expected = b""
        self._got = bytearray()
        self._key_len = 0

    def lock_all(self) -> None:
        self.locked = PROTECTED if self.algorithm else 0
        self._reset()

    def is_locked(self, resource: int) -> bool:
        return bool(self.locked & resource)

    def get_seed(self, mode: int, resource: int) -> tuple[int, bytes] | str:
        """(remaining seed length, this packet's seed bytes), or the name of the error."""
        if mode == 0:
            if resource not in (RES_CALPAG, RES_DAQ):
                return "ERR_OUT_OF_RANGE"
            self._reset()
            if not self.locked & resource:
                return 0, b""                   # seed length 0: the resource is not locked
            self._resource, self._seed = resource, os.urandom(SEED_BYTES)
            self._expected = bytes(self.algorithm(resource, self._seed))
        elif mode != 1 or not self._seed or self._sent >= len(self._seed):
            return "ERR_SEQUENCE"
        remaining = len(self._seed) - self._sent
        part = self._seed[self._sent:self._sent + SEED_PART]
        self._sent += len(part)
        return remaining, part

    def unlock(self, length: int, data: bytes) -> int | str:
        """The protection status after this UNLOCK packet (key complete or not), or the name of the error."""
        if not self._seed or self._sent < len(self._seed):
            self._reset()
            return "ERR_SEQUENCE"
        if not self._got:
            self._key_len = length
        elif length != self._key_len - len(self._got):
            self._reset()
            return "ERR_SEQUENCE"
        self._got += data[:min(length, SEED_PART)]
        if len(self._got) < self._key_len:
            return self.locked
        ok = hmac.compare_digest(bytes(self._got), self._expected)
        resource = self._resource
        self._reset()
        if not ok:
            self.failed_unlocks += 1
            self.lock_all()
            return "ERR_ACCESS_LOCKED"
        self.locked &= ~resource
        return self.locked


__all__ = ["KEY_ENV", "KEY_FILE_ENV", "RES_CALPAG", "RES_DAQ", "PROTECTED", "ResourceLock", "XcpKeyError",
           "hmac_key", "key_from_environment", "required_key", "KeyAlgorithm", "ALGORITHM_NAME"]
