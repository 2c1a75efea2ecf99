"""`hil bench`: timing lives here, never in the tests.

    hil bench loop      lockstep real-time factor of mu_step (simulated s per wall s), passive and pre_nmpc
    hil bench nmpc      time per control step of the traction NMPC (N = 10, 50; codegen on/off), median/p99
    hil bench codec     checked decode vs raw cantools decode (frames/s, ratio)
    hil bench recorder  recording cost per tick vs --rerun off
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path


def bench_loop(repeats: int = 3) -> None:
    from .config.scenario import load_scenario
    from .session import run_lockstep
    sc = load_scenario("mu_step")
    print(f"lockstep real-time factor, scenario {sc.name} ({sc.duration_s:.1f} s simulated), {repeats} runs each")
    for controller in ("passive", "pre_nmpc"):
        rtf = []
        with tempfile.TemporaryDirectory() as d:
            run_lockstep(sc, controller, Path(d) / "warmup")        # compile / cache outside the timing
            for i in range(repeats):
                r = run_lockstep(sc, controller, Path(d) / str(i))
                rtf.append(r.summary["real_time_factor"])
        print(f"  {controller:<9} median {statistics.median(rtf):5.1f}x  (runs: {', '.join(f'{x:.1f}' for x in rtf)})"
              "  target >= 5x")


def bench_recorder_closed_loop(controller: str = "passive", repeats: int = 2) -> None:
    """Runtime tick cost in the real closed loop paced at 100 Hz, everything recorded vs --rerun off."""
    import numpy as np

    from .config.scenario import load_scenario
    from .session import run_lockstep
    sc = load_scenario("mu_step")
    res = {"off": [], "save": []}
    with tempfile.TemporaryDirectory() as d:
        run_lockstep(sc, controller, Path(d) / "warmup")
        for i in range(repeats):
            for mode in ("off", "save"):   # interleaved so machine load hits both alike
                r = run_lockstep(sc, controller, Path(d) / f"{mode}{i}", rerun=mode, keep_node=True, pace_s=0.01)
                res[mode].extend(r.node.tick_exec)
    print(f"runtime tick cost, lockstep paced at 100 Hz, {controller} on mu_step, {repeats} interleaved runs each "
          "(us per tick, includes the recorder's calls on the control thread):")
    med = {}
    for mode, xs in res.items():
        a = np.asarray(xs) * 1e6
        med[mode] = (np.median(a), np.percentile(a, 99))
        print(f"  --rerun {mode:<5} median {med[mode][0]:7.1f}  p99 {med[mode][1]:7.1f}")
    extra_med = med["save"][0] - med["off"][0]
    extra_p99 = med["save"][1] - med["off"][1]
    print(f"  recording costs {extra_med:.1f} us median ({100 * extra_med / 1e4:.2f} % of the 10 ms tick), "
          f"{extra_p99:.1f} us at p99 ({100 * extra_p99 / 1e4:.2f} %); target < 5 %")


def _tool(name: str) -> None:
    """Run a script from the checkout's tools/ folder (not installed with the package)."""
    import runpy
    path = Path(__file__).resolve().parent.parent / "tools" / name
    if not path.exists():
        print(f"{name}: run it from a checkout of the repository (python tools/{name})")
        return
    import sys
    argv, sys.argv = sys.argv, [str(path)]
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit:
        pass
    finally:
        sys.argv = argv


def run_bench(what: str, args) -> int:
    t0 = time.perf_counter()
    if what == "loop":
        bench_loop()
    elif what == "nmpc":
        from .nmpc.bench import main as nmpc_main
        nmpc_main()
        try:
            from .nmpc.bench_braking import main as braking_main
        except ImportError:
            print("dt_nmpc benchmark: not available (hil_runtime.nmpc.bench_braking missing)")
        else:
            braking_main()
    elif what == "codec":
        _tool("bench_codec.py")
    elif what == "recorder":
        bench_recorder_closed_loop()
        _tool("bench_recorder.py")
    print(f"(benchmark took {time.perf_counter() - t0:.0f} s)")
    return 0
