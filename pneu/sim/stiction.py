"""The simulated rig's second plant family: stick-slip friction and orifice valve flow (profiles "stiction",
"stiction-mismatched"; issue 15).

The first family (pneu.sim.plant) is LuGre friction and ISO 6358 valve flow with a second-order spool. Where
the physics allows more than one honest model, this family takes another one, so that a check or a gain
that only works on the first family's particular formulation shows up:

- **Friction** (PLANT.md 2.1, 2.2): Karnopp stick-slip with a Stribeck curve, per axis and per direction.
  Sliding:  F = dir (F_C,dir + (K_brk - 1) F_C,dir exp(-(v/v_s)^2)) + sigma2 v, dir = the sliding direction
  fixed over a sub-step. Stuck: the piston holds (q'' = 0, a stiff critically damped pull to its anchor
  q_stick: q'' = -2 w q' - w^2 (q - q_stick), w = 1/(2h)) with whatever force that takes, found from the
  constrained mechanism's mobility G = dq''/dF (the three sliders are coupled through the rods, so two
  stuck axes are solved together), until that force exceeds the breakaway K_brk F_C,dir in the direction
  the piston would move. A sliding piston becomes a stick candidate when its velocity crosses zero or
  falls below 0.1 mm/s; it sticks if the holding force it would need is below breakaway. No bristle state,
  no pressure dependence, no guide term: independent of the first family's friction.
- **Valve** (PLANT.md 1.2, 1.3): the isentropic-nozzle (Sanville / St-Venant) mass flow through Cd Av,
  critical ratio 0.528 instead of ISO 6358's b, with a laminar branch near r = 1 (the nozzle form's slope is
  infinite at zero drop); an asymmetric flow map (each of P->A, A->R, P->B, B->R its own area gain,
  area = Cd Av gain a(s)^n with a per-valve exponent n); per-valve dead band and null offset; a first-order
  spool lag instead of the second-order one; a linear (laminar) leak on every edge.
- Chambers (thermal, PLANT.md 1.4), supply node, sensors, the multibody (3.3) and the end stops are the
  first family's: there the project has one model of each, and the chamber's energy balance is the more
  physical of the two forms PLANT.md gives.

State: the same 44-slot x as the first family (X_SD and X_Z stay 0); the stick state lives in the work
block (layout FW_STICK: mode, anchor, direction per axis; FW_MOB: the mobility scratch).
"""

from __future__ import annotations

import math

from numba import njit

from pneu.sim import _jitcache
from pneu.sim import layout

_jitcache.refresh()
from pneu.sim.chamber import temperature_rate, volume, wall_area
from pneu.sim.multibody import accelerations, jacobian_rows, project, schur, solve3
from pneu.sim.plant import (AUX_FC, AUX_FRIC, AUX_FS, AUX_NORMAL, AUX_STOP, AUX_SUPPLY_MDOT, N_AUX, end_stop_force,
                            valve_hysteresis)
from pneu.sim.valve import edge_flow, opening, temperature_factor

STICK_SPEED_M_S = 1e-4   # a sliding piston slower than this is a stick candidate (Karnopp's dead zone)
ST_MODE, ST_ANCHOR, ST_DIR = 0, 1, 2   # rows of the stick block


def orifice_constants(kappa: float, r_gas: float, laminar_ratio: float) -> tuple[float, float, float, float]:
    """(C1, C2, critical ratio, laminar slope) of the nozzle form for kappa and R (PLANT.md 1.2)."""
    c1 = math.sqrt(kappa / r_gas * (2.0 / (kappa + 1.0)) ** ((kappa + 1.0) / (kappa - 1.0)))
    c2 = math.sqrt(2.0 * kappa / (r_gas * (kappa - 1.0)))
    pcr = (2.0 / (kappa + 1.0)) ** (kappa / (kappa - 1.0))
    r = laminar_ratio
    lam = r ** (1.0 / kappa) * math.sqrt(1.0 - r ** ((kappa - 1.0) / kappa)) / (1.0 - r)
    return c1, c2, pcr, lam


