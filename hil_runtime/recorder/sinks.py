"""Where a recording goes: off, save .rrd, serve (gRPC + web viewer), connect, spawn.

All network sinks bind 127.0.0.1.  ``rr.serve_web_viewer`` of rerun-sdk 0.41
has no bind argument and listens on 0.0.0.0, so the web viewer is hosted by
the bundled ``rerun`` binary instead (``--serve-web --bind 127.0.0.1``),
as a child process owned by the recorder.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
import subprocess
import sys
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

SINK_KINDS = ("off", "save", "serve", "connect", "spawn")
# rerun-sdk 0.47 renamed its gRPC server sink (GrpcServerSink -> RelayServerSink) and serves on /relay
# (/proxy still accepted); the older name and path where it is older
ServerSink = getattr(rr, "RelayServerSink", None) or rr.GrpcServerSink
DEFAULT_CONNECT_URL = f"rerun+http://127.0.0.1:9876/{'relay' if hasattr(rr, 'RelayServerSink') else 'proxy'}"


@dataclass(frozen=True)
class RerunSink:
    """Target of a recording.

    kind: one of SINK_KINDS.  path: .rrd file for "save", and for "serve" the file it also
    writes (None: none; run commands fill in the run folder's recording.rrd unless no_save).
    url: gRPC proxy URL for "connect".  grpc_port / web_port: TCP ports for "serve" (0 = any
    free port for gRPC, see OpenedSink.grpc_url); web_viewer: also host the web viewer for "serve".
    """

    kind: str = "off"
    path: str | None = None
    url: str | None = None
    grpc_port: int = 9876
    web_port: int = 9090
    web_viewer: bool = True
    server_memory_limit: str = "1GiB"
    no_save: bool = False

    def __post_init__(self) -> None:
        if self.kind not in SINK_KINDS:
            raise ValueError(f"rerun sink kind {self.kind!r}: expected one of {', '.join(SINK_KINDS)}")
        if self.kind == "save" and not self.path:
            raise ValueError("rerun sink 'save' needs a path to an .rrd file")

    @staticmethod
    def parse(text: str) -> RerunSink:
        """Parse "off", "save PATH.rrd" (or just "PATH.rrd"), "serve [GRPC_PORT[:WEB_PORT]] [PATH.rrd | nosave]",
        "serve-grpc [GRPC_PORT] [PATH.rrd | nosave]" (no web viewer), "connect [URL]", "spawn"."""
        words = text.strip().split(maxsplit=1)
        if not words:
            raise ValueError("empty rerun sink; expected off | save PATH.rrd | serve | connect [URL] | spawn")
        head, arg = words[0].lower(), (words[1].strip() if len(words) > 1 else "")
        if head.endswith(".rrd") and not arg:
            return RerunSink("save", path=words[0])
        if head == "save":
            return RerunSink("save", path=arg or None)
        if head in ("serve", "serve-grpc"):
            grpc_port, web_port, path, no_save = 9876, 9090, None, False
            for word in arg.split():
                if word.lower() == "nosave":
                    no_save = True
                elif word.endswith(".rrd"):
                    path = word
                else:
                    parts = word.split(":")
                    try:
                        grpc_port = int(parts[0])
                        if len(parts) > 1:
                            web_port = int(parts[1])
                    except ValueError:
                        raise ValueError(f"rerun sink {text!r}: expected 'serve [GRPC_PORT[:WEB_PORT]] "
                                         "[PATH.rrd | nosave]'") from None
            return RerunSink("serve", path=None if no_save else path, grpc_port=grpc_port, web_port=web_port,
                             web_viewer=head == "serve", no_save=no_save)
        if head == "connect":
            return RerunSink("connect", url=arg or DEFAULT_CONNECT_URL)
        if head in ("off", "spawn") and not arg:
            return RerunSink(head)
        raise ValueError(f"rerun sink {text!r}: expected off | save PATH.rrd | serve | connect [URL] | spawn")


def rerun_binary() -> str:
    """Path of the real ``rerun`` executable shipped in the ``rerun_cli`` package (not the Python
    wrapper script in bin/, whose child would survive terminate()); else ``rerun`` from PATH."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        pkg = Path(spec.origin).parent
        suffix = ".exe" if sys.platform.startswith("win") else ""
        for cand in (pkg / "Rerun.app" / "Contents" / "MacOS" / "Rerun", pkg / f"rerun{suffix}"):
            if cand.exists():
                return str(cand)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the 'rerun' binary (rerun-sdk / rerun-cli) is not installed")
    return found


def has_display() -> bool:
    """True if a native viewer window can open (macOS/Windows, or $DISPLAY / $WAYLAND_DISPLAY on Linux)."""
    if sys.platform != "linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_listening(url: str, timeout_s: float = 1.0) -> None:
    """ConnectionError (one line, with a hint) unless something accepts TCP at ``url``'s host:port."""
    parsed = urllib.parse.urlparse(url.replace("rerun+", "", 1))
    host, port = parsed.hostname or "127.0.0.1", parsed.port or 9876
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        raise ConnectionError(
            f"--rerun connect: no Rerun viewer at {url} ({exc.strerror or exc}); start one first "
            f"(`{Path(sys.executable).parent / 'rerun'}` or `hil view`), or use --rerun serve / --rerun save"
        ) from None


def web_viewer_url(web_port: int, grpc_url: str) -> str:
    """URL to open in a browser for a web viewer connected to ``grpc_url``."""
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(grpc_url, safe='')}"


