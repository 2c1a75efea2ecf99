"""Non-blocking Rerun recorder for the control loop.

The caller's thread only appends a small tuple to a bounded deque; a
background thread drains it every ``poll_s``, groups samples by
entity into columns and sends them with ``RecordingStream.send_columns`` every
``flush_period_s`` of sim time (or every ``flush_rows`` rows, or every
``flush_wall_s`` of wall time when sim time stalls).  When the deque is full
the VIEW sample is dropped and counted (``stats.samples_dropped``); the caller
never blocks.

Timelines (RecorderNaming): ``timeline`` (default "sim_time", a duration in s) on every sample, and
``wall_timeline`` (default None; e.g. "wall_time" for real-time runs: a timestamp, the
caller's ``wall_time_ns`` or ``time.time_ns()`` at the call).

Saved files (sink "save", or "serve" with a path) are optimised on close with
``rerun rrd optimize`` (large chunks: the live recorder writes one small chunk per entity
and flush), unless ``RecorderTuning(optimize=False)``.

One recording from several recorders: every Recorder/process that uses the
same ``application_id`` and ``recording_id`` writes into the same Rerun
recording.  Either (a) pass the ground truth through the same Recorder with
"truth/..." entity paths (one-process demo), or (b) give the sim its own
Recorder with the same ids: "connect" it to the runtime's "serve" URL or to a
viewer, or "save" it to its own file and combine the files with
``rerun rrd merge runtime.rrd truth.rrd -o both.rrd`` (or open both in the
viewer: they show as one recording).
"""

from __future__ import annotations

import atexit
import math
import threading
import time
import uuid
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from . import columns as colb
from .blueprint import make_blueprint
from .sinks import OpenedSink, RerunSink, attach_sink
from .view import optimize_file

_SCALARS, _SERIES, _TEXT, _STATE, _POSE, _GPS, _STRIP = range(7)
_RING = 1 << 16  # caller-side timings kept for the p99
_TEXT_LEVELS = ("CRITICAL", "ERROR", "WARN", "INFO", "DEBUG", "TRACE")
_now_ns = time.time_ns
_pc_ns = time.perf_counter_ns


def new_recording_id() -> str:
    """A fresh recording id (UUID4 string) to share between runtime and sim."""
    return str(uuid.uuid4())


@dataclass(frozen=True)
class RecorderStats:
    """Snapshot of a recorder's counters.

    calls: recorder calls from the caller's thread; samples_enqueued / samples_dropped:
    calls accepted / dropped because the queue was full; samples_logged: rows sent
    (one row = one entity at one time); batches_sent: flush cycles that sent data;
    sends: send_columns calls; send_errors / last_error: failures in the background
    thread; call_mean_us / call_p99_us / call_max_us: time spent in the caller's
    thread per call; queue_high_water: max queue length seen; background_cpu_s:
    CPU time of the background thread.
    """

    calls: int = 0
    samples_enqueued: int = 0
    samples_dropped: int = 0
    samples_logged: int = 0
    batches_sent: int = 0
    sends: int = 0
    send_errors: int = 0
    last_error: str = ""
    call_mean_us: float = 0.0
    call_p99_us: float = 0.0
    call_max_us: float = 0.0
    queue_high_water: int = 0
    background_cpu_s: float = 0.0


def _to_xyz(arr: np.ndarray) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"expected an (N, 2) or (N, 3) array of x, y[, z] in m, got shape {a.shape}")
    return a if a.shape[1] == 3 else np.column_stack([a, np.zeros(len(a))])


def mu_color(mu: np.ndarray) -> np.ndarray:
    """RGB (uint8) for friction coefficients: blue (mu <= 0.1, ice) to green (mu >= 1.0, dry)."""
    s = np.clip((np.asarray(mu, dtype=np.float64) - 0.1) / 0.9, 0.0, 1.0)[:, None]
    low, high = np.array([40.0, 110.0, 255.0]), np.array([40.0, 170.0, 60.0])
    return (low + s * (high - low)).astype(np.uint8)


