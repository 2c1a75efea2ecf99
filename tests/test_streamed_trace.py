"""Streamed traces and live summaries: flushed by rows and by wall time (an injected clock), readable
while written and after a kill up to the last flush, bounded memory; a long lockstep run with the
collector off leaves no reference cycles and does not grow."""
import gc
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.nodeio.summary import RUNNING, LiveSummary
from hil_runtime.nodeio.trace import Trace, TraceStreaming, load_trace
from hil_runtime.plan import RunOptions, resolve

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def row(k: int) -> dict:
    return {"t_s": 0.01 * k, "x": float(k) ** 0.5, "flag": k % 3 == 0}


def test_a_streamed_trace_flushes_every_flush_rows_or_flush_s_and_reads_back_while_written(tmp_path):
    clock, flushes = FakeClock(), []
    tr = Trace(tmp_path / "tr", TraceStreaming(flush_rows=100, flush_s=1.0, fsync=False),
               on_flush=lambda: flushes.append(len(tr)), clock=clock)
    for k in range(250):                        # 100 rows well within a second: a flush by rows
        tr.append(row(k))
    assert flushes == [100, 200] and tr._n == 50
    tr.wait_written()                           # the writer thread has them on disk
    assert len(load_trace(tmp_path / "tr.arrows")["t_s"]) == 200      # the file, as it is being written
    for k in range(250, 290):                   # 0.4 s, 40 rows: no flush ...
        clock.t += 0.01
        tr.append(row(k))
    assert flushes == [100, 200]
    clock.t += 0.6                              # ... until a second passed since the last one
    tr.append(row(290))
    assert flushes == [100, 200, 291] and tr._n == 0
    tr.wait_written()
    part = load_trace(tmp_path / "tr.arrows")
    mem = Trace()
    for k in range(291):
        mem.append(row(k))
    assert all(part[c].tobytes() == v.tobytes() for c, v in mem.arrays().items())
    assert list(tr.arrays()) == ["t_s", "x", "flag"]


def test_a_cut_short_file_reads_up_to_its_last_complete_batch_and_a_late_column_opens_a_part(tmp_path):
    tr = Trace(tmp_path / "tr.arrows", TraceStreaming(flush_rows=10, fsync=False))
    for k in range(35):
        tr.append({**row(k), **({"late_Nm": -k} if k >= 30 else {})})
    tr.flush()
    tr.wait_written()
    whole = load_trace(tmp_path / "tr.arrows")
    assert len(whole["t_s"]) == 35 and np.isnan(whole["late_Nm"][:30]).all() and whole["late_Nm"][34] == -34
    assert (tmp_path / "tr.1.arrows").exists()          # rows 30..34 brought late_Nm: a second part
    head = (tmp_path / "tr.arrows").read_bytes()
    (tmp_path / "cut.arrows").write_bytes(head[:-40])   # a kill in the middle of the third batch
    cut = load_trace(tmp_path / "cut.arrows")
    assert len(cut["t_s"]) == 20 and cut["t_s"].tobytes() == whole["t_s"][:20].tobytes()
    tr.close()
    import pyarrow.ipc as ipc                           # what pyarrow alone reads: the first part
    assert ipc.open_stream(str(tmp_path / "tr.arrows")).read_all().num_rows == 30


