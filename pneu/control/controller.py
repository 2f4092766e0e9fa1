"""Dual-loop pneumatic position control with inverse dynamics (thesis ch. 5), and our improved scheme.

Contract (docs/control.md has the full table): ``Controller(cfg, kin, scheme)``; ``reset(fb)`` before the
first ``step`` (bumpless); ``step(fb, q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, dt_s) -> (3,) valve volts``,
the returned array is the controller's own and is overwritten by the next step; ``saturated`` (3,) bool
tells which outputs hit 0 V or 10 V this tick.

Per tick, in execution order (units: SI inside, mm and bar at the edges; docs/control.md 2.1-2.2):

1. speed v: backward difference of the encoder, first-order low-pass (``derivative_filter_hz`` for the
   thesis scheme, ``best_derivative_filter_hz`` for best).
2. outer loop, Eq. 5.6: e = q_d - q, u_q = q_d'' + K_D (q_d' - v) + K_P e [+ K_I int e: outer_integral].
3. inverse dynamics, Eq. 5.4 with 5.5: tau = M(q) u_q + C(q, v_c) v_c + G(q) [+ friction]; v_c = v
   (thesis) or q_d' (reference_velocity_model). Friction (friction_ff): the Stribeck curve of
   models.stribeck_force, its level at the estimated speed (friction_estimated_speed), scaled by the
   adapted theta (friction_adapt), its direction from q_d'(t + friction_lead_s) by a second-order Taylor
   step (q_d', q_d'' and the difference of q_d''). Force to pressure (Fig. 5.4): dP_ref = tau / A_p.
4. pressure loop per axis, e_p = dP_ref - (P1 - P2):
   - thesis, Eq. 5.2 / Fig. 5.2: u = centre + s (K_p,in e_p + I), u_sat = clip(u),
     I += dt (K_i,in e_p + K_b,in s (u_sat - u)); s = +1 if a positive voltage fills chamber A (P1);
   - best (valve_inversion): desired d(dP)/dt = dP_ref' + 2 pi pressure_loop_hz e_p + I, turned into a
     spool opening by inverting the chamber and ISO 6358 valve model (models.valve_opening_for_rate).

``reset`` zeroes the estimators and integrators and makes the first output the centre voltage (the valves'
state when a controller takes over): no jump. The adapted friction scale survives resets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.config import valve_sign
from pneu.control import delay
from pneu.control.models import ManipulatorModel, model_terms, stribeck_force, valve_opening_for_rate

SCHEMES = ("thesis", "best")

# indices into the parameter vector of the compiled step
(P_KP_IN, P_KI_IN, P_KB_IN, P_KP_OUT, P_KD_OUT, P_KI_OUT, P_I_LIM, P_DFILT_HZ, P_PL_HZ, P_PL_KI,
 P_DEADBAND, P_FC, P_FCP, P_FRATIO, P_VS, P_FVISC, P_AREA, P_VMIN, P_VMAX, P_VC, P_SIGN, P_PAMB,
 P_F_FRICTION, P_F_VALVE, P_F_INTEGRAL, P_F_REFVEL, P_F_ADAPT, P_ADAPT_GAIN, P_ADAPT_LAMBDA,
 P_ADAPT_MIN, P_ADAPT_MAX, P_F_FEST, P_FLEAD, P_PERIOD, P_PRED_N, P_DB0) = range(36)
N_PARAMS = P_DB0 + 3  # P_DB0..P_DB0+2: the dead band per valve (the config's, or identified)
PRED_MAX = 32  # ticks of u_q history the delay predictor keeps (>= the longest loop delay it may be given)

# the improvements over the thesis scheme, each switchable for the ablation in bench/bench_control.py
FEATURES = ("friction_ff", "friction_estimated_speed", "friction_adapt", "valve_inversion", "outer_integral",
            "reference_velocity_model", "delay_predictor")
# kept because they measurably helped on the simulated rig (docs/control.md, bench/bench_control.py)
BEST_FEATURES = ("friction_ff", "friction_estimated_speed", "friction_adapt", "valve_inversion",
                 "outer_integral", "reference_velocity_model", "delay_predictor")


@njit(inline="always")
def _take_over(y_mm, ydd_ref_mm_s2, st_y, st_v, st_yprev, st_oint, st_theta, st_yddref):
    """First tick after reset: estimators start at the measurement, the outer integral at zero, and an
    unset friction scale at 1 (the model's Coulomb level as identified)."""
    for i in range(3):
        st_y[i] = y_mm[i]
        st_v[i] = 0.0
        st_yprev[i] = y_mm[i]
        st_oint[i] = 0.0
        st_yddref[i] = ydd_ref_mm_s2[i]
        if st_theta[i] <= 0.0:
            st_theta[i] = 1.0


@njit(inline="always")
def _inertia_and_bias(geom, masses, y_mm, y_ref_mm, vc, m, n, p):
    """M(q) and C(q, v_c) v_c + G(q) of Eq. 5.4-5.5 into m, n (p scratch), at the measured pistons.
    A measurement off the assembly falls back to the reference pose, then to the carriage masses alone:
    never NaN to the valves."""
    ok = model_terms(geom, masses, y_mm, vc, m, n, p)
    if not ok:
        ok = model_terms(geom, masses, y_ref_mm, vc, m, n, p)
        if not ok:
            for i in range(3):
                n[i] = 0.0
                for k in range(3):
                    m[i, k] = masses[0] if i == k else 0.0


@njit(inline="always")
def _friction_feedforward(par, pr_bar, yd_ref_mm_s, ydd_ref_mm_s2, dt, st_v, st_theta, st_yddref,
                          use_fest, use_adapt, fric):
    """The friction term added to Eq. 5.4's tau (N per axis, into fric): the Stribeck curve (PLANT.md 1.4,
    models.stribeck_force) at a Coulomb level that grows with the chamber pressures, scaled by the adapted
    theta. Reads the speed estimate of the previous tick (st_v before this tick's update)."""
    mm = 1e-3
    for i in range(3):
        fc = par[P_FC] + par[P_FCP] * (pr_bar[i, 0] + pr_bar[i, 1])
        # anticipate a reversal: the pressure difference needs ~the lead time L to swing by 2 F_C,
        # so the friction direction is taken from q_d'(t + L) ~ q_d' + L q_d'' + L^2/2 jerk (Taylor to
        # second order; the jerk is the difference of the reference's q_d''). The jerk term matters at
        # a stop: there q_d'' -> 0 together with q_d', and the first-order guess flips the direction
        # before the stop (pushing backwards as if reversing); the second-order one stays >= 0.
        jerk = (ydd_ref_mm_s2[i] - st_yddref[i]) / dt
        lead = par[P_FLEAD]
        v_lead = (yd_ref_mm_s[i] + lead * ydd_ref_mm_s2[i] + 0.5 * lead * lead * jerk) * mm
        if use_fest:
            # Stribeck level at the estimated speed (cancels the friction curve's negative slope, the
            # cause of stick-slip), direction and viscous part from the reference
            vr = yd_ref_mm_s[i] * mm
            ve = st_v[i] * mm if st_v[i] * yd_ref_mm_s[i] > 0.0 else 0.0
            x = ve / par[P_VS]
            fric[i] = (fc * (1.0 + (par[P_FRATIO] - 1.0) * math.exp(-x * x))
                       * math.tanh(20.0 * v_lead / par[P_VS]) + par[P_FVISC] * vr)
        else:
            fric[i] = stribeck_force(v_lead, fc, par[P_FRATIO], par[P_VS], par[P_FVISC])
        if use_adapt:
            fric[i] *= st_theta[i]


@njit(inline="always")
def _estimate_speed(par, y_mm, ydd_ref_mm_s2, dt, first, st_v, st_yprev, st_yddref):
    """Step 1: the encoder's backward difference through a first-order low-pass (mm/s, into st_v); also
    remembers this tick's position and q_d'' for the next tick's difference and jerk."""
    alpha = 1.0 - math.exp(-2.0 * math.pi * par[P_DFILT_HZ] * dt)
    for i in range(3):
        raw = (y_mm[i] - st_yprev[i]) / dt if not first else 0.0
        st_v[i] += alpha * (raw - st_v[i])
    for i in range(3):
        st_yprev[i] = y_mm[i]
        st_yddref[i] = ydd_ref_mm_s2[i]


@njit(inline="always")
def _predict(par, st_uq, head, i, y_mm, v_mm_s):
    """Position (m) and speed (m/s) of axis i one loop delay (N ticks) ahead: the accelerations commanded
    in the last N ticks have not acted yet (ZOH, DAC tick, spool, line, PLANT.md 1.3), so they are
    integrated onto the measured state (a finite-horizon predictor: the PD then acts on the state its
    command will meet)."""
    mm = 1e-3
    n = int(par[P_PRED_N])
    dt = par[P_PERIOD]
    y = y_mm * mm
    v = v_mm_s * mm
    dv = 0.0
    dy = 0.0
    for j in range(1, n + 1):
        a = st_uq[i, (head - j) % PRED_MAX]
        dv += a * dt
        dy += a * dt * dt * (j - 0.5)
    return y + v * n * dt + dy, v + dv


@njit(inline="always")
def _outer_loop(par, y_mm, y_ref_mm, yd_ref_mm_s, ydd_ref_mm_s2, dt, st_v, st_oint, st_theta, use_int,
                adapt_friction, st_uq, st_head, uq):
    """Step 2, Eq. 5.6: u_q = q_d'' + K_D (q_d' - v) + K_P e [+ K_I int e, clamped] (m/s^2, into uq), on the
    state predicted one loop delay ahead against the reference there, and the adaptation of the friction
    scale theta from the measured errors."""
    mm = 1e-3
    head = int(st_head[0])
    n = par[P_PRED_N] * par[P_PERIOD]
    for i in range(3):
        e_meas = (y_ref_mm[i] - y_mm[i]) * mm
        ed_meas = (yd_ref_mm_s[i] - st_v[i]) * mm
        yp, vp = _predict(par, st_uq, head, i, y_mm[i], st_v[i])
        # the reference one delay ahead (Taylor, the reference is smooth: jerk-limited)
        yr = (y_ref_mm[i] + yd_ref_mm_s[i] * n + 0.5 * ydd_ref_mm_s2[i] * n * n) * mm
        vr = (yd_ref_mm_s[i] + ydd_ref_mm_s2[i] * n) * mm
        e = yr - yp
        ed = vr - vp
        u = ydd_ref_mm_s2[i] * mm + par[P_KD_OUT] * ed + par[P_KP_OUT] * e
        if use_int:
            st_oint[i] += e_meas * dt
            lim = par[P_I_LIM] * mm / par[P_KI_OUT]
            if st_oint[i] > lim:
                st_oint[i] = lim
            elif st_oint[i] < -lim:
                st_oint[i] = -lim
            u += par[P_KI_OUT] * st_oint[i]
        uq[i] = u
        st_uq[i, head % PRED_MAX] = u
        if adapt_friction:
            # adaptive Coulomb scale: theta' = gamma s sign(q_d'), s = e + e'/lambda (a sliding variable);
            # a positive s while moving forward means too little friction compensation
            sv = e_meas + ed_meas / par[P_ADAPT_LAMBDA]
            st_theta[i] += dt * par[P_ADAPT_GAIN] * (sv / mm) * math.tanh(yd_ref_mm_s[i] / 1.0)
            if st_theta[i] < par[P_ADAPT_MIN]:
                st_theta[i] = par[P_ADAPT_MIN]
            elif st_theta[i] > par[P_ADAPT_MAX]:
                st_theta[i] = par[P_ADAPT_MAX]


@njit(inline="always")
def _valve_by_inversion(par, pneumatic, i, y_m, v_m_s, pr_bar, ep, dt, first, st_dprate, st_iint):
    """Step 4b (best scheme), axis i: the desired d(dP)/dt = dP_ref' + 2 pi f_pl e_p + I turned into a
    spool opening by inverting the chamber and ISO 6358 valve model (docs/control.md); the rate integrator
    has back-calculation from the saturated output. Returns (unsaturated, saturated) volts."""
    if first:
        st_iint[i] = 0.0
    rate = st_dprate[i] + 2.0 * math.pi * par[P_PL_HZ] * ep + st_iint[i]  # bar/s
    p_a = (pr_bar[i, 0] + par[P_PAMB]) * 1e5
    p_b = (pr_bar[i, 1] + par[P_PAMB]) * 1e5
    a, gain = valve_opening_for_rate(pneumatic, y_m, v_m_s, p_a, p_b, rate * 1e5)
    d = par[P_DB0 + i]
    # spool command: skip the overlap d with a smooth step so noise around a = 0 does not chatter
    s_cmd = a * (1.0 - d) + d * math.tanh(a / 0.005)
    u = par[P_VC] + par[P_SIGN] * s_cmd * (par[P_VMAX] - par[P_VC])
    us = min(max(u, par[P_VMIN]), par[P_VMAX])
    # back-calculation on the rate integrator: the rate the saturated output can deliver
    excess_bar_s = (us - u) * par[P_SIGN] / (par[P_VMAX] - par[P_VC]) * gain * 1e-5
    if first:
        us = par[P_VC]
    st_iint[i] += dt * (par[P_PL_KI] * ep + par[P_KB_IN] * excess_bar_s)
    return u, us


@njit(inline="always")
def _valve_by_inner_pi(par, i, ep, dt, first, st_iint):
    """Step 4a (thesis scheme), axis i: inner PI on the pressure difference with back-calculation
    anti-windup, Eq. 5.2 / Fig. 5.2; bumpless: the first output is the centre voltage. Returns
    (unsaturated, saturated) volts."""
    if first:
        st_iint[i] = -par[P_KP_IN] * ep
    u = par[P_VC] + par[P_SIGN] * (par[P_KP_IN] * ep + st_iint[i])
    us = min(max(u, par[P_VMIN]), par[P_VMAX])
    st_iint[i] += dt * (par[P_KI_IN] * ep + par[P_KB_IN] * (us - u) * par[P_SIGN])
    return u, us


@njit(inline="always")
def _pressure_loops(par, pneumatic, y_mm, pr_bar, dt, m, n, fric, uq, st_v, st_iint, st_dpref, st_dprate,
                    first, use_valve, out_v, out_sat, out_dpref_bar, out_dp_bar):
    """Step 3, Eq. 5.4: tau = M u_q + C v + G (+ friction), to the pressure difference of Fig. 5.4
    (dP_ref = tau / A_p), with its filtered rate; then step 4 per axis on e_p = dP_ref - (P1 - P2)."""
    mm = 1e-3
    alpha_d = 1.0 - math.exp(-2.0 * math.pi * par[P_DFILT_HZ] * dt)
    for i in range(3):
        tau = n[i] + fric[i]
        for k in range(3):
            tau += m[i, k] * uq[k]
        dp_ref = tau / par[P_AREA] * 1e-5  # Fig. 5.4 force -> pressure difference, bar
        out_dpref_bar[i] = dp_ref
        dp = pr_bar[i, 0] - pr_bar[i, 1]
        out_dp_bar[i] = dp
        ep = dp_ref - dp
        if first:
            st_dpref[i] = dp_ref
            st_dprate[i] = 0.0
        st_dprate[i] += alpha_d * ((dp_ref - st_dpref[i]) / dt - st_dprate[i])
        st_dpref[i] = dp_ref
        if use_valve:
            u, us = _valve_by_inversion(par, pneumatic, i, y_mm[i] * mm, st_v[i] * mm, pr_bar, ep, dt, first,
                                        st_dprate, st_iint)
        else:
            u, us = _valve_by_inner_pi(par, i, ep, dt, first, st_iint)
        out_v[i] = us
        out_sat[i] = us != u


@njit(cache=True)
def _step(par, geom, masses, pneumatic, y_mm, pr_bar, y_ref_mm, yd_ref_mm_s, ydd_ref_mm_s2, dt,
          st_y, st_v, st_yprev, st_oint, st_iint, st_dpref, st_dprate, st_theta, st_yddref, st_uq, st_head,
          first, out_v, out_sat, out_dpref_bar, out_dp_bar):
    """One control period (module docstring, steps 1-4). The friction term and the model terms read the
    previous tick's speed estimate, the outer loop this tick's."""
    use_fric = par[P_F_FRICTION] > 0.5
    use_valve = par[P_F_VALVE] > 0.5
    use_int = par[P_F_INTEGRAL] > 0.5 and par[P_KI_OUT] > 0.0
    use_refvel = par[P_F_REFVEL] > 0.5
    use_adapt = par[P_F_ADAPT] > 0.5
    use_fest = par[P_F_FEST] > 0.5
    if first:
        _take_over(y_mm, ydd_ref_mm_s2, st_y, st_v, st_yprev, st_oint, st_theta, st_yddref)
        st_uq[:, :] = 0.0
    # model terms at the measured pistons (Eq. 5.4); C q' with the reference (noise-free) or estimated speed
    m = np.empty((3, 3))
    n = np.empty(3)
    p = np.empty(3)
    vc = np.empty(3)
    for i in range(3):
        vc[i] = yd_ref_mm_s[i] if use_refvel else st_v[i]
    _inertia_and_bias(geom, masses, y_mm, y_ref_mm, vc, m, n, p)
    fric = np.zeros(3)
    if use_fric:
        _friction_feedforward(par, pr_bar, yd_ref_mm_s, ydd_ref_mm_s2, dt, st_v, st_theta, st_yddref,
                              use_fest, use_adapt, fric)
    _estimate_speed(par, y_mm, ydd_ref_mm_s2, dt, first, st_v, st_yprev, st_yddref)
    uq = np.empty(3)
    _outer_loop(par, y_mm, y_ref_mm, yd_ref_mm_s, ydd_ref_mm_s2, dt, st_v, st_oint, st_theta, use_int,
                use_fric and use_adapt, st_uq, st_head, uq)
    _pressure_loops(par, pneumatic, y_mm, pr_bar, dt, m, n, fric, uq, st_v, st_iint, st_dpref, st_dprate,
                    first, use_valve, out_v, out_sat, out_dpref_bar, out_dp_bar)
    st_head[0] = (int(st_head[0]) + 1) % PRED_MAX

class Controller:
    """Position controller of the three axes; ``scheme`` "thesis" (ch. 5 as written) or "best"."""

    def __init__(self, cfg, kin, scheme: str = "best", features=None):
        if scheme not in SCHEMES:
            raise ValueError(f"unknown control scheme {scheme!r}: use one of {', '.join(SCHEMES)}")
        if features is None:
            features = BEST_FEATURES if scheme == "best" else ()
        unknown = set(features) - set(FEATURES)
        if unknown:
            raise ValueError(f"unknown controller feature {sorted(unknown)[0]!r}: use {', '.join(FEATURES)}")
        self.features = tuple(f for f in FEATURES if f in features)
        self.scheme = scheme
        self.model = ManipulatorModel(cfg, kin)
        c, v = cfg.control, cfg.valves
        par = np.zeros(N_PARAMS)
        par[P_KP_IN] = c.inner_kp_v_per_bar
        par[P_KI_IN] = c.inner_ki_v_per_bar_s
        par[P_KB_IN] = c.inner_kb_per_s
        par[P_KP_OUT] = c.outer_kp_per_s2  # the same PD in both schemes: they differ in everything else
        par[P_KD_OUT] = c.outer_kd_per_s
        par[P_KI_OUT] = c.outer_ki_per_s3
        par[P_I_LIM] = c.outer_integral_limit_mm_s2
        # the best scheme's raw speed and pressure-rate filters are much faster (measured: section 5 of
        # docs/control.md); the thesis scheme keeps its derivative filter
        par[P_DFILT_HZ] = c.derivative_filter_hz if scheme == "thesis" else c.best_derivative_filter_hz
        # the loop-delay rules (pneu.control.delay, docs/control.md 2.3): the pressure loop's bandwidth from its
        # phase margin, the outer loop's prediction horizon
        par[P_PL_HZ] = delay.pressure_loop_hz(cfg)
        par[P_PL_KI] = c.pressure_loop_ki_per_s2
        par[P_DEADBAND] = c.valve_dead_band
        par[P_DB0:P_DB0 + 3] = c.valve_dead_band
        par[P_FC], par[P_FCP] = self.model.coulomb_n, self.model.coulomb_per_bar_n
        par[P_FRATIO], par[P_VS], par[P_FVISC] = self.model.friction  # -, m/s, N s/m
        par[P_PAMB] = cfg.pneumatics.ambient_bar_abs
        par[P_ADAPT_GAIN] = c.friction_adapt_gain_per_mm_s
        par[P_ADAPT_LAMBDA] = c.friction_adapt_lambda_per_s
        par[P_FLEAD] = c.friction_lead_s
        par[P_PERIOD] = c.period_s
        # delay_predictor off: a horizon of 0 ticks is the plain PD on the measured state
        par[P_PRED_N] = delay.predictor_ticks(cfg, PRED_MAX - 1) if "delay_predictor" in self.features else 0.0
        par[P_ADAPT_MIN], par[P_ADAPT_MAX] = 0.3, 2.0  # projection: the Coulomb level is known within x0.3..x2
        par[P_AREA] = self.model.piston_area_m2
        par[P_VMIN], par[P_VMAX], par[P_VC] = v.min_v, v.max_v, v.centre_v
        par[P_SIGN] = valve_sign(cfg)
        for flag, name in ((P_F_FRICTION, "friction_ff"), (P_F_VALVE, "valve_inversion"),
                           (P_F_INTEGRAL, "outer_integral"), (P_F_REFVEL, "reference_velocity_model"),
                           (P_F_ADAPT, "friction_adapt"),
                           (P_F_FEST, "friction_estimated_speed")):
            par[flag] = 1.0 if name in self.features else 0.0
        self.params = par
        self.period_s = c.period_s
        self.centre_v = v.centre_v
        self._y_est = np.zeros(3)
        self._v_est = np.zeros(3)
        self._theta = np.ones(3)
        self._qdd_ref_prev = np.zeros(3)
        self._y_prev = np.zeros(3)
        self._outer_int = np.zeros(3)
        self._inner_int = np.zeros(3)
        self._dp_ref_prev = np.zeros(3)
        self._dp_rate = np.zeros(3)
        self._dp_bar = np.zeros(3)
        self._uq_hist = np.zeros((3, PRED_MAX))
        self._uq_head = np.zeros(1, dtype=np.int64)
        self._first = True
        self.valve_v = np.full(3, v.centre_v)
        self.saturated = np.zeros(3, dtype=bool)
        self.dp_ref_bar = np.zeros(3)
        # per-valve null offset (V, pneu.identified.null_offset_v): the spool's centre is at centre_v + this,
        # so the whole command, dead-band skip included, is shifted by it (PLANT.md 1.3: s_cmd - s_off)
        self.null_offset_v = np.zeros(3)
        self.dead_band = self.params[P_DB0:P_DB0 + 3]  # per valve, a view the kernel reads (identified)
        self._v_lim = (v.min_v, v.max_v)

    @property
    def velocity_mm_s(self) -> np.ndarray:
        """The current piston velocity estimate (mm/s)."""
        return self._v_est

    @property
    def dp_bar(self) -> np.ndarray:
        """The measured pressure differences P1 - P2 (bar) of the last step."""
        return self._dp_bar

    def reset(self, fb) -> None:
        """Take over bumplessly from the measured state in ``fb`` (a HAL Feedback)."""
        y = fb.pistons_mm
        self._y_est[:] = y
        self._y_prev[:] = y
        self._v_est[:] = 0.0
        self._outer_int[:] = 0.0
        self._inner_int[:] = 0.0
        self._first = True
        self.valve_v[:] = self.centre_v
        self.saturated[:] = False

    def reset_adaptation(self) -> None:
        """Start the friction adaptation's Coulomb scale afresh (1: the model's level). :meth:`reset` keeps it
        (a bumpless take-over keeps what was learnt); comparing two sets of values on the same path needs
        both to start from the same state (pneu.identify.verify)."""
        self._theta[:] = 1.0

    def step(self, fb, q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, dt_s: float) -> np.ndarray:
        """One control period: measured feedback + reference -> valve volts (3,). ``dt_s`` is the real
        elapsed time since the previous step (the nominal period is used if it is not positive)."""
        if not dt_s > 0.0:
            dt_s = self.period_s
        _step(self.params, self.model.geom, self.model.masses, self.model.pneumatics, fb.pistons_mm,
              fb.pressures_bar, q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, dt_s,
              self._y_est, self._v_est, self._y_prev, self._outer_int, self._inner_int, self._dp_ref_prev,
              self._dp_rate, self._theta, self._qdd_ref_prev, self._uq_hist, self._uq_head, self._first,
              self.valve_v, self.saturated,
              self.dp_ref_bar, self._dp_bar)
        self._first = False
        if self.null_offset_v.any():
            self.valve_v += self.null_offset_v
            np.clip(self.valve_v, self._v_lim[0], self._v_lim[1], out=self.valve_v)
        return self.valve_v