@njit(cache=True, inline="always")
def nozzle(cda, p_up, p_dn, sqrt_t_up, c1, c2, pcr, r_lam, lam, inv_kappa):
    """Mass flow (kg/s) from p_up to p_dn <= p_up through the discharge area cda (m^2), PLANT.md 1.2:
    choked cda C1 p_up / sqrt(T_up) for r <= 0.528, subsonic cda C2 p_up / sqrt(T_up) r^(1/k)
    sqrt(1 - r^((k-1)/k)); linear in (1 - r) above r_lam, meeting the subsonic branch there."""
    if cda <= 0.0 or p_up <= 0.0:
        return 0.0
    r = p_dn / p_up
    base = cda * p_up / sqrt_t_up
    if r <= pcr:
        return base * c1
    if r < r_lam:
        t = r ** inv_kappa
        return base * c2 * t * math.sqrt(1.0 - r / t)  # r^((k-1)/k) = r / r^(1/k)
    return base * c2 * lam * (1.0 - r)


@njit(cache=True, inline="always")
def edge(cda, leak_k, p_1, t_1, st_1, p_2, t_2, st_2, c1, c2, pcr, r_lam, lam, inv_kappa):
    """Signed mass flow node 1 -> node 2 (kg/s) through an open edge plus its laminar leak, and the upstream
    temperature. st_n = sqrt(T_n)."""
    if p_1 >= p_2:
        return nozzle(cda, p_1, p_2, st_1, c1, c2, pcr, r_lam, lam, inv_kappa) + leak_k * (p_1 - p_2) / st_1, t_1
    return -nozzle(cda, p_2, p_1, st_2, c1, c2, pcr, r_lam, lam, inv_kappa) + leak_k * (p_1 - p_2) / st_2, t_2


@njit(cache=True, inline="always")
def sliding_force(v, direction, fc_pos, fc_neg, k_brk, vs, visc):
    """Generalised friction force on q (N, +q positive) while sliding in ``direction`` (+1 / -1)."""
    fc = fc_pos if direction > 0.0 else fc_neg
    e = math.exp(-(v / vs) * (v / vs))
    return -direction * fc * (1.0 + (k_brk - 1.0) * e) - visc * v


@njit(cache=True, inline="always")
def mobility(x, minv, ga, gb, gu, s, phi_y, w, a3, vec, mob):
    """G (6, 3): the accelerations of y per unit generalised force on q_j with the rod constraints
    holding, G = [M^-1 - W A^-1 W^T] restricted to the q columns (W = M^-1 Phi_y^T, A = Phi_y W)."""
    phi = vec[0:3]
    jacobian_rows(x, ga, gb, gu, s, phi_y, phi)
    schur(phi_y, minv, w, a3)
    e = vec[3:6]
    col = vec[6:9]
    for j in range(3):
        # z_j = A^-1 W[j, :]^T
        for k in range(3):
            e[k] = w[j, k]
        solve3(a3, e, col)
        for r in range(6):
            mob[r, j] = minv[r, j] - (w[r, 0] * col[0] + w[r, 1] * col[1] + w[r, 2] * col[2])


@njit(cache=True, inline="always")
def solve_stuck(mob, stuck, rhs, out, m3, r3):
    """out = G_SS^-1 rhs on the stuck set S (out = 0 off S): the generalised forces on the stuck axes that
    change their accelerations by rhs."""
    for i in range(3):
        for j in range(3):
            if stuck[i] > 0.5 and stuck[j] > 0.5:
                m3[i, j] = mob[i, j]
            elif i == j:
                m3[i, j] = 1.0
            else:
                m3[i, j] = 0.0
        r3[i] = rhs[i] if stuck[i] > 0.5 else 0.0
    solve3(m3, r3, out)


