"""Per-tick traces: columns appear late, a streamed trace reads back what an in-memory one holds."""
import numpy as np

from hil_runtime.nodeio.trace import Trace, TraceStreaming, load_trace


def _rows(n):
    for k in range(n):
        row = {"tick": k, "x": 0.1 * k}
        if k >= 7:
            row["late"] = -k          # a column that appears later: NaN before
        yield row


def test_a_streamed_trace_saves_what_an_in_memory_one_saves(tmp_path):
    mem, disk = Trace(), Trace(tmp_path / "disk", TraceStreaming(flush_rows=5, fsync=False))
    for row in _rows(23):
        mem.append(row)
        disk.append(row)
    assert len(disk) == 23 and disk._n == 3        # only the rows since the last flush are held
    a = load_trace(mem.save(tmp_path / "mem.npz"))
    b = load_trace(disk.save(tmp_path / "disk.arrows"))
    assert list(a) == list(b) == ["tick", "x", "late"]
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
    assert np.isnan(b["late"][:7]).all() and b["late"][7] == -7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["disk.1.arrows", "disk.arrows", "mem.npz"]
