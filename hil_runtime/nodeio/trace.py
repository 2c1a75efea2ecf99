"""Per-tick traces: named float columns, appended once per tick, saved as ``.npz``.

Values are floats (bools and ints are stored as floats too). A column that appears later or is
missing in some rows is NaN there. Columns are ``array('d')``: 8 bytes per value, so an hour at
100 Hz with 60 columns is ~170 MB, not the GBs of per-row dicts. Traces are what the
determinism tests compare bit for bit.
"""
from __future__ import annotations

from array import array
from pathlib import Path

import numpy as np

NAN = float("nan")


class Trace:
    def __init__(self):
        self._cols: dict[str, array] = {}
        self._n = 0

    def append(self, row: dict) -> None:
        n = self._n
        cols = self._cols
        for name, value in row.items():
            col = cols.get(name)
            if col is None:
                col = cols[name] = array("d", [NAN]) * n
            col.append(float(value))
        if len(row) != len(cols):          # a column this row does not have
            for col in cols.values():
                if len(col) == n:
                    col.append(NAN)
        self._n = n + 1

    def __len__(self) -> int:
        return self._n

    @property
    def names(self) -> list[str]:
        return list(self._cols)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.frombuffer(col, dtype=float).copy() for name, col in self._cols.items()}

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        np.savez(p, **self.arrays())
        return p


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}