def test_a_killed_writer_leaves_every_row_flushed_before_the_kill(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from pathlib import Path
        from hil_runtime.nodeio.summary import write_json_atomic
        from hil_runtime.nodeio.trace import Trace, TraceStreaming
        tr = Trace(Path({str(tmp_path)!r}) / "k.arrows", TraceStreaming(flush_rows=50))
        tr.on_flush = lambda: tr.submit(write_json_atomic, Path({str(tmp_path)!r}, "flushed"), {{"rows": len(tr)}})
        k = 0
        while True:
            tr.append({{"k": k, "y": 2.0 * k}})
            k += 1
        """)
    p = subprocess.Popen([sys.executable, "-c", script])
    flushed = tmp_path / "flushed"
    deadline = time.monotonic() + 60
    while (not flushed.exists() or json.loads(flushed.read_text())["rows"] < 5000) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    last = json.loads(flushed.read_text())["rows"]          # written after each flush (atomically)
    got = load_trace(tmp_path / "k.arrows")
    assert len(got["k"]) >= last and len(got["k"]) % 50 == 0
    assert np.array_equal(got["k"], np.arange(len(got["k"]))) and np.array_equal(got["y"], 2.0 * got["k"])


def test_a_streamed_trace_holds_at_most_flush_rows_however_long(tmp_path):
    tr = Trace(tmp_path / "long", TraceStreaming(flush_rows=100, fsync=False))
    cols = {f"c{i}_m": 0.0 for i in range(40)}
    for k in range(2000):
        tr.append({**cols, "k": k})
    tracemalloc.start()
    before, arrow_before = tracemalloc.get_traced_memory()[0], pa.total_allocated_bytes()
    for k in range(2000, 22000):                     # 20000 rows x 41 columns: 6.6 MB in memory
        tr.append({**cols, "k": k})
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    # bounded, not growing with the run: the rows take 6.6 MB; what stays is the writer thread's backlog of a
    # few 33 KB batches (how many depends on the host's load: 117 KB seen on a quiet one), a twentieth of that
    bound = 6.6e6 / 20
    assert grown < bound and pa.total_allocated_bytes() - arrow_before < bound, grown
    assert len(tr) == 22000 and tr._n <= 100


def test_the_live_summary_is_replaced_at_most_once_per_period_and_says_running(tmp_path):
    clock, n = FakeClock(), [0]
    live = LiveSummary(tmp_path / "s.json", lambda: {"ticks": n[0], "exit_reason": "completed"}, 1.0, clock)
    for k in range(300):
        n[0] = k
        clock.t = 0.01 * k
        live.write()
    assert live.writes == 3                           # at 0, 1.00 and 2.00 s
    d = json.loads((tmp_path / "s.json").read_text())
    assert d.pop("written_unix_s") > 0 and d == {"ticks": 200, "exit_reason": RUNNING, "exit_code": None}
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]      # the temporary file was renamed


@pytest.mark.slow
def test_a_long_lockstep_run_without_the_collector_leaves_no_cycles_and_does_not_grow(tmp_path):
    """long_drive with pre_nmpc (500 foreign frames/s, V2X patches, live summaries), gc off from tick 1000:
    ticks 1000-4000 of both nodes leave nothing for the collector, and from tick 2000 (caches filled) to
    4000 the traced memory grows less than a quarter of what the in-memory trace alone grew (0.4 MiB per
    1000 ticks)."""
    got = {}

    def between(k, node):
        if k == 1000:
            gc.collect()
            gc.disable()
            tracemalloc.start()
        elif k in (2000, 4000):
            got[k] = tracemalloc.get_traced_memory()[0]
        if k == 4000:
            tracemalloc.stop()
            got["unreachable"] = gc.collect()
            gc.enable()

    plan = resolve(load_scenario("long_drive", duration_s=40.2), "pre_nmpc")
    try:
        res = run_lockstep(plan, tmp_path / "run", RunOptions(secoc_key=bytes(range(16))), between_ticks=between)
    finally:
        gc.enable()
        tracemalloc.stop()
    assert got["unreachable"] == 0
    # the in-memory trace grew 0.8 MiB over these 2000 ticks; what is left (events kept up to their bound, the
    # writer's batches not yet written: how many depends on the host's load, 0.06-0.1 MiB measured) stays
    # under a quarter of that
    assert got[4000] - got[2000] < 2 * 0.4 * 2**20 / 4, got
    assert len(load_trace(tmp_path / "run" / "runtime_trace.arrows")["t_s"]) == res.summary["runtime"]["ticks"] == 4020