@njit(cache=True, inline="always")
def derivatives(x, forced_s, flags, ga, gb, gu, minv, ax, sc, h, stick, mob, gen, acc, lam, s, phi_y, w, a3,
                vec, dx, aux, sel, m3):
    """dx/dt of the full state with the stuck axes held (their friction fills aux[AUX_FRIC])."""
    supply_ok = flags[1]
    area = sc[layout.SC_AREA]
    stroke = sc[layout.SC_STROKE]
    origin = sc[layout.SC_ORIGIN]
    r_gas = sc[layout.SC_R]
    kappa = sc[layout.SC_KAPPA]
    inv_kappa = 1.0 / kappa
    cv = r_gas / (kappa - 1.0)
    cp = kappa * cv
    t_sup = sc[layout.SC_TSUP]
    st_sup = math.sqrt(t_sup)
    p_atm = sc[layout.SC_PATM]
    r_lam = sc[layout.SC_RLAM]
    c1 = sc[layout.SC_OR_C1]
    c2 = sc[layout.SC_OR_C2]
    pcr = sc[layout.SC_OR_PCR]
    lam_k = sc[layout.SC_OR_LAM]
    p_sup = x[layout.X_PS]
    g = sc[layout.SC_G]
    m_r = sc[layout.SC_MR]
    fric_on = sc[layout.SC_FRICTION]
    supply_draw = 0.0
    n_stuck = 0
    for i in range(3):
        y = x[layout.X_Q + i] - origin
        v = x[layout.X_V + i]
        # --- spool: first-order lag toward s_cmd = H((u - 5)/5) - s_off (PLANT.md 1.3's alternative form)
        spool = x[layout.X_S + i]
        if math.isnan(forced_s[i]):
            s_cmd = x[layout.X_HYS + i] - ax[layout.AX_NULL, i]
        else:
            s_cmd = forced_s[i]
        dx[layout.X_S + i] = (s_cmd - spool) / ax[layout.AX_OR_TAU, i]
        dx[layout.X_SD + i] = 0.0
        dx[layout.X_HYS + i] = 0.0
        db = ax[layout.AX_DB, i]
        n_exp = ax[layout.AX_OR_EXP, i]
        a_pa = opening(spool, db)
        a_pb = opening(-spool, db)
        if n_exp != 1.0:
            if a_pa > 0.0:
                a_pa = a_pa ** n_exp
            if a_pb > 0.0:
                a_pb = a_pb ** n_exp
        cda = ax[layout.AX_OR_CDA, i]
        leak_k = ax[layout.AX_OR_LEAK, i] * cda * c1
        # --- chambers (1.4, as the first family)
        v_a = volume(ax[layout.AX_V0A, i], area, y)
        v_b = volume(ax[layout.AX_V0B, i], area, stroke - y)
        m_a = x[layout.X_MA + i]
        m_b = x[layout.X_MB + i]
        t_a = x[layout.X_TA + i]
        t_b = x[layout.X_TB + i]
        p_a = m_a * r_gas * t_a / v_a
        p_b = m_b * r_gas * t_b / v_b
        st_a = math.sqrt(t_a)
        st_b = math.sqrt(t_b)
        m_pa, tu_pa = edge(cda * ax[layout.AX_OR_PA, i] * a_pa, leak_k, p_sup, t_sup, st_sup, p_a, t_a, st_a,
                           c1, c2, pcr, r_lam, lam_k, inv_kappa)
        m_ar, tu_ar = edge(cda * ax[layout.AX_OR_AR, i] * a_pb, leak_k, p_a, t_a, st_a, p_atm, t_sup, st_sup,
                           c1, c2, pcr, r_lam, lam_k, inv_kappa)
        m_pb, tu_pb = edge(cda * ax[layout.AX_OR_PB, i] * a_pb, leak_k, p_sup, t_sup, st_sup, p_b, t_b, st_b,
                           c1, c2, pcr, r_lam, lam_k, inv_kappa)
        m_br, tu_br = edge(cda * ax[layout.AX_OR_BR, i] * a_pa, leak_k, p_b, t_b, st_b, p_atm, t_sup, st_sup,
                           c1, c2, pcr, r_lam, lam_k, inv_kappa)
        supply_draw += m_pa + m_pb
        dm_a = m_pa - m_ar
        dm_b = m_pb - m_br
        h_a = cp * (tu_pa * m_pa - tu_ar * m_ar)
        h_b = cp * (tu_pb * m_pb - tu_br * m_br)
        hw = sc[layout.SC_HWALL]
        tw = sc[layout.SC_TWALL]
        dx[layout.X_MA + i] = dm_a
        dx[layout.X_MB + i] = dm_b
        dx[layout.X_TA + i] = temperature_rate(m_a, t_a, v_a, area * v, dm_a, h_a, hw,
                                          wall_area(area, sc[layout.SC_BORE], v_a), tw, p_a, cv)
        dx[layout.X_TB + i] = temperature_rate(m_b, t_b, v_b, -area * v, dm_b, h_b, hw,
                                          wall_area(area, sc[layout.SC_BORE], v_b), tw, p_b, cv)
        tau = sc[layout.SC_TAUP]
        dx[layout.X_LAG + 2 * i] = (p_a - x[layout.X_LAG + 2 * i]) / tau
        dx[layout.X_LAG + 2 * i + 1] = (p_b - x[layout.X_LAG + 2 * i + 1]) / tau
        dx[layout.X_Z + i] = 0.0
        # --- friction: sliding force, or (stuck) solved for below
        f_gen = 0.0
        sel[i] = 0.0
        if fric_on > 0.0:
            if stick[ST_MODE, i] > 0.5:
                sel[i] = 1.0
                n_stuck += 1
            else:
                f_gen = sliding_force(v, stick[ST_DIR, i], ax[layout.AX_KF_POS, i], ax[layout.AX_KF_NEG, i],
                                      ax[layout.AX_KF_BRK, i], ax[layout.AX_KF_VS, i], ax[layout.AX_KF_VISC, i])
        f_stop = end_stop_force(y, v, stroke, sc[layout.SC_KSTOP], sc[layout.SC_CSTOP])
        aux[AUX_FRIC + i] = -f_gen
        aux[AUX_STOP + i] = f_stop
        aux[AUX_NORMAL + i] = 0.0
        aux[AUX_FC + i] = ax[layout.AX_KF_POS, i] if stick[ST_DIR, i] > 0.0 else ax[layout.AX_KF_NEG, i]
        aux[AUX_FS + i] = ax[layout.AX_KF_BRK, i] * aux[AUX_FC + i]
        gen[i] = area * (p_a - p_b) + f_gen + f_stop - (ax[layout.AX_MS, i] + 0.5 * m_r) * g * gu[i, 2]
    gen[3] = 0.0
    gen[4] = 0.0
    gen[5] = -(sc[layout.SC_MP] + 1.5 * m_r) * g
    p_reg = sc[layout.SC_PREG] if supply_ok > 0.0 else p_atm
    f_sup = temperature_factor(t_sup)
    m_reg, _ = edge_flow(sc[layout.SC_CREG], sc[layout.SC_BREG], r_lam, p_reg, t_sup, f_sup, p_sup, t_sup, f_sup)
    dx[layout.X_PS] = r_gas * t_sup / sc[layout.SC_VLINE] * (m_reg - supply_draw)
    aux[AUX_SUPPLY_MDOT] = m_reg
    accelerations(x, gen, minv, ga, gb, gu, sc[layout.SC_ROD], sc[layout.SC_BAUM], acc, lam, s, phi_y, w, a3, vec)
    if n_stuck > 0:
        # hold the stuck axes: the friction forces f_S with G_SS f_S = target_S - q''_S (the stiff pull to
        # the anchor as the target), then every acceleration corrected by G f
        wn = 0.5 / h
        tgt = vec[12:15]
        for i in range(3):
            if sel[i] > 0.5:
                tgt[i] = (-2.0 * wn * x[layout.X_V + i] - wn * wn * (x[layout.X_Q + i] - stick[ST_ANCHOR, i])) - acc[i]
            else:
                tgt[i] = 0.0
        fs = m3[3]
        solve_stuck(mob, sel, tgt, fs, m3[0:3], m3[4])
        for r in range(6):
            acc[r] += mob[r, 0] * fs[0] + mob[r, 1] * fs[1] + mob[r, 2] * fs[2]
        for i in range(3):
            if sel[i] > 0.5:
                aux[AUX_FRIC + i] = -fs[i]
    for r in range(6):
        dx[r] = x[6 + r]
        dx[6 + r] = acc[r]
    dx[layout.X_T] = 1.0


