"""`hil faults [SET]`: a matrix of injected faults on one scenario, one lockstep run per row.

A set file (``configs/faults/*.yaml``) names the scenario, the controller, a default fault window
and the rows (each a ``faults:`` list). Every row runs over the real bus path (the simulated ECU's
frames through the fault-injecting bus, the runtime's receive monitor and safety gate) and gives:
fault | detected | first flag (ticks after the fault start) | deepest tier | ticks to ACTIVE after
the fault | peak slip (traction) or lane / V - V_max (braking) | max request step at a tier change
| bad frames sent (decoded from the bus log: non-finite or outside the DBC range) | crash | as expected.
A row states what it must give (``expect:``: detected, deepest tier, first flag, ticks to ACTIVE);
"as expected" compares the run with it (``unexpected``: what differs). The table goes to the terminal
and, as Markdown and CSV, into the run folder.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from ..interface import Interface, load_interface
from ..config.loader import ConfigError, from_dict, load_yaml
from ..paths import resolve_config
from ..safety.gate import MODE_ACTIVE, MODE_INIT, MODE_NAMES, MODE_RANK


@dataclass(frozen=True)
class RowExpectation:
    """What a row must give, as the table's columns name it (every key stated; null: none)."""
    detected: bool
    tier: str                             # deepest tier: ACTIVE, PASSTHROUGH, DEGRADED, BACKUP or LIMP
    first_flag_ticks: int | None          # ticks from the fault start to the first fault bit or tier change
    ticks_to_active: int | None           # ticks after the fault window until ACTIVE again

    def validate(self):
        if self.tier not in MODE_NAMES.values() or self.tier == "INIT":
            return ("tier", f"expected one of {', '.join(n for n in MODE_NAMES.values() if n != 'INIT')}, "
                            f"got {self.tier!r}")


@dataclass(frozen=True)
class FaultRow:
    name: str
    faults: list[dict[str, Any]] = field(default_factory=list)
    controller: str | None = None        # default: the set's controller
    expect: RowExpectation | None = None  # None: nothing stated (the column says "–")


def unexpected(metrics: dict, expect: RowExpectation | None) -> list[str]:
    """What a row's metrics give that its expectation does not (empty: as expected)."""
    if expect is None:
        return []
    got = {"detected": metrics["detected"], "tier": metrics["deepest_tier"],
           "first_flag_ticks": metrics["first_flag_ticks"], "ticks_to_active": metrics["ticks_to_active"]}
    return [f"{k} {got[k]!r}, expected {v!r}" for k, v in vars(expect).items() if got[k] != v]


@dataclass(frozen=True)
class FaultSet:
    scenario: str
    controller: str
    rows: list[FaultRow]
    description: str = ""
    start_s: float = 1.0                  # default fault window [s] for faults that give none
    end_s: float | None = None
    duration_s: float | None = None       # shorter than the scenario's (None: the scenario's)
    quick: list[str] = field(default_factory=list)   # row names of the --quick subset
    source: str = ""


def load_fault_set(path) -> FaultSet:
    p = resolve_config(path, "faults")
    fs = from_dict(FaultSet, load_yaml(p), source=str(p))
    names = [r.name for r in fs.rows]
    for i, q in enumerate(fs.quick):
        if q not in names:
            raise ConfigError(str(p), f"quick[{i}]", f"no row named {q!r}")
    return replace(fs, source=str(p))


def _with_window(faults: list[dict], fs: FaultSet) -> list[dict]:
    out = []
    for f in faults:
        f = dict(f)
        f.setdefault("start_s", fs.start_s)
        if fs.end_s is not None and f.get("type") not in ("duplicate", "counter_skip", "interface_down"):
            f.setdefault("end_s", fs.end_s)
        out.append(f)
    return out


def bad_frames_sent(bus_log: Path, iface: Interface) -> int:
    """Frames the runtime wrote to the log whose decoded values are non-finite or outside the DBC range."""
    own = {m.frame_id: m.spec for m in iface.sent_by_runtime()}
    bad = 0
    for msg in can.LogReader(str(bus_log)):
        spec = own.get(msg.arbitration_id)
        if spec is None or msg.is_rx:
            continue
        try:
            values = spec.message.decode(bytes(msg.data), decode_choices=False)
        except Exception:  # noqa: BLE001 - an undecodable frame is a bad frame
            bad += 1
            continue
        for s in spec.signals:
            v = values[s.name]
            if not math.isfinite(v) or (s.minimum is not None and not s.minimum - 1e-9 <= v <= s.maximum + 1e-9):
                bad += 1
                break
    return bad


