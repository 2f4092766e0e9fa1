"""The simulated rig's plant: the whole 3-axis state advanced in numba sub-steps.

One sub-step (h <= 0.1 ms, PLANT.md 5 "Timing") is Heun's method (explicit trapezoid) on the smooth
states -- spool, chamber masses and temperatures, supply node, sensor lags and the multibody -- followed
by the exact exponential update of the stiff LuGre bristle states (pneu.sim.friction). Baumgarte
stabilisation holds the constraints within a call, and one Newton projection at the end of every call
(= every control tick) puts positions and velocities back on the constraint manifold (pneu.sim.multibody).
Valve voltages are held over a whole call (the DAC's zero-order hold); the valve hysteresis state is
updated once per call from them.

Sign conventions: chamber A is the upper chamber (P1); a piston position y = q - q_origin grows downward
along the guide and V_A = V_A0 + A y, V_B = V_B0 + A (L - y) (PLANT.md 1.4). The rig config's
``positive_v_fills_chamber`` says which chamber u > 5 V fills; the Python side maps it to ``valve_sign``.
"""

from __future__ import annotations

import math

from numba import njit

from pneu.sim import _jitcache
from pneu.sim import layout

_jitcache.refresh()  # before any kernel below loads its cached machine code
from pneu.sim.chamber import temperature_rate, volume, wall_area
from pneu.sim.friction import advance_bristle, force, levels
from pneu.sim.multibody import accelerations, project, residual_m
from pneu.sim.valve import edge_flow, opening, spool_accel, temperature_factor


N_AUX = 20
AUX_LAM = 0      # 0..2 Lagrange multipliers (N/m^2 scale: rod force = 2 lambda s)
AUX_NORMAL = 3   # 3..5 guide normal load on each slider (N)
AUX_FRIC = 6     # 6..8 friction force along each guide (N, opposing +v)
AUX_STOP = 9     # 9..11 end-stop force along each guide (N)
AUX_SUPPLY_MDOT = 12  # mass flow drawn from the regulator (kg/s)
AUX_FC = 13      # 13..15 Coulomb level of the last evaluation (N)
AUX_FS = 16      # 16..18 breakaway level of the last evaluation (N)


@njit(cache=True, inline="always")
def end_stop_force(y, v, stroke, k_stop, c_stop):
    """The end stops at y = 0 and y = stroke, for both plant families: a spring-damper that only pushes
    (stiffness and damping from pneu.sim.params, SC_KSTOP / SC_CSTOP)."""
    f = 0.0
    if y < 0.0:
        f = -k_stop * y - c_stop * v
        if f < 0.0:
            f = 0.0
    elif y > stroke:
        f = -k_stop * (y - stroke) - c_stop * v
        if f > 0.0:
            f = 0.0
    return f


