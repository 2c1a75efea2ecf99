"""The simulated V2X gateway: the road's friction map broadcast as patches, the way a car receives it.

Every 1/rate_hz s the gateway takes the segments of its map that lie within ``range_m`` ahead of
the car (and the ones under and just behind it) and queues one patch frame per segment; each
frame is lost with probability ``loss`` and released ``latency_s`` later (whole base ticks).
Map errors: every start shifted by ``position_offset_m``, every mu shifted by ``mu_error``, and
``map_segments``: the gateway's own map when it no longer matches the road (a stale map).
Patch ids are the segment indices modulo 256 (a known id replaces the runtime's old patch).
"""
from __future__ import annotations

from collections import deque

import numpy as np

from hil_runtime.config.v2x import MAX_LENGTH_M, V2XGatewayConfig

BEHIND_M = 20.0                 # segments ending up to this far behind the car are still sent [m]


class V2XGateway:
    """Which patches go on the bus at each base tick (values in runtime units, keyed by logical input)."""

    def __init__(self, cfg: V2XGatewayConfig, road_segments, tick_s: float):
        segs = sorted(cfg.map_segments if cfg.map_segments is not None else road_segments)
        self.cfg = cfg
        self._starts = [float(s) for s, _ in segs]
        self._mus = [float(m) for _, m in segs]
        self._period = max(1, round(1.0 / (cfg.rate_hz * tick_s)))   # base ticks between broadcasts
        self._lag = round(cfg.latency_s / tick_s)                      # base ticks of latency
        self._queue: deque = deque()                                   # (release tick, values)
        self._rng = np.random.default_rng([cfg.seed, 3])
        self.sent = 0
        self.lost = 0

    def due(self, k: int, s_car_m: float) -> list[dict]:
        """The patch frames to send at base tick ``k`` with the car at path distance ``s_car_m`` [m]."""
        cfg = self.cfg
        if k % self._period == 0:
            for values in self._patches(s_car_m):
                if cfg.loss > 0.0 and float(self._rng.random()) < cfg.loss:
                    self.lost += 1
                else:
                    self._queue.append((k + self._lag, values))
        out = []
        while self._queue and self._queue[0][0] <= k:
            out.append(self._queue.popleft()[1])
        self.sent += len(out)
        return out

    def _patches(self, s_car_m: float) -> list[dict]:
        cfg, starts, n = self.cfg, self._starts, len(self._starts)
        horizon = s_car_m + cfg.range_m
        out = []
        for i, a in enumerate(starts):
            b = starts[i + 1] if i + 1 < n else max(horizon, a + 1.0)
            if b < s_car_m - BEHIND_M or a > horizon:
                continue
            a_err, b_err = max(0.0, a + cfg.position_offset_m), b + cfg.position_offset_m
            if a_err > MAX_LENGTH_M:       # beyond the DBC's StartDistance range: not representable
                continue
            length = min(b_err - a_err, MAX_LENGTH_M)
            if length < 0.1:
                continue
            mu = min(max(self._mus[i] + cfg.mu_error, 0.05), 1.5)
            out.append({"v2x_patch_id": i % 256, "v2x_start": a_err, "v2x_length": length, "v2x_mu": mu})
        return out

    def summary(self) -> dict:
        return {"patches_sent": self.sent, "patches_lost": self.lost, "queued": len(self._queue)}
