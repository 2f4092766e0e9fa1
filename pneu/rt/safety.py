"""Per-tick safety checks of the loop. Each returns a :class:`pneu.rt.states.Fault` code (0 = fine)
and leaves the axis, the offending value and the limit in ``axis``/``value``/``limit`` for the status.

- Following error (LinuxCNC's FERROR idea): per piston |q_ref - y| > FE_min + FE_per_speed |qd_ref|
  (limits.following_error_min_mm, limits.following_error_per_mm_s): a fast reference tolerates more lag,
  a standing one almost none.
- Soft limits: every piston inside [limits.soft_min_y_mm, limits.soft_max_y_mm] once homed.
- Pressure plausibility: gauge pressures inside [safety.pressure_min_bar, safety.pressure_max_bar]; a
  reading outside cannot come from a 6 bar supply and means an open, shorted or failed sensor.
- Encoder jump: a step larger than safety.encoder_jump_mm per period of the time between the two samples
  (the samples' timestamps or the wake-to-wake dt, whichever is longer; 2 m/s at 1 kHz;
  the pistons never approach that, PLANT.md 1.5). A frozen encoder has one rule set, the plausibility
  checks' (:mod:`pneu.rt.plausibility`, on a job's path); outside a path the following-error check is
  its backstop (a frozen reading with the reference moving away opens up the error), and homing drives
  the valves at most ``homing.max_valve_offset_v`` off centre, not enough to tell a stuck seal from a
  frozen counter.
The arithmetic is one numba kernel per call (``_check``) over preallocated state arrays: the loop calls
:meth:`SafetyMonitor.check` once per tick (sensors, then following error and soft limits), which costs
one dispatch instead of the ~20 small numpy operations the same checks take in Python (13.6 us p50 per
printing tick, bench/bench_daemon.py). Nothing is allocated per tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.rt.states import Fault

_PRESSURE = int(Fault.PRESSURE)
_JUMP = int(Fault.ENCODER_JUMP)
_SOFT = int(Fault.SOFT_LIMIT)
_FERROR = int(Fault.FOLLOWING_ERROR)

# prm slots
P_MIN, P_MAX, JUMP_MM, PERIOD_S, SOFT_MIN, SOFT_MAX, FE_MIN, FE_PER = range(8)
# fst slots: prev_y 0..2, have_prev 3, prev sample time 4 (s)


@njit(cache=True, nogil=True)
def _sensors(p, y, dt_s, t_s, prm, fst, res):
    # pressure window; a NaN reading (failed conversion) counts as out of range before anything else
    k_nan, k_lo, k_hi = -1, 0, 0
    for k in range(6):
        v = p.flat[k]
        if v != v:
            if k_nan < 0:
                k_nan = k
        else:
            if v < p.flat[k_lo]:
                k_lo = k
            if v > p.flat[k_hi]:
                k_hi = k
    if k_nan >= 0:
        res[0], res[1], res[2] = k_nan // 2, p.flat[k_nan], prm[P_MAX]
        return _PRESSURE
    if p.flat[k_lo] < prm[P_MIN]:
        res[0], res[1], res[2] = k_lo // 2, p.flat[k_lo], prm[P_MIN]
        return _PRESSURE
    if p.flat[k_hi] > prm[P_MAX]:
        res[0], res[1], res[2] = k_hi // 2, p.flat[k_hi], prm[P_MAX]
        return _PRESSURE
    if fst[3] != 0.0:
        # the jump limit is a speed (jump_mm per period) times the time the two samples lie apart: the
        # tick's wake-to-wake dt, or the samples' own timestamps when the process was held up between
        # waking and reading (the counter ran on meanwhile; a realtime simulated rig integrates to the read)
        elapsed_s = max(dt_s, t_s - fst[4])
        limit = prm[JUMP_MM] * max(1.0, elapsed_s / prm[PERIOD_S])
        k_max, a_max = 0, -1.0
        for i in range(3):
            a = abs(y[i] - fst[i])
            if a > a_max:
                k_max, a_max = i, a
        if a_max > limit:
            res[0], res[1], res[2] = k_max, a_max, limit
            return _JUMP
    for i in range(3):
        fst[i] = y[i]
    fst[3] = 1.0
    fst[4] = t_s
    return 0


@njit(cache=True, nogil=True)
def _tracking(y, q_ref, qd_ref, soft, extra_mm, prm, res):
    if soft:
        k_lo, k_hi = 0, 0
        for i in range(1, 3):
            if y[i] < y[k_lo]:
                k_lo = i
            if y[i] > y[k_hi]:
                k_hi = i
        if y[k_lo] < prm[SOFT_MIN]:
            res[0], res[1], res[2] = k_lo, y[k_lo], prm[SOFT_MIN]
            return _SOFT
        if y[k_hi] > prm[SOFT_MAX]:
            res[0], res[1], res[2] = k_hi, y[k_hi], prm[SOFT_MAX]
            return _SOFT
    k_worst, worst = -1, -math.inf
    for i in range(3):
        a = abs(q_ref[i] - y[i])
        b = prm[FE_MIN] + extra_mm + prm[FE_PER] * abs(qd_ref[i])
        if a > b and a - b > worst:
            k_worst, worst = i, a - b
            res[0], res[1], res[2] = i, a, b
    if k_worst >= 0:
        return _FERROR
    return 0


@njit(cache=True, nogil=True)
def _check(p, y, dt_s, t_s, q_ref, qd_ref, track, soft, extra_mm, prm, fst, res):
    code = _sensors(p, y, dt_s, t_s, prm, fst, res)
    if code == 0 and track:
        code = _tracking(y, q_ref, qd_ref, soft, extra_mm, prm, res)
    return code


MASS_UNCERTAINTY = 0.2  # the masses are estimates (rig.yaml ESTIMATE, PLANT.md 3.2): the gravity model within 20 %
_POSE_GRID = 15         # poses per axis over the soft-limit box for the model's lightest axis inertia


_MODEL_CACHE: dict[tuple, float] = {}


def _per_config(compute, cfg, sections: tuple[str, ...]) -> float:
    """``compute(cfg)``, kept per the values of the config sections it reads (a model scan over the stroke
    is tens of ms: computed once per configuration, not per SafetyMonitor or loop)."""
    d = cfg.as_dict()
    key = (compute.__name__, repr([d[k] for k in sections]))
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = compute(cfg)
    return _MODEL_CACHE[key]


def _lightest_axis_inertia_kg(cfg) -> float:
    """The least diagonal entry M_ii of the controller's lumped-mass model over the poses inside the soft
    limits (a grid of _POSE_GRID^3 piston positions; poses that do not assemble are skipped). ~45 ms, so
    kept per geometry, masses and limits."""
    return _per_config(_lightest_axis_inertia_on_grid, cfg, ("geometry", "cylinders", "masses", "limits"))


def _lightest_axis_inertia_on_grid(cfg) -> float:
    from pneu.control.models import ManipulatorModel
    from pneu.kinematics import DeltaKinematics

    model = ManipulatorModel(cfg, DeltaKinematics.from_config(cfg))
    ys = np.linspace(cfg.limits.soft_min_y_mm, cfg.limits.soft_max_y_mm, _POSE_GRID)
    least, zero = math.inf, np.zeros(3)
    for a in ys:
        for b in ys:
            for c in ys:
                try:
                    m, _, _ = model.terms(np.array([a, b, c]), zero)
                except ValueError:
                    continue
                least = min(least, float(np.min(np.diag(m))))
    return least if math.isfinite(least) else model.slider_mass_kg


def held_piston_error_mm(cfg) -> float:
    """The largest following error a fault-free piston held by its seal can reach while the loop builds
    the force that breaks it away (docs/security-derivations.md, "Following error"), from rig quantities:

    the force the chambers must reach, F = F_S,max (safety.frozen_breakaway_n: identified x 1.3 when
    present) + the pressure sensors' error on it, A (2 e_off + e_gain dp_max) + the gravity model's error
    (MASS_UNCERTAINTY |G|max) + the other axes' coupling (safety.frozen_coupling_n), with nothing credited
    to the friction feed-forward; the outer loop turns an error into force through M_ii K_P, M_ii the
    model's lightest axis inertia inside the soft limits, less the outer integral when it opposes at its
    clamp; and the delay predictor believes the commanded accelerations it carries N ticks ahead, which a
    held piston does not make, so it sees 1 + K_P (N dt)^2 / 2 + K_D N dt times less error."""
    from pneu.config import piston_area_m2
    from pneu.control import delay
    from pneu.control.controller import PRED_MAX

    c, s = cfg.control, cfg.safety
    gauge_max_pa = (cfg.pneumatics.supply_bar_abs - cfg.pneumatics.ambient_bar_abs) * 1e5
    sensor_n = piston_area_m2(cfg) * (2.0 * s.pressure_offset_bar * 1e5 + s.pressure_gain_error * gauge_max_pa)
    force_n = max(s.frozen_breakaway_n) + sensor_n + MASS_UNCERTAINTY * s.frozen_gravity_n + s.frozen_coupling_n
    integral_m_s2 = c.outer_integral_limit_mm_s2 * 1e-3 if c.outer_ki_per_s3 > 0.0 else 0.0
    horizon_s = delay.predictor_ticks(cfg, PRED_MAX - 1) * c.period_s
    softening = 1.0 + c.outer_kp_per_s2 * horizon_s ** 2 / 2.0 + c.outer_kd_per_s * horizon_s
    accel_m_s2 = force_n / _lightest_axis_inertia_kg(cfg) + integral_m_s2
    return 1e3 * softening * accel_m_s2 / c.outer_kp_per_s2


def following_error_min_mm(cfg) -> float:
    """FERROR's standstill allowance: limits.following_error_min_mm as configured, or with ``auto`` the
    largest error a fault-free held piston reaches (:func:`held_piston_error_mm`)."""
    v = cfg.limits.following_error_min_mm
    return held_piston_error_mm(cfg) if v == "auto" else float(v)


def _largest_force_rate_n_s(cfg) -> float:
    """The fastest a valve at full opening can change its axis's force A d(P1 - P2)/dt, piston at rest,
    over the soft-limit stroke (50 positions): the controller's valve and chamber model
    (models.valve_opening_for_rate), the filling chamber at ambient (its inflow choked, the most) and the
    venting one at supply (its outflow the most); the small chamber at a soft limit sets it."""
    return _per_config(_largest_force_rate_on_stroke, cfg, ("geometry", "cylinders", "valves", "pneumatics", "limits"))


def _largest_force_rate_on_stroke(cfg) -> float:
    from pneu.config import piston_area_m2
    from pneu.control.models import ManipulatorModel, valve_opening_for_rate
    from pneu.kinematics import DeltaKinematics

    pn = ManipulatorModel(cfg, DeltaKinematics.from_config(cfg)).pneumatics
    p_amb, p_s = cfg.pneumatics.ambient_bar_abs * 1e5, cfg.pneumatics.supply_bar_abs * 1e5
    best = 0.0
    for y_mm in np.linspace(cfg.limits.soft_min_y_mm, cfg.limits.soft_max_y_mm, 50):
        for push in (1.0, -1.0):
            p_a, p_b = (p_amb, p_s) if push > 0.0 else (p_s, p_amb)
            _, gain = valve_opening_for_rate(pn, y_mm * 1e-3, 0.0, p_a, p_b, push * 1e12)
            best = max(best, gain)
    return best * piston_area_m2(cfg)


def watchdog_gap_bound_s(cfg) -> tuple[float, dict]:
    """The longest loop stall a piston may drift through unsupervised and still stay inside FERROR's
    standstill allowance e (docs/security-derivations.md, "Watchdog"): during a stall the valves hold the
    last command. Tracking: v0 T + a T^2 / 2 <= e at the print speed and the joint acceleration limit;
    saturated from rest: the force rises at most at the valve's full-open rate F', on the lightest axis
    inertia M inside the soft limits, F' T^3 / (6 M) <= e. Returns (the lesser, its terms)."""
    e_m = following_error_min_mm(cfg) * 1e-3
    v0 = cfg.limits.print_speed_mm_s * 1e-3
    a = cfg.limits.max_joint_accel_mm_s2 * 1e-3
    tracking_s = (-v0 + math.sqrt(v0 * v0 + 2.0 * a * e_m)) / a
    rate_n_s, mass_kg = _largest_force_rate_n_s(cfg), _lightest_axis_inertia_kg(cfg)
    saturated_s = (6.0 * e_m * mass_kg / rate_n_s) ** (1.0 / 3.0)
    return min(tracking_s, saturated_s), {"tracking_s": tracking_s, "saturated_s": saturated_s,
                                          "force_rate_n_per_ms": rate_n_s * 1e-3, "allowance_mm": e_m * 1e3}