@dataclass
class OpenedSink:
    """What attach_sink did: the gRPC URL and web URL (serve), and the web viewer child process."""

    grpc_url: str | None = None
    web_url: str | None = None
    web_process: subprocess.Popen | None = None

    def stop(self) -> None:
        """Terminate the web viewer child process, if any."""
        proc, self.web_process = self.web_process, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)


def attach_sink(stream: rr.RecordingStream, sink: RerunSink, blueprint=None, *, announce=print) -> OpenedSink:
    """Attach ``sink`` to ``stream`` (call before logging anything), sending ``blueprint`` as default."""
    opened = OpenedSink()
    if sink.kind == "save":
        Path(sink.path).parent.mkdir(parents=True, exist_ok=True)
        stream.save(sink.path, default_blueprint=blueprint)
    elif sink.kind == "connect":
        url = sink.url or DEFAULT_CONNECT_URL
        _check_listening(url)
        stream.connect_grpc(url, default_blueprint=blueprint)
    elif sink.kind == "spawn":
        if not has_display():
            raise ValueError("--rerun spawn: no display here ($DISPLAY and $WAYLAND_DISPLAY unset); use "
                             "--rerun serve and open the printed URL, or --rerun save and `hil view FILE.rrd`")
        try:
            binary = rerun_binary()
        except FileNotFoundError as exc:
            raise FileNotFoundError(f"--rerun spawn: {exc}; pip install rerun-sdk") from None
        rr.spawn(executable_path=binary, default_blueprint=blueprint, recording=stream)
    elif sink.kind == "serve":
        server = ServerSink(
            bind_ip="127.0.0.1", port=sink.grpc_port, server_memory_limit=sink.server_memory_limit
        )
        sinks = [server]
        if sink.path:
            Path(sink.path).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(sink.path)))
        stream.set_sinks(*sinks, default_blueprint=blueprint)
        opened.grpc_url = server.uri
        if sink.web_viewer:
            cmd = [rerun_binary(), "--serve-web", "--bind", "127.0.0.1",
                   "--web-viewer-port", str(sink.web_port), server.uri]
            opened.web_process = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
            opened.web_url = web_viewer_url(sink.web_port, server.uri)
            announce(f"rerun: web viewer at {opened.web_url}")
        announce(f"rerun: gRPC at {server.uri}  (native viewer: rerun --connect {server.uri})")
        if sink.path:
            announce(f"rerun: also saving to {sink.path}")
    elif sink.kind != "off":
        raise ValueError(f"unknown rerun sink kind {sink.kind!r}")
    return opened
