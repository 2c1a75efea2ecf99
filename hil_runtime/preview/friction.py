"""Friction map mu(S): tyre-road friction ahead as a function of travelled distance S.

A static base map (piecewise constant: programmed a priori, or the nominal mu when nothing is
known) plus V2X patches received live on the bus. A patch with an id already known replaces the
old one; a patch of length 0 removes it; a patch not refreshed within the expiry is dropped.
Patches win over the base map where they overlap (newest id last). ``mu_at_min`` is the map
eroded by a position uncertainty: the lowest mu within +-margin of each distance, so a preview
placed up to ``margin`` metres off still sees a friction drop in time.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

NOMINAL_MU = 1.0   # [-] assumed where nothing is known (dry tarmac)


@dataclass(frozen=True)
class FrictionPatch:
    patch_id: int
    start_m: float
    length_m: float
    mu: float


class FrictionMap:
    def __init__(self, segments: list[tuple[float, float]] | None = None, default_mu: float = NOMINAL_MU):
        """``segments``: [(start_m, mu), ...] sorted by start; mu holds until the next start."""
        segs = sorted(segments or [(0.0, default_mu)])
        self.a_priori = bool(segments)             # a map given before the run (else the nominal mu + V2X)
        self._starts = np.array([s for s, _ in segs], dtype=float)
        self._mus = np.array([m for _, m in segs], dtype=float)
        self._starts_list, self._mus_list = self._starts.tolist(), self._mus.tolist()   # for mu_at1
        self._patches: dict[int, FrictionPatch] = {}
        self._received: dict[int, float] = {}      # patch id -> time it was last received [s]
        self._eroded: tuple | None = None          # (version, margin, starts, padded mus) of mu_at_min
        self._plain: tuple | None = None           # (version, starts, padded mus) of lookup_table(0)
        self.version = 0  # bumps on every change, so users can tell the map moved

    def apply_patch(self, patch: FrictionPatch, t_s: float | None = None) -> bool:
        """Add, replace or (length 0) remove a patch, received at ``t_s`` [s]; True when the map changed."""
        if t_s is not None:
            self._received[patch.patch_id] = t_s
        if patch.length_m <= 0.0:
            changed = self._patches.pop(patch.patch_id, None) is not None
            self._received.pop(patch.patch_id, None)
        else:
            changed = self._patches.get(patch.patch_id) != patch
            self._patches[patch.patch_id] = patch
        if changed:
            self.version += 1
        return changed

    def expire(self, t_s: float, max_age_s: float) -> list[int]:
        """Drop the patches not received within ``max_age_s`` before ``t_s`` [s]; the ids dropped."""
        old = [i for i, t in self._received.items() if t_s - t > max_age_s]
        for i in old:
            del self._received[i]
            self._patches.pop(i, None)
        if old:
            self.version += 1
        return old

    def patch(self, patch_id: int) -> FrictionPatch | None:
        """The patch held under ``patch_id``, if any."""
        return self._patches.get(patch_id)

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

    def pieces(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole map (base and patches) as piecewise-constant (starts [m], mu [-])."""
        edges = set(self._starts_list)
        for p in self._patches.values():
            edges.update((p.start_m, p.start_m + p.length_m))
        starts = np.array(sorted(edges))
        return starts, self.mu_at(starts)

    def mu_at_min(self, s_m, margin_m: float) -> np.ndarray:
        """The lowest mu [-] within [s - margin, s + margin] of each distance ``s_m`` [m] (margin 0: ``mu_at``)."""
        if margin_m <= 0.0:
            return self.mu_at(s_m)
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        return self.mu_at_min_into(s, margin_m, np.empty_like(s))

    def mu_at_min_into(self, s_m: np.ndarray, margin_m: float, out: np.ndarray) -> np.ndarray:
        """``mu_at_min`` of the distances ``s_m`` [m] (a float array of any shape) written into ``out`` (the same
        shape) [-] and returned: one searchsorted over every distance and one take (the per-tick lookup; margin
        <= 0: ``mu_at``'s values from its table)."""
        edges, padded = self.lookup_table(margin_m)
        # every index is in range ("clip": no checked, buffered take)
        return padded.take(edges.searchsorted(s_m, side="right"), out=out, mode="clip")

    def lookup_table(self, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(edges [m], mu [-], one longer): ``mu_at_min(s, margin_m)`` = mu[number of edges <= s] for every s, the
        whole lookup as a table (for compiled code); margin <= 0: the map itself (``pieces``). Cached with the
        map's version and the margin; do not write into it."""
        if margin_m > 0.0:
            return self._eroded_table(margin_m)
        e = self._plain
        if e is None or e[0] != self.version:
            starts, mus = self.pieces()
            # before the first edge no patch applies: the base map's first mu (as mu_at)
            e = self._plain = (self.version, starts, np.concatenate([self._mus[:1], mus]))
        return e[1], e[2]

    def _eroded_table(self, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The map eroded by ``margin_m`` > 0 [m] (``eroded_pieces``) as (starts [m], mu [-] with its first entry
        repeated in front: entry i is piece i - 1, piece 0 before the first start, so a searchsorted index needs
        no shift), cached until the map or the margin changes."""
        e = self._eroded
        if e is None or e[0] != self.version or e[1] != margin_m:
            edges, mus = eroded_pieces(*self.pieces(), margin_m)
            e = self._eroded = (self.version, margin_m, edges, np.concatenate([mus[:1], mus]))
        return e[2], e[3]


def eroded_pieces(starts: np.ndarray, mus: np.ndarray, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-constant map (starts, mu) -> the map of min mu over [s - margin, s + margin] (same form).

    Vectorised (one ``minimum.reduceat`` over every window): it runs in the loop whenever a V2X patch changes
    the map, and a long road has thousands of pieces."""
    edges = np.unique(np.concatenate([starts - margin_m, starts + margin_m]))
    ends = np.append(edges[1:], edges[-1] + 2.0 * margin_m)
    c = 0.5 * (edges + ends)                           # the window of any s in [a, b) meets the same pieces
    lo = np.maximum(np.searchsorted(starts, c - margin_m, side="right") - 1, 0)
    hi = np.maximum(np.searchsorted(starts, c + margin_m, side="right") - 1, 0)
    bounds = np.empty(2 * len(edges), dtype=np.intp)   # [lo_0, hi_0 + 1, lo_1, hi_1 + 1, ...]
    bounds[0::2], bounds[1::2] = lo, hi + 1
    padded = np.append(np.asarray(mus, float), np.inf)  # hi + 1 may be one past the last piece
    return edges, np.minimum.reduceat(padded, bounds)[0::2]
