"""`hil dbc`: the protocol (messages, IDs, senders, cycle times, signals) and its bus load."""
from __future__ import annotations

from ..canio.protocol import Protocol, format_report


def cmd_dbc(args) -> int:
    protocol = Protocol.load(args.dbc)
    if protocol.messages and not any(m.cycle_time_s for m in protocol.messages):
        raise ValueError(f"{protocol.path}: no message has a cycle time (GenMsgCycleTime, BA_DEF_/BA_ near the "
                         "end of the file); is the DBC complete?")
    print(format_report(protocol, args.bitrate_bps))
    return 0


def register(sub):
    p = sub.add_parser("dbc", help="print the protocol and its bus load")
    p.add_argument("--dbc", default=None, help="DBC file (default: ./dbc/hil_vehicle.dbc, else the shipped one)")
    p.add_argument("--bitrate-bps", type=int, default=500_000, help="nominal bit rate for the load figure")
    p.set_defaults(func=cmd_dbc)
