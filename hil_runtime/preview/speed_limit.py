"""Curvature speed limit (paper eq. 16): V_max = min(V_veh,max, sqrt(F_s mu g / |K|))."""
from __future__ import annotations

import numpy as np

from ..models.constants import G_MPS2


def speed_limit_mps(K, mu, safety_factor: float, v_veh_max: float, k_floor: float = 1e-4) -> np.ndarray:
    """V_max [m/s] for curvature ``K`` [1/m] and friction ``mu``; |K| below ``k_floor`` counts as straight."""
    k = np.maximum(np.abs(np.asarray(K, float)), k_floor)
    return np.minimum(v_veh_max, np.sqrt(safety_factor * np.asarray(mu, float) * G_MPS2 / k))
