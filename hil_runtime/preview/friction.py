"""Friction map mu(S): tyre-road friction ahead as a function of travelled distance S.

A static base map (piecewise constant, from the scenario config) plus V2X patches received
live on the bus. A patch with an id already known replaces the old one; a patch of length 0
removes it. Patches win over the base map where they overlap (newest id last).
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrictionPatch:
    patch_id: int
    start_m: float
    length_m: float
    mu: float


class FrictionMap:
    def __init__(self, segments: list[tuple[float, float]] | None = None, default_mu: float = 1.0):
        """``segments``: [(start_m, mu), ...] sorted by start; mu holds until the next start."""
        segs = sorted(segments or [(0.0, default_mu)])
        self._starts = np.array([s for s, _ in segs], dtype=float)
        self._mus = np.array([m for _, m in segs], dtype=float)
        self._first_mu = float(self._mus[0])
        self._starts_list, self._mus_list = self._starts.tolist(), self._mus.tolist()   # for mu_at1
        self._patches: dict[int, FrictionPatch] = {}
        self.version = 0  # bumps on every change, so users can tell the map moved

    def apply_patch(self, patch: FrictionPatch) -> None:
        if patch.length_m <= 0.0:
            self._patches.pop(patch.patch_id, None)
        else:
            self._patches[patch.patch_id] = patch
        self.version += 1

    @property
    def patches(self) -> list[FrictionPatch]:
        return list(self._patches.values())

    def mu_at(self, s_m) -> np.ndarray:
        """mu at distances ``s_m`` (scalar or array) [-]."""
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        # before the first start the first mu holds: index 0 covers (-inf, starts[1])
        idx = np.searchsorted(self._starts, s, side="right")
        idx -= 1
        np.maximum(idx, 0, out=idx)
        mu = self._mus[idx]
        for p in self._patches.values():
            inside = (s >= p.start_m) & (s < p.start_m + p.length_m)
            mu = np.where(inside, p.mu, mu)
        return mu

    def mu_at1(self, s_m: float) -> float:
        """``mu_at`` of one distance [m] as a float [-], without numpy (the same lookup: NaN past the last start)."""
        i = max(bisect_right(self._starts_list, s_m) - 1, 0)
        mu = self._mus_list[i]
        for p in self._patches.values():
            if p.start_m <= s_m < p.start_m + p.length_m:
                mu = p.mu
        return float(mu)
