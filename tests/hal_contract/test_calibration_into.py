"""The allocation-free calibration variants give exactly the results of the allocating ones."""

import numpy as np

from pneu.hal.calibration import Calibration


def test_volts_to_dac_into_equals_volts_to_dac(cfg):
    cal = Calibration(cfg)
    rng = np.random.default_rng(0)
    # every half-code boundary (rint ties), the clip edges, and random values beyond the range
    volts = np.concatenate([(np.arange(4097) + 0.5) * 10.0 / 4096, np.arange(4097) * 10.0 / 4096,
                            [-1e9, -0.0, 0.0, 9.9988, 9.99879, 10.0, 10.5, 1e9], rng.uniform(-3, 13, 20000)])
    out = np.zeros(3, dtype=np.int64)
    for k in range(0, len(volts) - 2, 3):
        cal.volts_to_dac_into(volts[k:k + 3], out)
        np.testing.assert_array_equal(out, cal.volts_to_dac(volts[k:k + 3]))


def test_adc_and_counts_into_equal_the_allocating_versions(cfg):
    cal = Calibration(cfg)
    codes = np.arange(4096, dtype=np.int64).reshape(-1, 2)
    out = np.zeros(codes.shape)
    cal.adc_to_bar_into(codes, out)
    np.testing.assert_array_equal(out, cal.adc_to_bar(codes))
    rng = np.random.default_rng(1)
    counts = rng.integers(-(1 << 40), 1 << 40, size=(1000, 3))
    zero = rng.integers(-(1 << 40), 1 << 40, size=3)
    mm = np.zeros(3)
    for row in counts:
        cal.counts_to_mm_into(row, zero, mm)
        np.testing.assert_array_equal(mm, cal.counts_to_mm(row, zero))