def sent_requests(bus_log: Path, iface: Interface) -> list[tuple]:
    """(timestamp, id, data) of every frame the runtime sent, in order (for bit-identity)."""
    own = {m.frame_id for m in iface.sent_by_runtime()}
    return [(round(m.timestamp, 6), m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(bus_log))
            if m.arbitration_id in own and not m.is_rx]


def _window_ticks(faults: list[dict], tick_s: float, n: int) -> tuple[int, int]:
    starts = [f.get("start_s", 0.0) for f in faults]
    ends = [f.get("end_s") if f.get("end_s") is not None else
            (f.get("start_s", 0.0) + f.get("duration_s", 0.0) if f.get("type") == "interface_down" else None)
            for f in faults]
    k0 = int(round(min(starts) / tick_s)) if starts else 0
    k1 = n if any(e is None for e in ends) or not ends else int(round(max(ends) / tick_s))
    if any(f.get("type") in ("duplicate", "counter_skip") and f.get("end_s") is None for f in faults):
        k1 = min(n, k0 + 1)
    return k0, min(k1, n)


def row_metrics(res, row_faults: list[dict], kind: str, clean_requests=None, iface=None) -> dict:
    rt = res.runtime
    mode = rt["mode"].astype(int)
    n = len(mode)
    k0, k1 = _window_ticks(row_faults, res.scenario.tick_s, n) if row_faults else (0, n)
    s = res.summary
    rts = s["runtime"]
    started = np.flatnonzero(mode != MODE_INIT)
    k_on = int(started[0]) if started.size else n          # INIT at the start is not a fault
    k0 = max(k0, k_on) if row_faults else k_on
    flagged = (mode != MODE_ACTIVE) | (rt["fault_bits"] != 0)
    first = np.flatnonzero(flagged[k0:]) if row_faults else np.zeros(0, int)
    after = mode[k1:]
    seen = mode[k0:]
    deepest = MODE_NAMES[int(seen[int(np.argmax([MODE_RANK[m] for m in seen]))])] if seen.size else "INIT"
    to_active = None
    if row_faults and k1 < n:
        ok = np.flatnonzero(after == MODE_ACTIVE)
        to_active = int(ok[0]) if ok.size else None
    tq = rt["torque_request_Nm"]
    steps = np.abs(np.diff(tq))
    change = [int(i) for i in np.flatnonzero(mode[1:] != mode[:-1]) if i >= k_on]
    near = sorted({i + d for i in change for d in range(0, 3) if i + d < len(steps)})
    counted = rts["rx"]
    detected = bool(first.size) or any(counted.get(k, 0) for k in
                                       ("repeated", "lost", "counter_errors", "crc_errors", "wrong_length",
                                        "decode_errors", "timeouts", "unknown_ids", "error_frames"))
    out = {"detected": detected, "first_flag_ticks": int(first[0]) if first.size else None,
           "deepest_tier": deepest, "ticks_to_active": to_active,
           "max_step_at_change_Nm": float(steps[near].max()) if near else 0.0,
           "bad_frames_sent": bad_frames_sent(res.files["bus_log"], iface),
           "crash": s["exit_reason"] != "completed", "exit_reason": s["exit_reason"],
           "ticks_in_mode": rts["ticks_in_mode"]}
    m = s.get("metrics", {})
    if kind == "traction":
        out["peak_slip"] = m.get("peak_driven_slip_after_drop", float("nan"))
    else:
        out["left_lane"] = m.get("left_lane")
        out["max_V_minus_Vmax_mps"] = m.get("max_V_minus_Vmax_course_mps", float("nan"))
        out["max_lateral_deviation_m"] = m.get("max_lateral_deviation_m", float("nan"))
    if clean_requests is not None:
        out["requests_equal_clean"] = sent_requests(res.files["bus_log"], iface) == clean_requests
    return out


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else (f"{v:.3f}" if abs(v) < 10 else f"{v:.0f}")
    return str(v)


