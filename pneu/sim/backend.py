"""SimHal: the simulated rig behind the HAL contract (pneu.hal.base), at channel level.

It keeps the raw quantities the cards do -- 12-bit DAC codes for the valves, 12-bit ADC codes for the
six pressure sensors, 32-bit wrapping encoder counters at 1 um -- and converts them with the arithmetic and
the constants of pneu.hal.calibration.Calibration (Calibration.kernel_constants(), compiled into the
per-tick kernels of pneu.sim.tick and tested bit-equal to Calibration's functions), as the PCI backend
does. See docs/hal.md.

Timing:
- clock="virtual": write() advances the plant by exactly one control period (cfg.control.period_s) in
  sub-steps of <= 0.1 ms. The command written at tick k acts from tick k+1 (one sample of DAC ZOH delay:
  the plant runs tick k's period on the code latched at tick k-1). read() samples without advancing, so
  a run is bit-identical for a seed and as fast as the CPU allows. advance(n) lets time pass without
  a write (homing before activation, waiting in tests).
- clock="realtime": read() first integrates the plant up to time.monotonic(); write() only latches the
  code, which acts from the moment of the write until the next one.
safe() acts at once in both modes: centre codes, extruder off, and no delayed command left in a line delay.

Per-tick cost: read() and write() are one numba call each (pneu.sim.tick) on three packed blocks
(pneu.sim.layout FW_/KC_/IW_); x, aux, the card registers, the Feedback arrays and zero_counts are views
into them, so tests and tools that read or poke those arrays in place see what the kernels see. Faults keep
their Python hooks (registers are latched, faults applied, then converted). A plant state that is no longer
finite after a tick is a HalFault.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pneu.config import valve_sign
from pneu.hal.base import Hal, HalFault
from pneu.hal.calibration import Calibration, COUNTER_MODULUS
from pneu.kinematics import DeltaKinematics, Unreachable
from pneu.errors import ConfigError
from pneu.sim import layout
from pneu.sim import faults as sim_faults
from pneu.sim import tick
from pneu.sim.multibody import mass_matrix
from pneu.sim.params import SimParams
from pneu.sim.plant import AUX_FRIC, AUX_NORMAL, AUX_STOP, N_AUX, chamber_pressures, constraint_residual_m

HOME_PLATFORM_MM = (0.0, 0.0, -250.0)  # start="home": the platform centre, pistons by inverse kinematics
MAX_SUBSTEP_S = 1e-4                   # PLANT.md 5: inner plant step <= 0.1 ms
START_PRESSURE_PA = 4.5e5              # mean chamber pressure at start (about the leak equilibrium)
_NOISE_BLOCK = 4096                    # ticks of pressure noise drawn at once (no per-tick allocation)
_MAX_CATCHUP_S = 1.0                   # realtime: never integrate more than this in one read()
_DIVERGED = "sim: plant state is no longer finite (diverged)"

# the per-tick kernels and their mode words, bound at module level (no attribute lookups per tick)
_write_tick = tick.write_tick
_read_tick = tick.read_tick
_isfinite = math.isfinite
_W_TICK = tick.W_CODES | tick.W_ADVANCE | tick.W_LATCH
_W_STALLED = tick.W_CODES | tick.W_ADVANCE    # the stalled update is converted but never reaches the DAC
_W_LATCH_NEW = tick.W_CODES | tick.W_LATCH
_R_BOTH = tick.R_SAMPLE | tick.R_CONVERT


class SimHal(Hal):
    """The simulated rig as a HAL backend (``make_backend("sim", cfg, **options)``).

    profile    "nominal" | "mismatched" | "hard" (LuGre / ISO 6358 plant, pneu.sim.plant) or
               "stiction" | "stiction-mismatched" (stick-slip / orifice plant, pneu.sim.stiction): parameter
               draws (pneu.sim.params)
    seed       reproducible draws of parameters, start pose, encoder offsets and sensor noise
    clock      "virtual" (write() advances one period) | "realtime" (read() follows time.monotonic())
    start      "home" (platform at HOME_PLATFORM_MM) | "random" (each piston random, mechanism assembled)
    faults     fault specs (pneu.sim.faults); more with inject()
    overrides  parameter name -> value (or 3 values), applied after the draws
    noise_seed None: the sensors' noise is the seed's own; an int: another realisation of it from its own
               stream, with the parameter draw, start pose and encoder offsets the seed's (how much a result
               moves by the noise alone)
    """

    name = "sim"

    def __init__(self, cfg, profile: str = "nominal", seed: int = 0, clock: str = "virtual",
                 start: str = "random", faults=None, overrides: dict | None = None, noise_seed: int | None = None):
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
        # the plant family (the write kernel runs the one sc[SC_FAMILY] names; both share the blocks)
        self.family = int(self.params.scalars[layout.SC_FAMILY])
        self._wtick = _write_tick
        self.substep_s = self.period_s / self.n_sub
        # ---- the three packed blocks the per-tick kernels work on (pneu.sim.layout FW_/KC_/IW_, pneu.sim.tick);
        # every named array below is a view into one of them
        delay_ticks = int(round(self.params.line_delay_s / self.period_s))
        delay_rows = delay_ticks + 1 if delay_ticks else 0
        self._fw = fw = np.zeros(layout.FW_N)
        self._kc = kc = np.zeros(layout.KC_N)
        self._iw = iw = np.zeros(layout.IW_N + 3 * delay_rows, dtype=np.int64)
        # geometry in m; the plant recomputes nothing from the controller side
        self.ga = kc[layout.KC_GA:layout.KC_GA + 9].reshape(3, 3)
        self.gb = kc[layout.KC_GB:layout.KC_GB + 9].reshape(3, 3)
        self.gu = kc[layout.KC_GU:layout.KC_GU + 9].reshape(3, 3)
        self.ga[:] = self.kin.a * 1e-3
        self.gb[:] = self.kin.b * 1e-3
        self.gu[:] = self.kin.d0
        ax, sc = self.params.axis, self.params.scalars
        self.mass = mass_matrix(ax[layout.AX_MS], sc[layout.SC_MP], sc[layout.SC_MR], self.gu)
        self.minv = kc[layout.KC_MINV:layout.KC_MINV + 36].reshape(6, 6)
        self.minv[:] = np.linalg.inv(self.mass)
        self.valve_sign = valve_sign(cfg)
        self.count_sign = int(self.cal.count_sign)
        self._rng = np.random.default_rng([self.seed, 0xE7C0])
        self._noise_rng = self._rng if noise_seed is None else np.random.default_rng([self.seed, 0xE7C0, int(noise_seed)])
        # ---- preallocated per-tick buffers
        self.x = fw[layout.FW_X:layout.FW_X + layout.NX]
        self.aux = fw[layout.FW_AUX:layout.FW_AUX + N_AUX]
        self._forced_s = fw[layout.FW_FORCED:layout.FW_FORCED + 3]
        self._forced_s[:] = np.nan
        self._flags = fw[layout.FW_FLAGS:layout.FW_FLAGS + 2]  # [valve_sign, supply_ok], read by the kernel
        self._flags[:] = (0.0, 1.0)
        self._vin = fw[layout.FW_VIN:layout.FW_VIN + 3]
        # the PCI-1720U's output registers: the last code written; in virtual time it starts acting at the
        # next tick boundary (one sample of ZOH delay, see the module doc)
        self.applied_codes = iw[layout.IW_APPLIED:layout.IW_APPLIED + 3]
        self.applied_codes[:] = self.cal.centre_code
        self._new_codes = iw[layout.IW_NEW:layout.IW_NEW + 3]
        self._new_codes[:] = self.applied_codes
        self._v_per_code = float(self.cal.dac_to_volts(1))
        iw[layout.IW_DELAY_ROWS] = delay_rows
        self._delay = iw[layout.IW_DELAY:layout.IW_DELAY + 3 * delay_rows].reshape(delay_rows, 3) if delay_rows else None
        if self._delay is not None:
            self._delay[:] = self.cal.centre_code
        self._u_v = fw[layout.FW_UV:layout.FW_UV + 3]
        self._u_v[:] = self.cal.dac_to_volts(self.applied_codes)
        self.extruder_on = False
        self.adc_codes = iw[layout.IW_ADC:layout.IW_ADC + 6].reshape(3, 2)
        self.counter_raw = iw[layout.IW_RAW:layout.IW_RAW + 3]
        self._ext = iw[layout.IW_EXT:layout.IW_EXT + 3]
        self._noise = np.zeros((_NOISE_BLOCK, 3, 2))
        self._noise_i = _NOISE_BLOCK
        self._bar_per_v = float(self.cal.bar_per_v)
        self._codes_per_v = 4096.0 / self.cal.adc_full_scale_v
        self._t0_wall = 0.0
        # encoders: incremental, so the counter starts anywhere (unknown zero until homing)
        self.enc_offset = iw[layout.IW_ENC:layout.IW_ENC + 3]
        self.enc_offset[:] = self._rng.integers(0, COUNTER_MODULUS, size=3, dtype=np.int64)
        iw[layout.IW_SIGN] = self.count_sign
        self._flags[0] = self.valve_sign
        self._init_state()
        # sensor errors and calibration constants for the kernels (fixed from here on)
        kc[layout.KC_OFFSET:layout.KC_OFFSET + 6] = self.params.pressure_offset_bar.ravel()
        kc[layout.KC_GAIN:layout.KC_GAIN + 6] = self.params.pressure_gain.ravel()
        kc[layout.KC_H] = self.substep_s
        kc[layout.KC_BAR_PER_V] = self._bar_per_v
        kc[layout.KC_ADC_CODES_PER_V] = self._codes_per_v
        k = self.cal.kernel_constants()
        kc[layout.KC_ADC_V_PER_CODE] = k["adc_v_per_code"]
        kc[layout.KC_CAL_BAR_PER_V] = k["bar_per_v"]
        kc[layout.KC_MM_PER_COUNT] = k["mm_per_count_signed"]
        kc[layout.KC_VALVE_MIN_V] = k["valve_min_v"]
        kc[layout.KC_VALVE_MAX_V] = k["valve_max_v"]
        kc[layout.KC_DAC_CODES] = k["dac_codes"]
        kc[layout.KC_DAC_FULL_SCALE_V] = k["dac_full_scale_v"]
        kc[layout.KC_DAC_V_PER_CODE] = k["dac_v_per_code"]
        # the Feedback arrays and the homing zero live in the blocks too, so read() converts straight into them
        fb = self.feedback
        fb.counts = iw[layout.IW_COUNTS:layout.IW_COUNTS + 3]
        fb.pistons_mm = fw[layout.FW_PIST:layout.FW_PIST + 3]
        fb.pressures_bar = fw[layout.FW_PRESS:layout.FW_PRESS + 6].reshape(3, 2)
        self.zero_counts = iw[layout.IW_ZERO:layout.IW_ZERO + 3]
        # the kernels' arguments, bound once
        self._wargs = (fw, kc, ax, self.params.scalars, iw)
        self._rargs = (fw, kc, ax, self.params.scalars, iw, self._noise)
        self._realtime = clock == "realtime"
        self._platform_m = self.x[layout.X_P:layout.X_P + 3]
        self.faults: list[sim_faults.Fault] = [sim_faults.parse(f) for f in (faults or [])]
        self._stall_pending_s = 0.0

    @property
    def _substeps_done(self) -> int:
        return int(self._iw[layout.IW_SUBSTEPS])

    @property
    def _delay_i(self) -> int:
        return int(self._iw[layout.IW_DELAY_I])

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
        x[layout.X_Q:layout.X_Q + 3] = self.kin.d_from_piston(y_mm) * 1e-3
        x[layout.X_P:layout.X_P + 3] = p_mm * 1e-3
        delta_p = self.static_pressure_difference_pa()
        r, area = sc[layout.SC_R], sc[layout.SC_AREA]
        t_w = sc[layout.SC_TWALL]
        y_m = y_mm * 1e-3
        for i in range(3):
            p_a = START_PRESSURE_PA + 0.5 * delta_p[i]
            p_b = START_PRESSURE_PA - 0.5 * delta_p[i]
            v_a = ax[layout.AX_V0A, i] + area * y_m[i]
            v_b = ax[layout.AX_V0B, i] + area * (sc[layout.SC_STROKE] - y_m[i])
            x[layout.X_MA + i] = p_a * v_a / (r * t_w)
            x[layout.X_MB + i] = p_b * v_b / (r * t_w)
            x[layout.X_TA + i] = t_w
            x[layout.X_TB + i] = t_w
            x[layout.X_LAG + 2 * i] = p_a
            x[layout.X_LAG + 2 * i + 1] = p_b
            x[layout.X_S + i] = -ax[layout.AX_NULL, i]  # spool resting at the centred command
        x[layout.X_PS] = sc[layout.SC_PREG]
        x[layout.X_T] = 0.0

    def static_pressure_difference_pa(self, pos=None) -> np.ndarray:
        """p_A - p_B per axis that holds the mechanism still against gravity (no friction), from the rod
        forces of the multibody (3.3): platform balance sum_i 2 lambda_i s_i = (m_p + 3 m_r/2) g z,
        then each slider's guide balance A dp_i = 2 lambda_i s_i.u_i + (m_s + m_r/2) g u_iz."""
        sc, ax = self.params.scalars, self.params.axis
        pos = self.x[0:6] if pos is None else np.asarray(pos, dtype=float)
        s = pos[3:6] + self.gb - self.ga - pos[0:3, None] * self.gu
        g = sc[layout.SC_G]
        two_lam = np.linalg.solve(s.T, np.array([0.0, 0.0, (sc[layout.SC_MP] + 1.5 * sc[layout.SC_MR]) * g]))
        su = np.einsum("ij,ij->i", s, self.gu)
        tau = two_lam * su + (ax[layout.AX_MS] + 0.5 * sc[layout.SC_MR]) * g * self.gu[:, 2]
        return tau / sc[layout.SC_AREA]

    # ------------------------------------------------------------------ lifecycle hooks
    def _do_open(self):
        self._do_safe()  # first thing, as on the real cards
        self._warm_kernels()
        self._t0_wall = time.monotonic() - self.x[layout.X_T]
        self._sample_registers()
        for i in range(3):
            self._ext[i] = Calibration.signed32(int(self.counter_raw[i]))
        c0 = self.enc_offset + self.count_sign * self._ideal_counts()
        self._ext_base = np.array([self._ext[i] - int(c0[i]) for i in range(3)], dtype=np.int64)

    def _do_configure(self):
        if self.clock == "realtime":
            self._t0_wall = time.monotonic() - self.x[layout.X_T]

    def _do_read(self):
        faults = self.faults
        if faults:
            self._update_faults()
        if self._realtime:
            self._catch_up()
            if faults:
                self._update_faults()
        i = self._noise_i
        if i >= _NOISE_BLOCK:
            i = self._draw_noise()
        self._noise_i = i + 1
        if faults:  # sensor faults act on the registers, between latching them and converting them
            _read_tick(*self._rargs, i, tick.R_SAMPLE)
            self._apply_sensor_faults()
            _read_tick(*self._rargs, i, tick.R_CONVERT)
        else:
            _read_tick(*self._rargs, i, _R_BOTH)
        fb = self.feedback
        fb.t_s = self._t0_wall + self.x[layout.X_T] if self._realtime else self.x[layout.X_T]
        fb.seq += 1
        fb.digital_in = 0
        return fb

    def _do_write(self, valve_v, extruder_on):
        try:
            u0, u1, u2 = valve_v
            finite = _isfinite(u0) and _isfinite(u1) and _isfinite(u2)
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise HalFault(f"sim: valve command must be 3 finite voltages, got {valve_v!r}")
        vin = self._vin
        vin[0] = u0
        vin[1] = u1
        vin[2] = u2
        if self._realtime:  # the code acts from now until the next write; read() integrates
            self._wtick(*self._wargs, 0, _W_LATCH_NEW)
            self.extruder_on = extruder_on
            return
        if self.faults:
            self._update_faults()
        if self._stall_pending_s > 0.0:  # a stalled tick: this update never reaches the DAC
            stall, self._stall_pending_s = self._stall_pending_s, 0.0
            status = self._wtick(*self._wargs, self.n_sub * max(1, int(round(stall / self.period_s))), _W_STALLED)
        else:
            # this period runs on the previously latched code (ZOH, one sample late), then the new one latches
            status = self._wtick(*self._wargs, self.n_sub, _W_TICK)
            self.extruder_on = extruder_on
        if status:
            raise HalFault(_DIVERGED)

    def _latch(self, codes, extruder_on):
        """The DAC takes ``codes`` (the chambers see them at once, or after the line delay)."""
        self._new_codes[:] = codes
        self._wtick(*self._wargs, 0, tick.W_LATCH)
        self.extruder_on = extruder_on

    def _do_safe(self):
        if self._delay is not None:  # safe() is not delayed (see docs/hal.md, "hard" profile)
            self._delay[:] = self.cal.centre_code
        self._latch(self.cal.centre_code, False)

    def _warm_kernels(self):
        """Compile (or load from numba's cache) the per-tick kernels now, on copies of the blocks, so the
        first control tick is not late by the ~0.5 s cache load (or a compile)."""
        fw, iw = self._fw.copy(), self._iw.copy()
        args = (fw, self._kc, self.params.axis, self.params.scalars, iw)
        self._wtick(*args, 0, _W_TICK)
        _read_tick(*args, self._noise.copy(), 0, _R_BOTH)

    # ------------------------------------------------------------------ plant stepping
    def _step(self, n_sub: int) -> int:
        """n_sub plant sub-steps on the latched voltages; nonzero when the state is no longer finite."""
        return self._wtick(*self._wargs, n_sub, tick.W_ADVANCE)

    def _catch_up(self):
        stall = self._stall_pending_s
        if stall > 0.0:
            self._stall_pending_s = 0.0
            time.sleep(stall)
        behind = time.monotonic() - self._t0_wall - self.x[layout.X_T]
        if behind > _MAX_CATCHUP_S:  # the caller slept: do not burn a long catch-up, skip the plant ahead
            self._t0_wall += behind - _MAX_CATCHUP_S
            behind = _MAX_CATCHUP_S
        n = int(behind / self.substep_s)
        if n > 0 and self._step(n):
            raise HalFault(_DIVERGED)

    def advance(self, n_ticks: int = 1) -> None:
        """Virtual clock: let n_ticks control periods pass with the outputs as they are (any open state)."""
        if self.clock != "virtual":
            raise RuntimeError("advance() is for the virtual clock; the realtime clock follows the wall")
        if self.faults:
            self._update_faults()
        if self._step(self.n_sub * int(n_ticks)):
            self.fail(_DIVERGED)
            raise HalFault(_DIVERGED)

    def now_s(self) -> float:
        """Plant time (s) in virtual mode; the monotonic clock's time in realtime mode."""
        return self.x[layout.X_T] if self.clock == "virtual" else time.monotonic()

    def _ideal_counts(self) -> np.ndarray:
        y_um = (self.x[layout.X_Q:layout.X_Q + 3] - self.params.scalars[layout.SC_ORIGIN]) * 1e6 * self.params.axis[layout.AX_ENC]
        return np.floor(y_um + 0.5).astype(np.int64)

    def _draw_noise(self) -> int:
        """Refill the block of pressure noise (standard normal draws scaled to bar); returns row 0."""
        self._noise_rng.standard_normal(out=self._noise)
        self._noise *= self.params.pressure_noise_bar
        return 0

    def _sample_registers(self):
        i = self._noise_i
        if i >= _NOISE_BLOCK:
            i = self._draw_noise()
        self._noise_i = i + 1
        _read_tick(*self._rargs, i, tick.R_SAMPLE)
        if self.faults:
            self._apply_sensor_faults()

    # ------------------------------------------------------------------ faults
    def inject(self, name: str, at_s: float | None = None, **params) -> sim_faults.Fault:
        """Schedule a fault at plant time at_s (default: now). See pneu.sim.faults and docs/hal.md."""
        t = self.x[layout.X_T] if at_s is None else float(at_s)
        fault = sim_faults.make_fault(name, t, **params)
        self.faults.append(fault)
        return fault

    def _update_faults(self):
        t = self.x[layout.X_T]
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
        return self.x[layout.X_P:layout.X_P + 3] * 1e3

    def platform_mm_into(self, out) -> None:
        """platform_mm() into a float (3,) array (e.g. a row of a preallocated log), without allocating:
        the same product as truth()["platform_mm"], bit for bit, at ~1 us instead of truth()'s ~15 us."""
        np.multiply(self._platform_m, 1e3, out=out)

    def pressures_noise_free_bar_into(self, out) -> None:
        """What each pressure sensor would read without noise (bar gauge, its gain and offset applied, after
        its lag), (axis, chamber) into a float (3, 2) array: the fault tests' and sweeps' ground truth."""
        gauge = (self.x[layout.X_LAG:layout.X_LAG + 6].reshape(3, 2) - self.params.scalars[layout.SC_PATM]) * 1e-5
        np.multiply(self.params.pressure_gain, gauge, out=out)
        out += self.params.pressure_offset_bar

    def energy_j(self) -> dict:
        """Kinetic, gravitational and gas internal energy (J) of the whole plant, for conservation checks:
        T = 1/2 v^T M v (exact rod inertia, 3.3), V = sum (m_s + m_r/2) g z_slider + (m_p + 3 m_r/2) g z_p,
        U = sum m cv T over the six chambers (1.4)."""
        sc, ax, x = self.params.scalars, self.params.axis, self.x
        v = x[layout.X_V:layout.X_V + 6]
        kinetic = 0.5 * float(v @ self.mass @ v)
        g = sc[layout.SC_G]
        potential = float(np.sum((ax[layout.AX_MS] + 0.5 * sc[layout.SC_MR]) * g * x[layout.X_Q:layout.X_Q + 3] * self.gu[:, 2])
                          + (sc[layout.SC_MP] + 1.5 * sc[layout.SC_MR]) * g * x[layout.X_P + 2])
        cv = sc[layout.SC_R] / (sc[layout.SC_KAPPA] - 1.0)
        internal = float(cv * (x[layout.X_MA:layout.X_MA + 3] @ x[layout.X_TA:layout.X_TA + 3] + x[layout.X_MB:layout.X_MB + 3] @ x[layout.X_TB:layout.X_TB + 3]))
        return {"kinetic": kinetic, "potential": potential, "internal": internal,
                "total": kinetic + potential + internal}

    def truth(self) -> dict:
        """Ground truth for tests and reports (allocates; not for the control loop)."""
        x = self.x
        p_pa = np.zeros((3, 2))
        chamber_pressures(x, self.params.axis, self.params.scalars, p_pa)
        origin = self.params.scalars[layout.SC_ORIGIN]
        return {
            "t_s": float(x[layout.X_T]),
            "pistons_mm": (x[layout.X_Q:layout.X_Q + 3] - origin) * 1e3,
            "piston_speed_mm_s": x[layout.X_V:layout.X_V + 3] * 1e3,
            "platform_mm": x[layout.X_P:layout.X_P + 3] * 1e3,
            "platform_speed_mm_s": x[layout.X_V + 3:layout.X_V + 6] * 1e3,
            "chamber_pa": p_pa,
            "chamber_temperature_k": np.stack([x[layout.X_TA:layout.X_TA + 3], x[layout.X_TB:layout.X_TB + 3]], axis=1),
            "chamber_mass_kg": np.stack([x[layout.X_MA:layout.X_MA + 3], x[layout.X_MB:layout.X_MB + 3]], axis=1),
            "spool": x[layout.X_S:layout.X_S + 3].copy(),
            "supply_pa": float(x[layout.X_PS]),
            "valve_codes": self.applied_codes.copy(),
            "extruder_on": bool(self.extruder_on),
            "friction_n": self.aux[AUX_FRIC:AUX_FRIC + 3].copy(),
            "normal_load_n": self.aux[AUX_NORMAL:AUX_NORMAL + 3].copy(),
            "end_stop_n": self.aux[AUX_STOP:AUX_STOP + 3].copy(),
            "constraint_residual_m": float(constraint_residual_m(x, self.ga, self.gb, self.gu,
                                                                 self.params.scalars[layout.SC_ROD])),
            # stiction family: which pistons are stuck (held by static friction) after the last sub-step
            "stuck": (self._fw[layout.FW_STICK:layout.FW_STICK + 3] > 0.5) if self.family else np.zeros(3, dtype=bool),
        }
