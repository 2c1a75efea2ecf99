"""A planar reference path, densely sampled along its arc length s.

Built from segments (straight, arc, clothoid: curvature linear in s inside each segment) starting
at a pose, or from a list of points. ISO 8855 axes: x forward, y left, heading counter-clockwise
positive, curvature positive when turning left. Beyond its ends the path continues as a straight
line along the end tangents (curvature 0 there).

``Path.curvature_at`` is the curvature map K_ref,fut = f_K(S_fut) of the paper, eq. (17).
"""
from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from typing import NamedTuple, Optional, Sequence

import numpy as np

DEFAULT_STEP_M = 0.1


def wrap_angle(a):
    """Wrap angle(s) to [-pi, pi) [rad]."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _searchsorted1(sorted_list: list, v: float) -> int:
    """``np.searchsorted(arr, v)`` (side left) of one float in the list of ``arr``: NaN sorts last as in numpy."""
    return bisect_left(sorted_list, v) if v == v else len(sorted_list)


def _wrap1(a: float) -> float:
    """``wrap_angle`` of one float [rad]: Python's float ``%`` is numpy's remainder (same IEEE result)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Segment:
    """One piece of a path; curvature varies linearly from k_start to k_end over length_m.

    Use the constructors ``straight``, ``arc``, ``clothoid`` rather than the fields directly.
    """
    length_m: float
    k_start_1pm: float
    k_end_1pm: float

    @staticmethod
    def straight(length_m: float) -> "Segment":
        return Segment(float(length_m), 0.0, 0.0)

    @staticmethod
    def arc(radius_m: Optional[float] = None, angle_rad: Optional[float] = None, *,
            length_m: Optional[float] = None, curvature_1pm: Optional[float] = None) -> "Segment":
        """Circular arc. Give (radius_m > 0, signed angle_rad; + = left turn) or
        (signed curvature_1pm, length_m) or (radius_m, length_m; left turn)."""
        if curvature_1pm is None:
            if radius_m is None or radius_m <= 0:
                raise ValueError("arc: expected radius_m > 0 or curvature_1pm")
            sign = 1.0 if angle_rad is None else math.copysign(1.0, angle_rad)
            curvature_1pm = sign / radius_m
        if length_m is None:
            if angle_rad is None or curvature_1pm == 0:
                raise ValueError("arc: expected angle_rad or length_m")
            length_m = abs(angle_rad / curvature_1pm)
        return Segment(float(length_m), float(curvature_1pm), float(curvature_1pm))

    @staticmethod
    def clothoid(length_m: float, k_start_1pm: float, k_end_1pm: float) -> "Segment":
        return Segment(float(length_m), float(k_start_1pm), float(k_end_1pm))


class Pose(NamedTuple):
    x_m: np.ndarray | float
    y_m: np.ndarray | float
    heading_rad: np.ndarray | float


class Projection(NamedTuple):
    s_m: float                 # arc length of the closest point (may be < 0 or > length beyond the ends)
    lateral_offset_m: float    # signed distance from the path, left positive
    heading_error_rad: float   # wrap(yaw - path heading); nan when no yaw was given


