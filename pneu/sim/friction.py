"""Per-axis LuGre friction with pressure-dependent levels and guide friction (PLANT.md 2.1, 2.2).

    g(v)  = F_C + (F_S - F_C) exp(-(v/v_s)^2)
    dz/dt = v - sigma0 |v| z / g(v)
    F     = sigma0 z + sigma1 exp(-(v/v_s)^2) dz/dt + sigma2 v

with F_C = (F_C0 + f_cp (p_A + p_B - 2 p_atm)) (1 + ripple sin(2 pi y / wavelength + phase)) + mu |N|
(Simscape cylinder-friction pressure form, 2.1, plus the guide term on the normal load N from the
rod reaction, 2.2) and F_S = K_brk F_C. The bristle damping fades with speed (exp factor) so that it
acts in presliding only; this is the common fix for LuGre's excessive damping at sliding speeds.

The bristle state is stiff (rate sigma0 |v| / g up to ~1e5 1/s), so the plant advances it with the
exact exponential solution for v held over a sub-step (:func:`advance_bristle`) instead of in the RK stages.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def levels(fc0, fcp, kbrk, ripple, ripple_phase, wavelength, y, p_a, p_b, p_atm, mu, normal_n):
    """(F_C, F_S) in N."""
    gauge = p_a + p_b - 2.0 * p_atm
    if gauge < 0.0:
        gauge = 0.0
    fc = fc0 + fcp * gauge
    if ripple != 0.0:
        fc *= 1.0 + ripple * math.sin(2.0 * math.pi * y / wavelength + ripple_phase)
    fc += mu * abs(normal_n)
    return fc, kbrk * fc


@njit(cache=True, inline="always")
def force(v, z, fc, fs, vs, sig0, sig1, sig2):
    """Friction force opposing +v (N) and dz/dt."""
    e = math.exp(-(v / vs) * (v / vs))
    g = fc + (fs - fc) * e
    if g < 1e-9:
        g = 1e-9
    zdot = v - sig0 * abs(v) * z / g
    return sig0 * z + sig1 * e * zdot + sig2 * v, zdot


@njit(cache=True, inline="always")
def advance_bristle(z, v, fc, fs, vs, sig0, h):
    """Exact z after h for constant v: z -> z_ss + (z - z_ss) exp(-a h), a = sigma0 |v| / g."""
    e = math.exp(-(v / vs) * (v / vs))
    g = fc + (fs - fc) * e
    if g < 1e-9:
        g = 1e-9
    a = sig0 * abs(v) / g
    if a * h < 1e-12:
        return z + v * h  # stick: the bristle follows the displacement
    z_ss = v / a
    return z_ss + (z - z_ss) * math.exp(-a * h)
