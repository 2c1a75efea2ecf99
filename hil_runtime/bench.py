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
        import runpy
        runpy.run_path(str(Path(__file__).resolve().parent.parent / "tools" / "bench_codec.py"), run_name="__main__")
    elif what == "recorder":
        import runpy
        runpy.run_path(str(Path(__file__).resolve().parent.parent / "tools" / "bench_recorder.py"), run_name="__main__")
    print(f"(benchmark took {time.perf_counter() - t0:.0f} s)")
    return 0
