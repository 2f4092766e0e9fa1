"""The per-tick kernels (pneu.sim.tick) convert exactly as pneu.hal.calibration.Calibration does."""

import numpy as np
import pytest

from pneu.hal.base import HalFault, HalState
from pneu.hal.calibration import Calibration
from pneu.sim import layout
from pneu.sim import tick
from pneu.sim.backend import SimHal


def _volts_cases(rng):
    # every code centre and every half-code boundary (rint ties), the clip edges, values far outside
    return np.concatenate([(np.arange(4097) + 0.5) * 10.0 / 4096, np.arange(4097) * 10.0 / 4096,
                           [-1e9, -0.0, 0.0, 9.9988, 9.99879, 10.0, 10.5, 1e9, 5e-324, -5e-324],
                           rng.uniform(-3.0, 13.0, 20000)])


def test_dac_codes_and_output_volts_equal_calibration(cfg):
    hal = SimHal(cfg, start="home")
    cal = Calibration(cfg)
    volts = _volts_cases(np.random.default_rng(0))
    volts = np.concatenate([volts, np.zeros((-len(volts)) % 3)])
    codes = np.empty(len(volts), dtype=np.int64)
    seen_v = np.empty(len(volts))
    for k in range(0, len(volts), 3):
        hal._vin[:] = volts[k:k + 3]
        assert tick.write_tick(*hal._wargs, 0, tick.W_CODES | tick.W_LATCH) == 0
        codes[k:k + 3] = hal.applied_codes
        seen_v[k:k + 3] = hal._u_v
    np.testing.assert_array_equal(codes, cal.volts_to_dac(volts))
    assert codes.min() == 0 and codes.max() == 4095
    # the chambers see the DAC output of exactly those codes: Calibration.dac_to_volts, bit for bit
    assert seen_v.tobytes() == cal.dac_to_volts(codes).tobytes()
    assert hal.x[layout.X_T] == 0.0   # no W_ADVANCE: the plant did not move


def test_pressures_for_every_adc_code_equal_calibration(cfg):
    hal = SimHal(cfg, start="home")
    cal = Calibration(cfg)
    all_codes = np.arange(4096, dtype=np.int64)
    got = np.empty(4096)
    for k in range(0, 4096, 6):
        block = all_codes[k:k + 6]
        hal.adc_codes.ravel()[:len(block)] = block
        tick.read_tick(*hal._rargs, 0, tick.R_CONVERT)
        got[k:k + len(block)] = hal.feedback.pressures_bar.ravel()[:len(block)]
    assert got.tobytes() == cal.adc_to_bar(all_codes).tobytes()
    assert got[0] == 0.0 and got[-1] == pytest.approx(4095 * 10.0 / 4096 * cal.bar_per_v)


@pytest.mark.parametrize("sign", [1, -1])
def test_counter_unwrap_and_mm_equal_calibration(cfg, sign):
    hal = SimHal(cfg, start="home")
    cal = Calibration(cfg)
    cal.count_sign = sign   # both encoder directions: the kernel takes the signed step from the block
    hal._kc[layout.KC_MM_PER_COUNT] = cal.kernel_constants()["mm_per_count_signed"]
    rng = np.random.default_rng(5)
    zero = rng.integers(-(1 << 33), 1 << 33, size=3)
    hal.zero_counts[:] = zero
    start = rng.integers(0, 1 << 32, size=3)
    hal._ext[:] = [Calibration.signed32(int(r)) for r in start]
    ext_ref = [int(v) for v in hal._ext]
    raw = start.copy()
    wraps = 0
    for _ in range(3000):
        # steps up to just under half the counter range, either way: the unwrap must keep the true change
        step = rng.integers(-(1 << 31) + 1, 1 << 31, size=3) if rng.random() < 0.2 else rng.integers(-5000, 5000, 3)
        new = (raw + step) % (1 << 32)
        wraps += int(np.sum(np.abs(new - raw) > (1 << 31)))
        raw = new
        hal.counter_raw[:] = raw
        tick.read_tick(*hal._rargs, 0, tick.R_CONVERT)
        ext_ref = [cal.unwrap_counts(e, int(r)) for e, r in zip(ext_ref, raw)]
        assert list(hal.feedback.counts) == ext_ref
        assert hal.feedback.pistons_mm.tobytes() == cal.counts_to_mm(np.array(ext_ref), zero).tobytes()
    assert wraps > 50   # the raw counter really wrapped, many times


def test_kernel_constants_are_calibrations_own(cfg):
    cal = Calibration(cfg)
    k = cal.kernel_constants()
    assert k["dac_v_per_code"] == float(cal.dac_to_volts(1))
    assert k["adc_v_per_code"] * k["bar_per_v"] == float(cal.adc_to_bar(1))
    assert k["mm_per_count_signed"] == float(cal.counts_to_mm(1))
    assert (k["valve_min_v"], k["valve_max_v"], k["dac_codes"]) == (cfg.valves.min_v, cfg.valves.max_v, 4096.0)


def test_feedback_arrays_are_the_blocks_and_read_fills_them_in_place(cfg):
    hal = SimHal(cfg, profile="mismatched", seed=2, start="home")
    hal.start()
    fb = hal.read()
    ids = (id(fb.counts), id(fb.pistons_mm), id(fb.pressures_bar))
    assert fb.counts.dtype == np.int64 and fb.pressures_bar.shape == (3, 2)
    before = fb.copy()
    hal.write([9.0, 1.0, 5.0], False)
    hal.write([9.0, 1.0, 5.0], False)
    fb2 = hal.read()
    assert fb2 is fb and (id(fb.counts), id(fb.pistons_mm), id(fb.pressures_bar)) == ids
    assert fb.seq == before.seq + 1 and fb.t_s == pytest.approx(before.t_s + 0.002, abs=1e-12)
    assert not np.array_equal(fb.pressures_bar, before.pressures_bar)
    # the copy a caller keeps does not change with the next read
    assert before.counts is not fb.counts and before.seq == fb.seq - 1
    hal.close()


def test_a_diverged_plant_is_a_hal_fault_with_valves_centred(cfg):
    hal = SimHal(cfg, start="home")
    hal.start()
    hal.write([8.0, 5.0, 5.0], True)
    hal.x[layout.X_MA] = np.nan          # as if the integration had blown up
    with pytest.raises(HalFault, match="no longer finite"):
        hal.write([8.0, 5.0, 5.0], True)
    assert hal.state is HalState.ERROR
    assert list(hal.applied_codes) == [2048] * 3 and not hal.extruder_on
    assert np.all(hal._u_v == 5.0)
    hal.close()
