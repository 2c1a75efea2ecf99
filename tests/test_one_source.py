"""Facts that used to be written in several places are written once (issue 17's list, as a grep over
hil_runtime/, sim_ecu/ and tools/): a second copy makes this test name the file and line."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted(p for d in ("hil_runtime", "sim_ecu", "tools") for p in (ROOT / d).rglob("*.py"))

# pattern -> where its one occurrence lives
ONCE = {
    r"\b9\.8(1|0665)\b": "hil_runtime/models/constants.py",              # g
    r"0x[fF]{8}\b": "hil_runtime/nodeio/lockstep.py",                     # READY_TICK
    r"51\.2426": "hil_runtime/config/scenario.py",                        # the default GPS origin
    r"OVERHANG_M\s*=": "hil_runtime/config/vehicle.py",                   # body length = wheelbase + overhangs
    r"^\s*def peak_slips\b": "hil_runtime/models/tyre.py",
    r"^\s*def static_wheel_loads_N\b": "hil_runtime/models/loads.py",
    r"^\s*def cache_dir\b.*\n.*\n.*HIL_CACHE_DIR|environ.get\(\"HIL_CACHE_DIR\"\)": "hil_runtime/paths.py",
    r"^CONTROLLERS\s*=|^REGISTRY\s*[:=]": "hil_runtime/config/controllers.py",
    r"^MODE_[\w, ]*\bMODE_ACTIVE\b[\w, ]*=\s*(range|\d)": "hil_runtime/safety/gate.py",   # the modes
}
NEVER = [r"wheelbase_m\s*\+\s*1\.2", r"HIL_CASADI_CACHE", r"\bmode\s*==\s*1\b"]


def _hits(pattern: str) -> list[str]:
    rx = re.compile(pattern, re.M)
    out = []
    for p in FILES:
        text = p.read_text()
        for m in rx.finditer(text):
            out.append(f"{p.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}")
    return out


@pytest.mark.parametrize("pattern", list(ONCE))
def test_written_once(pattern):
    hits = _hits(pattern)
    assert len(hits) == 1 and hits[0].startswith(ONCE[pattern] + ":"), hits


@pytest.mark.parametrize("pattern", NEVER)
def test_never_written(pattern):
    assert _hits(pattern) == []
