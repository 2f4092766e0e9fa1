"""SimHal's per-tick kernels: one numba call per read() and one per write() (issue 4 item 6, >= 50x real time).

The per-tick path used to be a dozen Python steps around the plant kernel (counter unwrap, three unit
conversions, the DAC latch, the line delay), each a few hundred ns, plus ~65 ns per array argument of
every numba call. Here the sensor pipeline, the calibration and the DAC bookkeeping run inside the same
call as the plant, on the three flat blocks of pneu.sim.layout (FW_*, KC_*, IW_*).

Nothing physical changes: the plant is pneu.sim.plant.advance (or, for the second plant family,
pneu.sim.stiction.advance) and the sensors pneu.sim.sensors.sample_sensors, called as they are. The unit conversions repeat pneu.hal.calibration.Calibration's arithmetic operation
for operation, with its constants (Calibration.kernel_constants()), so the results are the same bits:

- valve: clip to [min_v, max_v], rint(v * 4096 / full scale) (round half to even, like np.rint and
  Python's round), clip to 0..4095 (Calibration.volts_to_dac);
- DAC output: code * (full scale / 4096) (Calibration.dac_to_volts);
- pressure: (code * (full scale / 4096)) * bar_per_v (Calibration.adc_to_bar);
- encoder: the 32-bit change taken as signed (Calibration.unwrap_counts), then
  float(counts - zero) * (sign * mm per count) (Calibration.counts_to_mm).

tests/sim/test_sim_tick.py checks each against Calibration (every 12-bit code, the rint ties, the clip
edges, counter wraps), and tests/sim/test_sim_bit_identity.py that whole fixed-seed runs are unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.sim import _jitcache
from pneu.sim import layout

_jitcache.refresh()
from pneu.sim.plant import N_AUX, advance
from pneu.sim.sensors import sample_sensors
from pneu.sim.stiction import advance as stiction_advance

assert N_AUX == layout.N_AUX_SLOTS

# write_tick mode bits
W_CODES = 1     # convert fw[FW_VIN] into DAC codes iw[IW_NEW]
W_ADVANCE = 2   # run the plant n_sub sub-steps on the voltages latched before
W_LATCH = 4     # latch iw[IW_NEW] into the DAC (and the line delay)
# read_tick mode bits
R_SAMPLE = 1    # latch the card registers (ADC codes, counters) from the plant state
R_CONVERT = 2   # registers -> Feedback (unwrap, mm, bar)

_COUNTER_MASK = np.int64(0xFFFFFFFF)
_HALF_RANGE = np.int64(1 << 31)
_MODULUS = np.int64(1 << 32)


@njit(cache=True, inline="always")
def volts_to_code(v, lo, hi, dac_codes, full_scale_v):
    """Calibration.volts_to_dac for one finite voltage."""
    v = lo if v < lo else (hi if v > hi else v)
    code = np.rint(v * dac_codes / full_scale_v)
    if code < 0.0:
        return np.int64(0)
    if code > dac_codes - 1.0:
        return np.int64(dac_codes - 1.0)
    return np.int64(code)


@njit(cache=True, inline="always")
def unwrap(previous, raw):
    """Calibration.unwrap_counts: previous extended count + the 32-bit change taken as signed."""
    delta = (raw - previous) & _COUNTER_MASK   # = (raw - previous) mod 2^32 in two's complement
    if delta >= _HALF_RANGE:
        delta -= _MODULUS
    return previous + delta


@njit(cache=True, error_model="numpy")
def latch(fw, kc, iw):
    """The DAC takes iw[IW_NEW]; the chambers see it at once, or delay-rows writes later."""
    rows = iw[layout.IW_DELAY_ROWS]
    v_per_code = kc[layout.KC_DAC_V_PER_CODE]
    if rows > 0:
        di = iw[layout.IW_DELAY_I]
        for i in range(3):
            code = iw[layout.IW_NEW + i]
            iw[layout.IW_APPLIED + i] = code
            iw[layout.IW_DELAY + 3 * di + i] = code
        di = (di + 1) % rows
        iw[layout.IW_DELAY_I] = di
        for i in range(3):
            fw[layout.FW_UV + i] = iw[layout.IW_DELAY + 3 * di + i] * v_per_code
    else:
        for i in range(3):
            code = iw[layout.IW_NEW + i]
            iw[layout.IW_APPLIED + i] = code
            fw[layout.FW_UV + i] = code * v_per_code


@njit(cache=True, inline="always")
def new_codes(fw, kc, iw):
    """The DAC codes of the volts in fw[FW_VIN] (clipped to the valve range), into iw[IW_NEW]: both families."""
    lo = kc[layout.KC_VALVE_MIN_V]
    hi = kc[layout.KC_VALVE_MAX_V]
    dac_codes = kc[layout.KC_DAC_CODES]
    full_scale = kc[layout.KC_DAC_FULL_SCALE_V]
    for i in range(3):
        iw[layout.IW_NEW + i] = volts_to_code(fw[layout.FW_VIN + i], lo, hi, dac_codes, full_scale)


@njit(cache=True, inline="always")
def _advance(x, fw, kc, ax, sc, n_sub):
    """n_sub sub-steps of the plant family sc[SC_FAMILY] names (0: pneu.sim.plant.advance, LuGre and ISO 6358;
    1: pneu.sim.stiction.advance, stick-slip and orifice flow, which also takes its stick state) on the
    blocks' slices."""
    u_v, forced, flags = fw[layout.FW_UV:layout.FW_UV + 3], fw[layout.FW_FORCED:layout.FW_FORCED + 3], fw[layout.FW_FLAGS:layout.FW_FLAGS + 2]
    ga, gb = kc[layout.KC_GA:layout.KC_GA + 9].reshape((3, 3)), kc[layout.KC_GB:layout.KC_GB + 9].reshape((3, 3))
    gu, minv = kc[layout.KC_GU:layout.KC_GU + 9].reshape((3, 3)), kc[layout.KC_MINV:layout.KC_MINV + 36].reshape((6, 6))
    h, aux = kc[layout.KC_H], fw[layout.FW_AUX:layout.FW_AUX + N_AUX]
    k1, k2, xt = fw[layout.FW_K1:layout.FW_K1 + layout.NX], fw[layout.FW_K2:layout.FW_K2 + layout.NX], fw[layout.FW_XT:layout.FW_XT + layout.NX]
    gen, acc, lam = fw[layout.FW_GEN:layout.FW_GEN + 6], fw[layout.FW_ACC:layout.FW_ACC + 6], fw[layout.FW_LAM:layout.FW_LAM + 3]
    s, phi_y = fw[layout.FW_S:layout.FW_S + 9].reshape((3, 3)), fw[layout.FW_PHIY:layout.FW_PHIY + 18].reshape((3, 6))
    w, a3 = fw[layout.FW_W:layout.FW_W + 18].reshape((6, 3)), fw[layout.FW_A3:layout.FW_A3 + 9].reshape((3, 3))
    vec = fw[layout.FW_VEC:layout.FW_VEC + 16]
    if sc[layout.SC_FAMILY] > 0.5:
        stick = fw[layout.FW_STICK:layout.FW_STICK + 9].reshape((3, 3))
        mob, scr = fw[layout.FW_MOB:layout.FW_MOB + 18].reshape((6, 3)), fw[layout.FW_SCR:layout.FW_SCR + 18].reshape((6, 3))
        stiction_advance(x, u_v, forced, flags, ga, gb, gu, minv, ax, sc, n_sub, h, aux, stick, mob, scr,
                         k1, k2, xt, gen, acc, lam, s, phi_y, w, a3, vec)
    else:
        advance(x, u_v, forced, flags, ga, gb, gu, minv, ax, sc, n_sub, h, aux, k1, k2, xt, gen, acc, lam, s,
                phi_y, w, a3, vec)


