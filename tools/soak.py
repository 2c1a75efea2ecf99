"""A soak run: `hil sim` + `hil run` in real time as two processes over udp_multicast in a private network
namespace, for a given duration and foreign-traffic rate; reports overruns, task p99s and both processes'
RSS along the run (from the summaries they replace every second, and /proc).

    sudo python tools/soak.py [--duration-s 3600] [--foreign-fps 1000] [--scenario long_drive]
        [--controller pre_nmpc] [--rt-priority 50] [--rt-cpus 1] [--rt-no-gc] [--sample-s 10] [--out DIR]

Needs root (``unshare -n``: nothing reaches the real network). Writes DIR/soak.csv (one row per sample:
elapsed s, RSS of both [MB], ticks, overruns, windowed p99s [us], load average), DIR/soak_report.json
and prints the report; the runs themselves are DIR/rt and DIR/sim.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
CHANNEL = "239.74.163.77"
KEY = "00112233445566778899aabbccddeeff"
FIELDS = ("elapsed_s", "rt_rss_MB", "sim_rss_MB", "rt_ticks", "rt_overruns", "sim_ticks", "sim_overruns",
          "rt_lateness_p99_us", "rt_receive_p99_us", "rt_control_p99_us", "rt_record_p99_us", "sim_p99_us",
          "load_1min")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=3600.0, help="run length [s] (wall = simulated)")
    ap.add_argument("--foreign-fps", type=float, default=1000.0, help="foreign frames per second on the bus")
    ap.add_argument("--scenario", default="long_drive")
    ap.add_argument("--controller", default="pre_nmpc")
    ap.add_argument("--rt-priority", type=int, default=50)
    ap.add_argument("--rt-cpus", default="1")
    ap.add_argument("--rt-no-gc", action="store_true", help="`hil run --rt-no-gc`")
    ap.add_argument("--sample-s", type=float, default=10.0, help="sampling period of RSS and summaries [s]")
    ap.add_argument("--settle-s", type=float, default=60.0, help="RSS growth is judged after this [s]")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / f"soak_{time.strftime('%Y%m%d_%H%M%S')}")
    ap.add_argument("--in-netns", action="store_true", help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def soak_scenario(name: str, foreign_fps: float, out: Path) -> Path:
    """The scenario file with its foreign traffic replaced by ``foreign_fps`` frames/s (0: none)."""
    src = Path(name) if name.endswith(".yaml") else ROOT / "configs" / "scenarios" / f"{name}.yaml"
    data = yaml.safe_load(src.read_text())
    faults = [f for f in data.get("faults") or [] if f.get("type") != "foreign_traffic"]
    if foreign_fps > 0:
        faults.append({"type": "foreign_traffic", "frames_per_s": float(foreign_fps)})
    data["faults"] = faults
    p = out / f"soak_{data['name']}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def rss_MB(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def read_summary(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def sample(t0: float, rt, sim, out: Path) -> dict:
    r, s = read_summary(out / "rt" / "run_summary.json"), read_summary(out / "sim" / "sim_summary.json")
    rtt, st = r.get("timing", {}), s.get("timing", {})
    task = lambda tm, name: tm.get("tasks", {}).get(name, {}).get("p99_us", float("nan"))
    return {"elapsed_s": round(time.monotonic() - t0, 1), "rt_rss_MB": round(rss_MB(rt.pid), 1),
            "sim_rss_MB": round(rss_MB(sim.pid), 1), "rt_ticks": rtt.get("ticks"), "rt_overruns": rtt.get("overruns"),
            "sim_ticks": st.get("ticks"), "sim_overruns": st.get("overruns"),
            "rt_lateness_p99_us": rtt.get("lateness_p99_us"), "rt_receive_p99_us": task(rtt, "receive"),
            "rt_control_p99_us": task(rtt, "control"),
            "rt_record_p99_us": task(rtt, "record"), "sim_p99_us": task(st, "sim"),
            "load_1min": round(os.getloadavg()[0], 2)}


def growth(rows: list[dict], key: str, settle_s: float) -> dict:
    """RSS [MB] at the settle point and at the end, and the spread (max - min) after settling."""
    vals = [r[key] for r in rows if r["elapsed_s"] >= settle_s and r[key] == r[key]]
    if not vals:
        return {}
    return {"at_settle_MB": vals[0], "end_MB": vals[-1], "min_MB": min(vals), "max_MB": max(vals),
            "spread_MB": round(max(vals) - min(vals), 1), "end_minus_settle_MB": round(vals[-1] - vals[0], 1)}


def hil(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "hil_runtime.cli", *args]


def run_soak(a) -> int:
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    scen = soak_scenario(a.scenario, a.foreign_fps, out)
    bus = ["-i", "udp_multicast", "-c", CHANNEL]
    common = [str(scen), "--realtime", "--duration-s", str(a.duration_s), *bus]
    rt_args = ["run", *common, "--controller", a.controller, "--out", str(out / "rt"),
               "--rt-priority", str(a.rt_priority), "--rt-cpus", a.rt_cpus] + (["--rt-no-gc"] if a.rt_no_gc else [])
    env = {**os.environ, "HIL_V2X_KEY": KEY, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with open(out / "rt.txt", "w") as rt_log, open(out / "sim.txt", "w") as sim_log:
        rt = subprocess.Popen(hil(rt_args), stdout=rt_log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        deadline = time.monotonic() + 300
        while "hil run:" not in (out / "rt.txt").read_text() and rt.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)                  # the runtime built (NMPC compiled) before the car starts
        sim = subprocess.Popen(hil(["sim", *common, "--out", str(out / "sim")]), stdout=sim_log,
                               stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        print(f"soak: {scen.name} with {a.controller}, {a.duration_s:.0f} s, {a.foreign_fps:g} foreign frames/s; "
              f"runtime pid {rt.pid}, simulator pid {sim.pid}; files {out}", flush=True)
        t0, rows = time.monotonic(), []
        with open(out / "soak.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, FIELDS)
            w.writeheader()
            while rt.poll() is None or sim.poll() is None:
                time.sleep(a.sample_s)
                if rt.poll() is not None and sim.poll() is not None:
                    break
                row = sample(t0, rt, sim, out)
                rows.append(row)
                w.writerow(row)
                fh.flush()
                print("  " + "  ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    report = make_report(a, out, rows, rt.returncode, sim.returncode)
    (out / "soak_report.json").write_text(json.dumps(report, indent=2, default=str))
    print(json.dumps(report, indent=2, default=str))
    return 0 if rt.returncode == 0 and sim.returncode == 0 else 1


def make_report(a, out: Path, rows: list[dict], rt_rc, sim_rc) -> dict:
    r, s = read_summary(out / "rt" / "run_summary.json"), read_summary(out / "sim" / "sim_summary.json")
    rtt, st = r.get("timing", {}), s.get("timing", {})
    col_max = lambda key: max((x[key] for x in rows if x[key] is not None and x[key] == x[key]), default=None)
    loads = [x["load_1min"] for x in rows]
    return {
        "command": vars(a) | {"out": str(out)}, "exit_codes": {"runtime": rt_rc, "sim": sim_rc},
        "runtime": {"ticks": rtt.get("ticks"), "overruns": rtt.get("overruns"),
                    "skipped_ticks": rtt.get("skipped_ticks"),
                    "max_overrun_streak": rtt.get("max_consecutive_overruns"),
                    "lateness_p99_us_final_window": rtt.get("lateness_p99_us"),
                    "lateness_max_us": rtt.get("lateness_max_us"),
                    "tasks_final_window": rtt.get("tasks"), "worst_windowed_p99_us": {
                        "lateness": col_max("rt_lateness_p99_us"), "receive": col_max("rt_receive_p99_us"),
                        "control": col_max("rt_control_p99_us"),
                        "record": col_max("rt_record_p99_us")},
                    "realtime_setup": r.get("realtime_setup"), "frames_rx": r.get("frames_rx"),
                    "frames_rejected": r.get("frames_rejected"), "deepest_mode": r.get("deepest_mode"),
                    "rss": growth(rows, "rt_rss_MB", a.settle_s)},
        "sim": {"ticks": st.get("ticks"), "overruns": st.get("overruns"), "missed_ticks": s.get("missed_ticks"),
                "tasks_final_window": st.get("tasks"), "worst_windowed_p99_us": col_max("sim_p99_us"),
                "rss": growth(rows, "sim_rss_MB", a.settle_s)},
        "load_1min": {"min": min(loads, default=None), "median": sorted(loads)[len(loads) // 2] if loads else None,
                      "max": max(loads, default=None)},
        "cpus": os.cpu_count(), "samples": len(rows),
    }


def main(argv=None) -> int:
    a = parse_args(argv)
    if a.in_netns:
        return run_soak(a)
    if os.geteuid() != 0:
        print("soak: needs root for a private network namespace (unshare -n)", file=sys.stderr)
        return 2
    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = " ".join(map(_q, [sys.executable, str(Path(__file__).resolve()), *argv, "--in-netns"]))
    return subprocess.call(["unshare", "-n", "bash", "-c", f"set -e; {NETNS_SETUP}; exec {cmd}"])


def _q(s: str) -> str:
    return "'" + s.replace("'", "'\\''") + "'"


if __name__ == "__main__":
    sys.exit(main())
