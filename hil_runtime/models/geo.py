"""GPS projection: equirectangular (east x, north y) in m around an origin in degrees; mm-accurate over a few km."""
from __future__ import annotations

import math

EARTH_RADIUS_M = 6_378_137.0
DEG = math.pi / 180.0


def latlon_to_local(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """(east x, north y) [m] of a fix relative to the origin."""
    x = (lon_deg - lon0_deg) * DEG * EARTH_RADIUS_M * math.cos(lat0_deg * DEG)
    y = (lat_deg - lat0_deg) * DEG * EARTH_RADIUS_M
    return x, y


def local_to_latlon(x_m: float, y_m: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """(lat, lon) [deg] of a local point; the inverse of latlon_to_local."""
    lat = lat0_deg + y_m / EARTH_RADIUS_M / DEG
    lon = lon0_deg + x_m / (EARTH_RADIUS_M * math.cos(lat0_deg * DEG)) / DEG
    return lat, lon