@njit(cache=True, inline="always")
def update_stick(x, ax, aux, acc, stick, mob, vec, sel, m3):
    """Karnopp's switch at the start of a sub-step: which axes are stuck for it.

    Candidates are the stuck axes and the sliding ones whose velocity crossed zero or is below
    STICK_SPEED_M_S. The holding forces they need come from the last evaluation: the generalised friction
    force each had plus G_SS^-1 (-q''_S) (what brings their accelerations to zero). The candidate needing the
    largest multiple of its breakaway force slides (in the direction the net force pushes it) while that
    multiple exceeds 1, and the others' needs are updated for its new friction; the rest stick.
    G (``mob``) is evaluated once per call of :func:`advance` (the pose moves < 1 mm in a tick; the stiff pull
    to the anchor absorbs the difference)."""
    n = 0
    for i in range(3):
        v = x[layout.X_V + i]
        cand = stick[ST_MODE, i] > 0.5 or abs(v) < STICK_SPEED_M_S or v * stick[ST_DIR, i] < 0.0
        sel[i] = 1.0 if cand else 0.0
        if cand:
            n += 1
        elif v != 0.0:
            stick[ST_DIR, i] = 1.0 if v > 0.0 else -1.0
    if n == 0:
        return
    need = m3[3]
    pred = vec[12:15]
    for i in range(3):
        pred[i] = acc[i]
    for _ in range(3):
        solve_stuck(mob, sel, vec[12:15], need, m3[0:3], m3[4])
        worst = 1.0
        j_worst = -1
        for i in range(3):
            if sel[i] > 0.5:
                need[i] = -aux[AUX_FRIC + i] - need[i]  # current friction (gen.) + the change to zero q''
                direction = -1.0 if need[i] > 0.0 else 1.0   # where the piston goes without friction
                fc = ax[layout.AX_KF_POS, i] if direction > 0.0 else ax[layout.AX_KF_NEG, i]
                ratio = abs(need[i]) / (ax[layout.AX_KF_BRK, i] * fc)
                if ratio > worst:
                    worst = ratio
                    j_worst = i
        if j_worst < 0:
            break
        j = j_worst
        direction = -1.0 if need[j] > 0.0 else 1.0
        f_new = sliding_force(x[layout.X_V + j], direction, ax[layout.AX_KF_POS, j], ax[layout.AX_KF_NEG, j],
                              ax[layout.AX_KF_BRK, j], ax[layout.AX_KF_VS, j], ax[layout.AX_KF_VISC, j])
        delta = f_new - (-aux[AUX_FRIC + j])
        for i in range(3):
            pred[i] += mob[i, j] * delta
        aux[AUX_FRIC + j] = -f_new
        sel[j] = 0.0
        stick[ST_MODE, j] = 0.0
        stick[ST_DIR, j] = direction
        n -= 1
        if n == 0:
            break
    for i in range(3):
        if sel[i] > 0.5 and stick[ST_MODE, i] < 0.5:
            stick[ST_MODE, i] = 1.0
            stick[ST_ANCHOR, i] = x[layout.X_Q + i]


