"""The checksums of production cars' CAN frames, as opendbc computes them (no second copy here).

opendbc (PyPI ``opendbc``, MIT; the ``opendbc`` extra of this package) is the reference the
openpilot community keeps for these algorithms: each is a function ``(frame ID, signal, data) ->
checksum`` over the whole frame, that knows which bytes it skips. A map names one by the kind
opendbc gives it (``OEM_KINDS``); ``function()`` returns opendbc's own function, and
``opendbc_signal()`` describes the DBC's checksum signal the way those functions read it (start bit,
size, byte order). opendbc is imported on first use only, so maps without an OEM kind never need it
(nor pay for its import). ``kind: python`` takes a user's function with the same signature instead.
"""
from __future__ import annotations

import importlib

# kind -> the function's name in opendbc.can.dbc, which imports every one of them
OEM_KINDS = {
    "tesla": "tesla_checksum",
    "toyota": "toyota_checksum",
    "honda": "honda_checksum",
    "hkg_can_fd": "hkg_can_fd_checksum",
    "vw_mqb": "volkswagen_mqb_meb_checksum",     # VW MQB and MEB
    "vw_mlb": "volkswagen_mlb_checksum",
    "xor": "xor_checksum",                       # VW PQ
    "subaru": "subaru_checksum",
    "chrysler": "chrysler_checksum",
    "fca_giorgio": "fca_giorgio_checksum",
    "psa": "psa_checksum",
    "body": "body_checksum",                     # comma body
}
_BE_BITS = [j + i * 8 for i in range(64) for j in range(7, -1, -1)]    # Motorola bit order, as opendbc walks it


class OpendbcMissing(ImportError):
    """opendbc is not installed; the message says how to install it."""


def _opendbc_dbc():
    try:
        return importlib.import_module("opendbc.can.dbc")
    except ImportError as exc:
        raise OpendbcMissing("OEM checksum kinds use opendbc's functions: pip install 'hil_runtime[opendbc]' "
                             f"(opendbc 0.3, Python 3.11-3.12) ({exc})") from None


def function(kind: str):
    """opendbc's checksum function for ``kind`` (one of ``OEM_KINDS``)."""
    return getattr(_opendbc_dbc(), OEM_KINDS[kind])


def user_function(spec: str):
    """``module:callable`` of ``kind: python`` imported; ValueError naming what is missing."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"expected module:callable, got {spec!r}")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"{spec}: {exc}") from None
    if not callable(fn):
        raise ValueError(f"{spec} is not callable")
    return fn


def opendbc_signal(signal):
    """A cantools signal as opendbc's ``Signal`` (the form its checksum functions take); a plain record
    with the same fields where opendbc is not installed (``kind: python``)."""
    start, size, little = signal.start, signal.length, signal.byte_order == "little_endian"
    if little:
        lsb, msb = start, start + size - 1
    else:
        lsb, msb = _BE_BITS[_BE_BITS.index(start) + size - 1], start
    fields = dict(name=signal.name, start_bit=start, msb=msb, lsb=lsb, size=size, is_signed=signal.is_signed,
                  factor=float(signal.scale), offset=float(signal.offset), is_little_endian=little)
    try:
        return _opendbc_dbc().Signal(**fields)
    except OpendbcMissing:
        return type("Signal", (), fields)()


__all__ = ["OEM_KINDS", "OpendbcMissing", "function", "opendbc_signal", "user_function"]
