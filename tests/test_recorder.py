"""Rerun recorder: real .rrd files written and read back with rerun.chunk.RrdReader; no viewer."""

from __future__ import annotations

import inspect
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from hil_runtime.recorder import (
    NullRecorder,
    Recorder,
    RecorderNaming,
    RecorderTuning,
    RerunSink,
    make_blueprint,
    make_recorder,
    mu_color,
    optimize_file,
    rerun_binary,
    view_file,
)

APP = "hil_runtime"
DT_S = 0.01


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def read_rrd(path: Path) -> tuple[list, dict[str, dict]]:
    """(recordings, {entity: {"static": bool, "rows": n, column: [values...]}}) concatenated over chunks,
    rows sorted by sim_time for temporal entities; timelines as int64 ns. An entity with temporal data
    keeps its static columns (e.g. line styles) apart, under "static_cols"."""
    reader = RrdReader(path)
    parts: dict[str, list] = {}
    for chunk in reader.stream().to_chunks():
        parts.setdefault(chunk.entity_path, []).append((chunk.is_static, chunk.num_rows, chunk.to_record_batch()))
    ents: dict[str, dict] = {}
    for entity, chunks in parts.items():
        temporal = [c for c in chunks if not c[0]]
        e = ents[entity] = {"static": not temporal, "rows": 0}
        if temporal:
            e["static_cols"] = {n: rb.column(n).to_pylist() for st, _, rb in chunks if st for n in rb.schema.names[1:]}
        for _, nrows, rb in temporal or chunks:
            e["rows"] += nrows
            for name in rb.schema.names[1:]:
                col = rb.column(name)
                if pa.types.is_temporal(col.type):  # timelines as int64 ns
                    e.setdefault(name, []).extend(col.cast(pa.int64()).to_pylist())
                else:
                    e.setdefault(name, []).extend(col.to_pylist())
        if "sim_time" in e:
            order = np.argsort(e["sim_time"], kind="stable")
            for k, v in e.items():
                if isinstance(v, list):
                    e[k] = [v[i] for i in order]
    return reader.recordings(), ents


def sim_times_s(ent: dict) -> np.ndarray:
    return np.array(ent["sim_time"], dtype=np.float64) / 1e9


