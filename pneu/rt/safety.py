"""Per-tick safety checks of the loop. Each returns a :class:`pneu.rt.states.Fault` code (0 = fine)
and leaves the axis, the offending value and the limit in ``axis``/``value``/``limit`` for the status.

- Following error (LinuxCNC's FERROR idea): per piston |q_ref - y| > FE_min + FE_per_speed |qd_ref|
  (limits.following_error_min_mm, limits.following_error_per_mm_s): a fast reference tolerates more lag,
  a standing one almost none.
- Soft limits: every piston inside [limits.soft_min_y_mm, limits.soft_max_y_mm] once homed.
- Pressure plausibility: gauge pressures inside [safety.pressure_min_bar, safety.pressure_max_bar]; a
  reading outside cannot come from a 6 bar supply and means an open, shorted or failed sensor.
- Encoder jump: a step larger than safety.encoder_jump_mm per period of elapsed time (2 m/s at 1 kHz;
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
# fst slots: prev_y 0..2, have_prev 3


@njit(cache=True, nogil=True)
def _sensors(p, y, dt_s, prm, fst, res):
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
        # the jump limit is a speed (jump_mm per period): a late tick legitimately sees a longer step
        limit = prm[JUMP_MM] * max(1.0, dt_s / prm[PERIOD_S])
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
def _check(p, y, dt_s, q_ref, qd_ref, track, soft, extra_mm, prm, fst, res):
    code = _sensors(p, y, dt_s, prm, fst, res)
    if code == 0 and track:
        code = _tracking(y, q_ref, qd_ref, soft, extra_mm, prm, res)
    return code


class SafetyMonitor:
    def __init__(self, cfg):
        lim, dmn = cfg.limits, cfg.safety
        self.prm = np.zeros(8)
        self.prm[P_MIN], self.prm[P_MAX] = dmn.pressure_min_bar, dmn.pressure_max_bar
        self.prm[JUMP_MM], self.prm[PERIOD_S] = dmn.encoder_jump_mm, cfg.control.period_s
        self.prm[SOFT_MIN], self.prm[SOFT_MAX] = lim.soft_min_y_mm, lim.soft_max_y_mm
        self.prm[FE_MIN], self.prm[FE_PER] = lim.following_error_min_mm, lim.following_error_per_mm_s
        self._fst = np.zeros(4)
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
    def have_prev(self) -> bool:
        return self._fst[3] != 0.0

    def reset(self) -> None:
        self._fst[3] = 0.0

    def check(self, fb, dt_s: float, q_ref_mm, qd_ref_mm_s, track: bool, soft_limits: bool = True,
              extra_mm: float = 0.0) -> int:
        """One tick: :meth:`sensors`, then (``track``: closed loop on a homed rig) :meth:`tracking`."""
        return _check(fb.pressures_bar, fb.pistons_mm, dt_s, q_ref_mm, qd_ref_mm_s, track, soft_limits,
                      extra_mm, self.prm, self._fst, self._res)

    def sensors(self, fb, dt_s: float) -> int:
        """Pressure window and encoder jump (every state, homed or not)."""
        return _sensors(fb.pressures_bar, fb.pistons_mm, dt_s, self.prm, self._fst, self._res)

    def tracking(self, y_mm, q_ref_mm, qd_ref_mm_s, soft_limits: bool = True, extra_mm: float = 0.0) -> int:
        """Following error and soft limits (closed loop on a homed rig). While the first move eases the
        pistons off the end stops homing ended on, ``soft_limits`` is False (y = 0 lies outside them) and
        ``extra_mm`` widens FERROR for the seals' breakaway from the stop (PLANT.md 2)."""
        return _tracking(y_mm, q_ref_mm, qd_ref_mm_s, soft_limits, extra_mm, self.prm, self._res)