@dataclass(frozen=True)
class RecorderTuning:
    """The recorder's knobs, every default here.

    queue_size: max queued calls before dropping; flush_period_s / flush_rows / flush_wall_s: send a
    batch every that much sim time [s], that many rows, or that much wall time [s] (sim time stalled);
    poll_s: how often the background thread drains the queue [s]; trail_period_s / trail_window_s:
    the car's trail is re-sent every trail_period_s [s] and covers the last trail_window_s [s];
    optimize: run ``rerun rrd optimize`` on a saved file when closing.
    """

    queue_size: int = 4096
    flush_period_s: float = 0.2
    flush_rows: int = 2000
    flush_wall_s: float = 0.3
    poll_s: float = 0.01
    trail_period_s: float = 0.5
    trail_window_s: float = 30.0
    optimize: bool = True


@dataclass(frozen=True)
class RecorderNaming:
    """How a recording is named: application_id (shared by all recorders of one run), the sim-time
    timeline, the wall-clock timeline (None: none), the world root entity (logged static with ISO 8855
    view coordinates, x fwd, y left, z up; None: none) and the recording's display name (None: none)."""

    application_id: str = "hil_runtime"
    timeline: str = "sim_time"
    wall_timeline: str | None = None
    world_root: str | None = "world"
    recording_name: str | None = None