def synthetic_run(rec, n_ticks: int, *, root: str = "runtime") -> dict:
    """~Traction-scenario-like data at 100 Hz; returns what was sent."""
    x_h = np.linspace(0.0, 0.5, 11)
    sent = {"slip_FL": [], "pred": {}, "modes": [], "texts": []}
    rec.geometry_static("world/track/left", strips=[np.c_[np.linspace(0, 100, 21), np.full(21, 3.5)]])
    rec.geometry_static("world/cones", points=np.c_[np.linspace(0, 100, 11), np.full(11, 3.5)], color=(255, 140, 0))
    rec.geometry_static("world/friction", strips=[np.c_[np.linspace(0, 100, 21), np.zeros(21)]],
                        mu=np.r_[np.full(10, 1.0), np.full(11, 0.2)])
    for k in range(n_ticks):
        t = k * DT_S
        slip = 0.1 * np.sin(2 * np.pi * 0.7 * t) + 0.02 * k / n_ticks
        sent["slip_FL"].append(slip)
        values = {f"{root}/est/slip/FL": slip, f"{root}/est/slip/FR": -slip, f"{root}/est/speed/V_mps": 10 + t}
        values.update({f"{root}/rx/WHEEL_SPEEDS/S{i}": i + t for i in range(8)})
        rec.scalars(t, values)
        pred = np.cos(x_h + t)
        sent["pred"][k] = pred
        rec.series(t, f"{root}/nmpc/pred/slip", x_h, {"FL": pred, "FR": -pred})
        rec.pose(t, "world/car", 10 * t, 0.5 * t, 0.2 * t, 4.6, 1.8)
        rec.gps(t, "gps/car", 52.0 + 1e-6 * k, 13.0)
        if k % 50 == 0:
            mode = "nmpc" if (k // 50) % 2 == 0 else "fallback"
            sent["modes"].append((t, mode))
            rec.state(t, f"{root}/mode", mode)
        if k % 75 == 0:
            sent["texts"].append((t, f"fault {k}"))
            rec.text(t, f"{root}/log", f"fault {k}", level="ERROR")
    return sent


def test_save_roundtrip_values_and_paths(tmp_path):
    path = tmp_path / "run.rrd"
    n = 300  # 3 s at 100 Hz
    rec = make_recorder(RerunSink("save", path=str(path)), "rid-save-1", RecorderNaming(recording_name="roundtrip"),
                        blueprint="traction")
    assert isinstance(rec, Recorder)
    sent = synthetic_run(rec, n)
    rec.close()
    st = rec.stats
    assert st.samples_dropped == 0 and st.send_errors == 0, st
    assert st.calls == st.samples_enqueued
    assert st.batches_sent >= 2  # batched, not one send per tick nor a single final send

    recs, ents = read_rrd(path)
    assert [(r.application_id, r.recording_id) for r in recs] == [(APP, "rid-save-1")]
    assert len(RrdReader(path).blueprints()) == 1
    RrdReader(path).store()  # needs the footer: the file was finalized by close()

    for p in ["/runtime/est/slip/FL", "/runtime/est/slip/FR", "/runtime/rx/WHEEL_SPEEDS/S7",
              "/runtime/nmpc/pred/slip/FL", "/runtime/nmpc/pred/slip/FR", "/world/car", "/world/car/heading",
              "/world/car/body", "/world/car_trail", "/gps/car", "/gps/car/trail", "/runtime/mode", "/runtime/log",
              "/world/track/left", "/world/cones", "/world/friction", "/world"]:
        assert p in ents, p

    fl = ents["/runtime/est/slip/FL"]
    assert fl["rows"] == n - st.samples_dropped == n
    vals = np.array([v[0] for v in fl["Scalars:scalars"]])
    np.testing.assert_allclose(vals, sent["slip_FL"], rtol=0, atol=1e-12)
    assert vals.max() == pytest.approx(max(sent["slip_FL"]), abs=1e-12)
    np.testing.assert_allclose(sim_times_s(fl), np.arange(n) * DT_S, atol=1e-9)
    assert "wall_time" not in fl                        # lockstep-like: sim_time only (the blueprint's timeline)
    slip_chunks = [c for c in RrdReader(path).stream().to_chunks() if c.entity_path == "/runtime/est/slip/FL"]
    assert len(slip_chunks) == 1                        # optimised on close: one chunk, not one per flush
    fr = np.array([v[0] for v in ents["/runtime/est/slip/FR"]["Scalars:scalars"]])
    np.testing.assert_allclose(fr, -np.array(sent["slip_FL"]), atol=1e-12)

    curve = ents["/runtime/nmpc/pred/slip/FL"]          # a curve over the horizon per tick
    assert curve["rows"] == n
    for k in (0, 137, n - 1):
        pts = np.asarray(curve["LineStrips2D:strips"][k][0])
        assert pts.shape == (11, 2)
        np.testing.assert_allclose(pts[:, 0], np.linspace(0, 0.5, 11), atol=1e-6)
        np.testing.assert_allclose(pts[:, 1], sent["pred"][k], atol=1e-6)
        assert sim_times_s(curve)[k] == pytest.approx(k * DT_S)

    states = ents["/runtime/mode"]
    assert [s[0] for s in states["StateChange:state"]] == [m for _, m in sent["modes"]]
    np.testing.assert_allclose(sim_times_s(states), [t for t, _ in sent["modes"]], atol=1e-9)
    logs = ents["/runtime/log"]
    assert [s[0] for s in logs["TextLog:text"]] == [m for _, m in sent["texts"]]
    assert {s[0] for s in logs["TextLog:level"]} == {"ERROR"}

    car = ents["/world/car"]                            # the car's frame: translation + yaw
    assert car["rows"] == n
    k = 200
    t = k * DT_S
    np.testing.assert_allclose(car["Transform3D:translation"][k][0][:2], [10 * t, 0.5 * t], atol=1e-5)
    q = car["Transform3D:quaternion"][k][0]  # xyzw, rotation about z by yaw
    assert 2 * np.arctan2(q[2], q[3]) == pytest.approx(0.2 * t, abs=1e-6)
    body = ents["/world/car/body"]
    assert body["static"]
    np.testing.assert_allclose(body["Boxes3D:half_sizes"][0][0][:2], [2.3, 0.9], atol=1e-6)
    trail = ents["/world/car_trail"]["LineStrips3D:strips"][-1][0]
    assert np.asarray(trail)[-1][0] == pytest.approx(10 * (n - 1) * DT_S, abs=1e-4)
    gps = ents["/gps/car"]["GeoPoints:positions"]
    assert gps[-1][0] == pytest.approx([52.0 + 1e-6 * (n - 1), 13.0], abs=1e-9)

    fric = ents["/world/friction"]
    assert fric["static"] and len(fric["LineStrips3D:strips"][0]) == 20
    colors = np.array(fric["LineStrips3D:colors"][0], dtype=np.uint32)
    assert len(set(colors.tolist())) == 2  # two friction patches, two colours
    assert ents["/world/cones"]["static"] and len(ents["/world/cones"]["Points3D:positions"][0]) == 11


def test_queue_full_drops_and_never_blocks(tmp_path):
    path = tmp_path / "drops.rrd"
    # The background thread sleeps 60 s between polls: with a blocking queue this would hang.
    rec = Recorder(RerunSink("save", path=str(path)), "rid-drop", tuning=RecorderTuning(queue_size=8, poll_s=60.0),
                   blueprint=None)
    n = 2000
    for k in range(n):
        rec.scalars(k * DT_S, {"runtime/a": float(k)})
    st = rec.stats
    assert st.samples_enqueued == 8 and st.samples_dropped == n - 8 and st.calls == n
    rec.close()
    _, ents = read_rrd(path)
    vals = [v[0] for v in ents["/runtime/a"]["Scalars:scalars"]]
    assert vals == [float(k) for k in range(8)]  # the oldest kept, newer dropped
    assert rec.stats.samples_logged == 8


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_serve_second_client_and_truth_from_second_recorder(tmp_path):
    out = tmp_path / "client.rrd"
    gport, wport = free_port(), free_port()
    rec = Recorder(RerunSink("serve", grpc_port=gport, web_port=wport, web_viewer=True), "rid-serve",
                   blueprint="braking", announce=lambda s: None)
    served = urllib.parse.urlsplit(rec.grpc_url)            # the URL rerun itself gives, on loopback
    assert served.scheme == "rerun+http" and (served.hostname, served.port) == ("127.0.0.1", gport)
    # the web viewer (rerun --serve-web --bind 127.0.0.1) answers on loopback
    body = b""
    for _ in range(100):
        try:
            body = urllib.request.urlopen(f"http://127.0.0.1:{wport}/", timeout=1).read()
            break
        except OSError:
            time.sleep(0.1)
    assert body, "web viewer did not answer"
    client = subprocess.Popen(
        [rerun_binary(), rec.grpc_url, "--save", str(out), "--bind", "127.0.0.1", "--port", str(free_port())],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    truth = Recorder(RerunSink("connect", url=rec.grpc_url), "rid-serve", blueprint=None)
    try:
        n = 100
        for k in range(n):
            rec.scalars(k * DT_S, {"runtime/est/speed/V_mps": 20.0 - 0.1 * k})
            truth.scalars(k * DT_S, {"truth/speed/V_mps": 20.0 - 0.1 * k + 0.01})
        rec.text(0.5, "runtime/log", "served", level="INFO")
        assert rec.flush() and truth.flush()
        ents: dict = {}
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            try:
                recs, ents = read_rrd(out)
                if all(ents.get(p, {}).get("rows", 0) >= n for p in
                       ("/runtime/est/speed/V_mps", "/truth/speed/V_mps")) and "/runtime/log" in ents:
                    break
            except (RuntimeError, ValueError):  # not there yet, or too short to be an RRD
                pass
            time.sleep(0.2)
    finally:
        truth.close()
        client.send_signal(signal.SIGINT)  # rerun --save stops on Ctrl-C
        try:
            client.wait(timeout=10)
        except subprocess.TimeoutExpired:
            client.kill()
            client.wait()
        rec.close()
    recs, ents = read_rrd(out)
    assert {(r.application_id, r.recording_id) for r in recs} == {(APP, "rid-serve")}
    assert ents["/runtime/est/speed/V_mps"]["rows"] == n
    assert ents["/truth/speed/V_mps"]["rows"] == n
    v = [x[0] for x in ents["/truth/speed/V_mps"]["Scalars:scalars"]]
    assert min(v) == pytest.approx(20.0 - 0.1 * (n - 1) + 0.01)
    assert rec._opened.web_process is None  # web viewer child stopped by close()


@pytest.mark.slow
def test_two_processes_same_recording_merge(tmp_path):
    a, b, merged = tmp_path / "runtime.rrd", tmp_path / "truth.rrd", tmp_path / "both.rrd"
    script = textwrap.dedent(f"""
        from hil_runtime.recorder import make_recorder
        rec = make_recorder("save {b}", "rid-merge", blueprint=None)
        for k in range(50):
            rec.scalars(k * 0.01, {{"truth/slip/FL": 0.001 * k}})
        rec.close()
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    rec = make_recorder(f"save {a}", "rid-merge", blueprint="traction")
    for k in range(50):
        rec.scalars(k * 0.01, {"runtime/est/slip/FL": 0.001 * k + 0.002})
    rec.close()
    assert proc.wait(timeout=60) == 0
    subprocess.run([rerun_binary(), "rrd", "merge", str(a), str(b), "-o", str(merged)], check=True,
                   capture_output=True, timeout=60)
    recs, ents = read_rrd(merged)
    assert [(r.application_id, r.recording_id) for r in recs] == [(APP, "rid-merge")]
    assert ents["/runtime/est/slip/FL"]["rows"] == 50 and ents["/truth/slip/FL"]["rows"] == 50
    optimize_file(merged)  # compaction keeps the data
    recs, ents2 = read_rrd(merged)
    assert [r.recording_id for r in recs] == ["rid-merge"]
    assert ents2["/truth/slip/FL"]["Scalars:scalars"] == ents["/truth/slip/FL"]["Scalars:scalars"]


@pytest.mark.slow
def test_exit_without_close_flushes_the_file(tmp_path):
    path = tmp_path / "interrupted.rrd"
    script = textwrap.dedent(f"""
        from hil_runtime.recorder import make_recorder
        rec = make_recorder("save {path}", "rid-int", blueprint=None)
        for k in range(500):
            rec.scalars(k * 0.01, {{"runtime/a": float(k)}})
        raise KeyboardInterrupt  # like Ctrl-C in the control loop, close() never called
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert res.returncode != 0 and b"KeyboardInterrupt" in res.stderr
    RrdReader(path).store()  # footer written by the atexit close()
    _, ents = read_rrd(path)
    assert ents["/runtime/a"]["rows"] == 500
    assert ents["/runtime/a"]["Scalars:scalars"][-1] == [499.0]


def test_close_twice_and_off_recorder_has_same_api(tmp_path):
    rec = make_recorder(f"save {tmp_path / 'x.rrd'}", "rid-close", blueprint=None)
    rec.scalars(0.0, {"runtime/a": 1.0})
    rec.close()
    rec.close()
    rec.scalars(0.01, {"runtime/a": 2.0})  # after close: ignored, no error
    assert rec.closed and rec.stats.samples_logged == 1

    off = make_recorder("off", "rid-off")
    assert isinstance(off, NullRecorder)
    public = {n for n, _ in inspect.getmembers(Recorder) if not n.startswith("_")}
    assert public <= {n for n, _ in inspect.getmembers(NullRecorder) if not n.startswith("_")}
    for name in ("scalars", "series", "text", "state", "pose", "gps"):
        real = list(inspect.signature(getattr(Recorder, name)).parameters)
        null = list(inspect.signature(getattr(NullRecorder, name)).parameters)
        assert real == null, name
    with off:
        synthetic_run(off, 5)
    off.close()
    assert off.closed and off.stats.calls == 0
    with pytest.raises(ValueError):
        Recorder(RerunSink("off"), "rid")


def test_sink_parsing_blueprints_and_view(tmp_path, monkeypatch, capsys):
    assert RerunSink.parse("save out/run.rrd") == RerunSink("save", path="out/run.rrd")
    assert RerunSink.parse("run.rrd") == RerunSink("save", path="run.rrd")
    assert RerunSink.parse("serve 9000:9001") == RerunSink("serve", grpc_port=9000, web_port=9001)
    assert RerunSink.parse("serve-grpc").web_viewer is False
    assert RerunSink.parse("serve 9000 out/r.rrd") == RerunSink("serve", path="out/r.rrd", grpc_port=9000)
    assert RerunSink.parse("serve nosave").no_save and RerunSink.parse("serve nosave").path is None
    default = urllib.parse.urlsplit(RerunSink.parse("connect").url)   # rerun's own default viewer address
    assert (default.hostname, default.port) == ("127.0.0.1", 9876)
    assert RerunSink.parse("spawn").kind == "spawn"
    for bad in ("save", "serve x", "teleport", ""):
        with pytest.raises(ValueError):
            RerunSink.parse(bad)

    for kind in ("traction", "braking"):
        make_blueprint(kind)
    make_blueprint("braking", contents={"speed": ["+ /my/V_mps"]})
    with pytest.raises(ValueError):
        make_blueprint("drifting")
    with pytest.raises(ValueError):
        make_blueprint("traction", contents={"no_such_view": []})

    c = mu_color(np.array([0.0, 0.1, 1.0, 2.0]))
    assert (c[0] == c[1]).all() and (c[2] == c[3]).all() and not (c[1] == c[2]).all()

    f = tmp_path / "v.rrd"
    f.write_bytes(b"")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform == "linux":
        assert view_file(f) == 0
        printed = capsys.readouterr().out
        assert f"{rerun_binary()} {f}" in printed and "--serve-web --bind 127.0.0.1" in printed
    assert view_file(tmp_path / "missing.rrd") == 2


@pytest.mark.slow
def test_spawn_without_display_and_connect_without_viewer_are_one_line_errors(tmp_path):
    """`--rerun spawn` with no display and `--rerun connect` with nothing listening: `hil: error: ...`
    (one line with a hint, exit code 2), no traceback, before the run starts."""
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    url = f"rerun+http://127.0.0.1:{free_port()}/relay"
    for spec, words in (("spawn", "no display"), (f"connect {url}", "no Rerun viewer at")):
        res = subprocess.run([sys.executable, "-m", "hil_runtime.cli", "demo", "--controller", "passive",
                              "--duration-s", "0.1", "--out", str(tmp_path / spec.split()[0]), "--rerun", spec],
                             capture_output=True, text=True, timeout=120, env=env)
        err = [line for line in res.stderr.splitlines() if "error" in line.lower()]
        assert res.returncode == 2, res.stderr
        assert len(err) == 1 and err[0].startswith("hil: error: --rerun ") and words in err[0], res.stderr
        assert res.stderr.strip().splitlines()[-1] == err[0]
        assert "Traceback" not in res.stderr and " or " in err[0]        # ... with what to do instead
