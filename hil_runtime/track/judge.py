"""Judge a driven trajectory on a track: cones hit, lane exits, lateral deviation from the path.

The car is a rectangle length x width, rotated by yaw, around its reference point (the point whose
(x, y) is logged, normally the CoG); ``ref_to_front_m`` is the distance from it to the front bumper
(default: length / 2). A cone (a disc of ``cone_radius_m``) is hit if it overlaps the rectangle at
any sample; each cone counts once. The lane is left when any corner is outside the lane limits.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .courses import Track
from .refpath import CarBody


@dataclass(frozen=True)
class JudgeResult:
    cones_hit: int
    hit_cone_indices: tuple          # indices into track.cones_xy
    first_hit_sample: Optional[int]
    left_lane: bool
    lane_exit_samples: tuple         # sample indices with a corner outside the lane
    first_lane_exit_xy: Optional[tuple]   # the offending corner (x, y) at the first exit [m]
    max_outside_m: float             # worst distance of a corner beyond a lane limit [m] (0: never)
    max_lateral_deviation_m: float   # max |lateral offset| of the reference point from track.path
    max_lateral_deviation_s_m: float # where (s along track.path)


def car_corners(x, y, yaw, length_m: float, width_m: float, ref_to_front_m: Optional[float] = None) -> np.ndarray:
    """Corners (T, 4, 2) in order front-left, front-right, rear-right, rear-left [m]."""
    x, y, yaw = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, yaw))
    f = 0.5 * length_m if ref_to_front_m is None else ref_to_front_m
    r = length_m - f
    h = 0.5 * width_m
    lx = np.array([f, f, -r, -r])
    ly = np.array([h, -h, -h, h])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack((x[:, None] + c * lx - s * ly, y[:, None] + s * lx + c * ly), axis=-1)


def cones_hit_mask(cones_xy, x, y, yaw, body: CarBody, cone_radius_m: float = 0.1,
                   chunk: int = 2048) -> np.ndarray:
    """Boolean (T, M): cone m overlaps the car rectangle ``body`` at sample t (exact disc-rectangle test)."""
    cones = np.asarray(cones_xy, dtype=float).reshape(-1, 2)
    x, y, yaw = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, yaw))
    f = body.front_m
    r = body.length_m - f
    h = 0.5 * body.width_m
    out = np.zeros((x.size, cones.shape[0]), dtype=bool)
    if cones.shape[0] == 0:
        return out
    for a in range(0, x.size, chunk):
        sl = slice(a, a + chunk)
        dx = cones[None, :, 0] - x[sl, None]
        dy = cones[None, :, 1] - y[sl, None]
        c, s = np.cos(yaw[sl])[:, None], np.sin(yaw[sl])[:, None]
        lx = c * dx + s * dy
        ly = -s * dx + c * dy
        px = np.clip(lx, -r, f)
        py = np.clip(ly, -h, h)
        out[sl] = (lx - px) ** 2 + (ly - py) ** 2 <= cone_radius_m ** 2
    return out


def lane_outside_m(track: Track, corners: np.ndarray, s_hint=None) -> np.ndarray:
    """How far each corner (T, 4, 2) is beyond a lane limit [m], (T, 4); 0 inside or unbounded."""
    pts = corners.reshape(-1, 2)
    hint = None if s_hint is None else np.repeat(np.asarray(s_hint, dtype=float), corners.shape[1])
    s, lat = track.lane_axis.project_many(pts[:, 0], pts[:, 1], s_hint=hint)
    ax = track.lane_axis.s_m
    inside_axis = (s >= ax[0]) & (s <= ax[-1])
    i = np.clip(np.rint(np.interp(s, ax, np.arange(ax.size))).astype(int), 0, ax.size - 1)
    lo, hi = track.lane_right_m[i], track.lane_left_m[i]
    over = np.maximum(np.nan_to_num(lo - lat, nan=0.0), np.nan_to_num(lat - hi, nan=0.0))
    over = np.where(inside_axis, np.maximum(over, 0.0), 0.0)
    return over.reshape(corners.shape[:2])


def judge(track: Track, x, y, yaw, length_m: float, width_m: float,
          ref_to_front_m: Optional[float] = None, cone_radius_m: float = 0.1) -> JudgeResult:
    """Judge the trajectory (arrays over time: x [m], y [m], yaw [rad]) of a car on ``track``."""
    x, y, yaw = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, yaw))
    hits = cones_hit_mask(track.cones_xy, x, y, yaw, CarBody(length_m, width_m, ref_to_front_m), cone_radius_m)
    hit_idx = tuple(int(i) for i in np.flatnonzero(hits.any(axis=0)))
    rows = np.flatnonzero(hits.any(axis=1))
    s_path, lat = track.path.project_many(x, y)
    k = int(np.argmax(np.abs(lat))) if lat.size else 0
    corners = car_corners(x, y, yaw, length_m, width_m, ref_to_front_m)
    s_axis, _ = track.lane_axis.project_many(x, y)
    over = lane_outside_m(track, corners, s_hint=s_axis)
    bad = np.flatnonzero(over.max(axis=1) > 0.0)
    first_xy = None
    if bad.size:
        c = int(np.argmax(over[bad[0]]))
        first_xy = (float(corners[bad[0], c, 0]), float(corners[bad[0], c, 1]))
    return JudgeResult(
        cones_hit=len(hit_idx), hit_cone_indices=hit_idx,
        first_hit_sample=int(rows[0]) if rows.size else None,
        left_lane=bool(bad.size), lane_exit_samples=tuple(int(b) for b in bad),
        first_lane_exit_xy=first_xy, max_outside_m=float(over.max()) if over.size else 0.0,
        max_lateral_deviation_m=float(abs(lat[k])) if lat.size else 0.0,
        max_lateral_deviation_s_m=float(s_path[k]) if lat.size else 0.0,
    )


__all__ = ["CarBody", "JudgeResult", "judge", "car_corners", "cones_hit_mask", "lane_outside_m"]
