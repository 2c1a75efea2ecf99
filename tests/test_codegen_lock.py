"""One compile per cache key: two processes asking for the same library compile it once; a lock left by a
killed process is taken over. Real processes, a real gcc (behind a wrapper that counts its calls and
takes a second, so the two requests overlap)."""
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hil_runtime import codegen

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not codegen.compiler_available("gcc"), reason="no gcc on this machine")

CHILD = textwrap.dedent("""
    import sys
    import casadi as ca
    from hil_runtime.codegen import compile_library
    x = ca.SX.sym("x", 3)
    f = ca.Function("lock_probe", [x], [ca.sin(x) * ca.exp(x[0])])
    print(compile_library(f, compiler=sys.argv[1], directory=sys.argv[2]), flush=True)
""")


def _slow_gcc(tmp_path: Path) -> tuple[Path, Path]:
    calls = tmp_path / "gcc_calls"
    wrapper = tmp_path / "slow-gcc"
    wrapper.write_text(f'#!/bin/sh\necho $$ >> "{calls}"\nsleep 1\nexec gcc "$@"\n')
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    return wrapper, calls


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def test_two_processes_compile_one_key_once(tmp_path):
    gcc, calls = _slow_gcc(tmp_path)
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(gcc), str(cache)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=_env()) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in outs]
    libs = {out.strip() for out, _ in outs}
    assert len(libs) == 1 and Path(libs.pop()).exists()                 # both load the same library
    assert len(calls.read_text().split()) == 1                          # compiled once
    errs = "".join(err for _, err in outs)
    assert errs.count("compiling lock_probe (") == 1
    assert "waiting for pid " in errs and "which is compiling lock_probe" in errs


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    gcc, calls = _slow_gcc(tmp_path)
    cache = tmp_path / "cache"
    holder = subprocess.Popen([sys.executable, "-c", CHILD, str(gcc), str(cache)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=_env())
    for _ in range(6000):                           # until the holder has the lock and is compiling
        if calls.exists():
            break
        assert holder.poll() is None, holder.communicate()[1]
        time.sleep(0.01)
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=10)
    assert not list(cache.glob("lock_probe_*.so"))   # it died before its library was in place
    out = subprocess.run([sys.executable, "-c", CHILD, str(gcc), str(cache)], capture_output=True, text=True,
                         env=_env(), timeout=120)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()).exists() and "waiting for" not in out.stderr
    assert len(calls.read_text().split()) == 2       # the killed compile, then the one that took over
