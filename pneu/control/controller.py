"""Dual-loop pneumatic position control with inverse dynamics (thesis ch. 5), and our improved scheme.

Contract (docs/control.md has the full table): ``Controller(cfg, kin, scheme)``; ``reset(fb)`` before the
first ``step`` (bumpless); ``step(fb, q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, dt_s) -> (3,) valve volts``,
the returned array is the controller's own and is overwritten by the next step; ``saturated`` (3,) bool
tells which outputs hit 0 V or 10 V this tick.

Per tick, in execution order (units: SI inside, mm and bar at the edges):

1. velocity estimate v
   - thesis: raw backward difference of the encoder, first-order low-pass at ``derivative_filter_hz``;
   - best:   observer y^ += v^ dt + u_q dt^2/2, v^ += u_q dt (model input: last tick's commanded
             acceleration), corrected by r = y - y^: y^ += 2 w dt r, v^ += w^2 dt r (w = 2 pi observer_hz).
2. outer loop, Eq. 5.6: e = q_d - q, u_q = q_d'' + K_D (q_d' - v) + K_P e [+ K_I int e, best only, clamped].
3. inverse dynamics, Eq. 5.4 with 5.5: tau = M(q) u_q + C(q, v_c) v_c + G(q) [+ F_fric(q_d'), best only],
   v_c = v (thesis) or q_d' (best: noise-free). Force to pressure (Fig. 5.4): dP_ref = tau / A_p.
4. inner loop, Eq. 5.2 / Fig. 5.2, per axis: e_p = dP_ref - dP, u = 5 V + s (K_p,in e_p + I + u_ff),
   u_sat = clip(u, 0, 10), I += dt (K_i,in e_p + K_b,in (u_sat - u) s); s = +1 if a positive valve
   voltage fills chamber A (P1), else -1. u_ff (best) = K_v q_d' + K_dp d(dP_ref)/dt.

``reset`` sets y^ = q, v^ = 0 and every integrator so the first output equals the centre voltage, the
valves' state when a controller takes over: no jump.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.control.models import ManipulatorModel, model_terms, stribeck_force

SCHEMES = ("thesis", "best")

# indices into the parameter vector of the compiled step
P_KP_IN, P_KI_IN, P_KB_IN, P_KP_OUT, P_KD_OUT, P_KI_OUT, P_I_LIM, P_DFILT_HZ, P_OBS_HZ, P_KV, P_KDP, \
    P_FC, P_FBRK, P_VBRK, P_FVISC, P_AREA, P_VMIN, P_VMAX, P_VC, P_SIGN, P_BEST, N_PARAMS = range(22)


@njit(cache=True)
def _step(par, geom, masses, y_mm, dp_bar, y_ref_mm, yd_ref_mm_s, ydd_ref_mm_s2, dt,
          st_y, st_v, st_yprev, st_oint, st_iint, st_dpref, st_dprate, st_uq, first, out_v, out_sat,
          out_dpref_bar):
    best = par[P_BEST] > 0.5
    mm = 1e-3
    # 1. velocity estimate (mm/s)
    if first:
        for i in range(3):
            st_y[i] = y_mm[i]
            st_v[i] = 0.0
            st_yprev[i] = y_mm[i]
            st_oint[i] = 0.0
            st_uq[i] = 0.0
    if best:
        w = 2.0 * math.pi * par[P_OBS_HZ]
        for i in range(3):
            a_in = st_uq[i] / mm  # mm/s^2
            st_y[i] += st_v[i] * dt + 0.5 * a_in * dt * dt
            st_v[i] += a_in * dt
            r = y_mm[i] - st_y[i]
            st_y[i] += 2.0 * w * dt * r
            st_v[i] += w * w * dt * r
    else:
        alpha = 1.0 - math.exp(-2.0 * math.pi * par[P_DFILT_HZ] * dt)
        for i in range(3):
            raw = (y_mm[i] - st_yprev[i]) / dt if not first else 0.0
            st_v[i] += alpha * (raw - st_v[i])
    for i in range(3):
        st_yprev[i] = y_mm[i]
    # 2. outer loop, Eq. 5.6 (m/s^2)
    uq = np.empty(3)
    for i in range(3):
        e = (y_ref_mm[i] - y_mm[i]) * mm
        ed = (yd_ref_mm_s[i] - st_v[i]) * mm
        u = ydd_ref_mm_s2[i] * mm + par[P_KD_OUT] * ed + par[P_KP_OUT] * e
        if best and par[P_KI_OUT] > 0.0:
            st_oint[i] += e * dt
            lim = par[P_I_LIM] * mm / par[P_KI_OUT]
            if st_oint[i] > lim:
                st_oint[i] = lim
            elif st_oint[i] < -lim:
                st_oint[i] = -lim
            u += par[P_KI_OUT] * st_oint[i]
        uq[i] = u
        st_uq[i] = u
    # 3. inverse dynamics, Eq. 5.4: tau = M u_q + C v + G, evaluated at the measured pistons
    m = np.empty((3, 3))
    n = np.empty(3)
    p = np.empty(3)
    vc = np.empty(3)
    for i in range(3):
        vc[i] = yd_ref_mm_s[i] if best else st_v[i]
    ok = model_terms(geom, masses, y_mm, vc, m, n, p)
    if not ok:  # a measurement off the assembly: use the reference pose (never NaN to the valves)
        ok = model_terms(geom, masses, y_ref_mm, vc, m, n, p)
    for i in range(3):
        tau = 0.0
        if ok:
            tau = n[i]
            for k in range(3):
                tau += m[i, k] * uq[k]
        if best:
            tau += stribeck_force(yd_ref_mm_s[i] * mm, par[P_FC], par[P_FBRK], par[P_VBRK], par[P_FVISC])
        dp_ref = tau / par[P_AREA] * 1e-5  # Fig. 5.4 force -> pressure difference, bar
        out_dpref_bar[i] = dp_ref
        # 4. inner PI with back-calculation anti-windup, Eq. 5.2 / Fig. 5.2
        if first:
            st_dpref[i] = dp_ref
            st_dprate[i] = 0.0
        alpha_d = 1.0 - math.exp(-2.0 * math.pi * par[P_DFILT_HZ] * dt)
        st_dprate[i] += alpha_d * ((dp_ref - st_dpref[i]) / dt - st_dprate[i])
        st_dpref[i] = dp_ref
        ep = dp_ref - dp_bar[i]
        ff = 0.0
        if best:
            ff = par[P_KV] * yd_ref_mm_s[i] * mm + par[P_KDP] * st_dprate[i]
        if first:
            st_iint[i] = -(par[P_KP_IN] * ep + ff)  # bumpless: the first output is the centre voltage
        u = par[P_VC] + par[P_SIGN] * (par[P_KP_IN] * ep + st_iint[i] + ff)
        us = min(max(u, par[P_VMIN]), par[P_VMAX])
        st_iint[i] += dt * (par[P_KI_IN] * ep + par[P_KB_IN] * (us - u) * par[P_SIGN])
        out_v[i] = us
        out_sat[i] = us != u


class Controller:
    """Position controller of the three axes; ``scheme`` "thesis" (ch. 5 as written) or "best"."""

    def __init__(self, cfg, kin, scheme: str = "best"):
        if scheme not in SCHEMES:
            raise ValueError(f"unknown control scheme {scheme!r}: use one of {', '.join(SCHEMES)}")
        self.scheme = scheme
        self.model = ManipulatorModel(cfg, kin)
        c, v = cfg.control, cfg.valves
        par = np.zeros(N_PARAMS)
        par[P_KP_IN] = c.inner_kp_v_per_bar
        par[P_KI_IN] = c.inner_ki_v_per_bar_s
        par[P_KB_IN] = c.inner_kb_per_s
        par[P_KP_OUT] = c.outer_kp_per_s2
        par[P_KD_OUT] = c.outer_kd_per_s
        par[P_KI_OUT] = c.outer_ki_per_s3
        par[P_I_LIM] = c.outer_integral_limit_mm_s2
        par[P_DFILT_HZ] = c.derivative_filter_hz
        par[P_OBS_HZ] = c.observer_hz
        par[P_KV] = c.valve_velocity_ff_v_per_m_s
        par[P_KDP] = c.valve_pressure_rate_ff_v_per_bar_s
        par[P_FC], par[P_FBRK], par[P_VBRK], par[P_FVISC] = self.model.friction  # N, N, m/s, N s/m
        par[P_AREA] = self.model.piston_area_m2
        par[P_VMIN], par[P_VMAX], par[P_VC] = v.min_v, v.max_v, v.centre_v
        par[P_SIGN] = 1.0 if v.positive_v_fills_chamber == "a" else -1.0
        par[P_BEST] = 1.0 if scheme == "best" else 0.0
        self.params = par
        self.period_s = c.period_s
        self.centre_v = v.centre_v
        self._y_est = np.zeros(3)
        self._v_est = np.zeros(3)
        self._y_prev = np.zeros(3)
        self._outer_int = np.zeros(3)
        self._inner_int = np.zeros(3)
        self._dp_ref_prev = np.zeros(3)
        self._dp_rate = np.zeros(3)
        self._uq = np.zeros(3)
        self._dp_bar = np.zeros(3)
        self._first = True
        self.valve_v = np.full(3, v.centre_v)
        self.saturated = np.zeros(3, dtype=bool)
        self.dp_ref_bar = np.zeros(3)

    @property
    def velocity_mm_s(self) -> np.ndarray:
        """The current piston velocity estimate (mm/s)."""
        return self._v_est

    def reset(self, fb) -> None:
        """Take over bumplessly from the measured state in ``fb`` (a HAL Feedback)."""
        y = fb.pistons_mm
        self._y_est[:] = y
        self._y_prev[:] = y
        self._v_est[:] = 0.0
        self._outer_int[:] = 0.0
        self._inner_int[:] = 0.0
        self._uq[:] = 0.0
        self._first = True
        self.valve_v[:] = self.centre_v
        self.saturated[:] = False

    def step(self, fb, q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, dt_s: float) -> np.ndarray:
        """One control period: measured feedback + reference -> valve volts (3,). ``dt_s`` is the real
        elapsed time since the previous step (the nominal period on the first)."""
        pr = fb.pressures_bar
        dp = self._dp_bar
        dp[0] = pr[0, 0] - pr[0, 1]
        dp[1] = pr[1, 0] - pr[1, 1]
        dp[2] = pr[2, 0] - pr[2, 1]
        if not dt_s > 0.0:
            dt_s = self.period_s
        _step(self.params, self.model.geom, self.model.masses, fb.pistons_mm, dp,
              q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, dt_s,
              self._y_est, self._v_est, self._y_prev, self._outer_int, self._inner_int, self._dp_ref_prev,
              self._dp_rate, self._uq, self._first, self.valve_v, self.saturated, self.dp_ref_bar)
        self._first = False
        return self.valve_v