@dataclass(frozen=True, eq=False)
class Path:
    """Densely sampled path. Arrays are 1-D, same length, s strictly increasing from 0."""
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray      # continuous (unwrapped)
    curvature_1pm: np.ndarray

    def __post_init__(self):
        for name in ("s_m", "x_m", "y_m", "heading_rad", "curvature_1pm"):
            arr = np.asarray(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        n = self.s_m.size
        if n < 2 or any(getattr(self, k).shape != (n,) for k in ("x_m", "y_m", "heading_rad", "curvature_1pm")):
            raise ValueError("Path: arrays must be 1-D, of equal length >= 2")
        if np.any(np.diff(self.s_m) <= 0):
            raise ValueError("Path: s_m must be strictly increasing")
        # the samples as Python floats, for the scalar queries at 100 Hz (same values, no numpy per call)
        for name in ("s_m", "x_m", "y_m", "heading_rad", "curvature_1pm"):
            object.__setattr__(self, f"_{name}", getattr(self, name).tolist())
        object.__setattr__(self, "_ds_m", float(self.s_m[-1]) / (n - 1))     # mean sample spacing [m]

    # ---- construction -------------------------------------------------------------------------
    @staticmethod
    def from_segments(segments: Sequence[Segment], x0_m: float = 0.0, y0_m: float = 0.0,
                      heading0_rad: float = 0.0, step_m: float = DEFAULT_STEP_M) -> "Path":
        """Integrate the segments exactly in heading (Simpson in position); every segment end is a
        sample; at a joint the sample takes the next segment's start curvature."""
        if not segments:
            raise ValueError("Path.from_segments: no segments")
        s_all, x_all, y_all, h_all, k_all = [np.zeros(1)], [np.array([x0_m])], [np.array([y0_m])], \
            [np.array([heading0_rad])], [np.array([segments[0].k_start_1pm])]
        s0, x0, y0, h0 = 0.0, float(x0_m), float(y0_m), float(heading0_rad)
        for seg in segments:
            L = seg.length_m
            if not L > 0:
                raise ValueError(f"Path.from_segments: segment length must be > 0, got {L}")
            n = max(1, int(math.ceil(L / step_m - 1e-9)))
            u = np.linspace(0.0, L, n + 1)
            dk = (seg.k_end_1pm - seg.k_start_1pm) / L

            def head(v, _h0=h0, _k0=seg.k_start_1pm, _dk=dk):
                return _h0 + _k0 * v + 0.5 * _dk * v * v

            h = head(u)
            hm = head(0.5 * (u[:-1] + u[1:]))
            du = np.diff(u)
            dx = du * (np.cos(h[:-1]) + 4.0 * np.cos(hm) + np.cos(h[1:])) / 6.0
            dy = du * (np.sin(h[:-1]) + 4.0 * np.sin(hm) + np.sin(h[1:])) / 6.0
            xs = x0 + np.concatenate(([0.0], np.cumsum(dx)))
            ys = y0 + np.concatenate(([0.0], np.cumsum(dy)))
            ks = seg.k_start_1pm + dk * u
            k_all[-1][-1] = seg.k_start_1pm  # joint takes the new segment's start curvature
            s_all.append(s0 + u[1:]); x_all.append(xs[1:]); y_all.append(ys[1:])
            h_all.append(h[1:]); k_all.append(ks[1:])
            s0, x0, y0, h0 = s0 + L, float(xs[-1]), float(ys[-1]), float(h[-1])
        return Path(np.concatenate(s_all), np.concatenate(x_all), np.concatenate(y_all),
                    np.concatenate(h_all), np.concatenate(k_all))

    @staticmethod
    def from_points(x_m, y_m, heading_rad=None, curvature_1pm=None,
                    step_m: Optional[float] = DEFAULT_STEP_M) -> "Path":
        """Path through points (polyline arc length). Heading and curvature are taken from the
        arguments when given (e.g. analytic), else from finite differences. With ``step_m`` the
        result is resampled uniformly in s (linear interpolation); ``None`` keeps the points."""
        x = np.asarray(x_m, dtype=float)
        y = np.asarray(y_m, dtype=float)
        keep = np.concatenate(([True], np.hypot(np.diff(x), np.diff(y)) > 1e-12))
        x, y = x[keep], y[keep]
        if x.size < 2:
            raise ValueError("Path.from_points: need at least 2 distinct points")
        s = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
        if heading_rad is None:
            h = np.unwrap(np.arctan2(np.gradient(y, s), np.gradient(x, s)))
        else:
            h = np.unwrap(np.asarray(heading_rad, dtype=float)[keep])
        k = np.gradient(h, s) if curvature_1pm is None else np.asarray(curvature_1pm, dtype=float)[keep]
        if step_m is not None:
            n = max(1, int(math.ceil(s[-1] / step_m - 1e-9)))
            su = np.linspace(0.0, s[-1], n + 1)
            x, y, h, k = (np.interp(su, s, a) for a in (x, y, h, k))
            s = su
        return Path(s, x, y, h, k)

    # ---- queries ------------------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def curvature_at(self, s_m):
        """Curvature [1/m] at arc length(s) ``s_m`` (scalar or array): linear interpolation,
        0 beyond the ends. This is the map f_K of eq. (17)."""
        k = np.interp(s_m, self.s_m, self.curvature_1pm, left=0.0, right=0.0)
        return float(k) if np.ndim(k) == 0 else k

    def pose_at(self, s_m) -> Pose:
        """(x, y, heading) at arc length(s) ``s_m``; straight extrapolation beyond the ends."""
        s = np.asarray(s_m, dtype=float)
        x = np.interp(s, self.s_m, self.x_m)
        y = np.interp(s, self.s_m, self.y_m)
        h = np.interp(s, self.s_m, self.heading_rad)
        for end, sel in ((0, s < self.s_m[0]), (-1, s > self.s_m[-1])):
            if np.any(sel):
                d = s - self.s_m[end]
                he = self.heading_rad[end]
                x = np.where(sel, self.x_m[end] + d * math.cos(he), x)
                y = np.where(sel, self.y_m[end] + d * math.sin(he), y)
        if s.ndim == 0:
            return Pose(float(x), float(y), float(h))
        return Pose(x, y, h)

    def project(self, x_m: float, y_m: float, s_hint: Optional[float] = None,
                yaw_rad: Optional[float] = None, window_m: float = 5.0) -> Projection:
        """Closest point of the path to (x, y). With ``s_hint`` only samples within ``window_m``
        of it are searched (O(window), for 100 Hz use); if the best sample lies on the window's
        edge the search falls back to the whole path. Without a hint: global search."""
        n = self.s_m.size
        if s_hint is None:
            lo, hi = 0, n
        else:
            c = _searchsorted1(self._s_m, s_hint)
            w = int(window_m / max(self._ds_m, 1e-9)) + 2
            lo, hi = max(0, c - w), min(n, c + w + 1)
        # squared distances (x - x_m)^2 + (y - y_m)^2 of the searched samples, in place: the same
        # IEEE values as the plain expression with fewer temporaries; the first minimum, as np.argmin
        d2 = self.x_m[lo:hi] - x_m
        d2 *= d2
        dy = self.y_m[lo:hi] - y_m
        dy *= dy
        d2 += dy
        j = int(d2.argmin())
        i = lo + j
        if s_hint is not None and ((j == 0 and lo > 0) or (j == hi - lo - 1 and hi < n)):
            return self.project(x_m, y_m, None, yaw_rad)
        s = self._refine(i, x_m, y_m)
        ds_max = self._ds_m
        for _ in range(2):   # Newton on the tangential error (removes the chord error off curves)
            px, py, ph, k = self._pose1(s)
            c, sn = math.cos(ph), math.sin(ph)
            tang = (x_m - px) * c + (y_m - py) * sn
            den = 1.0 - k * (-(x_m - px) * sn + (y_m - py) * c)
            s += min(max(tang / den if den > 0.1 else tang, -ds_max), ds_max)
        px, py, ph, _ = self._pose1(s)
        lat = -(x_m - px) * math.sin(ph) + (y_m - py) * math.cos(ph)
        he = _wrap1(yaw_rad - ph) if yaw_rad is not None else float("nan")
        return Projection(float(s), float(lat), he)

    def _pose1(self, s: float) -> tuple:
        """Scalar (x, y, heading, curvature) at s; fast path of pose_at/curvature_at."""
        sa = self._s_m
        if s <= sa[0] or s >= sa[-1]:
            e = 0 if s <= sa[0] else len(sa) - 1
            d, h = s - sa[e], self._heading_rad[e]
            return (self._x_m[e] + d * math.cos(h), self._y_m[e] + d * math.sin(h), h,
                    self._curvature_1pm[e] if d == 0.0 else 0.0)
        i = _searchsorted1(sa, s)
        a = i - 1
        t = (s - sa[a]) / (sa[i] - sa[a])
        x, y, h, k = self._x_m, self._y_m, self._heading_rad, self._curvature_1pm
        return (x[a] + t * (x[i] - x[a]), y[a] + t * (y[i] - y[a]), h[a] + t * (h[i] - h[a]),
                k[a] + t * (k[i] - k[a]))

    def _refine(self, i: int, x: float, y: float) -> float:
        """Project onto the chords next to sample i; extends beyond the ends along the tangent."""
        sa, xa, ya = self._s_m, self._x_m, self._y_m
        n = len(sa)
        best = (math.inf, sa[i])
        for a in (i - 1, i):
            if a < 0 or a + 1 >= n:
                continue
            ax, ay = xa[a], ya[a]
            ex, ey = xa[a + 1] - ax, ya[a + 1] - ay
            L2 = ex * ex + ey * ey
            t = ((x - ax) * ex + (y - ay) * ey) / L2
            lo_t = -math.inf if a == 0 else 0.0
            hi_t = math.inf if a + 1 == n - 1 else 1.0
            t = min(max(t, lo_t), hi_t)
            d2 = (ax + t * ex - x) ** 2 + (ay + t * ey - y) ** 2
            if d2 < best[0]:
                best = (d2, sa[a] + t * (sa[a + 1] - sa[a]))
        return best[1]

    def project_many(self, x_m, y_m, s_hint=None, window_m: float = 6.0, chunk: int = 512) -> tuple:
        """Vectorised projection of many points: returns (s_m, lateral_offset_m) arrays.
        ``s_hint`` (array, same shape) restricts each search to +-window_m; else global."""
        x = np.asarray(x_m, dtype=float).ravel()
        y = np.asarray(y_m, dtype=float).ravel()
        n = self.s_m.size
        idx = np.empty(x.size, dtype=int)
        if s_hint is None:
            for a in range(0, x.size, chunk):
                d2 = (self.x_m[None, :] - x[a:a + chunk, None]) ** 2 + (self.y_m[None, :] - y[a:a + chunk, None]) ** 2
                idx[a:a + chunk] = np.argmin(d2, axis=1)
        else:
            w = int(window_m / (self.length_m / (n - 1))) + 2
            c = np.searchsorted(self.s_m, np.asarray(s_hint, dtype=float).ravel())
            cand = np.clip(c[:, None] + np.arange(-w, w + 1)[None, :], 0, n - 1)
            d2 = (self.x_m[cand] - x[:, None]) ** 2 + (self.y_m[cand] - y[:, None]) ** 2
            idx = cand[np.arange(x.size), np.argmin(d2, axis=1)]
        # refine on the two neighbouring chords
        best_s = self.s_m[idx].copy()
        best_d2 = np.full(x.size, np.inf)
        for a in (idx - 1, idx):
            ok = (a >= 0) & (a + 1 < n)
            a = np.clip(a, 0, n - 2)
            ax, ay = self.x_m[a], self.y_m[a]
            ex, ey = self.x_m[a + 1] - ax, self.y_m[a + 1] - ay
            t = ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)
            t = np.clip(t, np.where(a == 0, -np.inf, 0.0), np.where(a + 1 == n - 1, np.inf, 1.0))
            d2 = np.where(ok, (ax + t * ex - x) ** 2 + (ay + t * ey - y) ** 2, np.inf)
            better = d2 < best_d2
            best_d2 = np.where(better, d2, best_d2)
            best_s = np.where(better, self.s_m[a] + t * (self.s_m[a + 1] - self.s_m[a]), best_s)
        best_s = self._newton(best_s, x, y)
        px, py, ph = self.pose_at(best_s)
        lat = -(x - px) * np.sin(ph) + (y - py) * np.cos(ph)
        return best_s, lat

    def _newton(self, s: np.ndarray, x: np.ndarray, y: np.ndarray, iters: int = 2) -> np.ndarray:
        """Newton steps on the tangential error with interpolated heading/curvature; removes the
        chord error for points off a curved path. Steps are limited to one sample spacing."""
        ds_max = self.length_m / (self.s_m.size - 1)
        for _ in range(iters):
            px, py, ph = self.pose_at(s)
            c, sn = np.cos(ph), np.sin(ph)
            tang = (x - px) * c + (y - py) * sn
            lat = -(x - px) * sn + (y - py) * c
            k = np.interp(s, self.s_m, self.curvature_1pm, left=0.0, right=0.0)
            den = 1.0 - k * lat
            step = np.where(den > 0.1, tang / np.maximum(den, 0.1), tang)
            s = s + np.clip(step, -ds_max, ds_max)
        return s

    def offset_polyline(self, offset_m) -> np.ndarray:
        """Points (N, 2) at lateral offset(s) ``offset_m`` (left positive) from the samples."""
        off = np.broadcast_to(np.asarray(offset_m, dtype=float), self.s_m.shape)
        return np.column_stack((self.x_m - off * np.sin(self.heading_rad),
                                self.y_m + off * np.cos(self.heading_rad)))


__all__ = ["Path", "Segment", "Pose", "Projection", "wrap_angle", "DEFAULT_STEP_M"]
