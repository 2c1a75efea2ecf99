"""Magic Formula tyre forces (MF 5.2 form, pure and combined slip, friction scaling).

Pure functions that work on Python floats and on casadi SX/MX alike (they only use
casadi's elementwise maths), so the plant, the NMPC prediction models and the reference-slip
table generator share one tyre.

Conventions (ISO 8855 axes, wheel frame): ``kappa`` is the longitudinal slip
(omega R - v_x) / |v_x| (positive in traction), ``alpha`` the slip angle in rad with the
sign chosen so that a positive ``alpha`` gives a positive lateral force (alpha = delta -
atan(v_y / v_x) at a wheel). ``mu_scale`` = road friction / reference friction of the
coefficient set (lambda_mu): it scales the peak force only, so on low mu the peak moves to
a smaller slip, as in MF 5.2. Forces in N.
"""
from __future__ import annotations

import math

import casadi as ca

from ..config.vehicle import Tyre


def _load_terms(tyre: Tyre, fz):
    dfz = (fz - tyre.nominal_load_N) / tyre.nominal_load_N
    return dfz


def longitudinal_coefficients(tyre: Tyre, fz, mu_scale):
    """(B, C, D, E) of the pure-slip longitudinal curve at load ``fz`` [N]."""
    dfz = _load_terms(tyre, fz)
    c = tyre.pcx1
    d = (tyre.pdx1 + tyre.pdx2 * dfz) * mu_scale * fz
    k = fz * (tyre.pkx1 + tyre.pkx2 * dfz) * ca.exp(tyre.pkx3 * dfz)
    b = k / (c * d + 1e-6)
    return b, c, d, tyre.pex1


def lateral_coefficients(tyre: Tyre, fz, mu_scale):
    """(B, C, D, E) of the pure-slip lateral curve at load ``fz`` [N] (force positive for alpha > 0)."""
    dfz = _load_terms(tyre, fz)
    c = tyre.pcy1
    d = ca.fabs(tyre.pdy1 + tyre.pdy2 * dfz) * mu_scale * fz
    k = abs(tyre.pky1) * tyre.nominal_load_N * ca.sin(2.0 * ca.atan(fz / (tyre.pky2 * tyre.nominal_load_N)))
    b = k / (c * d + 1e-6)
    return b, c, d, tyre.pey1


def magic_formula(x, b, c, d, e):
    """D sin(C atan(B x - E (B x - atan(B x))))."""
    bx = b * x
    return d * ca.sin(c * ca.atan(bx - e * (bx - ca.atan(bx))))


def pure_longitudinal_force(tyre: Tyre, kappa, fz, mu_scale=1.0):
    """F_x0 [N] for slip ``kappa`` at load ``fz`` [N]."""
    return magic_formula(kappa, *longitudinal_coefficients(tyre, fz, mu_scale))


def pure_lateral_force(tyre: Tyre, alpha, fz, mu_scale=1.0):
    """F_y0 [N] for slip angle ``alpha`` [rad] at load ``fz`` [N]."""
    return magic_formula(alpha, *lateral_coefficients(tyre, fz, mu_scale))


def combined_forces(tyre: Tyre, kappa, alpha, fz, mu_scale=1.0):
    """(F_x, F_y) [N] with MF 5.2 combined-slip weighting functions G_xa and G_yk."""
    fx0 = pure_longitudinal_force(tyre, kappa, fz, mu_scale)
    fy0 = pure_lateral_force(tyre, alpha, fz, mu_scale)
    bxa = tyre.rbx1 * ca.cos(ca.atan(tyre.rbx2 * kappa))
    # weights clamped at >= 0: at very large slip the cosine would flip the force's sign
    gxa = ca.fmax(0.0, ca.cos(tyre.rcx1 * ca.atan(bxa * alpha)))
    byk = tyre.rby1 * ca.cos(ca.atan(tyre.rby2 * alpha))
    gyk = ca.fmax(0.0, ca.cos(tyre.rcy1 * ca.atan(byk * kappa)))
    return fx0 * gxa, fy0 * gyk


def peak_longitudinal_slip(tyre: Tyre, fz: float, mu_scale: float, kappa_max: float = 0.6, n: int = 1201) -> float:
    """Slip ``kappa`` at which the pure longitudinal force peaks (grid search, for tables)."""
    best_k, best_f = 0.0, -1.0
    for i in range(1, n):
        k = kappa_max * i / (n - 1)
        f = float(pure_longitudinal_force(tyre, k, float(fz), float(mu_scale)))
        if f > best_f:
            best_k, best_f = k, f
    return best_k


def peak_lateral_slip_rad(tyre: Tyre, fz: float, mu_scale: float = 1.0, alpha_max_deg: float = 25.0,
                          n: int = 491) -> float:
    """Slip angle [rad] at which the pure lateral force peaks (grid 0.5 deg to ``alpha_max_deg``)."""
    best_a, best_f = 0.0, -1.0
    for i in range(n):
        a = math.radians(0.5 + (alpha_max_deg - 0.5) * i / (n - 1))
        f = float(pure_lateral_force(tyre, a, float(fz), float(mu_scale)))
        if f > best_f:
            best_a, best_f = a, f
    return best_a


def peak_slips(tyre: Tyre, fz: float, mu_scale: float = 1.0) -> tuple[float, float]:
    """(kappa_peak, alpha_peak [rad]) of the pure-slip curves at load ``fz`` [N]."""
    return peak_longitudinal_slip(tyre, fz, mu_scale), peak_lateral_slip_rad(tyre, fz, mu_scale)