def format_table(rows: list[dict], kind: str, markdown: bool = False) -> str:
    cols = ["fault", "detected", "first flag (ticks)", "deepest tier", "ticks to ACTIVE after"]
    cols += ["peak slip"] if kind == "traction" else ["left lane", "V - V_max [m/s]"]
    cols += ["max step at tier change [Nm]", "requests = clean", "bad frames sent", "crash", "as expected"]
    keys = ["name", "detected", "first_flag_ticks", "deepest_tier", "ticks_to_active"]
    keys += ["peak_slip"] if kind == "traction" else ["left_lane", "max_V_minus_Vmax_mps"]
    keys += ["max_step_at_change_Nm", "requests_equal_clean", "bad_frames_sent", "crash"]
    table = [[_fmt(r.get(k)) for k in keys] + [_fmt(None if r.get("unexpected") is None else not r["unexpected"])]
             for r in rows]
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        return "\n".join(lines + ["| " + " | ".join(t) + " |" for t in table])
    w = [max(len(c), *(len(t[i]) for t in table)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(cols))]
    lines += ["  ".join(t[i].ljust(w[i]) for i in range(len(cols))) for t in table]
    return "\n".join(lines)


def run_fault_set(set_file, out: Path, quick: bool = False, progress=print, jobs: int = 1) -> list[dict]:
    """Every row of the set as a lockstep run, ``jobs`` at a time (worker processes; each run is
    bit-reproducible, so the table does not depend on ``jobs``); the rows' metrics in set order."""
    from ..config.scenario import load_scenario
    from ..harness.lockstep import run_lockstep_many
    fs = load_fault_set(set_file)
    overrides = {"duration_s": fs.duration_s} if fs.duration_s else {}
    sc = load_scenario(fs.scenario, **overrides)
    iface = load_interface()
    rows = [r for r in fs.rows if not quick or not fs.quick or r.name in fs.quick]
    jobs = max(1, min(int(jobs), len(rows)))
    progress(f"hil faults: {len(rows)} runs of {sc.name} with {fs.controller} ({fs.source}), "
             f"{jobs} at a time; folder {out}")
    plan = [(row, _with_window(row.faults, fs), row.controller or fs.controller) for row in rows]
    finished = iter(range(1, len(rows) + 1))
    done = run_lockstep_many([(replace(sc, faults=faults), ctrl, out / f"{i:02d}_{_slug(row.name)}")
                              for i, (row, faults, ctrl) in enumerate(plan)], jobs,
                             done=lambda i, res, wall_s: progress(f"  [{next(finished)}/{len(rows)}] "
                                                                  f"{plan[i][0].name}: done in {wall_s:.1f} s"))
    clean_i = next((i for i, (_, faults, ctrl) in enumerate(plan) if not faults and ctrl == fs.controller), None)
    clean = sent_requests(done[clean_i][0].files["bus_log"], iface) if clean_i is not None else None
    results = []
    key = "peak_slip" if sc.kind == "traction" else "max_lateral_deviation_m"
    for i, (row, faults, controller) in enumerate(plan):
        res, wall_s = done[i]
        metrics = row_metrics(res, faults, sc.kind, clean if i != clean_i else None, iface)
        if i == clean_i:
            metrics["requests_equal_clean"] = True
        metrics.update(name=row.name, controller=controller, wall_s=wall_s,
                       faults=faults, injected=res.summary["sim"].get("faults", {}),
                       unexpected=unexpected(metrics, row.expect) if row.expect is not None else None)
        results.append(metrics)
        differs = f"; NOT AS EXPECTED: {'; '.join(metrics['unexpected'])}" if metrics["unexpected"] else ""
        progress(f"  {row.name}: deepest {metrics['deepest_tier']}, {key} {_fmt(metrics.get(key))}{differs}")
    text = format_table(results, sc.kind)
    progress("\n" + text)
    (out / "faults.md").write_text(f"# {fs.description or sc.name}: {fs.controller}\n\n"
                                   + format_table(results, sc.kind, markdown=True) + "\n")
    with open(out / "faults.csv", "w", newline="") as fh:
        keys = [k for k in results[0] if k not in ("faults", "injected", "ticks_in_mode", "unexpected")]
        wr = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        wr.writeheader()
        wr.writerows(results)
    progress(f"table: {out / 'faults.md'}, {out / 'faults.csv'}; runs in {out}")
    return results


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")[:40]