@njit(cache=True, inline="always", error_model="numpy")
def derivatives(x, u_v, forced_s, flags, ga, gb, gu, minv, ax, sc, gen, acc, lam, s, phi_y, w, a3,
                vec, dx, aux):
    """dx/dt of the full state; also fills aux (rod multipliers, normal loads, friction, stop forces).
    flags: [valve_sign (+1: u > 5 V fills chamber A; applied in advance), supply_ok (1, or 0 after a
    supply loss)]."""
    supply_ok = flags[1]
    area = sc[layout.SC_AREA]
    stroke = sc[layout.SC_STROKE]
    origin = sc[layout.SC_ORIGIN]
    r_gas = sc[layout.SC_R]
    kappa = sc[layout.SC_KAPPA]
    cv = r_gas / (kappa - 1.0)
    cp = kappa * cv
    t_sup = sc[layout.SC_TSUP]
    p_atm = sc[layout.SC_PATM]
    r_lam = sc[layout.SC_RLAM]
    p_sup = x[layout.X_PS]
    f_sup = temperature_factor(t_sup)  # supply and ambient air both at T_sup
    g = sc[layout.SC_G]
    m_p = sc[layout.SC_MP]
    m_r = sc[layout.SC_MR]
    fric_on = sc[layout.SC_FRICTION]
    supply_draw = 0.0
    for i in range(3):
        y = x[layout.X_Q + i] - origin
        v = x[layout.X_V + i]
        # --- valve spool (1.3): s_cmd = (u - 5)/5 - s_off, or held where a fault forces it
        spool = x[layout.X_S + i]
        sd = x[layout.X_SD + i]
        if math.isnan(forced_s[i]):
            s_cmd = x[layout.X_HYS + i] - ax[layout.AX_NULL, i]
        else:
            s_cmd = forced_s[i]
        dx[layout.X_S + i] = sd
        dx[layout.X_HYS + i] = 0.0  # updated once per call from the held command (advance)
        dx[layout.X_SD + i] = spool_accel(spool, sd, s_cmd, ax[layout.AX_WN, i], ax[layout.AX_ZETA, i])
        db = ax[layout.AX_DB, i]
        a_pa = opening(spool, db)   # P->A and B->R open for s > d
        a_pb = opening(-spool, db)  # P->B and A->R open for s < -d
        cmax = ax[layout.AX_CMAX, i]
        leak = ax[layout.AX_LEAK, i]
        b = ax[layout.AX_B, i]
        # --- chambers (1.4)
        v_a = volume(ax[layout.AX_V0A, i], area, y)
        v_b = volume(ax[layout.AX_V0B, i], area, stroke - y)
        m_a = x[layout.X_MA + i]
        m_b = x[layout.X_MB + i]
        t_a = x[layout.X_TA + i]
        t_b = x[layout.X_TB + i]
        p_a = m_a * r_gas * t_a / v_a
        p_b = m_b * r_gas * t_b / v_b
        f_a = temperature_factor(t_a)
        f_b = temperature_factor(t_b)
        m_pa, tu_pa = edge_flow(cmax * (a_pa + leak), b, r_lam, p_sup, t_sup, f_sup, p_a, t_a, f_a)
        m_ar, tu_ar = edge_flow(cmax * (a_pb + leak), b, r_lam, p_a, t_a, f_a, p_atm, t_sup, f_sup)
        m_pb, tu_pb = edge_flow(cmax * (a_pb + leak), b, r_lam, p_sup, t_sup, f_sup, p_b, t_b, f_b)
        m_br, tu_br = edge_flow(cmax * (a_pa + leak), b, r_lam, p_b, t_b, f_b, p_atm, t_sup, f_sup)
        m_ab, tu_ab = edge_flow(ax[layout.AX_CAB, i], b, r_lam, p_a, t_a, f_a, p_b, t_b, f_b)
        supply_draw += m_pa + m_pb
        dm_a = m_pa - m_ar - m_ab
        dm_b = m_pb - m_br + m_ab
        h_a = cp * (tu_pa * m_pa - tu_ar * m_ar - tu_ab * m_ab)
        h_b = cp * (tu_pb * m_pb - tu_br * m_br + tu_ab * m_ab)
        vdot_a = area * v
        vdot_b = -area * v
        hw = sc[layout.SC_HWALL]
        tw = sc[layout.SC_TWALL]
        dx[layout.X_MA + i] = dm_a
        dx[layout.X_MB + i] = dm_b
        dx[layout.X_TA + i] = temperature_rate(m_a, t_a, v_a, vdot_a, dm_a, h_a, hw,
                                          wall_area(area, sc[layout.SC_BORE], v_a), tw, p_a, cv)
        dx[layout.X_TB + i] = temperature_rate(m_b, t_b, v_b, vdot_b, dm_b, h_b, hw,
                                          wall_area(area, sc[layout.SC_BORE], v_b), tw, p_b, cv)
        # --- sensor lag (5): first order toward the true absolute pressure
        tau = sc[layout.SC_TAUP]
        dx[layout.X_LAG + 2 * i] = (p_a - x[layout.X_LAG + 2 * i]) / tau
        dx[layout.X_LAG + 2 * i + 1] = (p_b - x[layout.X_LAG + 2 * i + 1]) / tau
        # --- friction (2): LuGre with pressure-dependent levels + mu |N| (normal load from the last eval)
        f_fric = 0.0
        if fric_on > 0.0:
            fc, fs = levels(ax[layout.AX_FC0, i], ax[layout.AX_FCP, i], ax[layout.AX_KBRK, i], ax[layout.AX_RIP, i],
                            ax[layout.AX_RIPPH, i], sc[layout.SC_RIPWL], y, p_a, p_b, p_atm, ax[layout.AX_MU, i],
                            aux[AUX_NORMAL + i])
            aux[AUX_FC + i] = fc
            aux[AUX_FS + i] = fs
            f_fric, _ = force(v, x[layout.X_Z + i], fc, fs, ax[layout.AX_VS, i], ax[layout.AX_SIG0, i], ax[layout.AX_SIG1, i],
                              ax[layout.AX_SIG2, i])
        dx[layout.X_Z + i] = 0.0  # advanced exactly after the RK step
        # --- end stops at y = 0 and y = L: spring-damper that only pushes
        f_stop = end_stop_force(y, v, stroke, sc[layout.SC_KSTOP], sc[layout.SC_CSTOP])
        aux[AUX_FRIC + i] = f_fric
        aux[AUX_STOP + i] = f_stop
        # generalised force on q_i: pneumatic A (p_A - p_B) (1.4) - friction + stop - gravity gradient (3.3)
        gen[i] = area * (p_a - p_b) - f_fric + f_stop - (ax[layout.AX_MS, i] + 0.5 * m_r) * g * gu[i, 2]
    gen[3] = 0.0
    gen[4] = 0.0
    gen[5] = -(m_p + 1.5 * m_r) * g
    # --- supply node (5): isothermal line volume fed by the regulator through the shared line
    p_reg = sc[layout.SC_PREG] if supply_ok > 0.0 else p_atm
    m_reg, _ = edge_flow(sc[layout.SC_CREG], sc[layout.SC_BREG], r_lam, p_reg, t_sup, f_sup, p_sup, t_sup, f_sup)
    dx[layout.X_PS] = r_gas * t_sup / sc[layout.SC_VLINE] * (m_reg - supply_draw)
    aux[AUX_SUPPLY_MDOT] = m_reg
    # --- multibody (3.3)
    accelerations(x, gen, minv, ga, gb, gu, sc[layout.SC_ROD], sc[layout.SC_BAUM], acc, lam, s, phi_y, w, a3, vec)
    for r in range(6):
        dx[r] = x[6 + r]
        dx[6 + r] = acc[r]
    for i in range(3):
        aux[AUX_LAM + i] = lam[i]
        # normal load on slider i: the rod's reaction -2 lambda s_i plus the slider's weight, minus
        # their components along the guide
        sx = x[3] + gb[i, 0] - ga[i, 0] - x[i] * gu[i, 0]
        sy = x[4] + gb[i, 1] - ga[i, 1] - x[i] * gu[i, 1]
        sz = x[5] + gb[i, 2] - ga[i, 2] - x[i] * gu[i, 2]
        fx = -2.0 * lam[i] * sx
        fy = -2.0 * lam[i] * sy
        fz = -2.0 * lam[i] * sz - ax[layout.AX_MS, i] * g
        su = fx * gu[i, 0] + fy * gu[i, 1] + fz * gu[i, 2]
        nx = fx - su * gu[i, 0]
        ny = fy - su * gu[i, 1]
        nz = fz - su * gu[i, 2]
        aux[AUX_NORMAL + i] = math.sqrt(nx * nx + ny * ny + nz * nz)
    dx[layout.X_T] = 1.0


