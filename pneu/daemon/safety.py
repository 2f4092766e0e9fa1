"""Per-tick safety checks of the loop. Each returns a :class:`pneu.daemon.states.Fault` code (0 = fine)
and leaves the axis, the offending value and the limit in ``axis``/``value``/``limit`` for the status.

- Following error (LinuxCNC's FERROR idea): per piston |q_ref - y| > FE_min + FE_per_speed |qd_ref|
  (limits.following_error_min_mm, limits.following_error_per_mm_s): a fast reference tolerates more lag,
  a standing one almost none.
- Soft limits: every piston inside [limits.soft_min_y_mm, limits.soft_max_y_mm] once homed.
- Pressure plausibility: gauge pressures inside [daemon.pressure_min_bar, daemon.pressure_max_bar]; a
  reading outside cannot come from a 6 bar supply and means an open, shorted or failed sensor.
- Encoder plausibility: a step larger than daemon.encoder_jump_mm per period of elapsed time (2 m/s at
  1 kHz; the pistons never approach that, PLANT.md 1.5) is a jump; no count change for daemon.frozen_time_s while
  the valve is driven more than daemon.frozen_valve_offset_v off centre is a frozen encoder (a piston
  with a fully open valve moves within milliseconds).
Work arrays are preallocated: the checks allocate nothing per tick.
"""

from __future__ import annotations

import numpy as np

from pneu.daemon.states import Fault


class SafetyMonitor:
    def __init__(self, cfg):
        lim, dmn = cfg.limits, cfg.daemon
        self.fe_min_mm = lim.following_error_min_mm
        self.fe_per_mm_s = lim.following_error_per_mm_s
        self.soft_min_mm = lim.soft_min_y_mm
        self.soft_max_mm = lim.soft_max_y_mm
        self.p_min_bar = dmn.pressure_min_bar
        self.p_max_bar = dmn.pressure_max_bar
        self.jump_mm = dmn.encoder_jump_mm
        self.frozen_offset_v = dmn.frozen_valve_offset_v
        self.frozen_time_s = dmn.frozen_time_s
        self.centre_v = cfg.valves.centre_v
        self.period_s = cfg.control.period_s
        self.prev_y = np.zeros(3)
        self.prev_counts = np.zeros(3, dtype=np.int64)
        self.still_s = np.zeros(3)
        self.have_prev = False
        self._a = np.zeros(3)
        self._b = np.zeros(3)
        self._p = np.zeros((3, 2))
        self.axis, self.value, self.limit = -1, 0.0, 0.0

    def reset(self) -> None:
        self.have_prev = False
        self.still_s[:] = 0.0

    def _trip(self, code, axis, value, limit) -> int:
        self.axis, self.value, self.limit = int(axis), float(value), float(limit)
        return int(code)

    def sensors(self, fb, u_prev_v, dt_s: float) -> int:
        """Pressure and encoder plausibility (every state, homed or not)."""
        p = fb.pressures_bar
        lo = p.min()
        hi = p.max()
        if lo < self.p_min_bar or hi > self.p_max_bar or not np.isfinite(hi + lo):
            k = int(np.argmin(p)) if lo < self.p_min_bar else int(np.argmax(np.nan_to_num(p, nan=1e9)))
            val = float(p.flat[k])
            return self._trip(Fault.PRESSURE, k // 2, val, self.p_min_bar if val < self.p_min_bar else self.p_max_bar)
        y = fb.pistons_mm
        if self.have_prev:
            np.subtract(y, self.prev_y, out=self._a)
            np.abs(self._a, out=self._a)
            # the limit is a speed (jump_mm per period): a late tick legitimately sees a longer step
            limit = self.jump_mm * max(1.0, dt_s / self.period_s)
            if self._a.max() > limit:
                k = int(np.argmax(self._a))
                return self._trip(Fault.ENCODER_JUMP, k, self._a[k], limit)
            np.subtract(u_prev_v, self.centre_v, out=self._b)
            np.abs(self._b, out=self._b)
            for i in range(3):
                if fb.counts[i] == self.prev_counts[i] and self._b[i] > self.frozen_offset_v:
                    self.still_s[i] += dt_s
                    if self.still_s[i] >= self.frozen_time_s:
                        return self._trip(Fault.ENCODER_FROZEN, i, self.still_s[i], self._b[i])
                else:
                    self.still_s[i] = 0.0
        self.prev_y[:] = y
        self.prev_counts[:] = fb.counts
        self.have_prev = True
        return 0

    def tracking(self, y_mm, q_ref_mm, qd_ref_mm_s, soft_limits: bool = True, extra_mm: float = 0.0) -> int:
        """Following error and soft limits (closed loop on a homed rig). While the first move eases the
        pistons off the end stops homing ended on, ``soft_limits`` is False (y = 0 lies outside them) and
        ``extra_mm`` widens FERROR for the seals' breakaway from the stop (PLANT.md 2)."""
        if soft_limits and (y_mm.min() < self.soft_min_mm or y_mm.max() > self.soft_max_mm):
            k = int(np.argmin(y_mm)) if y_mm.min() < self.soft_min_mm else int(np.argmax(y_mm))
            lim = self.soft_min_mm if y_mm[k] < self.soft_min_mm else self.soft_max_mm
            return self._trip(Fault.SOFT_LIMIT, k, y_mm[k], lim)
        np.subtract(q_ref_mm, y_mm, out=self._a)
        np.abs(self._a, out=self._a)
        np.abs(qd_ref_mm_s, out=self._b)
        self._b *= self.fe_per_mm_s
        self._b += self.fe_min_mm + extra_mm
        if (self._a > self._b).any():
            k = int(np.argmax(self._a - self._b))
            return self._trip(Fault.FOLLOWING_ERROR, k, self._a[k], self._b[k])
        return 0
