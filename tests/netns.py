"""Run a shell script inside a private network namespace (udp_multicast stays off the host network).

Needs root: ``unshare -n`` gives the script its own loopback with a multicast route; nothing
it sends can reach the machine's real interfaces.
"""
from __future__ import annotations

import os
import shutil
import subprocess

SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"


def netns_available() -> str | None:
    """None if usable, else the reason it is not."""
    if os.geteuid() != 0:
        return "needs root to create a network namespace (unshare -n)"
    if not shutil.which("unshare") or not shutil.which("ip"):
        return "unshare or ip (iproute2) not installed"
    r = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip()}"
    return None


def run_in_netns(script: str, timeout_s: float = 120.0, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(["unshare", "-n", "bash", "-c", f"set -e; {SETUP}; {script}"],
                          capture_output=True, text=True, timeout=timeout_s, env=env)