@njit(cache=True, inline="always")
def valve_hysteresis(x, u_v, flags_sign, ax):
    """The spool's backlash (PLANT.md 5), for both plant families: the effective command in x[X_HYS] follows
    the DAC's only beyond a band of AX_HYST; the MPYE centre is 5 V with 5 V of half range (thesis Table 2.1)."""
    for i in range(3):
        cmd = flags_sign * (u_v[i] - 5.0) / 5.0
        width = ax[layout.AX_HYST, i]
        if cmd > x[layout.X_HYS + i] + width:
            x[layout.X_HYS + i] = cmd - width
        elif cmd < x[layout.X_HYS + i] - width:
            x[layout.X_HYS + i] = cmd + width


@njit(cache=True, error_model="numpy")
def advance(x, u_v, forced_s, flags, ga, gb, gu, minv, ax, sc, n_sub, h, aux,
            k1, k2, xt, gen, acc, lam, s, phi_y, w, a3, vec):
    """Advance the state x in place by n_sub sub-steps of h seconds. k1, k2, xt: (NX,) scratch;
    gen, acc (6,), lam (3,) and the multibody Scratch arrays s, phi_y, w, a3, vec."""
    valve_hysteresis(x, u_v, flags[0], ax)
    for _ in range(n_sub):
        derivatives(x, u_v, forced_s, flags, ga, gb, gu, minv, ax, sc, gen, acc, lam,
                    s, phi_y, w, a3, vec, k1, aux)
        for j in range(layout.NX):
            xt[j] = x[j] + h * k1[j]
        derivatives(xt, u_v, forced_s, flags, ga, gb, gu, minv, ax, sc, gen, acc, lam,
                    s, phi_y, w, a3, vec, k2, aux)
        for j in range(layout.NX):
            x[j] += 0.5 * h * (k1[j] + k2[j])
        for i in range(3):
            # spool travel is mechanically limited to |s| <= 1
            if x[layout.X_S + i] > 1.0:
                x[layout.X_S + i] = 1.0
                if x[layout.X_SD + i] > 0.0:
                    x[layout.X_SD + i] = 0.0
            elif x[layout.X_S + i] < -1.0:
                x[layout.X_S + i] = -1.0
                if x[layout.X_SD + i] < 0.0:
                    x[layout.X_SD + i] = 0.0
            if sc[layout.SC_FRICTION] > 0.0:
                # levels from the last (end-of-step) evaluation: they vary slowly next to z
                fc = aux[AUX_FC + i]
                fs = aux[AUX_FS + i]
                x[layout.X_Z + i] = advance_bristle(x[layout.X_Z + i], x[layout.X_V + i], fc, fs, ax[layout.AX_VS, i],
                                               ax[layout.AX_SIG0, i], h)
    # Baumgarte keeps the drift within a tick at ~1e-12 m; one Newton projection per call then puts the
    # sampled state back on the manifold to round-off (PLANT.md 3.3 acceptance: |phi| <= 1e-9 m)
    project(x, minv, ga, gb, gu, sc[layout.SC_ROD], 1, s, phi_y, w, a3, vec)


@njit(cache=True)
def chamber_pressures(x, ax, sc, out):
    """True absolute chamber pressures (Pa) into out (3, 2)."""
    area = sc[layout.SC_AREA]
    for i in range(3):
        y = x[layout.X_Q + i] - sc[layout.SC_ORIGIN]
        out[i, 0] = x[layout.X_MA + i] * sc[layout.SC_R] * x[layout.X_TA + i] / volume(ax[layout.AX_V0A, i], area, y)
        out[i, 1] = x[layout.X_MB + i] * sc[layout.SC_R] * x[layout.X_TB + i] / volume(ax[layout.AX_V0B, i], area,
                                                                         sc[layout.SC_STROKE] - y)


@njit(cache=True)
def constraint_residual_m(x, ga, gb, gu, rod_m):
    return residual_m(x, ga, gb, gu, rod_m)