class SafetyMonitor:
    def __init__(self, cfg):
        lim, dmn = cfg.limits, cfg.safety
        self.prm = np.zeros(8)
        self.prm[P_MIN], self.prm[P_MAX] = dmn.pressure_min_bar, dmn.pressure_max_bar
        self.prm[JUMP_MM], self.prm[PERIOD_S] = dmn.encoder_jump_mm, cfg.control.period_s
        self.prm[SOFT_MIN], self.prm[SOFT_MAX] = lim.soft_min_y_mm, lim.soft_max_y_mm
        self.prm[FE_MIN], self.prm[FE_PER] = following_error_min_mm(cfg), lim.following_error_per_mm_s
        self._fst = np.zeros(5)
        self._res = np.array([-1.0, 0.0, 0.0])

    @property
    def fe_min_mm(self) -> float:
        return float(self.prm[FE_MIN])

    @fe_min_mm.setter
    def fe_min_mm(self, value: float) -> None:  # headless measurement runs switch FERROR off with inf
        self.prm[FE_MIN] = value

    @property
    def axis(self) -> int:
        return int(self._res[0])

    @property
    def value(self) -> float:
        return float(self._res[1])

    @property
    def limit(self) -> float:
        return float(self._res[2])

    @property
    def rule(self) -> int:
        return 0  # one rule per fault code here (pneu.rt.states.FaultRule.NONE)

    @property
    def chamber(self) -> int:
        return -1

    @property
    def have_prev(self) -> bool:
        return self._fst[3] != 0.0

    def reset(self) -> None:
        self._fst[3] = 0.0

    def check(self, fb, dt_s: float, q_ref_mm, qd_ref_mm_s, track: bool, soft_limits: bool = True,
              extra_mm: float = 0.0) -> int:
        """One tick: :meth:`sensors`, then (``track``: closed loop on a homed rig) :meth:`tracking`."""
        return _check(fb.pressures_bar, fb.pistons_mm, dt_s, fb.t_s, q_ref_mm, qd_ref_mm_s, track, soft_limits,
                      extra_mm, self.prm, self._fst, self._res)

    def sensors(self, fb, dt_s: float) -> int:
        """Pressure window and encoder jump (every state, homed or not)."""
        return _sensors(fb.pressures_bar, fb.pistons_mm, dt_s, fb.t_s, self.prm, self._fst, self._res)

    def tracking(self, y_mm, q_ref_mm, qd_ref_mm_s, soft_limits: bool = True, extra_mm: float = 0.0) -> int:
        """Following error and soft limits (closed loop on a homed rig). While the first move eases the
        pistons off the end stops homing ended on, ``soft_limits`` is False (y = 0 lies outside them) and
        ``extra_mm`` widens FERROR for the seals' breakaway from the stop (PLANT.md 2)."""
        return _tracking(y_mm, q_ref_mm, qd_ref_mm_s, soft_limits, extra_mm, self.prm, self._res)
