"""Per-tick traces: named float columns, appended once per tick, saved as ``.npz``.

Values are floats (bools and ints are stored as floats too). A column that appears later or is
missing in some rows is NaN there. Columns are ``array('d')``: 8 bytes per value, so an hour at
100 Hz with 60 columns is ~170 MB, not the GBs of per-row dicts. With ``spill_dir`` the rows go
to disk every ``chunk_rows`` (one ``.npz`` per chunk) and memory stays bounded however long the run
(a replay of a long log); ``save`` then writes the ``.npz`` one column at a time. Traces are what
the determinism tests compare bit for bit.
"""
from __future__ import annotations

import shutil
import zipfile
from array import array
from pathlib import Path

import numpy as np

NAN = float("nan")


class Trace:
    def __init__(self, spill_dir: str | Path | None = None, chunk_rows: int = 20_000):
        self._cols: dict[str, array] = {}
        self._n = 0                      # rows in memory
        self._spilled = 0                # rows on disk
        self._chunks: list[Path] = []
        self.spill_dir = Path(spill_dir) if spill_dir is not None else None
        self.chunk_rows = chunk_rows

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
        if self.spill_dir is not None and self._n >= self.chunk_rows:
            self._spill()

    def _spill(self) -> None:
        self.spill_dir.mkdir(parents=True, exist_ok=True)
        p = self.spill_dir / f"chunk_{len(self._chunks):05d}.npz"
        np.savez(p, **{name: np.frombuffer(col, dtype=float) for name, col in self._cols.items()})
        self._chunks.append(p)
        self._spilled += self._n
        self._cols = {name: array("d") for name in self._cols}
        self._n = 0

    def __len__(self) -> int:
        return self._spilled + self._n

    @property
    def names(self) -> list[str]:
        return list(self._cols)

    def column(self, name: str) -> np.ndarray:
        """One column over every row (spilled chunks first; NaN where a chunk lacks it)."""
        parts = []
        for p in self._chunks:
            with np.load(p) as f:
                parts.append(f[name] if name in f.files else np.full(_rows(f), NAN))
        col = self._cols.get(name)
        parts.append(np.frombuffer(col, dtype=float).copy() if col is not None else np.full(self._n, NAN))
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: self.column(name) for name in self._cols}

    def save(self, path: str | Path) -> Path:
        """``.npz`` of every column (``np.load`` reads it); spilled chunks are merged and removed."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_name(p.name + ".npz")
        with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            for name in self._cols:
                with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, self.column(name), allow_pickle=False)
        if self._chunks:
            shutil.rmtree(self.spill_dir, ignore_errors=True)
            self._chunks = []
        return p


def _rows(npz) -> int:
    return len(npz[npz.files[0]]) if npz.files else 0


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}
