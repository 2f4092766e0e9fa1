"""A small first-order rig for the daemon tests: fast, deterministic, with hard end stops.

Not the project's simulated rig (pneu.sim, full pneumatics): this plant only has what the daemon's logic
needs to be exercised for real: piston speed follows the valve opening through a first-order lag
(y' -> k_v (u - 5 V), tau 15 ms), hard stops at y = 0 and the stroke, encoders with a random offset
(so homing must find the zero), chamber pressures that move with the valve, and faults to inject
(``freeze_encoder``, ``jump_mm``, ``pressure_override``). It follows the HAL contract (pneu.hal.base).
"""

from __future__ import annotations

import time

import numpy as np

from pneu.hal.base import Hal


class ToyRig(Hal):
    name = "toyrig"

    def __init__(self, cfg, clock: str = "virtual", start: str = "random", seed: int = 0, **_):
        super().__init__(cfg)
        self.clock = clock
        self.period_s = cfg.control.period_s
        self.stroke_mm = cfg.cylinders.stroke_mm
        self.mm_per_count = cfg.sensors.encoder_resolution_um * 1e-3
        rng = np.random.default_rng(seed)
        if start == "random":
            from pneu.kinematics import DeltaKinematics
            kin = DeltaKinematics.from_config(cfg)
            p = np.array([rng.uniform(-60, 60), rng.uniform(-60, 60), rng.uniform(-320, -220)])
            self.y = np.asarray(kin.inverse_pistons(p), dtype=float)
            self.offset_counts = rng.integers(-2_000_000, 2_000_000, 3)
        else:
            self.y = np.full(3, 243.0)
            self.offset_counts = np.zeros(3, dtype=np.int64)
        self.v = np.zeros(3)
        self.u = np.full(3, cfg.valves.centre_v)
        self.extruder = False
        self.k_v_mm_s_per_v = 60.0
        self.tau_s = 0.015
        self.t_s = 0.0
        self.t_wall0 = None
        self.freeze_encoder = -1
        self.frozen_counts = None
        self.jump_mm = 0.0
        self.pressure_override = None
        self.writes = 0
        self.safe_calls = 0

    def _do_open(self):
        self.u[:] = 5.0
        self.extruder = False

    def _do_configure(self):
        pass

    def _advance(self, dt_s):
        n = max(1, int(np.ceil(dt_s / 2.5e-4)))
        h = dt_s / n
        for _ in range(n):
            target = self.k_v_mm_s_per_v * (self.u - 5.0)
            self.v += (target - self.v) * (h / self.tau_s)
            self.y += self.v * h
            low, high = self.y < 0.0, self.y > self.stroke_mm
            self.y[low] = 0.0
            self.y[high] = self.stroke_mm
            self.v[low | high] = 0.0
        self.t_s += dt_s

    def _do_read(self):
        if self.clock == "virtual":
            self._advance(self.period_s)
        else:
            now = time.monotonic()
            if self.t_wall0 is None:
                self.t_wall0 = now - self.t_s
            dt = now - self.t_wall0 - self.t_s
            if dt > 0:
                self._advance(min(dt, 0.05))
        fb = self.feedback
        counts = np.round(self.y / self.mm_per_count).astype(np.int64) + self.offset_counts
        if self.jump_mm:
            counts[0] += int(self.jump_mm / self.mm_per_count)
        if self.freeze_encoder >= 0:
            if self.frozen_counts is None:
                self.frozen_counts = counts.copy()
            counts[self.freeze_encoder] = self.frozen_counts[self.freeze_encoder]
        fb.t_s = self.t_s
        fb.seq += 1
        fb.counts[:] = counts
        fb.pistons_mm[:] = (counts - self.zero_counts) * self.mm_per_count
        open_ = np.clip((self.u - 5.0) / 5.0, -1, 1)
        fb.pressures_bar[:, 0] = 3.0 + 2.5 * open_
        fb.pressures_bar[:, 1] = 3.0 - 2.5 * open_
        if self.pressure_override is not None:
            fb.pressures_bar[0, 0] = self.pressure_override
        return fb

    def _do_write(self, valve_v, extruder_on):
        self.u[:] = valve_v
        self.extruder = extruder_on
        self.writes += 1

    def _do_safe(self):
        self.u[:] = 5.0
        self.extruder = False
        self.safe_calls += 1


class CrashingRig(ToyRig):
    """A ToyRig whose write raises a programming error (not a HalFault) after ``crash_after`` writes:
    the loop's crash path must still leave the valves centred and the extruder off."""

    instances: list = []
    crash_after = 1500

    def __init__(self, cfg, **kw):
        super().__init__(cfg, **kw)
        CrashingRig.instances.append(self)

    def _do_write(self, valve_v, extruder_on):
        super()._do_write(valve_v, extruder_on)
        if self.writes > self.crash_after:
            raise ZeroDivisionError("a bug in the HAL")
