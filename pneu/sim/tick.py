"""SimHal's per-tick kernels: one numba call per read() and one per write() (issue 4 item 6, >= 50x real time).

The per-tick path used to be a dozen Python steps around the plant kernel (counter unwrap, three unit
conversions, the DAC latch, the line delay), each a few hundred ns, plus ~65 ns per array argument of
every numba call. Here the sensor pipeline, the calibration and the DAC bookkeeping run inside the same
call as the plant, on the three flat blocks of pneu.sim.layout (FW_*, KC_*, IW_*).

Nothing physical changes: the plant is pneu.sim.plant.advance and the sensors pneu.sim.sensors.sample_sensors,
called as they are. The unit conversions repeat pneu.hal.calibration.Calibration's arithmetic operation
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
from pneu.sim import layout as L

_jitcache.refresh()
from pneu.sim.plant import N_AUX, advance
from pneu.sim.sensors import sample_sensors

assert N_AUX == L.N_AUX_SLOTS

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
    rows = iw[L.IW_DELAY_ROWS]
    v_per_code = kc[L.KC_DAC_V_PER_CODE]
    if rows > 0:
        di = iw[L.IW_DELAY_I]
        for i in range(3):
            code = iw[L.IW_NEW + i]
            iw[L.IW_APPLIED + i] = code
            iw[L.IW_DELAY + 3 * di + i] = code
        di = (di + 1) % rows
        iw[L.IW_DELAY_I] = di
        for i in range(3):
            fw[L.FW_UV + i] = iw[L.IW_DELAY + 3 * di + i] * v_per_code
    else:
        for i in range(3):
            code = iw[L.IW_NEW + i]
            iw[L.IW_APPLIED + i] = code
            fw[L.FW_UV + i] = code * v_per_code


@njit(cache=True, inline="always")
def new_codes(fw, kc, iw):
    """The DAC codes of the volts in fw[FW_VIN] (clipped to the valve range), into iw[IW_NEW]: both families."""
    lo = kc[L.KC_VALVE_MIN_V]
    hi = kc[L.KC_VALVE_MAX_V]
    dac_codes = kc[L.KC_DAC_CODES]
    full_scale = kc[L.KC_DAC_FULL_SCALE_V]
    for i in range(3):
        iw[L.IW_NEW + i] = volts_to_code(fw[L.FW_VIN + i], lo, hi, dac_codes, full_scale)


@njit(cache=True, error_model="numpy")
def write_tick(fw, kc, ax, sc, iw, n_sub, mode):
    """One write(): codes from fw[FW_VIN], n_sub plant sub-steps on the previously latched voltages, latch.
    Returns 0, or 1 when the plant state is no longer finite after the sub-steps."""
    if mode & W_CODES:
        new_codes(fw, kc, iw)
    status = 0
    if mode & W_ADVANCE:
        x = fw[L.FW_X:L.FW_X + L.NX]
        advance(x, fw[L.FW_UV:L.FW_UV + 3], fw[L.FW_FORCED:L.FW_FORCED + 3], fw[L.FW_FLAGS:L.FW_FLAGS + 2],
                kc[L.KC_GA:L.KC_GA + 9].reshape((3, 3)), kc[L.KC_GB:L.KC_GB + 9].reshape((3, 3)),
                kc[L.KC_GU:L.KC_GU + 9].reshape((3, 3)), kc[L.KC_MINV:L.KC_MINV + 36].reshape((6, 6)),
                ax, sc, n_sub, kc[L.KC_H], fw[L.FW_AUX:L.FW_AUX + N_AUX],
                fw[L.FW_K1:L.FW_K1 + L.NX], fw[L.FW_K2:L.FW_K2 + L.NX], fw[L.FW_XT:L.FW_XT + L.NX],
                fw[L.FW_GEN:L.FW_GEN + 6], fw[L.FW_ACC:L.FW_ACC + 6], fw[L.FW_LAM:L.FW_LAM + 3],
                fw[L.FW_S:L.FW_S + 9].reshape((3, 3)), fw[L.FW_PHIY:L.FW_PHIY + 18].reshape((3, 6)),
                fw[L.FW_W:L.FW_W + 18].reshape((6, 3)), fw[L.FW_A3:L.FW_A3 + 9].reshape((3, 3)),
                fw[L.FW_VEC:L.FW_VEC + 16])
        # time from a sub-step count, not from summing h: t_s stays an exact multiple of the step
        iw[L.IW_SUBSTEPS] += n_sub
        x[L.X_T] = iw[L.IW_SUBSTEPS] * kc[L.KC_H]
        for j in range(L.NX):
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
        sample_sensors(fw[L.FW_X:L.FW_X + L.NX], ax, sc, iw[L.IW_ENC:L.IW_ENC + 3], iw[L.IW_SIGN], noise[noise_i],
                       kc[L.KC_OFFSET:L.KC_OFFSET + 6].reshape((3, 2)), kc[L.KC_GAIN:L.KC_GAIN + 6].reshape((3, 2)),
                       kc[L.KC_BAR_PER_V], kc[L.KC_ADC_CODES_PER_V], iw[L.IW_ADC:L.IW_ADC + 6].reshape((3, 2)),
                       iw[L.IW_RAW:L.IW_RAW + 3])
    if mode & R_CONVERT:
        mm_per_count = kc[L.KC_MM_PER_COUNT]
        for i in range(3):
            ext = unwrap(iw[L.IW_EXT + i], iw[L.IW_RAW + i])
            iw[L.IW_EXT + i] = ext
            iw[L.IW_COUNTS + i] = ext
            fw[L.FW_PIST + i] = np.float64(ext - iw[L.IW_ZERO + i]) * mm_per_count
        v_per_code = kc[L.KC_ADC_V_PER_CODE]
        bar_per_v = kc[L.KC_CAL_BAR_PER_V]
        for k in range(6):
            fw[L.FW_PRESS + k] = (iw[L.IW_ADC + k] * v_per_code) * bar_per_v
