"""Smooth point-to-point piston moves the loop makes on its own (park after homing, `move` command).

A quintic rest-to-rest blend per axis, q(s) = q0 + (q1 - q0)(10 s^3 - 15 s^4 + 6 s^5), s = t/T: position,
velocity and acceleration are continuous, so enabling a move never kicks the controller. The
duration is set by the slowest axis: the quintic's peak speed is 1.875 |dq| / T. Evaluated in closed
form per tick into preallocated arrays (nothing is allocated in the loop).
"""

from __future__ import annotations

import numpy as np


class SmoothMove:
    def __init__(self):
        self.q0 = np.zeros(3)
        self.dq = np.zeros(3)
        self.duration_s = 0.0
        self.t_s = 0.0
        self.active = False

    def start(self, q_from_mm, q_to_mm, peak_speed_mm_s: float, min_duration_s: float = 0.05) -> float:
        self.q0[:] = q_from_mm
        np.subtract(q_to_mm, q_from_mm, out=self.dq)
        span = float(np.abs(self.dq).max())
        self.duration_s = max(min_duration_s, 1.875 * span / peak_speed_mm_s)
        self.t_s = 0.0
        self.active = True
        return self.duration_s

    def sample(self, dt_s: float, q, qd, qdd) -> bool:
        """Advance by dt_s and write the reference; returns False once the move has ended (q = target)."""
        self.t_s += dt_s
        T = self.duration_s
        s = self.t_s / T
        if s >= 1.0:
            s = 1.0
            self.active = False
        s2 = s * s
        pos = s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
        vel = 30.0 * s2 * (1.0 - s) * (1.0 - s) / T
        acc = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T)
        np.multiply(self.dq, pos, out=q)
        q += self.q0
        np.multiply(self.dq, vel, out=qd)
        np.multiply(self.dq, acc, out=qdd)
        return self.active
