"""Homing: find each encoder's zero (the piston at its upper end stop, y = 0) from an unknown offset.

Why this sequence (computed with :mod:`pneu.kinematics`, Table 4.1 geometry): with all three sliders
at their upper ends (y = 0) the rods cannot meet, so the three upper stops are never reachable at
once; one axis's upper stop is reachable when the other two are low (y >= ~275 mm with both equal).
So homing runs three steps; in step k

- axis k is driven up (y decreasing) toward its upper stop,
- the two other axes are driven down toward their lower stops, at the same slow speed.

Every path of this kind from a reachable pose stays assembled (checked on 300 random reachable
starts: axis k up, others down, each clipped at its stop) and ends well away from singularities
(at y = (0, 500, 500): |s.d0|/l >= 0.85, det >= 0.83). Each axis is moved by a gentle relative
position loop on encoder increments: its reference runs at homing.speed_mm_s but never more than
homing.lead_mm ahead of the piston, and the valve authority is clipped to
homing.max_valve_offset_v, so against a stop the cylinder only leans on it. An axis is stalled
when it moves less than homing.stall_mm in a homing.stall_window_s window; a step ends when all three
are stalled. The upper stall of axis k gives its zero; the lower stalls (each axis hits its lower stop
in the two other steps) give a check: lower - upper must equal the stroke within
homing.stroke_tolerance_mm, which catches a stall that was not an end stop (a jammed slider, a rod
lock). All arithmetic is on preallocated arrays; ``update`` runs inside the 1 kHz tick.
"""

from __future__ import annotations

import numpy as np

from pneu.config import valve_sign

RUNNING, DONE, FAILED = 0, 1, -1
FAIL_TIMEOUT, FAIL_STROKE = 1, 2


class Homing:
    def __init__(self, cfg):
        d = cfg.homing
        self.speed_mm_s = d.speed_mm_s
        self.max_offset_v = d.max_valve_offset_v
        self.kp_v_per_mm = d.kp_v_per_mm
        self.lead_mm = d.lead_mm
        self.window_s = d.stall_window_s
        self.stall_mm = d.stall_mm
        self.tolerance_mm = d.stroke_tolerance_mm
        self.stroke_mm = cfg.cylinders.stroke_mm
        self.mm_per_count = cfg.sensors.encoder_resolution_um * 1e-3
        self.centre_v = cfg.valves.centre_v
        # u > centre fills chamber A (upper), pushing the piston down (y up) when wired "a"
        self.fill_sign = valve_sign(cfg)
        self.step_timeout_s = (self.stroke_mm + 50.0) / self.speed_mm_s + 3.0 * self.window_s + 2.0
        self.ref = np.zeros(3)
        self.direction = np.zeros(3)
        self.stalled = np.zeros(3, dtype=bool)
        self.window_y = np.zeros(3)
        self.upper_counts = np.zeros(3, dtype=np.int64)
        self.lower_counts = np.zeros(3, dtype=np.int64)
        self.have_lower = np.zeros(3, dtype=bool)
        self.measured_stroke_mm = np.full(3, np.nan)
        self._e = np.zeros(3)
        self.step = 0
        self.t_step_s = 0.0
        self.t_window_s = 0.0
        self.fail_axis, self.fail_value, self.fail_reason = -1, 0.0, 0

    def start(self, fb) -> None:
        self.step = 0
        self.have_lower[:] = False
        self.measured_stroke_mm[:] = np.nan
        self._begin_step(fb)

    def _begin_step(self, fb) -> None:
        self.direction[:] = 1.0          # down, toward the lower stops
        self.direction[self.step] = -1.0  # this step's axis: up, toward its upper stop
        self.ref[:] = fb.pistons_mm
        self.window_y[:] = fb.pistons_mm
        self.stalled[:] = False
        self.t_step_s = 0.0
        self.t_window_s = 0.0

    def update(self, fb, dt_s: float, u_out) -> int:
        """One tick: writes the valve voltages into ``u_out``; returns RUNNING, DONE or FAILED."""
        y = fb.pistons_mm
        self.t_step_s += dt_s
        self.t_window_s += dt_s
        # drag the reference: it moves at the homing speed but stays within lead_mm of the piston
        for i in range(3):
            if not self.stalled[i]:
                r = self.ref[i] + self.direction[i] * self.speed_mm_s * dt_s
                lo, hi = y[i] - self.lead_mm, y[i] + self.lead_mm
                self.ref[i] = lo if r < lo else (hi if r > hi else r)
        if self.t_window_s >= self.window_s:
            for i in range(3):
                if not self.stalled[i] and abs(y[i] - self.window_y[i]) < self.stall_mm:
                    self.stalled[i] = True
                    self.ref[i] = y[i]  # stop leaning on the stop
                    if self.direction[i] < 0:
                        self.upper_counts[i] = fb.counts[i]
                    else:
                        self.lower_counts[i] = fb.counts[i]
                        self.have_lower[i] = True
            self.window_y[:] = y
            self.t_window_s = 0.0
        np.subtract(self.ref, y, out=self._e)
        self._e *= self.kp_v_per_mm * self.fill_sign
        np.clip(self._e, -self.max_offset_v, self.max_offset_v, out=self._e)
        np.add(self._e, self.centre_v, out=u_out)
        if self.stalled.all():
            self.step += 1
            if self.step == 3:
                return self._finish()
            self._begin_step(fb)
        elif self.t_step_s > self.step_timeout_s:
            self.fail_axis = int(np.argmin(self.stalled))
            self.fail_value, self.fail_reason = self.t_step_s, FAIL_TIMEOUT
            return FAILED
        return RUNNING

    def _finish(self) -> int:
        for i in range(3):
            if self.have_lower[i]:
                self.measured_stroke_mm[i] = abs(int(self.lower_counts[i]) - int(self.upper_counts[i])) * self.mm_per_count
                if abs(self.measured_stroke_mm[i] - self.stroke_mm) > self.tolerance_mm:
                    self.fail_axis, self.fail_value = i, float(self.measured_stroke_mm[i])
                    self.fail_reason = FAIL_STROKE
                    return FAILED
        return DONE