class Recorder:
    """Rerun recorder used from the control loop once per tick (see module doc).

    sink: where to send (RerunSink; use make_recorder for "off").  recording_id and
    naming.application_id: shared by all recorders of one run.  blueprint: a kind
    ("traction" | "braking"), an rrb.Blueprint, or None (send none, e.g. for the
    sim's truth recorder).  naming: ids, timelines and names (RecorderNaming); tuning: queue,
    flush and trail knobs (RecorderTuning).
    """

    def __init__(
        self,
        sink: RerunSink,
        recording_id: str,
        naming: RecorderNaming | None = None,
        *,
        blueprint: str | rrb.Blueprint | None = "traction",
        tuning: RecorderTuning | None = None,
        announce=print,
    ) -> None:
        if sink.kind == "off":
            raise ValueError("Recorder with sink 'off': use make_recorder(), which returns a NullRecorder")
        naming = naming or RecorderNaming()
        tuning = tuning or RecorderTuning()
        self.naming, self.tuning = naming, tuning
        self.sink = sink
        self.recording_id = str(recording_id)
        self.application_id = application_id = naming.application_id
        self.timeline = naming.timeline
        self.wall_timeline = naming.wall_timeline
        self._cap = int(tuning.queue_size)
        self._flush_period_s = float(tuning.flush_period_s)
        self._flush_rows = int(tuning.flush_rows)
        self._flush_wall_s = float(tuning.flush_wall_s)
        self._poll_s = float(tuning.poll_s)
        self._trail_period_s = float(tuning.trail_period_s)
        self._trail_window_s = float(tuning.trail_window_s)
        self._optimize = bool(tuning.optimize)
        self._announce = announce
        self._bodies: set[str] = set()

        # caller-side state (written only by the caller's thread)
        self._q: deque = deque()
        self._closed = False
        self._dropped = 0
        self._enqueued = 0
        self._ncalls = 0
        self._sum_ns = 0
        self._ring = [0] * _RING

        # background-side state
        self._bufs: dict[tuple[int, str], list] = {}
        self._pending_rows = 0
        self._pending_t0: float | None = None
        self._pending_t1: float | None = None
        self._last_flush_wall = time.monotonic()
        self._trails: dict[str, deque] = {}
        self._trail_last_sent: dict[str, float] = {}
        self._logged = 0
        self._batches = 0
        self._sends = 0
        self._errors = 0
        self._last_error = ""
        self._high_water = 0
        self._bg_cpu_s = 0.0
        self._stop = threading.Event()
        self._flush_req = threading.Event()
        self._flush_done = threading.Event()
        self._close_lock = threading.Lock()

        if isinstance(blueprint, str):
            blueprint = make_blueprint(blueprint)
        self._stream = rr.RecordingStream(application_id, recording_id=self.recording_id, send_properties=True)
        self._opened: OpenedSink = attach_sink(self._stream, sink, blueprint, announce=announce)
        self.grpc_url = self._opened.grpc_url
        self.web_url = self._opened.web_url
        if naming.recording_name:
            self._stream.send_recording_name(naming.recording_name)
        if naming.world_root:
            self._stream.log(naming.world_root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

        self._thread = threading.Thread(target=self._run, name=f"rerun-recorder-{self.recording_id[:8]}", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    # ---------------------------------------------------------------- caller side
    def _put(self, item: tuple, t0: int) -> None:
        q = self._q
        if self._closed:
            return
        if len(q) < self._cap:
            q.append(item)
            self._enqueued += 1
        else:
            self._dropped += 1
        dt = _pc_ns() - t0
        i = self._ncalls
        self._ring[i & (_RING - 1)] = dt
        self._ncalls = i + 1
        self._sum_ns += dt

    def scalars(self, t_s: float, values: Mapping[str, float], wall_time_ns: int | None = None) -> None:
        """Log {entity path: value} at sim time t_s [s] (one row per entity)."""
        t0 = _pc_ns()
        self._put((_SCALARS, t_s, wall_time_ns or _now_ns(), dict(values)), t0)

    def series(self, t_s: float, path: str, x: np.ndarray, y: Mapping[str, np.ndarray],
               wall_time_ns: int | None = None) -> None:
        """Log curves over the horizon at t_s: entity path/<name> gets a LineStrips2D of the points
        (x, y[name]) (x: horizon time [s] or distance [m]); scrubbing shows the curve of that solve."""
        xs = np.asarray(x, dtype=np.float64)
        self.curves(t_s, path, {name: np.column_stack([xs[:len(v)], np.asarray(v, np.float64)[:len(xs)]])
                                for name, v in y.items()}, wall_time_ns)

    def curves(self, t_s: float, path: str, curves: Mapping[str, np.ndarray | Sequence[np.ndarray]],
               wall_time_ns: int | None = None) -> None:
        """Log 2D curves at t_s: entity path/<name> gets a LineStrips2D of curves[name], an (N, 2)
        array or a list of them (several strips)."""
        t0 = _pc_ns()
        cs = {name: [np.array(c, dtype=np.float64)] if np.ndim(c) == 2 else [np.array(s, np.float64) for s in c]
              for name, c in curves.items()}
        self._put((_SERIES, t_s, wall_time_ns or _now_ns(), path, None, cs), t0)

    def strip(self, t_s: float, path: str, points: np.ndarray, wall_time_ns: int | None = None) -> None:
        """Log a polyline in the top view at t_s (LineStrips3D; (N, 2|3) x, y[, z] in m), e.g. the
        predicted path; style it once with ``static``."""
        t0 = _pc_ns()
        self._put((_STRIP, t_s, wall_time_ns or _now_ns(), path, _to_xyz(points)), t0)

    def text(self, t_s: float, path: str, message: str, level: str = "WARN",
             wall_time_ns: int | None = None) -> None:
        """Log an event (fault, safety action) as rr.TextLog; level: CRITICAL ERROR WARN INFO DEBUG TRACE."""
        t0 = _pc_ns()
        self._put((_TEXT, t_s, wall_time_ns or _now_ns(), path, str(message), str(level).upper()), t0)

    def state(self, t_s: float, path: str, state: str, wall_time_ns: int | None = None) -> None:
        """Log a mode change as rr.StateChange (a lane in the StateTimelineView); "" ends the state."""
        t0 = _pc_ns()
        self._put((_STATE, t_s, wall_time_ns or _now_ns(), path, str(state)), t0)

    def pose(self, t_s: float, path: str, x_m: float, y_m: float, yaw_rad: float,
             length_m: float, width_m: float, wall_time_ns: int | None = None) -> None:
        """Log the car: path = Transform3D to (x, y) rotated by yaw [rad]; path/body (Boxes3D) and
        path/heading (arrow) static in the car frame (first call's size); path_trail = line of the
        last trail_window_s (updated every trail_period_s)."""
        t0 = _pc_ns()
        self._put((_POSE, t_s, wall_time_ns or _now_ns(), path, x_m, y_m, yaw_rad, length_m, width_m), t0)

    def gps(self, t_s: float, path: str, lat_deg: float, lon_deg: float, wall_time_ns: int | None = None) -> None:
        """Log a GPS fix as rr.GeoPoints (MapView) and path/trail as rr.GeoLineStrings."""
        t0 = _pc_ns()
        self._put((_GPS, t_s, wall_time_ns or _now_ns(), path, lat_deg, lon_deg), t0)

    # Static data: logged immediately from the caller's thread (setup time, not per tick).
    def geometry_static(self, path: str, *, strips: Sequence[np.ndarray] | None = None,
                        points: np.ndarray | None = None, mu: np.ndarray | None = None,
                        color: Sequence[int] | None = None, width_m: float = 0.1,
                        radius_m: float = 0.2, labels: Sequence[str] | None = None) -> None:
        """Draw geometry once (static=True) in the top view (x, y [m], z = 0 if omitted).

        strips: list of (M, 2|3) polylines (path, lane limits) -> LineStrips3D.
        points: (N, 2|3) positions (cones) -> Points3D.
        mu: with exactly one strip (road centre line, M vertices): (M,) friction per vertex;
            drawn as M-1 segments coloured by mu (mu_color) = the friction map.
        """
        if self._closed:
            return
        if mu is not None:
            if strips is None or len(strips) != 1:
                raise ValueError("geometry_static(mu=...) needs exactly one strip (the road centre line)")
            line = _to_xyz(strips[0])
            mu = np.asarray(mu, dtype=np.float64)
            if len(mu) != len(line):
                raise ValueError(f"geometry_static: mu has {len(mu)} values for {len(line)} vertices")
            segs = [line[i:i + 2] for i in range(len(line) - 1)]
            self._stream.log(path, rr.LineStrips3D(segs, radii=width_m / 2, colors=mu_color(mu[:-1])), static=True)
        elif strips is not None:
            self._stream.log(path, rr.LineStrips3D([_to_xyz(s) for s in strips], radii=width_m / 2,
                                                   colors=color, labels=labels), static=True)
        if points is not None:
            ppath = path if strips is None else f"{path}/points"
            self._stream.log(ppath, rr.Points3D(_to_xyz(points), radii=radius_m, colors=color, labels=labels),
                             static=True)

    def series_style(self, path: str, *, name: str | None = None, color: Sequence[int] | None = None,
                     width: float | None = None) -> None:
        """Name/colour a scalar entity's line (static rr.SeriesLines), e.g. truth in grey."""
        if not self._closed:
            self._stream.log(path, rr.SeriesLines(names=name, colors=color, widths=width), static=True)

    def static(self, path: str, archetype) -> None:
        """Log any Rerun archetype once, static (setup: plot frames, styles of curves)."""
        if not self._closed:
            self._stream.log(path, archetype, static=True)

    plot_static = static

    # ----------------------------------------------------------------- lifecycle
    def flush(self, timeout_s: float = 10.0) -> bool:
        """Send everything queued so far and wait for it (not for use in the control tick)."""
        if self._closed or not self._thread.is_alive():
            return False
        self._flush_done.clear()
        self._flush_req.set()
        ok = self._flush_done.wait(timeout_s)
        self._stream.flush(timeout_sec=timeout_s)
        return ok

    def close(self, timeout_s: float = 10.0) -> None:
        """Flush, stop the background thread, finalize the file / stop the server. Safe to call twice."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        atexit.unregister(self.close)
        self._stop.set()
        self._thread.join(timeout_s)
        try:
            self._stream.flush(timeout_sec=timeout_s)
        finally:
            self._stream.disconnect()  # writes the .rrd footer, shuts down a served gRPC server
            self._opened.stop()
        if self._optimize and self.file_path is not None and self.file_path.exists():
            try:
                optimize_file(self.file_path)
            except Exception as exc:  # keep the unoptimised file: still complete and readable
                self._announce(f"rerun: could not optimise {self.file_path} ({exc}); the file is unoptimised")

    @property
    def file_path(self):
        """The .rrd file this recorder writes (save, or serve with a path), else None."""
        return Path(self.sink.path) if self.sink.kind in ("save", "serve") and self.sink.path else None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def stats(self) -> RecorderStats:
        n = self._ncalls
        ring = np.asarray(self._ring[: min(n, _RING)], dtype=np.float64)
        return RecorderStats(
            calls=n, samples_enqueued=self._enqueued, samples_dropped=self._dropped,
            samples_logged=self._logged, batches_sent=self._batches, sends=self._sends,
            send_errors=self._errors, last_error=self._last_error,
            call_mean_us=(self._sum_ns / n / 1e3) if n else 0.0,
            call_p99_us=float(np.percentile(ring, 99) / 1e3) if n else 0.0,
            call_max_us=float(ring.max() / 1e3) if n else 0.0,
            queue_high_water=self._high_water, background_cpu_s=self._bg_cpu_s,
        )

    # ------------------------------------------------------------ background side
    def _run(self) -> None:
        while True:
            stopping = self._stop.wait(self._poll_s)
            c0 = time.thread_time()
            try:
                while True:  # drain in batches of at most flush_period_s of sim time / flush_rows rows
                    full = self._drain()
                    forced = stopping or self._flush_req.is_set()
                    if self._pending_rows and (full or forced or self._due()):
                        self._send_all()
                    if not (full and self._q):
                        break
            except Exception as exc:  # never let the recorder thread die
                self._errors += 1
                self._last_error = repr(exc)
            self._bg_cpu_s += time.thread_time() - c0
            if self._flush_req.is_set() and not self._q:
                self._flush_req.clear()
                self._flush_done.set()
            if stopping:
                return

    def _due(self) -> bool:
        if self._pending_rows >= self._flush_rows:
            return True
        if self._pending_t1 - self._pending_t0 >= self._flush_period_s:
            return True
        return time.monotonic() - self._last_flush_wall >= self._flush_wall_s

    def _buf(self, kind: int, path: str, width: int) -> list:
        key = (kind, path)
        buf = self._bufs.get(key)
        if buf is None:
            buf = self._bufs[key] = [[] for _ in range(width)]
        return buf

    def _drain(self) -> bool:
        """Move queued samples into column buffers; True when a batch is full (period or rows)."""
        q = self._q
        self._high_water = max(self._high_water, len(q))
        rows = 0
        while q:
            if self._pending_t0 is not None and (
                self._pending_rows + rows >= self._flush_rows
                or self._pending_t1 - self._pending_t0 >= self._flush_period_s
            ):
                self._pending_rows += rows
                return True
            item = q.popleft()
            kind, t, wall = item[0], item[1], item[2]
            if kind == _SCALARS:
                for path, v in item[3].items():
                    b = self._buf(_SCALARS, path, 3)
                    b[0].append(t)
                    b[1].append(wall)
                    b[2].append(v)
                    rows += 1
            elif kind == _SERIES:
                path, cs = item[3], item[5]
                for name, strips in cs.items():
                    b = self._buf(_SERIES, f"{path}/{name}", 3)
                    b[0].append(t)
                    b[1].append(wall)
                    b[2].append(strips)
                    rows += 1
            else:
                payload = item[4:]
                b = self._buf(kind, item[3], 2 + len(payload))
                b[0].append(t)
                b[1].append(wall)
                for i, v in enumerate(payload):
                    b[2 + i].append(v)
                rows += 1
            if self._pending_t0 is None or t < self._pending_t0:
                self._pending_t0 = t
            if self._pending_t1 is None or t > self._pending_t1:
                self._pending_t1 = t
        self._pending_rows += rows
        return False

    def _indexes(self, t: list, wall: list, cache: dict) -> list:
        key = (tuple(t), tuple(wall) if self.wall_timeline else None)
        idx = cache.get(key)
        if idx is None:
            idx = [colb.sim_time_column(self.timeline, t)]
            if self.wall_timeline:
                idx.append(colb.wall_time_column(self.wall_timeline, wall))
            cache[key] = idx
        return idx

    def _send(self, path: str, indexes: list, cols, nrows: int) -> None:
        try:
            self._stream.send_columns(path, indexes=indexes, columns=cols, strict=True)
            self._logged += nrows
        except Exception as exc:
            self._errors += 1
            self._last_error = f"{path}: {exc!r}"
        self._sends += 1
        time.sleep(0)  # release the GIL between sends so the control thread is never held up long

    def _send_all(self) -> None:
        bufs, self._bufs = self._bufs, {}
        cache: dict = {}
        for (kind, path), b in bufs.items():
            t, wall, n = b[0], b[1], len(b[0])
            idx = self._indexes(t, wall, cache)
            if kind == _SCALARS:
                try:
                    vals = np.asarray(b[2], dtype=np.float64)
                except (TypeError, ValueError):
                    vals = np.array([_as_float(v) for v in b[2]])
                self._send(path, idx, [colb.scalar_column(vals)], n)
            elif kind == _SERIES:
                lengths = [len(s) for s in b[2]]
                flat = [s for strips in b[2] for s in strips]
                self._send(path, idx, rr.LineStrips2D.columns(strips=flat).partition(lengths), n)
            elif kind == _STRIP:
                self._send(path, idx, rr.LineStrips3D.columns(strips=b[2]), n)
            elif kind == _TEXT:
                levels = [lv if lv in _TEXT_LEVELS else "INFO" for lv in b[3]]
                self._send(path, idx, rr.TextLog.columns(text=b[2], level=levels), n)
            elif kind == _STATE:
                self._send(path, idx, rr.StateChange.columns(state=b[2]), n)
            elif kind == _POSE:
                self._send_pose(path, idx, b, n)
            elif kind == _GPS:
                pos = np.column_stack([np.asarray(b[2], np.float64), np.asarray(b[3], np.float64)])
                self._send(path, idx, rr.GeoPoints.columns(positions=pos), n)
                self._send_trail(path, t, wall, pos, geo=True)
        self._batches += 1
        self._pending_rows = 0
        self._pending_t0 = self._pending_t1 = None
        self._last_flush_wall = time.monotonic()

    def _send_pose(self, path: str, idx: list, b: list, n: int) -> None:
        x, y, yaw = (np.asarray(b[i], np.float64) for i in (2, 3, 4))
        if path not in self._bodies:  # the car in its own frame, once
            self._bodies.add(path)
            length, width, height = float(b[5][0]), float(b[6][0]), 0.6
            self._stream.log(f"{path}/body", rr.Boxes3D(centers=[0.0, 0.0, height / 2],
                                                         half_sizes=[length / 2, width / 2, height / 2],
                                                         colors=(220, 30, 30), fill_mode="solid"), static=True)
            self._stream.log(f"{path}/heading", rr.Arrows3D(origins=[[0.0, 0.0, height]],
                                                             vectors=[[1.5 * length, 0.0, 0.0]],
                                                             radii=0.12 * width, colors=(255, 200, 0)),
                             static=True)
        trans = np.column_stack([x, y, np.zeros(n)])
        quats = np.column_stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)])  # xyzw
        self._send(path, idx, rr.Transform3D.columns(translation=trans, quaternion=quats), n)
        self._send_trail(path, b[0], b[1], trans, geo=False)

    def _send_trail(self, path: str, t: list, wall: list, pts: np.ndarray, *, geo: bool) -> None:
        trail = self._trails.setdefault(path, deque())
        trail.extend(zip(t, map(tuple, pts)))
        while trail and trail[-1][0] - trail[0][0] > self._trail_window_s:
            trail.popleft()
        last = self._trail_last_sent.get(path)
        if last is not None and t[-1] - last < self._trail_period_s and not self._stop.is_set():
            return
        self._trail_last_sent[path] = t[-1]
        line = np.array([p for _, p in trail], dtype=np.float64)
        idx = [colb.sim_time_column(self.timeline, [t[-1]])]
        if self.wall_timeline:
            idx.append(colb.wall_time_column(self.wall_timeline, [wall[-1]]))
        cols = (rr.GeoLineStrings.columns(line_strings=[line]) if geo
                else rr.LineStrips3D.columns(strips=[line], radii=[0.08]))
        self._send(f"{path}/trail" if geo else f"{path}_trail", idx, cols, 1)


def _as_float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


class NullRecorder:
    """Recorder for sink "off": same API, does nothing (near-zero cost)."""

    sink = RerunSink("off")
    grpc_url = None
    web_url = None

    def __init__(self, recording_id: str = "", application_id: str = "hil_runtime", *args, **kwargs) -> None:
        self.recording_id = str(recording_id)
        self.application_id = application_id
        self._closed = False

    def scalars(self, t_s, values, wall_time_ns=None) -> None:
        pass

    def series(self, t_s, path, x, y, wall_time_ns=None) -> None:
        pass

    def curves(self, t_s, path, curves, wall_time_ns=None) -> None:
        pass

    def strip(self, t_s, path, points, wall_time_ns=None) -> None:
        pass

    def static(self, path, archetype) -> None:
        pass

    plot_static = static
    file_path = None

    def text(self, t_s, path, message, level="WARN", wall_time_ns=None) -> None:
        pass

    def state(self, t_s, path, state, wall_time_ns=None) -> None:
        pass

    def pose(self, t_s, path, x_m, y_m, yaw_rad, length_m, width_m, wall_time_ns=None) -> None:
        pass

    def gps(self, t_s, path, lat_deg, lon_deg, wall_time_ns=None) -> None:
        pass

    def geometry_static(self, path, **kwargs) -> None:
        pass

    def series_style(self, path, **kwargs) -> None:
        pass

    def flush(self, timeout_s: float = 10.0) -> bool:
        return True

    def close(self, timeout_s: float = 10.0) -> None:
        self._closed = True

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def stats(self) -> RecorderStats:
        return RecorderStats()


def make_recorder(sink: RerunSink | str, recording_id: str | None = None, naming: RecorderNaming | None = None,
                  **kwargs) -> Recorder | NullRecorder:
    """Recorder for ``sink`` (a RerunSink or its text form, see RerunSink.parse); NullRecorder for "off".

    recording_id: None -> new_recording_id().  naming: RecorderNaming (None: the defaults).
    kwargs (blueprint, tuning, announce) go to Recorder.
    """
    if isinstance(sink, str):
        sink = RerunSink.parse(sink)
    rid = recording_id or new_recording_id()
    naming = naming or RecorderNaming()
    if sink.kind == "off":
        return NullRecorder(rid, naming.application_id)
    return Recorder(sink, rid, naming, **kwargs)
