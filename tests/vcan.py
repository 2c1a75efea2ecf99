"""Whether this machine has SocketCAN and a vcan0 (the socketcan-marked tests skip, naming why, where not)."""
from __future__ import annotations

import socket
from pathlib import Path


def vcan_reason() -> str | None:
    """None where vcan0 can be used, else why not (one line)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError) as exc:
        return f"no SocketCAN in this kernel ({exc}); CI runs these tests in the vcan VM"
    if not Path("/sys/class/net/vcan0").exists():
        return "no vcan0 interface (modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0)"
    return None
