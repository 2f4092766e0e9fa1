"""Fast sensor and actuator plausibility checks (issue 8 item 1), called by the loop after
:meth:`pneu.daemon.safety.SafetyMonitor.tracking` while a job's path runs (PRINTING, PAUSED): the regime
the thresholds below were measured in. Homing, easing off the end stops and the park move have other
pressure transients and are covered by the checks of :mod:`pneu.daemon.safety` alone.

The checks of :mod:`pneu.daemon.safety` catch gross faults (a reading outside any physical window, a
jump no piston can make, a following error over FERROR). Measured on the simulated rig, several faults
pass those for tens of ticks while the controller, trusting a bad reading, drives a piston hard (a
frozen encoder took 82 ticks to trip FERROR and let the piston reach 800 mm/s). Each check here looks
for the signature the fault leaves in the signals the loop already has, within a few ticks:

- Frozen encoder: a counter that has not changed for ``>= 2`` ticks while the reference moved more than
  ``daemon.frozen_ref_travel_mm`` over those ticks, or on ``daemon.frozen_open_ticks`` ticks with the
  valve more than ``daemon.frozen_open_v`` off centre. A tracking piston moves with its reference and
  an open valve moves it (the counter resolves 1 um); fault-free prints on the simulated rig showed at
  most 0.29 mm of reference travel, and at most 6 ticks with the valve > 2 V open, inside a run of
  unchanged counts (hard profile; reversals, where the seals stick, PLANT.md 2). The second rule catches the frozen
  counter when the controller, seeing no motion, opens the valve while the reference creeps.
- Open-circuit pressure sensor: a reading at or below ``daemon.pressure_open_bar``. The SDE1 reads
  0 V = 0 bar gauge with its wire off (PLANT.md 4); a chamber of a pressurized, closed-loop rig sits far
  above ambient (3.5-4.9 bar gauge measured in prints), so ~0 bar is a broken sensor, not a pressure.
- Stuck pressure sensor: the same reading (the same ADC code) on ``daemon.pressure_stuck_ticks`` ticks
  in a row in which that axis's valve command or its other chamber's reading changed. Sensor noise
  (0.05-0.1 % FS, PLANT.md 4) moves a live 12-bit reading by several codes per tick, and a changing
  valve opening moves the chamber pressure; fault-free prints never showed more than 5 identical
  samples in a row. Ticks with an
  unchanged command and sibling do not count (a noise-free reading of a still chamber may repeat).
- Supply lost: the mean of the six chamber pressures more than ``daemon.supply_fall_bar`` below its
  value when the checks started (the start of the job's path), or falling by more than
  ``daemon.supply_drop_bar`` within ``daemon.supply_drop_ticks`` ticks. With the supply present that
  mean is held by the valves' flow balance (4.17-4.39 bar gauge over whole prints of the nominal
  profile, never falling more than 0.033 bar in 5 ticks); without it, every chamber empties towards
  ambient through the valves together (PLANT.md 5, the shared supply line).
- Valve not responding (stuck spool): a command saturated the same way (``|u - centre| >
  daemon.valve_saturated_v``) for ``daemon.valve_check_ticks`` ticks while the following error grew by
  more than ``daemon.valve_against_mm`` in the direction that command should reduce (u > centre fills
  chamber A and pushes the piston to +y, so q_ref - y must fall). Fault-free prints grew at most 0.52 mm
  (nominal) and 1.25 mm (hard profile) that way over 5 saturated ticks (pneumatic lag after a
  reversal). safe() cannot close a stuck spool: detection names the cause and stops the other axes
  and the extruder; only removing the supply stops
  that axis.

No allocation per tick: fixed arrays and Python floats only. Each check returns a
:class:`pneu.daemon.states.Fault` code (0 = fine) and leaves ``axis``/``value``/``limit`` for the status,
like :class:`~pneu.daemon.safety.SafetyMonitor`.
"""

from __future__ import annotations

import numpy as np

from pneu.daemon.states import Fault


