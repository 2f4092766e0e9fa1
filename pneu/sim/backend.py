"""SimHal: the simulated rig behind the HAL contract (pneu.hal.base), at channel level.

It keeps the raw quantities the cards do -- 12-bit DAC codes for the valves, 12-bit ADC codes for the
six pressure sensors, 32-bit wrapping encoder counters at 1 um -- and converts them through
pneu.hal.calibration.Calibration exactly as the PCI backend does. See docs/hal.md.

Timing:
- clock="virtual": write() advances the plant by exactly one control period (cfg.control.period_s) in
  sub-steps of <= 0.1 ms. The command written at tick k acts from tick k+1 (one sample of DAC ZOH delay:
  the plant runs tick k's period on the code latched at tick k-1). read() samples without advancing, so
  a run is bit-identical for a seed and as fast as the CPU allows. advance(n) lets time pass without
  a write (homing before activation, waiting in tests).
- clock="realtime": read() first integrates the plant up to time.monotonic(); write() only latches the
  code, which acts from the moment of the write until the next one.
safe() acts at once in both modes: centre codes, extruder off, and no delayed command left in a line delay.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pneu.hal.base import Hal, HalFault
from pneu.hal.calibration import Calibration, COUNTER_MODULUS
from pneu.kinematics import DeltaKinematics, Unreachable
from pneu.errors import ConfigError
from pneu.sim import layout as L
from pneu.sim import faults as F
from pneu.sim.multibody import Scratch, mass_matrix
from pneu.sim.params import SimParams
from pneu.sim.plant import AUX_FRIC, AUX_NORMAL, AUX_STOP, N_AUX, advance, chamber_pressures, constraint_residual_m
from pneu.sim.sensors import sample_sensors

HOME_PLATFORM_MM = (0.0, 0.0, -250.0)  # start="home": the platform centre, pistons by inverse kinematics
MAX_SUBSTEP_S = 1e-4                   # PLANT.md 5: inner plant step <= 0.1 ms
START_PRESSURE_PA = 4.5e5              # mean chamber pressure at start (about the leak equilibrium)
_NOISE_BLOCK = 4096                    # ticks of pressure noise drawn at once (no per-tick allocation)
_MAX_CATCHUP_S = 1.0                   # realtime: never integrate more than this in one read()


class SimHal(Hal):
    """The simulated rig as a HAL backend (``make_backend("sim", cfg, **options)``).

    profile    "nominal" | "mismatched" | "hard": parameter draws (pneu.sim.params)
    seed       reproducible draws of parameters, start pose, encoder offsets and sensor noise
    clock      "virtual" (write() advances one period) | "realtime" (read() follows time.monotonic())
    start      "home" (platform at HOME_PLATFORM_MM) | "random" (each piston random, mechanism assembled)
    faults     fault specs (pneu.sim.faults); more with inject()
    overrides  parameter name -> value (or 3 values), applied after the draws
    """

    name = "sim"

    def __init__(self, cfg, profile: str = "nominal", seed: int = 0, clock: str = "virtual",
                 start: str = "random", faults=None, overrides: dict | None = None):
        super().__init__(cfg)
        if clock not in ("virtual", "realtime"):
            raise ConfigError(f"sim clock {clock!r}: use 'virtual' or 'realtime'")
        if start not in ("random", "home"):
            raise ConfigError(f"sim start {start!r}: use 'random' or 'home'")
        self.clock, self.start_mode, self.seed, self.profile = clock, start, int(seed), profile
        self.cal = Calibration(cfg)
        self.kin = DeltaKinematics.from_config(cfg)
        self.params = SimParams(cfg, profile, seed, overrides)
        self.period_s = float(cfg.control.period_s)
        self.n_sub = max(1, int(math.ceil(self.period_s / MAX_SUBSTEP_S - 1e-9)))
        self.substep_s = self.period_s / self.n_sub
        # geometry in m; the plant recomputes nothing from the controller side
        self.ga = np.ascontiguousarray(self.kin.a * 1e-3)
        self.gb = np.ascontiguousarray(self.kin.b * 1e-3)
        self.gu = np.ascontiguousarray(self.kin.d0)
        ax, sc = self.params.axis, self.params.scalars
        self.mass = mass_matrix(ax[L.AX_MS], sc[L.SC_MP], sc[L.SC_MR], self.gu)
        self.minv = np.ascontiguousarray(np.linalg.inv(self.mass))
        self.valve_sign = 1.0 if cfg.valves.positive_v_fills_chamber == "a" else -1.0
        self.count_sign = int(self.cal.count_sign)
        self._rng = np.random.default_rng([self.seed, 0xE7C0])
        # ---- preallocated per-tick buffers
        self.x = np.zeros(L.NX)
        self.aux = np.zeros(N_AUX)
        self._scratch = (np.zeros(L.NX), np.zeros(L.NX), np.zeros(L.NX), np.zeros(6), np.zeros(6), np.zeros(3),
                         *Scratch().arrays())
        self._forced_s = np.full(3, np.nan)
        self._flags = np.array([0.0, 1.0])  # [valve_sign, supply_ok], read by the kernel
        # the PCI-1720U's output registers: the last code written; in virtual time it starts acting at the
        # next tick boundary (one sample of ZOH delay, see the module doc)
        self.applied_codes = np.full(3, self.cal.centre_code, dtype=np.int64)
        self._new_codes = self.applied_codes.copy()
        self._v_per_code = float(self.cal.dac_to_volts(1))
        delay_ticks = int(round(self.params.line_delay_s / self.period_s))
        self._delay = np.full((delay_ticks + 1, 3), self.cal.centre_code, dtype=np.int64) if delay_ticks else None
        self._delay_i = 0
        self._u_v = self.cal.dac_to_volts(self.applied_codes)
        self.extruder_on = False
        self.adc_codes = np.zeros((3, 2), dtype=np.int64)
        self.counter_raw = np.zeros(3, dtype=np.int64)
        self._ext = [0, 0, 0]
        self._noise = np.zeros((_NOISE_BLOCK, 3, 2))
        self._noise_i = _NOISE_BLOCK
        self._bar_per_v = float(self.cal.bar_per_v)
        self._codes_per_v = 4096.0 / self.cal.adc_full_scale_v
        self._t0_wall = 0.0
        # encoders: incremental, so the counter starts anywhere (unknown zero until homing)
        self.enc_offset = self._rng.integers(0, COUNTER_MODULUS, size=3, dtype=np.int64)
        self._flags[0] = self.valve_sign
        self._init_state()
        # the kernel's arguments, bound once (no per-tick tuple building beyond the call itself)
        self._head = (self.x, self._u_v, self._forced_s, self._flags, self.ga, self.gb, self.gu, self.minv,
                      self.params.axis, self.params.scalars)
        self._tail = (self.substep_s, self.aux) + self._scratch
        self.faults: list[F.Fault] = [F.parse(f) for f in (faults or [])]
        self._stall_pending_s = 0.0
        self._substeps_done = 0

    # ------------------------------------------------------------------ initial state
    def _init_state(self):
        sc, ax, x = self.params.scalars, self.params.axis, self.x
        if self.start_mode == "home":
            y_mm = self.kin.inverse_pistons(np.array(HOME_PLATFORM_MM))
            p_mm = np.array(HOME_PLATFORM_MM)
        else:
            for _ in range(1000):
                y_mm = self._rng.uniform(40.0, 460.0, size=3)
                try:
                    p_mm = self.kin.forward_pistons(y_mm)
                    self.kin.check_reachable(p_mm)
                    break
                except (Unreachable, ValueError):
                    continue
            else:  # pragma: no cover - the box above is mostly inside the workspace
                raise RuntimeError("sim: no assembled random start found")
        x[L.X_Q:L.X_Q + 3] = self.kin.d_from_piston(y_mm) * 1e-3
        x[L.X_P:L.X_P + 3] = p_mm * 1e-3
        delta_p = self.static_pressure_difference_pa()
        r, area = sc[L.SC_R], sc[L.SC_AREA]
        t_w = sc[L.SC_TWALL]
        y_m = y_mm * 1e-3
        for i in range(3):
            p_a = START_PRESSURE_PA + 0.5 * delta_p[i]
            p_b = START_PRESSURE_PA - 0.5 * delta_p[i]
            v_a = ax[L.AX_V0A, i] + area * y_m[i]
            v_b = ax[L.AX_V0B, i] + area * (sc[L.SC_STROKE] - y_m[i])
            x[L.X_MA + i] = p_a * v_a / (r * t_w)
            x[L.X_MB + i] = p_b * v_b / (r * t_w)
            x[L.X_TA + i] = t_w
            x[L.X_TB + i] = t_w
            x[L.X_LAG + 2 * i] = p_a
            x[L.X_LAG + 2 * i + 1] = p_b
            x[L.X_S + i] = -ax[L.AX_NULL, i]  # spool resting at the centred command
        x[L.X_PS] = sc[L.SC_PREG]
        x[L.X_T] = 0.0

    def static_pressure_difference_pa(self, pos=None) -> np.ndarray:
        """p_A - p_B per axis that holds the mechanism still against gravity (no friction), from the rod
        forces of the multibody (3.3): platform balance sum_i 2 lambda_i s_i = (m_p + 3 m_r/2) g z,
        then each slider's guide balance A dp_i = 2 lambda_i s_i.u_i + (m_s + m_r/2) g u_iz."""
        sc, ax = self.params.scalars, self.params.axis
        pos = self.x[0:6] if pos is None else np.asarray(pos, dtype=float)
        s = pos[3:6] + self.gb - self.ga - pos[0:3, None] * self.gu
        g = sc[L.SC_G]
        two_lam = np.linalg.solve(s.T, np.array([0.0, 0.0, (sc[L.SC_MP] + 1.5 * sc[L.SC_MR]) * g]))
        su = np.einsum("ij,ij->i", s, self.gu)
        tau = two_lam * su + (ax[L.AX_MS] + 0.5 * sc[L.SC_MR]) * g * self.gu[:, 2]
        return tau / sc[L.SC_AREA]

    # ------------------------------------------------------------------ lifecycle hooks
    def _do_open(self):
        self._do_safe()  # first thing, as on the real cards
        self._warm_kernels()
        self._t0_wall = time.monotonic() - self.x[L.X_T]
        self._sample_registers()
        for i in range(3):
            self._ext[i] = Calibration.signed32(int(self.counter_raw[i]))
        c0 = self.enc_offset + self.count_sign * self._ideal_counts()
        self._ext_base = np.array([self._ext[i] - int(c0[i]) for i in range(3)], dtype=np.int64)

    def _do_configure(self):
        if self.clock == "realtime":
            self._t0_wall = time.monotonic() - self.x[L.X_T]

    def _do_read(self):
        if self.faults:
            self._update_faults()
        if self.clock == "realtime":
            self._catch_up()
            if self.faults:
                self._update_faults()
        self._sample_registers()
        cal, fb = self.cal, self.feedback
        for i in range(3):
            self._ext[i] = cal.unwrap_counts(self._ext[i], int(self.counter_raw[i]))
            fb.counts[i] = self._ext[i]
        cal.counts_to_mm_into(fb.counts, self.zero_counts, fb.pistons_mm)
        cal.adc_to_bar_into(self.adc_codes, fb.pressures_bar)
        fb.t_s = self.x[L.X_T] if self.clock == "virtual" else self._t0_wall + self.x[L.X_T]
        fb.seq += 1
        fb.digital_in = 0
        return fb

    def _do_write(self, valve_v, extruder_on):
        try:
            u0, u1, u2 = valve_v
            finite = math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise HalFault(f"sim: valve command must be 3 finite voltages, got {valve_v!r}")
        codes = self._new_codes
        self.cal.volts_to_dac_into(valve_v, codes)
        if self.clock == "realtime":
            self._latch(codes, extruder_on)
            return
        if self.faults:
            self._update_faults()
        if self._stall_pending_s > 0.0:  # a stalled tick: this update never reaches the DAC
            stall, self._stall_pending_s = self._stall_pending_s, 0.0
            self._step(self.n_sub * max(1, int(round(stall / self.period_s))))
            return
        self._step(self.n_sub)  # this period runs on the previously latched code (ZOH, one sample late)
        self._latch(codes, extruder_on)

    def _latch(self, codes, extruder_on):
        self.applied_codes[:] = codes
        self.extruder_on = extruder_on
        seen = self.applied_codes
        if self._delay is not None:  # line delay: the chambers see the command of delay_ticks writes ago
            self._delay[self._delay_i] = codes
            self._delay_i = (self._delay_i + 1) % len(self._delay)
            seen = self._delay[self._delay_i]
        # the DAC's output voltage: code * full scale / 4096, i.e. Calibration.dac_to_volts without allocating
        np.multiply(seen, self._v_per_code, out=self._u_v)

    def _do_safe(self):
        if self._delay is not None:  # safe() is not delayed (see docs/hal.md, "hard" profile)
            self._delay[:] = self.cal.centre_code
        self._latch(self.cal.centre_code, False)

    def _warm_kernels(self):
        """Compile (or load from numba's cache) the plant kernel now, on a copy of the state, so the first
        control tick is not late by the ~0.5 s cache load (or a compile)."""
        scratch = tuple(a.copy() for a in self._scratch)
        advance(self.x.copy(), *self._head[1:], 0, self.substep_s, self.aux.copy(), *scratch)

    # ------------------------------------------------------------------ plant stepping
    def _step(self, n_sub: int):
        advance(*self._head, n_sub, *self._tail)
        # time from a sub-step count, not from summing h: t_s stays an exact multiple of the step
        self._substeps_done += n_sub
        self.x[L.X_T] = self._substeps_done * self.substep_s

    def _catch_up(self):
        stall = self._stall_pending_s
        if stall > 0.0:
            self._stall_pending_s = 0.0
            time.sleep(stall)
        behind = time.monotonic() - self._t0_wall - self.x[L.X_T]
        if behind > _MAX_CATCHUP_S:  # the caller slept: do not burn a long catch-up, skip the plant ahead
            self._t0_wall += behind - _MAX_CATCHUP_S
            behind = _MAX_CATCHUP_S
        n = int(behind / self.substep_s)
        if n > 0:
            self._step(n)

    def advance(self, n_ticks: int = 1) -> None:
        """Virtual clock: let n_ticks control periods pass with the outputs as they are (any open state)."""
        if self.clock != "virtual":
            raise RuntimeError("advance() is for the virtual clock; the realtime clock follows the wall")
        if self.faults:
            self._update_faults()
        self._step(self.n_sub * int(n_ticks))

    def now_s(self) -> float:
        """Plant time (s) in virtual mode; the monotonic clock's time in realtime mode."""
        return self.x[L.X_T] if self.clock == "virtual" else time.monotonic()

    def _ideal_counts(self) -> np.ndarray:
        y_um = (self.x[L.X_Q:L.X_Q + 3] - self.params.scalars[L.SC_ORIGIN]) * 1e6 * self.params.axis[L.AX_ENC]
        return np.floor(y_um + 0.5).astype(np.int64)

    def _sample_registers(self):
        i = self._noise_i
        if i >= _NOISE_BLOCK:
            self._rng.standard_normal(out=self._noise)
            self._noise *= self.params.pressure_noise_bar
            i = 0
        self._noise_i = i + 1
        sample_sensors(self.x, self.params.axis, self.params.scalars, self.enc_offset, self.count_sign,
                       self._noise[i], self.params.pressure_offset_bar, self.params.pressure_gain,
                       self._bar_per_v, self._codes_per_v, self.adc_codes, self.counter_raw)
        if self.faults:
            self._apply_sensor_faults()

    # ------------------------------------------------------------------ faults
    def inject(self, name: str, at_s: float | None = None, **params) -> F.Fault:
        """Schedule a fault at plant time at_s (default: now). See pneu.sim.faults and docs/hal.md."""
        t = self.x[L.X_T] if at_s is None else float(at_s)
        fault = F.make_fault(name, t, **params)
        self.faults.append(fault)
        return fault

    def _update_faults(self):
        t = self.x[L.X_T]
        for f in self.faults:
            if f.active or f.done or t + 1e-12 < f.at_s:
                continue
            f.active = True
            p = f.params
            if f.name == "valve_stuck_open":
                self._forced_s[p["axis"]] = float(p["spool"])
            elif f.name == "supply_lost":
                self._flags[1] = 0.0
            elif f.name == "tick_stall":
                self._stall_pending_s = float(p["duration_s"])
                f.done = True
            elif f.name == "encoder_frozen":
                f.latched = int(self.counter_raw[p["axis"]])
            elif f.name == "pressure_stuck":
                f.latched = int(self.adc_codes[p["axis"], p["chamber"]])

    def _apply_sensor_faults(self):
        for f in self.faults:
            if not f.active:
                continue
            p = f.params
            if f.name == "encoder_frozen":
                self.counter_raw[p["axis"]] = f.latched
            elif f.name == "encoder_jump":
                self.counter_raw[p["axis"]] = (int(self.counter_raw[p["axis"]]) + int(p["counts"])) % COUNTER_MODULUS
            elif f.name == "pressure_stuck":
                self.adc_codes[p["axis"], p["chamber"]] = f.latched
            elif f.name == "pressure_open":
                self.adc_codes[p["axis"], p["chamber"]] = 0
            elif f.name == "pressure_out_of_range":
                self.adc_codes[p["axis"], p["chamber"]] = 4095

    # ------------------------------------------------------------------ ground truth
    def known_zero_counts(self) -> np.ndarray:
        """Extended counts at y = 0 on each axis (what homing would find), so headless simulation can
        skip homing: ``hal.set_zero(hal.known_zero_counts())``. Valid after open()."""
        if self.state.value in ("unconfigured", "closed"):
            raise RuntimeError("known_zero_counts() needs an opened SimHal")
        return (self.enc_offset + self._ext_base).astype(np.int64)

    def platform_mm(self) -> np.ndarray:
        """True platform centre (mm), a cheap per-tick accessor (allocates one (3,) array)."""
        return self.x[L.X_P:L.X_P + 3] * 1e3

    def energy_j(self) -> dict:
        """Kinetic, gravitational and gas internal energy (J) of the whole plant, for conservation checks:
        T = 1/2 v^T M v (exact rod inertia, 3.3), V = sum (m_s + m_r/2) g z_slider + (m_p + 3 m_r/2) g z_p,
        U = sum m cv T over the six chambers (1.4)."""
        sc, ax, x = self.params.scalars, self.params.axis, self.x
        v = x[L.X_V:L.X_V + 6]
        kinetic = 0.5 * float(v @ self.mass @ v)
        g = sc[L.SC_G]
        potential = float(np.sum((ax[L.AX_MS] + 0.5 * sc[L.SC_MR]) * g * x[L.X_Q:L.X_Q + 3] * self.gu[:, 2])
                          + (sc[L.SC_MP] + 1.5 * sc[L.SC_MR]) * g * x[L.X_P + 2])
        cv = sc[L.SC_R] / (sc[L.SC_KAPPA] - 1.0)
        internal = float(cv * (x[L.X_MA:L.X_MA + 3] @ x[L.X_TA:L.X_TA + 3] + x[L.X_MB:L.X_MB + 3] @ x[L.X_TB:L.X_TB + 3]))
        return {"kinetic": kinetic, "potential": potential, "internal": internal,
                "total": kinetic + potential + internal}

    def truth(self) -> dict:
        """Ground truth for tests and reports (allocates; not for the control loop)."""
        x = self.x
        p_pa = np.zeros((3, 2))
        chamber_pressures(x, self.params.axis, self.params.scalars, p_pa)
        origin = self.params.scalars[L.SC_ORIGIN]
        return {
            "t_s": float(x[L.X_T]),
            "pistons_mm": (x[L.X_Q:L.X_Q + 3] - origin) * 1e3,
            "piston_speed_mm_s": x[L.X_V:L.X_V + 3] * 1e3,
            "platform_mm": x[L.X_P:L.X_P + 3] * 1e3,
            "platform_speed_mm_s": x[L.X_V + 3:L.X_V + 6] * 1e3,
            "chamber_pa": p_pa,
            "chamber_temperature_k": np.stack([x[L.X_TA:L.X_TA + 3], x[L.X_TB:L.X_TB + 3]], axis=1),
            "chamber_mass_kg": np.stack([x[L.X_MA:L.X_MA + 3], x[L.X_MB:L.X_MB + 3]], axis=1),
            "spool": x[L.X_S:L.X_S + 3].copy(),
            "supply_pa": float(x[L.X_PS]),
            "valve_codes": self.applied_codes.copy(),
            "extruder_on": bool(self.extruder_on),
            "friction_n": self.aux[AUX_FRIC:AUX_FRIC + 3].copy(),
            "normal_load_n": self.aux[AUX_NORMAL:AUX_NORMAL + 3].copy(),
            "end_stop_n": self.aux[AUX_STOP:AUX_STOP + 3].copy(),
            "constraint_residual_m": float(constraint_residual_m(x, self.ga, self.gb, self.gu,
                                                                 self.params.scalars[L.SC_ROD])),
        }
