"""MPYE-5 proportional valve: spool dynamics, edge openings and ISO 6358 mass flow (PLANT.md 1.1, 1.3).

numba kernels; all SI. The spool state is integrated by the plant (pneu.sim.plant); these functions give
its acceleration, the four edge openings and the mass flow through one restriction.
"""

from __future__ import annotations

import math

from numba import njit

RHO0 = 1.185   # kg/m^3, ISO 6358 reference density (PLANT.md 1.1)
T0 = 293.15    # K, reference temperature


@njit(cache=True, inline="always")
def spool_accel(s, sd, s_cmd, wn, zeta):
    """s'' = wn^2 (s_cmd - s) - 2 zeta wn s' (PLANT.md 1.3)."""
    return wn * wn * (s_cmd - s) - 2.0 * zeta * wn * sd


@njit(cache=True, inline="always")
def opening(x, dead_band):
    """a(s) = sat((s - d)/(1 - d), 0, 1): normalised opening of one edge pair beyond the overlap (1.3)."""
    a = (x - dead_band) / (1.0 - dead_band)
    if a < 0.0:
        return 0.0
    if a > 1.0:
        return 1.0
    return a


@njit(cache=True, inline="always")
def temperature_factor(t_k):
    """sqrt(T0 / T): the ISO 6358 temperature correction of the upstream node (once per node and eval)."""
    return math.sqrt(T0 / t_k)


@njit(cache=True, inline="always")
def iso6358(c, b, r_lam, p_up, p_dn, factor_up):
    """Mass flow (kg/s) from p_up to p_dn >= 0 through conductance c (m^3/(s Pa)), ISO 6358 with the
    laminar branch for r >= r_lam chosen so the branches meet (PLANT.md 1.1). Requires p_up >= p_dn.
    factor_up = sqrt(T0 / T_up) (:func:`temperature_factor`)."""
    if c <= 0.0 or p_up <= 0.0:
        return 0.0
    r = p_dn / p_up
    choked = c * RHO0 * p_up * factor_up
    if r <= b:
        return choked
    if r < r_lam:
        x = (r - b) / (1.0 - b)
        return choked * math.sqrt(1.0 - x * x)
    xl = (r_lam - b) / (1.0 - b)
    return choked * math.sqrt(1.0 - xl * xl) * (1.0 - r) / (1.0 - r_lam)


@njit(cache=True, inline="always")
def edge_flow(c, b, r_lam, p_1, t_1, f_1, p_2, t_2, f_2):
    """Signed mass flow from node 1 to node 2 (kg/s) and the upstream temperature (flow follows the
    pressure difference, 1.1). f_n = sqrt(T0 / t_n)."""
    if p_1 >= p_2:
        return iso6358(c, b, r_lam, p_1, p_2, f_1), t_1
    return -iso6358(c, b, r_lam, p_2, p_1, f_2), t_2
