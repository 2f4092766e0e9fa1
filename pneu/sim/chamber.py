"""Chamber with dead volume: air mass and gas temperature states with wall heat exchange (PLANT.md 1.4).

The plant uses this thermal model on purpose while the controller uses the polytropic one, so the two
differ for a physical reason (PLANT.md 1.4, 3.3). Energy balance of an open control volume:

    dm/dt = sum(mdot_in) - sum(mdot_out)
    dU/dt = sum(cp T_up mdot) - p dV/dt + h A_w (T_w - T),   U = m cv T
    =>  dT/dt = (dU/dt - cv T dm/dt) / (m cv),   p = m R T / V
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def volume(dead_m3, area_m2, length_m):
    """Chamber volume for a piston at distance ``length_m`` from this chamber's end cap (1.4)."""
    v = dead_m3 + area_m2 * length_m
    floor = 0.2 * dead_m3  # an end-stop penetration of a few mm must not make the volume vanish
    return v if v > floor else floor


@njit(cache=True, inline="always")
def wall_area(area_m2, bore_m, vol_m3):
    """Wetted area: both end faces plus the barrel over the equivalent gas length V/A."""
    return 2.0 * area_m2 + math.pi * bore_m * (vol_m3 / area_m2)


@njit(cache=True, inline="always")
def temperature_rate(m, t, vol, vol_rate, mdot_net, enthalpy_in_w, h_wall, a_wall, t_wall, p, cv):
    """dT/dt of the gas (K/s) from the energy balance above."""
    u_rate = enthalpy_in_w - p * vol_rate + h_wall * a_wall * (t_wall - t)
    return (u_rate - cv * t * mdot_net) / (m * cv)
