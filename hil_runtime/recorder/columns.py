"""Lean Arrow column builders for ``rr.send_columns`` (rerun-sdk 0.41).

The archetype ``.columns()`` helpers of the SDK are correct but slow in Python
(about 250 us per scalar entity and batch on the 2-core dev machine, and
``BarChart``/``TensorData`` cannot be batched at all: "Tensors do not support
batches").  These builders make the same Arrow arrays directly; the
component descriptors and Arrow types are taken from the SDK once, so the
wire format is whatever the installed SDK produces (checked in tests by
reading the .rrd back).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.encodings import TensorDataBatch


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
_BAR = _descriptors(rr.BarChart.columns(values=[0.0], abscissa=[0.0], widths=[1.0]))
_TENSOR_TYPE: pa.StructType = TensorDataBatch(np.zeros(1)).as_arrow_array().type
_UNION_TYPE: pa.UnionType = _TENSOR_TYPE.field("buffer").type
_F64_CODE = next(code for f, code in zip(_UNION_TYPE, _UNION_TYPE.type_codes) if f.name == "F64")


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


def tensor_array(rows: Sequence[np.ndarray]) -> pa.StructArray:
    """A batch of 1-D float64 ``TensorData`` values (one tensor per entry)."""
    n = len(rows)
    lens = np.fromiter((len(r) for r in rows), dtype=np.int64, count=n)
    offs = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(lens, out=offs[1:])
    shape = pa.ListArray.from_arrays(
        pa.array(unit_offsets(n)), pa.array(lens.astype(np.uint64)), type=_TENSOR_TYPE.field("shape").type
    )
    names = pa.nulls(n, _TENSOR_TYPE.field("names").type)
    flat = np.concatenate(rows).astype(np.float64) if n else np.zeros(0)
    children = []
    for field in _UNION_TYPE:
        if field.name == "F64":
            children.append(pa.ListArray.from_arrays(pa.array(offs), pa.array(flat), type=field.type))
        else:
            children.append(pa.array([], field.type))
    type_ids = pa.array(np.full(n, _F64_CODE, dtype=np.int8))
    value_offsets = pa.array(np.arange(n, dtype=np.int32))
    buffer = pa.Array.from_buffers(
        _UNION_TYPE, n, [None, type_ids.buffers()[1], value_offsets.buffers()[1]], children=children
    )
    return pa.StructArray.from_arrays([shape, names, buffer], fields=list(_TENSOR_TYPE))


def bar_chart_columns(
    values: Sequence[np.ndarray], abscissa: Sequence[np.ndarray], widths: Sequence[np.ndarray] | None = None
) -> list[rr.ComponentColumn]:
    """``BarChart`` columns (values, abscissa[, widths]) with one chart per row."""
    n = len(values)
    cols = [
        rr.ComponentColumn(_BAR["values"], _RawBatch(tensor_array(values)), offsets=unit_offsets(n)),
        rr.ComponentColumn(_BAR["abscissa"], _RawBatch(tensor_array(abscissa)), offsets=unit_offsets(n)),
    ]
    if widths is not None:
        lens = np.fromiter((len(w) for w in widths), dtype=np.int64, count=n)
        offs = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(lens, out=offs[1:])
        flat = pa.array(np.concatenate(widths).astype(np.float32))
        cols.append(rr.ComponentColumn(_BAR["widths"], _RawBatch(flat), offsets=offs))
    return cols
