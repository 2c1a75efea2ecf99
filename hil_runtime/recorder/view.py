"""``hil view FILE.rrd``: open a recording in the Rerun viewer (the bundled ``rerun`` binary)."""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

from .sinks import has_display, rerun_binary


def view_command(path: str | Path, *, web: bool = False, web_port: int = 9090) -> list[str]:
    """The command that views ``path``: native viewer, or (web=True) a web viewer on 127.0.0.1."""
    cmd = [rerun_binary(), str(path)]
    if web:
        cmd += ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port)]
    return cmd


def view_file(path: str | Path, *, web: bool = False, web_port: int = 9090, out=print) -> int:
    """Open ``path`` (.rrd) in the viewer and wait; returns the exit code.

    Without a display (and web=False) nothing is started: the command to run on a machine
    with a display, and the web-viewer alternative, are printed and 0 is returned.
    """
    p = Path(path)
    if not p.exists():
        out(f"hil view: no such file: {p}")
        return 2
    if not web and not has_display():
        out("hil view: no display here; run this where there is one:")
        out("  " + shlex.join(view_command(p)))
        out("or serve a web viewer on this machine and open the printed http://127.0.0.1 URL:")
        out("  " + shlex.join(view_command(p, web=True, web_port=web_port)))
        return 0
    cmd = view_command(p, web=web, web_port=web_port)
    if web:
        out(f"hil view: web viewer at http://127.0.0.1:{web_port}  (Ctrl-C to stop)")
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130


def optimize_file(src: str | Path, dst: str | Path | None = None, timeout_s: float = 600.0) -> Path:
    """Compact a recorded .rrd with ``rerun rrd optimize`` (default object-store profile: chunks up
    to 2 MiB; the live recorder writes one small chunk per entity and flush).  Keeps the
    blueprint.  dst None: replace src.  Returns the written path."""
    src = Path(src)
    out = Path(dst) if dst is not None else src.with_suffix(".optimizing.rrd")
    subprocess.run([rerun_binary(), "rrd", "optimize", str(src), "-o", str(out)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=timeout_s)
    if dst is None:
        out.replace(src)
        return src
    return out
