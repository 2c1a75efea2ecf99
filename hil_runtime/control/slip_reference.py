"""Reference slip ratio sigma_ref = f(mu, F_z) (paper eq. 8) as a bilinear table.

The table (configs/tables/slip_reference_<vehicle>.yaml, written by
tools/make_slip_reference_table.py) holds, for each road friction mu (= the tyre's mu_scale)
and vertical load F_z, the slip ratio sigma = s / (omega R) at the peak of the pure
longitudinal Magic Formula force, times a margin < 1. Evaluation clamps to the grid edges.
The same table is evaluated in numpy (``value``) and in casadi SX (``casadi_expr``).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from ..config.loader import ConfigError, load_dataclass
from ..paths import configs_dir


@dataclass(frozen=True)
class SlipReferenceTable:
    mu: list[float]                  # road friction grid [-], increasing
    fz_N: list[float]                # vertical load grid [N], increasing
    sigma_ref: list[list[float]]     # [len(fz_N)][len(mu)] slip ratio [-]
    margin: float = 0.8              # applied factor (informative)
    vehicle: str = ""
    slip_definition: str = "sigma = s / (omega R)"
    note: str = ""

    def validate(self):
        if len(self.mu) < 2 or np.any(np.diff(self.mu) <= 0):
            return ("mu", "expected at least 2 increasing values")
        if len(self.fz_N) < 2 or np.any(np.diff(self.fz_N) <= 0):
            return ("fz_N", "expected at least 2 increasing values")
        if len(self.sigma_ref) != len(self.fz_N) or any(len(r) != len(self.mu) for r in self.sigma_ref):
            return ("sigma_ref", f"expected {len(self.fz_N)} rows of {len(self.mu)} values")

    def value(self, mu, fz_N):
        """sigma_ref for arrays/scalars mu, fz_N (numpy, bilinear, clamped; broadcast)."""
        mu, fz = np.broadcast_arrays(np.asarray(mu, float), np.asarray(fz_N, float))
        gm, gf, tab = np.asarray(self.mu), np.asarray(self.fz_N), np.asarray(self.sigma_ref)
        mu = np.clip(mu, gm[0], gm[-1])
        fz = np.clip(fz, gf[0], gf[-1])
        i = np.clip(np.searchsorted(gm, mu, side="right") - 1, 0, len(gm) - 2)
        j = np.clip(np.searchsorted(gf, fz, side="right") - 1, 0, len(gf) - 2)
        a = (mu - gm[i]) / (gm[i + 1] - gm[i])
        b = (fz - gf[j]) / (gf[j + 1] - gf[j])
        v = ((1 - a) * (1 - b) * tab[j, i] + a * (1 - b) * tab[j, i + 1]
             + (1 - a) * b * tab[j + 1, i] + a * b * tab[j + 1, i + 1])
        return v if v.ndim else float(v)

    @cached_property
    def _rows(self):
        return [float(f) for f in self.fz_N], [np.asarray(r, float) for r in self.sigma_ref]

    def row_at(self, fz_N: float) -> np.ndarray:
        """sigma_ref over the mu grid at one load (bilinear in fz, clamped): for np.interp over mu."""
        gf, rows = self._rows
        fz = min(max(float(fz_N), gf[0]), gf[-1])
        j = min(max(bisect.bisect_right(gf, fz) - 1, 0), len(gf) - 2)
        b = (fz - gf[j]) / (gf[j + 1] - gf[j])
        return (1 - b) * rows[j] + b * rows[j + 1]

    def casadi_expr(self, mu, fz_N):
        """The same bilinear interpolation as a casadi SX expression of scalars mu, fz_N."""
        mu_c = ca.fmin(ca.fmax(mu, self.mu[0]), self.mu[-1])
        fz_c = ca.fmin(ca.fmax(fz_N, self.fz_N[0]), self.fz_N[-1])
        rows = ca.vertcat(*[ca.pw_lin(mu_c, ca.DM(self.mu), ca.DM(r)) for r in self.sigma_ref])
        return ca.pw_lin(fz_c, ca.DM(self.fz_N), rows)


def load_slip_reference(path: str | Path) -> SlipReferenceTable:
    """Load a table; a path under ``configs/`` resolves in a checkout or an installed package."""
    p = Path(path)
    if not p.exists() and "configs" in p.parts:
        rel = p.parts[len(p.parts) - p.parts[::-1].index("configs"):]   # the part after the last "configs"
        if configs_dir().joinpath(*rel).exists():
            p = configs_dir().joinpath(*rel)
    if not p.exists():
        raise ConfigError(str(p), "", "slip reference table not found (run tools/make_slip_reference_table.py)")
    return load_dataclass(SlipReferenceTable, p)


__all__ = ["SlipReferenceTable", "load_slip_reference"]
