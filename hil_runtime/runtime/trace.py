"""Per-tick traces: named float columns, appended once per tick, saved as ``.npz``.

Values are floats (bools and ints are stored as floats too). A column that appears later or
is missing in some rows is NaN there. Traces are what the determinism tests compare bit for bit.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


class Trace:
    def __init__(self):
        self._names: dict[str, None] = {}
        self._rows: list[dict] = []

    def append(self, row: dict) -> None:
        for n in row:
            if n not in self._names:
                self._names[n] = None
        self._rows.append(row)

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def arrays(self) -> dict[str, np.ndarray]:
        nan = float("nan")
        return {n: np.fromiter((float(r.get(n, nan)) for r in self._rows), dtype=float, count=len(self._rows))
                for n in self._names}

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        np.savez(p, **self.arrays())
        return p


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}