class Plausibility:
    def __init__(self, cfg):
        d = cfg.daemon
        self.frozen_travel_mm = float(d.frozen_ref_travel_mm)
        self.frozen_open_v = float(d.frozen_open_v)
        self.frozen_open_ticks = int(d.frozen_open_ticks)
        self.open_bar = float(d.pressure_open_bar)
        self.stuck_ticks = int(d.pressure_stuck_ticks)
        self.supply_fall_bar = float(d.supply_fall_bar)
        self.mean0_bar = 0.0
        self.drop_bar = float(d.supply_drop_bar)
        self.drop_ticks = int(d.supply_drop_ticks)
        self.mean_hist = np.zeros(self.drop_ticks + 1)
        self.valve_ticks = int(d.valve_check_ticks)
        self.valve_sat_v = float(d.valve_saturated_v)
        self.valve_against_mm = float(d.valve_against_mm)
        self.centre_v = float(cfg.valves.centre_v)
        # which way a command above centre pushes: filling chamber A (upper) drives the piston to +y
        self.push_sign = 1.0 if cfg.valves.positive_v_fills_chamber == "a" else -1.0
        self.prev_counts = np.zeros(3, dtype=np.int64)
        self.still_ticks = np.zeros(3, dtype=np.int64)
        self.open_ticks = np.zeros(3, dtype=np.int64)
        self.still_s = np.zeros(3)
        self.travel_mm = np.zeros(3)
        self.prev_p = np.zeros((3, 2))
        self.prev_u = np.zeros(3)
        self.same_p = np.zeros((3, 2), dtype=np.int64)
        # valve check: following error and command direction history (a ring of valve_ticks + 1 ticks)
        self.e_hist = np.zeros((self.valve_ticks + 1, 3))
        self.sat_run = np.zeros(3, dtype=np.int64)
        self.sat_sign = np.zeros(3)
        self.k = 0
        self.have_prev = False
        self.axis, self.value, self.limit = -1, 0.0, 0.0

    def reset(self) -> None:
        """Forget the history (after homing, enable, reset): the next tick starts fresh."""
        self.have_prev = False
        self.still_ticks[:] = 0
        self.open_ticks[:] = 0
        self.still_s[:] = 0.0
        self.travel_mm[:] = 0.0
        self.same_p[:] = 0
        self.sat_run[:] = 0
        self.k = 0

    def _trip(self, code, axis, value, limit) -> int:
        self.axis, self.value, self.limit = int(axis), float(value), float(limit)
        return int(code)

    def check(self, fb, u_prev_v, y_mm, q_ref_mm, qd_ref_mm_s, dt_s: float) -> int:
        """One tick of every check. ``u_prev_v`` is the command that acted during the last period."""
        counts = fb.counts
        p = fb.pressures_bar
        c = self.centre_v
        if not self.have_prev:
            self.prev_counts[:] = counts
            self.prev_p[:] = p
            self.have_prev = True
            for i in range(3):
                self.e_hist[:, i] = q_ref_mm[i] - y_mm[i]
            self.mean0_bar = float(p.mean())
            self.mean_hist[:] = self.mean0_bar
            self.prev_u[:] = u_prev_v
            return 0
        code = 0
        # ---- pressure sensors: open circuit, stuck; supply
        total = 0.0
        for i in range(3):
            # evidence that this axis's pneumatics are live this tick: its command or either reading changed
            moved = (u_prev_v[i] != self.prev_u[i] or p[i, 0] != self.prev_p[i, 0]
                     or p[i, 1] != self.prev_p[i, 1])
            self.prev_u[i] = u_prev_v[i]
            for j in range(2):
                v = p[i, j]
                total += v
                if code:
                    continue
                if v <= self.open_bar:
                    code = self._trip(Fault.PRESSURE_OPEN, i, v, self.open_bar)
                    continue
                if v != self.prev_p[i, j]:
                    self.same_p[i, j] = 0
                elif moved:
                    self.same_p[i, j] += 1
                    if self.same_p[i, j] >= self.stuck_ticks:
                        code = self._trip(Fault.PRESSURE_STUCK, i, self.same_p[i, j], j)
        self.prev_p[:] = p
        if code:
            return code
        mean = total / 6.0
        if mean < self.mean0_bar - self.supply_fall_bar:
            return self._trip(Fault.SUPPLY_LOST, -1, mean, self.mean0_bar - self.supply_fall_bar)
        self.k += 1
        m = self.drop_ticks + 1
        self.mean_hist[self.k % m] = mean
        if self.k > self.drop_ticks:
            drop = self.mean_hist[(self.k - self.drop_ticks) % m] - mean
            if drop > self.drop_bar:
                return self._trip(Fault.SUPPLY_LOST, -1, mean, -drop)  # a negative limit: the drop
        # ---- encoders: frozen while the reference moves
        for i in range(3):
            if counts[i] == self.prev_counts[i]:
                self.still_ticks[i] += 1
                self.still_s[i] += dt_s
                self.travel_mm[i] += abs(qd_ref_mm_s[i]) * dt_s
                off = abs(u_prev_v[i] - c)
                if off > self.frozen_open_v:
                    self.open_ticks[i] += 1
                if (self.still_ticks[i] >= 2 and self.travel_mm[i] > self.frozen_travel_mm) \
                        or self.open_ticks[i] >= self.frozen_open_ticks:
                    code = self._trip(Fault.ENCODER_FROZEN, i, self.still_s[i], off)
                    break
            else:
                self.still_ticks[i] = 0
                self.open_ticks[i] = 0
                self.still_s[i] = 0.0
                self.travel_mm[i] = 0.0
        self.prev_counts[:] = counts
        if code:
            return code
        # ---- valves: saturated command, error growing the wrong way
        n = self.valve_ticks
        slot = self.k % (n + 1)
        old = (self.k - n) % (n + 1)
        for i in range(3):
            e = q_ref_mm[i] - y_mm[i]
            self.e_hist[slot, i] = e
            off = u_prev_v[i] - c
            if off > self.valve_sat_v or off < -self.valve_sat_v:
                s = self.push_sign if off > 0.0 else -self.push_sign
                if s == self.sat_sign[i]:
                    self.sat_run[i] += 1
                else:
                    self.sat_sign[i] = s
                    self.sat_run[i] = 1
            else:
                self.sat_run[i] = 0
                self.sat_sign[i] = 0.0
            if code == 0 and self.sat_run[i] >= n and self.k >= n:
                # pushing to +y (s = +1) must make e = q_ref - y fall; s * (e - e_old) > 0 is the wrong way
                growth = self.sat_sign[i] * (e - self.e_hist[old, i])
                if growth > self.valve_against_mm:
                    code = self._trip(Fault.VALVE_STUCK, i, growth, self.valve_against_mm)
        return code