@njit(cache=True, error_model="numpy")
def write_tick(fw, kc, ax, sc, iw, n_sub, mode):
    """One write(): codes from fw[FW_VIN], n_sub plant sub-steps on the previously latched voltages, latch.
    The plant is the family sc[SC_FAMILY] names (0: pneu.sim.plant, 1: pneu.sim.stiction); the DAC codes,
    the latch, the time count and the blocks are the same for both. Returns 0, or 1 when the plant state is
    no longer finite after the sub-steps."""
    if mode & W_CODES:
        new_codes(fw, kc, iw)
    status = 0
    if mode & W_ADVANCE:
        x = fw[layout.FW_X:layout.FW_X + layout.NX]
        _advance(x, fw, kc, ax, sc, n_sub)
        # time from a sub-step count, not from summing h: t_s stays an exact multiple of the step
        iw[layout.IW_SUBSTEPS] += n_sub
        x[layout.X_T] = iw[layout.IW_SUBSTEPS] * kc[layout.KC_H]
        for j in range(layout.NX):
            if not math.isfinite(x[j]):
                status = 1
    if mode & W_LATCH:
        latch(fw, kc, iw)
    return status


@njit(cache=True, error_model="numpy")
def read_tick(fw, kc, ax, sc, iw, noise, noise_i, mode):
    """One read(): the card registers from the plant state (noise row noise_i of the drawn block), then the
    Feedback arrays (fw[FW_PIST], fw[FW_PRESS], iw[IW_COUNTS]) from the registers."""
    if mode & R_SAMPLE:
        sample_sensors(fw[layout.FW_X:layout.FW_X + layout.NX], ax, sc, iw[layout.IW_ENC:layout.IW_ENC + 3], iw[layout.IW_SIGN], noise[noise_i],
                       kc[layout.KC_OFFSET:layout.KC_OFFSET + 6].reshape((3, 2)), kc[layout.KC_GAIN:layout.KC_GAIN + 6].reshape((3, 2)),
                       kc[layout.KC_BAR_PER_V], kc[layout.KC_ADC_CODES_PER_V], iw[layout.IW_ADC:layout.IW_ADC + 6].reshape((3, 2)),
                       iw[layout.IW_RAW:layout.IW_RAW + 3])
    if mode & R_CONVERT:
        mm_per_count = kc[layout.KC_MM_PER_COUNT]
        for i in range(3):
            ext = unwrap(iw[layout.IW_EXT + i], iw[layout.IW_RAW + i])
            iw[layout.IW_EXT + i] = ext
            iw[layout.IW_COUNTS + i] = ext
            fw[layout.FW_PIST + i] = np.float64(ext - iw[layout.IW_ZERO + i]) * mm_per_count
        v_per_code = kc[layout.KC_ADC_V_PER_CODE]
        bar_per_v = kc[layout.KC_CAL_BAR_PER_V]
        for k in range(6):
            fw[layout.FW_PRESS + k] = (iw[layout.IW_ADC + k] * v_per_code) * bar_per_v
