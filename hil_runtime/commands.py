"""Registration of the `hil` sub-commands beyond `dbc` (each handler imports its module lazily)."""
from __future__ import annotations

REGISTER: list = []
