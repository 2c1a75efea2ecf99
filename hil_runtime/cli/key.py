"""`hil key new FILE`: the V2X SecOC key the two processes (`hil sim`, `hil run`) share."""
from __future__ import annotations

import os
from pathlib import Path

from ..canio.secoc import KEY_FILE_ENV, throwaway_key
from .common import UsageError


def cmd_key_new(args) -> int:
    """`hil key new FILE`: a random 128-bit V2X SecOC key as hex, readable by the owner only."""
    path = Path(args.file)
    if path.exists() and not args.force:
        raise UsageError("FILE", f"{path} exists (--force replaces it; both nodes must then get the new key)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(throwaway_key().hex() + "\n")
    os.chmod(path, 0o600)
    print(f"wrote a 128-bit V2X key to {path} (mode 0600); give it to both `hil sim` and `hil run`:\n"
          f"  export {KEY_FILE_ENV}={path.resolve()}")
    return 0


def register(sub):
    p = sub.add_parser("key", help="the V2X SecOC key two processes share: `hil key new FILE`")
    s = p.add_subparsers(dest="key_command", metavar="ACTION", required=True)
    c = s.add_parser("new", help="write a random 128-bit key (hex, mode 0600) for $HIL_V2X_KEY_FILE")
    c.add_argument("file", metavar="FILE", help="where to write it, e.g. ~/.config/hil/v2x.key")
    c.add_argument("--force", action="store_true", help="replace an existing file")
    c.set_defaults(func=cmd_key_new)
