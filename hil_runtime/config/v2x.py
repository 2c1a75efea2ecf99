"""The simulated V2X gateway's settings (a scenario's ``v2x:`` section): broadcast rate, latency, loss,
range and map errors; ``sim_ecu.v2x_gateway`` broadcasts with them.
"""
from __future__ import annotations

from dataclasses import dataclass

MAX_LENGTH_M = 6553.5           # the DBC's PatchLength range [m]


@dataclass(frozen=True)
class V2XGatewayConfig:
    enabled: bool = True
    rate_hz: float = 5.0              # each patch in range re-sent this often [Hz]
    latency_s: float = 0.1            # from the gateway's decision to the frame on the bus [s]
    loss: float = 0.05                # probability a patch frame is lost [-]
    range_m: float = 300.0            # patches starting up to this far ahead of the car [m]
    position_offset_m: float = 0.0    # map error: every patch start shifted by this [m]
    mu_error: float = 0.0             # map error: added to every patch mu [-] (kept in [0.05, 1.5])
    map_segments: list[tuple[float, float]] | None = None   # its own (stale) map [[start_m, mu]]; None: the road
    seed: int = 1

    def validate(self):
        if not 0.0 < self.rate_hz <= 100.0:
            return ("rate_hz", f"expected 0 < rate_hz <= 100 Hz, got {self.rate_hz}")
        if not 0.0 <= self.latency_s <= 5.0:
            return ("latency_s", f"expected 0 to 5 s, got {self.latency_s}")
        if not 0.0 <= self.loss < 1.0:
            return ("loss", f"expected 0 <= loss < 1, got {self.loss}")
        if not 0.0 < self.range_m <= MAX_LENGTH_M:
            return ("range_m", f"expected 0 < range_m <= {MAX_LENGTH_M} m, got {self.range_m}")
        if self.map_segments is not None:
            starts = [s for s, _ in self.map_segments]
            if not starts or starts != sorted(starts):
                return ("map_segments", "expected segment starts in increasing order")


__all__ = ["MAX_LENGTH_M", "V2XGatewayConfig"]
