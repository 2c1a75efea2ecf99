"""`hil view FILE.rrd`: a saved recording in the Rerun viewer."""
from __future__ import annotations


def cmd_view(args) -> int:
    from ..recorder.view import view_file   # deferred: rerun-sdk
    return view_file(args.file)


def register(sub):
    p = sub.add_parser("view", help="open a saved .rrd recording in the Rerun viewer")
    p.add_argument("file")
    p.set_defaults(func=cmd_view)