@njit(cache=True, error_model="numpy")
def advance(x, u_v, forced_s, flags, ga, gb, gu, minv, ax, sc, n_sub, h, aux, stick, mob, scr,
            k1, k2, xt, gen, acc, lam, s, phi_y, w, a3, vec):
    """Advance x in place by n_sub sub-steps of h (Heun on the smooth states, the stick switch between
    sub-steps); the same hysteresis and end-of-call projection as pneu.sim.plant.advance."""
    valve_hysteresis(x, u_v, flags[0], ax)
    sel = scr[5]
    m3 = scr[0:5]
    fric_on = sc[layout.SC_FRICTION] > 0.0
    if fric_on:
        mobility(x, minv, ga, gb, gu, s, phi_y, w, a3, vec, mob)
    for _ in range(n_sub):
        if fric_on:
            update_stick(x, ax, aux, acc, stick, mob, vec, sel, m3)
        derivatives(x, forced_s, flags, ga, gb, gu, minv, ax, sc, h, stick, mob, gen, acc, lam, s, phi_y, w,
                    a3, vec, k1, aux, sel, m3)
        for j in range(layout.NX):
            xt[j] = x[j] + h * k1[j]
        derivatives(xt, forced_s, flags, ga, gb, gu, minv, ax, sc, h, stick, mob, gen, acc, lam, s, phi_y, w,
                    a3, vec, k2, aux, sel, m3)
        for j in range(layout.NX):
            x[j] += 0.5 * h * (k1[j] + k2[j])
        for i in range(3):
            if x[layout.X_S + i] > 1.0:
                x[layout.X_S + i] = 1.0
            elif x[layout.X_S + i] < -1.0:
                x[layout.X_S + i] = -1.0
    project(x, minv, ga, gb, gu, sc[layout.SC_ROD], 1, s, phi_y, w, a3, vec)
