"""A plain position loop with velocity feed-forward, used only when :mod:`pneu.control.controller`
cannot be imported (the loop logs a loud warning and status shows ``controller: fallback``).

u_i = centre + sign (kp (q_ref - y) + kff q'_ref): with a closed-centre proportional valve the piston
speed is roughly proportional to the opening (PLANT.md 1.3), so a P term on position plus a speed
feed-forward is the simplest loop that tracks a slow reference. It has the Controller interface
(``reset(fb)``, ``step(fb, q_ref, qd_ref, qdd_ref, dt_s)``) and allocates nothing per tick.
"""

from __future__ import annotations

import numpy as np

from pneu.config import valve_sign


class FallbackController:
    name = "fallback-p"

    def __init__(self, cfg, kin=None, kp_v_per_mm: float = 0.25, kff_v_per_mm_s: float = 0.012):
        self.centre_v = cfg.valves.centre_v
        self.min_v, self.max_v = cfg.valves.min_v, cfg.valves.max_v
        self.sign = valve_sign(cfg)
        self.kp, self.kff = kp_v_per_mm, kff_v_per_mm_s
        self.u = np.full(3, self.centre_v)
        self._e = np.zeros(3)

    def reset(self, fb) -> None:
        self.u[:] = self.centre_v

    def step(self, fb, q_ref, qd_ref, qdd_ref, dt_s):
        np.subtract(q_ref, fb.pistons_mm, out=self._e)
        self._e *= self.kp
        self._e += self.kff * qd_ref
        self._e *= self.sign
        np.add(self._e, self.centre_v, out=self.u)
        np.clip(self.u, self.min_v, self.max_v, out=self.u)
        return self.u
