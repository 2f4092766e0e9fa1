"""The controller's model of the manipulator: M(q), C(q, q') q', G(q) with lumped masses, and friction.

PLANT.md 3.2: each rod pair is lumped half on its slider and half on the platform,
m_s' = m_s + m_r / 2 and m_p' = m_p + 3 m_r / 2, the rods only translate, and with p' = J^-1 q'

    M(q)       = m_s' I + m_p' J^-T J^-1
    C(q,q') q' = -m_p' J^-T J^-1 J' p'          (d/dt J^-1 = -J^-1 J' J^-1)
    G(q)       = m_s' g (d0_i . z)_i + m_p' g J^-T z
    tau        = M q'' + C q' + G                (Eq. 5.4), along +q (down the guide), N

q is the piston coordinate y (Eq. 5.4 uses y_A, y_B, y_C); dq = dd so the Jacobian of pneu.kinematics
(dq = J dp) applies unchanged. Friction is the nominal steady-state Stribeck curve of PLANT.md 2.1; the plant
uses LuGre, so the two differ on purpose (PLANT.md 3.3).

The per-tick evaluation is one compiled kernel (:func:`model_terms`): the control loop runs it every
millisecond and the simulated rig runs ~50x real time, so numpy's per-call overhead on 3-vectors
(~50 us for a forward kinematics call) would dominate. The kernel repeats the closed-form forward
kinematics and Jacobian of pneu/kinematics.py (Eqs. 4.7-4.15, rows s_i / (s_i . d0_i));
tests/control/test_models.py holds it equal to that module to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.config import piston_area_m2

MM = 1e-3


@njit(cache=True)
def _forward(a, b, d0, rod_mm, d_mm, p_out):
    """Eq. 4.7-4.15 for one actuator set (mm). Returns False if the rod spheres do not meet."""
    ex = np.empty(3)
    ey = np.empty(3)
    ez = np.empty(3)
    ee = np.empty(3)
    for i in range(3):
        ex[i] = a[i, 0] - b[i, 0] + d_mm[i] * d0[i, 0]
        ey[i] = a[i, 1] - b[i, 1] + d_mm[i] * d0[i, 1]
        ez[i] = d_mm[i] * d0[i, 2]
        ee[i] = ex[i] * ex[i] + ey[i] * ey[i] + ez[i] * ez[i]
    d2 = 0.5 * (ee[1] - ee[0])
    d3 = 0.5 * (ee[2] - ee[0])
    x21, y21, z21 = ex[1] - ex[0], ey[1] - ey[0], ez[1] - ez[0]
    x31, y31, z31 = ex[2] - ex[0], ey[2] - ey[0], ez[2] - ez[0]
    s = x21 * y31 - x31 * y21
    if abs(s) < 1e-12:
        return False
    k1 = (d2 * y31 - d3 * y21) / s
    k2 = (z31 * y21 - z21 * y31) / s
    k3 = (d3 * x21 - d2 * x31) / s
    k4 = (z21 * x31 - z31 * x21) / s
    t1 = k2 * k2 + k4 * k4 + 1.0
    k1e = k1 - ex[0]
    k3e = k3 - ey[0]
    t2 = k1e * k2 + k3e * k4 - ez[0]
    t3 = k1e * k1e + k3e * k3e + ez[0] * ez[0] - rod_mm * rod_mm
    disc = t2 * t2 - t1 * t3
    if disc < 0.0:
        return False
    pz = (-t2 - math.sqrt(disc)) / t1
    p_out[0] = k1 + k2 * pz
    p_out[1] = k3 + k4 * pz
    p_out[2] = pz
    return True


@njit(cache=True)
def _inv3(m, out):
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if abs(det) < 1e-12:
        return False
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) * inv
    out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) * inv
    out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) * inv
    out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) * inv
    out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) * inv
    out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) * inv
    return True


@njit(cache=True)
def model_terms(geom, masses, y_mm, yd_mm_s, m_out, n_out, p_out):
    """M(q) (kg) into m_out (3,3) and N = C q' + G (N) into n_out (3,), platform p (mm) into p_out.

    geom: (10,3) rows 0-2 a_i, 3-5 b_i, 6-8 d0_i (mm, unit), row 9 = (rod length, stroke origin, 0) mm.
    masses: (m_s', m_p', g). y_mm: piston positions; yd_mm_s: piston velocities used in C q'.
    Returns False (outputs untouched) when q has no assembly or J is singular.
    """
    a = geom[0:3]
    b = geom[3:6]
    d0 = geom[6:9]
    rod = geom[9, 0]
    d = np.empty(3)
    for i in range(3):
        d[i] = y_mm[i] + geom[9, 1]
    p = np.empty(3)
    if not _forward(a, b, d0, rod, d, p):
        return False
    jac = np.empty((3, 3))
    s = np.empty((3, 3))
    sd = np.empty(3)
    for i in range(3):
        for c in range(3):
            s[i, c] = p[c] + b[i, c] - a[i, c] - d[i] * d0[i, c]  # rod vector s_i (mm)
        sd[i] = s[i, 0] * d0[i, 0] + s[i, 1] * d0[i, 1] + s[i, 2] * d0[i, 2]
        for c in range(3):
            jac[i, c] = s[i, c] / sd[i]
    jinv = np.empty((3, 3))
    if not _inv3(jac, jinv):
        return False
    ms, mp, g = masses[0], masses[1], masses[2]
    # p' = J^-1 q' (m/s)
    pd = np.zeros(3)
    for r in range(3):
        for c in range(3):
            pd[r] += jinv[r, c] * yd_mm_s[c] * MM
    # J' p' (m/s^2): row i = s_i'.p'/(s.u) - (s_i.p')(s_i'.u)/(s.u)^2 with s_i' = p' - q_i' u_i (mm-based ratio)
    jdp = np.zeros(3)
    for i in range(3):
        sdot = np.empty(3)
        sdu = 0.0
        for c in range(3):
            sdot[c] = pd[c] / MM - yd_mm_s[i] * d0[i, c]  # mm/s
            sdu += sdot[c] * d0[i, c]
        acc1 = 0.0
        acc2 = 0.0
        for c in range(3):
            acc1 += sdot[c] * pd[c]
            acc2 += s[i, c] * pd[c]
        jdp[i] = acc1 / sd[i] - acc2 * sdu / (sd[i] * sd[i])
    # W = J^-T J^-1 (symmetric)
    for r in range(3):
        for c in range(3):
            w = 0.0
            for k in range(3):
                w += jinv[k, r] * jinv[k, c]
            m_out[r, c] = mp * w + (ms if r == c else 0.0)
    # C q' = -m_p' J^-T (J^-1 J' p'); G = m_s' g d0_z + m_p' g J^-T z
    x = np.zeros(3)
    for r in range(3):
        for c in range(3):
            x[r] += jinv[r, c] * jdp[c]
    for i in range(3):
        cq = 0.0
        for k in range(3):
            cq += jinv[k, i] * x[k]
        n_out[i] = -mp * cq + ms * g * d0[i, 2] + mp * g * jinv[2, i]
    for c in range(3):
        p_out[c] = p[c]
    return True


@njit(cache=True)
def stribeck_force(v_m_s, coulomb_n, breakaway_ratio, stribeck_speed_m_s, viscous_n_s_per_m):
    """Steady-state Stribeck friction (PLANT.md 2.1), N, with the sign of v (the force motion must overcome):

    F = [F_C + (F_S - F_C) exp(-(v/v_s)^2)] tanh(v / v_t) + f v,   F_S = ratio * F_C,  v_t = v_s / 20.

    The tanh replaces sign(v) so the compensation is continuous through a reversal; it is the steady
    state of LuGre's g(v) (the plant's dynamic model), without its bristle dynamics.
    """
    x = v_m_s / stribeck_speed_m_s
    level = coulomb_n * (1.0 + (breakaway_ratio - 1.0) * math.exp(-x * x))
    return level * math.tanh(20.0 * x) + viscous_n_s_per_m * v_m_s


RHO0_KG_M3 = 1.185  # ISO 6358 reference density (PLANT.md 1.1)
T0_K = 293.15


@njit(cache=True, inline="always")
def flow_function(r, b):
    """ISO 6358 flow function psi of the pressure ratio r = p_dn / p_up (PLANT.md 1.1): 1 when choked
    (r <= b), the ellipse above b, 0 at r >= 1. The controller's model and the daemon's plausibility
    envelope (pneu.rt.plausibility) both use it."""
    if r >= 1.0:
        return 0.0
    if r <= b:
        return 1.0
    x = (r - b) / (1.0 - b)
    return math.sqrt(1.0 - x * x)


@njit(cache=True)
def iso6358_flow(c_m3_s_pa, b, p_up_pa, p_dn_pa, t_up_k, psi_min):
    """Mass flow (kg/s) through a fully open edge, ISO 6358 (PLANT.md 1.1), flow function floored at psi_min.

    The floor keeps the inverted valve gain finite as p_dn -> p_up (the plant's laminar branch goes to 0
    there; the controller only needs a bounded, monotone estimate).
    """
    if p_up_pa <= 0.0:
        return 0.0
    psi = flow_function(p_dn_pa / p_up_pa, b)
    if psi < psi_min:
        psi = psi_min
    return c_m3_s_pa * RHO0_KG_M3 * p_up_pa * math.sqrt(T0_K / t_up_k) * psi


@njit(cache=True)
def valve_opening_for_rate(pn, y_m, v_m_s, p_a_pa, p_b_pa, rate_pa_s):
    """Spool opening a in [-1, 1] that makes d(p_A - p_B)/dt equal rate_pa_s (inverse of Eq. 5.1's
    chamber equations, PLANT.md 1.4 polytropic form), and the gain d(rate)/da used there.

    pn: (11,) k, R T, supply Pa abs, ambient Pa abs, air T, C, b, area m^2, V0A m^3, V0B m^3, stroke m.
    a > 0 connects supply -> A and B -> ambient; a < 0 supply -> B and A -> ambient.
    d(dP)/dt = a k R T (mdot_A,full / V_A + mdot_B,full / V_B) - k A v (p_A / V_A + p_B / V_B).
    """
    k, rt, ps, pa, temp, c, b, area, v0a, v0b, stroke = (pn[0], pn[1], pn[2], pn[3], pn[4], pn[5], pn[6],
                                                         pn[7], pn[8], pn[9], pn[10])
    va = v0a + area * min(max(y_m, 0.0), stroke)
    vb = v0b + area * (stroke - min(max(y_m, 0.0), stroke))
    motion = k * area * v_m_s * (p_a_pa / va + p_b_pa / vb)
    demand = rate_pa_s + motion
    if demand >= 0.0:
        gain = k * rt * (iso6358_flow(c, b, ps, p_a_pa, temp, 0.05) / va
                         + iso6358_flow(c, b, p_b_pa, pa, temp, 0.05) / vb)
    else:
        gain = k * rt * (iso6358_flow(c, b, p_a_pa, pa, temp, 0.05) / va
                         + iso6358_flow(c, b, ps, p_b_pa, temp, 0.05) / vb)
    a = demand / gain
    if a > 1.0:
        a = 1.0
    elif a < -1.0:
        a = -1.0
    return a, gain


class ManipulatorModel:
    """Lumped-mass rigid-body model of the 3-PUU, from the configuration (PLANT.md 3.2)."""

    def __init__(self, cfg, kin):
        m = cfg.masses
        self.slider_mass_kg = m.moving_mass_kg + 0.5 * m.rod_pair_mass_kg
        self.platform_mass_kg = m.platform_mass_kg + 1.5 * m.rod_pair_mass_kg
        self.gravity_m_s2 = m.gravity_m_per_s2
        self.masses = np.array([self.slider_mass_kg, self.platform_mass_kg, self.gravity_m_s2])
        self.geom = np.zeros((10, 3))
        self.geom[0:3] = kin.a
        self.geom[3:6] = kin.b
        self.geom[6:9] = kin.d0
        self.geom[9, 0] = kin.rod_length_mm
        self.geom[9, 1] = kin.stroke_origin_mm
        self.piston_area_m2 = piston_area_m2(cfg)
        c = cfg.control
        # Coulomb level F_C = F_C0 + k (P1 + P2) (Simscape cylinder-friction form, PLANT.md 2.1)
        self.coulomb_n = c.friction_coulomb_n
        self.coulomb_per_bar_n = c.friction_coulomb_per_bar_n
        self.friction = (c.friction_breakaway_ratio, c.friction_stribeck_speed_mm_s * MM,
                         c.friction_viscous_n_s_per_m)
        pn, cyl, val = cfg.pneumatics, cfg.cylinders, cfg.valves
        rt = pn.gas_constant_j_per_kg_k * pn.air_temperature_k
        self.pneumatics = np.array([pn.heat_ratio, rt, pn.supply_bar_abs * 1e5, pn.ambient_bar_abs * 1e5,
                                    pn.air_temperature_k, val.sonic_conductance_m3_per_s_pa,
                                    val.critical_pressure_ratio, self.piston_area_m2,
                                    cyl.dead_volume_a_cm3 * 1e-6, cyl.dead_volume_b_cm3 * 1e-6,
                                    cyl.stroke_mm * MM])
        self._m = np.zeros((3, 3))
        self._n = np.zeros(3)
        self._p = np.zeros(3)

    def terms(self, y_mm, yd_mm_s):
        """(M (3,3) kg, N = C q' + G (3,) N, p (3,) mm) at a piston state; raises ValueError off-assembly."""
        y = np.ascontiguousarray(y_mm, dtype=float)
        yd = np.ascontiguousarray(yd_mm_s, dtype=float)
        if not model_terms(self.geom, self.masses, y, yd, self._m, self._n, self._p):
            raise ValueError(f"pistons {y} mm: no assembly or singular Jacobian")
        return self._m.copy(), self._n.copy(), self._p.copy()

    def joint_force(self, y_mm, yd_mm_s, ydd_mm_s2):
        """tau = M q'' + C q' + G (N), Eq. 5.4, with q'' in mm/s^2."""
        m, n, _ = self.terms(y_mm, yd_mm_s)
        return m @ (np.asarray(ydd_mm_s2, dtype=float) * MM) + n

    def friction_force(self, yd_mm_s, pressure_sum_bar=None):
        """Nominal friction (N) per axis at piston speeds (mm/s) and P1 + P2 gauge sums (bar; 0 if None)."""
        v = np.asarray(yd_mm_s, dtype=float)
        ps = np.zeros(3) if pressure_sum_bar is None else np.asarray(pressure_sum_bar, dtype=float)
        return np.array([stribeck_force(v[i] * MM, self.coulomb_n + self.coulomb_per_bar_n * ps[i], *self.friction)
                         for i in range(3)])
