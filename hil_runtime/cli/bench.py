"""`hil bench nmpc|loop|codec|recorder`: the benchmarks (timing lives here, not in the tests)."""
from __future__ import annotations


def cmd_bench(args) -> int:
    from ..benchmarks import run_bench   # deferred: casadi (the NMPC builds)
    return run_bench(args.what, args)


def register(sub):
    p = sub.add_parser("bench", help="benchmarks: nmpc (time per control step), loop (real-time factor)")
    p.add_argument("what", choices=("nmpc", "loop", "codec", "recorder"))
    p.add_argument("--steps", type=int, default=1000)
    p.set_defaults(func=cmd_bench)
