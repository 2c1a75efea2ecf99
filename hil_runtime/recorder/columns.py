"""Lean Arrow column builders for ``rr.send_columns`` (rerun-sdk 0.46).

The archetype ``.columns()`` helpers of the SDK are correct but slow in Python
(per scalar entity and batch; see docs/code-notes.md).  These
builders make the same Arrow arrays directly; the
component descriptors and Arrow types are taken from the SDK once, so the
wire format is whatever the installed SDK produces (checked in tests by
reading the .rrd back).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr


class _RawBatch:
    """A pre-built Arrow array that satisfies rerun's ComponentBatchLike."""

    __slots__ = ("_array",)

    def __init__(self, array: pa.Array) -> None:
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


def _descriptors(columns: rr.ComponentColumnList) -> dict[str, rr.ComponentDescriptor]:
    out = {}
    for col in columns:
        desc = col.component_descriptor()
        out[str(desc).split(":")[-1]] = desc
    return out


_SCALARS = _descriptors(rr.Scalars.columns(scalars=[0.0]))["scalars"]


def unit_offsets(n: int) -> np.ndarray:
    """Offsets 0..n (int32): one instance per row."""
    return np.arange(n + 1, dtype=np.int32)


def sim_time_column(timeline: str, t_s: Sequence[float] | np.ndarray) -> rr.TimeColumn:
    """Duration timeline column from seconds (float64)."""
    return rr.TimeColumn(timeline, duration=np.asarray(t_s, dtype=np.float64))


def wall_time_column(timeline: str, wall_ns: Sequence[int] | np.ndarray) -> rr.TimeColumn:
    """Timestamp timeline column from integer nanoseconds since the Unix epoch."""
    return rr.TimeColumn(timeline, timestamp=np.asarray(wall_ns, dtype="int64").astype("datetime64[ns]"))


def scalar_column(values: Sequence[float] | np.ndarray) -> rr.ComponentColumn:
    """``Scalars:scalars`` column, one value per row."""
    arr = pa.array(np.asarray(values, dtype=np.float64))
    return rr.ComponentColumn(_SCALARS, _RawBatch(arr), offsets=unit_offsets(len(arr)))
