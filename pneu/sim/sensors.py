"""Sensor channels of the simulated rig: what the cards latch from the plant state (PLANT.md 5).

Pressure sensors: per-sensor gain and offset, white noise (drawn by the backend), the first-order lag (a
plant state), gauge against the true ambient, then the PCI-1710UL's 12-bit conversion on 0-10 V with
clipping. Encoders: 1 um quantisation with a per-axis scale error, into a 32-bit wrapping counter.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.sim import _jitcache
from pneu.sim import layout

_jitcache.refresh()


@njit(cache=True)
def sample_sensors(x, ax, sc, enc_offset, count_sign, noise_bar, offset_bar, gain, bar_per_v, adc_codes_per_v,
                   adc_codes, counter_raw):
    """What the cards latch: 12-bit ADC codes of the six pressure sensors and the 32-bit counters (PLANT.md 5).

    The ADC rule (floor of volts * 4096/10, clipped to 0..4095) is Calibration.volts_to_adc's; a test
    checks the two agree. noise_bar: (3, 2) standard-normal draws already scaled to bar.
    """
    p_atm = sc[layout.SC_PATM]
    for i in range(3):
        for j in range(2):
            gauge_bar = x[layout.X_LAG + 2 * i + j] * 1e-5 - p_atm * 1e-5
            volts = (gain[i, j] * gauge_bar + offset_bar[i, j] + noise_bar[i, j]) / bar_per_v
            code = math.floor(volts * adc_codes_per_v)
            if code < 0.0:
                code = 0.0
            elif code > 4095.0:
                code = 4095.0
            adc_codes[i, j] = np.int64(code)
        y_um = (x[layout.X_Q + i] - sc[layout.SC_ORIGIN]) * 1e6 * ax[layout.AX_ENC, i]
        counts = enc_offset[i] + count_sign * np.int64(math.floor(y_um + 0.5))
        counter_raw[i] = counts & np.int64(0xFFFFFFFF)
