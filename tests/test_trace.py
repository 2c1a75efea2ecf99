"""Per-tick traces: columns appear late, spilled chunks on disk give the same .npz as an in-memory trace."""
import numpy as np

from hil_runtime.nodeio.trace import Trace, load_trace


def _rows(n):
    for k in range(n):
        row = {"tick": k, "x": 0.1 * k}
        if k >= 7:
            row["late"] = -k          # a column that appears later: NaN before
        yield row


def test_a_spilled_trace_saves_what_an_in_memory_one_saves(tmp_path):
    mem, disk = Trace(), Trace(spill_dir=tmp_path / "chunks", chunk_rows=5)
    for row in _rows(23):
        mem.append(row)
        disk.append(row)
    assert len(disk) == 23 and len(list((tmp_path / "chunks").glob("chunk_*.npz"))) == 4
    assert disk._n == 3                       # only the rows since the last chunk are held
    a = load_trace(mem.save(tmp_path / "mem.npz"))
    b = load_trace(disk.save(tmp_path / "disk.npz"))
    assert set(a) == set(b) == {"tick", "x", "late"}
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert np.isnan(b["late"][:7]).all() and b["late"][7] == -7
    assert not (tmp_path / "chunks").exists()  # merged and removed
