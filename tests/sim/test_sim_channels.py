"""Channel-level realism of SimHal: DAC/ADC codes, 32-bit counters, sensor errors, ZOH delay, timing."""

import time

import numpy as np
import pytest

from pneu.errors import UserError
from pneu.hal import make_backend
from pneu.hal.calibration import Calibration
from pneu.sim import layout
from pneu.sim.backend import HOME_PLATFORM_MM, SimHal
from pneu.sim.sensors import sample_sensors


def _drive(hal, n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        fb = hal.read()
        out.append((fb.t_s, fb.counts.copy(), fb.pressures_bar.copy()))
        hal.write(5.0 + 2.0 * rng.standard_normal(3), False)
    return out


def test_same_seed_is_bit_identical_and_seeds_differ(cfg):
    runs = []
    for seed in (7, 7, 8):
        hal = SimHal(cfg, profile="mismatched", seed=seed, start="random")
        hal.start()
        runs.append((_drive(hal, 500), hal.truth()["chamber_pa"].copy()))
        hal.close()
    (a, pa), (b, pb), (c, pc) = runs
    for (ta, ca, xa), (tb, cb, xb) in zip(a, b):
        assert ta == tb and np.array_equal(ca, cb) and np.array_equal(xa, xb)
    assert np.array_equal(pa, pb)
    assert not np.array_equal(pa, pc)


def test_pressures_are_12bit_adc_codes_through_calibration(cfg):
    hal = SimHal(cfg, profile="mismatched", seed=1)
    cal = Calibration(cfg)
    hal.start()
    for _ in range(50):
        fb = hal.read()
        hal.write([6.0, 4.0, 5.0], False)
        assert hal.adc_codes.dtype == np.int64
        assert np.all((hal.adc_codes >= 0) & (hal.adc_codes <= 4095))
        np.testing.assert_array_equal(fb.pressures_bar, cal.adc_to_bar(hal.adc_codes))
    hal.close()


def test_adc_rule_matches_calibration_including_clipping(cfg):
    """The kernel's ADC model must quantize exactly like Calibration.volts_to_adc (floor, clip 0..4095)."""
    hal = SimHal(cfg)
    cal = Calibration(cfg)
    gauge_bar = np.array([[-0.5, 0.0], [0.00123, 3.3333], [9.999, 12.0]])
    x = hal.x.copy()
    p_atm = hal.params.scalars[layout.SC_PATM]
    x[layout.X_LAG:layout.X_LAG + 6] = (gauge_bar.ravel() * 1e5 + p_atm)
    codes = np.zeros((3, 2), dtype=np.int64)
    raw = np.zeros(3, dtype=np.int64)
    sample_sensors(x, hal.params.axis, hal.params.scalars, hal.enc_offset, 1, np.zeros((3, 2)),
                   np.zeros((3, 2)), np.ones((3, 2)), 1.0, 409.6, codes, raw)
    expected = cal.volts_to_adc(cal.bar_to_volts(gauge_bar))
    np.testing.assert_array_equal(codes, expected)
    assert codes[0, 0] == 0 and codes[2, 1] == 4095


def test_encoder_counts_wrap_at_32_bits_and_unwrap(cfg):
    hal = SimHal(cfg, start="home")
    y0_counts = int(hal.truth()["pistons_mm"][0] * 1000)
    hal.enc_offset[:] = (1 << 32) - y0_counts - 50_000   # the register starts 50 mm below the wrap
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    raws = []
    for _ in range(300):                            # drive down at full speed through the wrap
        hal.write([10.0, 10.0, 10.0], False)
        fb = hal.read()
        raws.append(int(hal.counter_raw[0]))
        scale = hal.params.axis[layout.AX_ENC]
        np.testing.assert_allclose(fb.pistons_mm, hal.truth()["pistons_mm"] * scale, atol=0.00051 + 1e-9)
    assert max(raws) > (1 << 32) - 50_000 and min(raws) < 50_000   # the raw register really wrapped
    assert all(0 <= r < (1 << 32) for r in raws)


def test_known_zero_gives_true_positions_and_random_start_assembles(cfg, kin):
    for seed in range(4):
        hal = SimHal(cfg, profile="mismatched", seed=seed, start="random")
        hal.start()
        hal.set_zero(hal.known_zero_counts())
        fb = hal.read()
        truth = hal.truth()
        # 1 um quantization plus the drawn encoder scale error (<= 20 ppm of the travel)
        assert np.all(np.abs(fb.pistons_mm - truth["pistons_mm"]) <= 0.0005 + 20e-6 * truth["pistons_mm"] + 1e-9)
        assert np.all((truth["pistons_mm"] > 0) & (truth["pistons_mm"] < 500))
        np.testing.assert_allclose(kin.forward_pistons(truth["pistons_mm"]), truth["platform_mm"], atol=1e-6)
        hal.close()
    home = SimHal(cfg, start="home")
    home.start()
    np.testing.assert_allclose(home.truth()["platform_mm"], HOME_PLATFORM_MM, atol=1e-9)
    # unhomed: pistons_mm is relative to an unknown zero (the counter's random start)
    fb = home.read()
    assert np.all(np.abs(fb.pistons_mm - home.truth()["pistons_mm"]) > 1.0)


def test_sensor_offsets_gain_and_noise_per_seed(cfg):
    hal = SimHal(cfg, profile="mismatched", seed=4, start="home")
    hal.start()
    error = []
    lsb_bar = 10.0 / 4096
    for _ in range(400):
        hal.advance(1)
        reading = hal.read().pressures_bar.copy()
        gauge = (hal.truth()["chamber_pa"] - hal.params.scalars[layout.SC_PATM]) / 1e5
        error.append(reading - (hal.params.pressure_gain * gauge + hal.params.pressure_offset_bar))
    error = np.array(error)[100:]
    # what is left is noise, the ADC's floor (-1/2 LSB on average) and the 1 ms lag of slow drifts
    np.testing.assert_allclose(error.mean(axis=0), -0.5 * lsb_bar, atol=0.003)
    sd = error.std(axis=0)
    assert np.all(sd > 0.5 * hal.params.pressure_noise_bar) and np.all(sd < 2.0 * hal.params.pressure_noise_bar)
    assert np.any(np.abs(hal.params.pressure_offset_bar) > 0.02)  # mismatched draws real offsets
    nominal = SimHal(cfg, profile="nominal", seed=4)
    assert np.all(nominal.params.pressure_offset_bar == 0) and np.all(nominal.params.pressure_gain == 1)


def test_noise_seed_draws_other_sensor_noise_on_the_same_plant(cfg):
    """noise_seed: another realisation of the pressure noise; the parameter draw and the encoder offsets are
    the seed's, and None is the seed's own noise bit for bit."""
    def run(**kw):
        hal = SimHal(cfg, profile="mismatched", seed=5, start="home", **kw)
        hal.start()
        readings = []
        for _ in range(300):
            hal.advance(1)
            readings.append(hal.read().pressures_bar.copy())
        out = (np.array(readings), hal.enc_offset.copy(), float(hal.params.pressure_noise_bar),
               hal.truth()["chamber_pa"].copy())
        hal.close()
        return out
    own, same, other = run(), run(noise_seed=None), run(noise_seed=3)
    assert np.array_equal(own[0], same[0])
    np.testing.assert_array_equal(own[1], other[1])
    assert own[2] == other[2]
    np.testing.assert_array_equal(own[3], other[3])  # open loop: the plant itself is the same
    diff = (own[0] - other[0])[50:]
    assert np.mean(diff != 0) > 0.5  # most readings differ by the noise ...
    # ... and by as much as two independent draws of it: sqrt(2) sigma, within the 12-bit code's rounding
    sd = diff.std(axis=0)
    sigma = own[2]
    assert np.all(sd > 0.8 * np.sqrt(2) * sigma) and np.all(sd < 1.3 * np.sqrt(2) * sigma + 10.0 / 4096), sd


def test_dac_zoh_one_sample_delay(cfg):
    hal = SimHal(cfg, start="home")
    hal.start()
    hal.write([5.0, 5.0, 5.0], False)
    s0 = hal.truth()["spool"].copy()
    hal.write([10.0, 5.0, 5.0], False)       # latched now; this period still runs on 5 V
    assert np.array_equal(hal.truth()["spool"], s0)
    assert list(hal.applied_codes) == [4095, 2048, 2048]
    hal.write([10.0, 5.0, 5.0], False)       # the code acts over this period
    assert hal.truth()["spool"][0] > 0.1     # 2nd order at 80-125 Hz: ~0.15 after 1 ms


def test_supply_droops_when_all_valves_draw(cfg):
    hal = SimHal(cfg, start="home")
    hal.start()
    p0 = hal.truth()["supply_pa"]
    low = p0
    for _ in range(150):
        hal.write([10.0, 10.0, 10.0], False)
        low = min(low, hal.truth()["supply_pa"])
    assert 0.03e5 < p0 - low < 0.6e5


def test_realtime_clock_follows_the_wall(cfg):
    hal = SimHal(cfg, clock="realtime", start="home")
    hal.start()
    hal.read()  # the first read after start: any one-time cost is outside the measured interval
    w0 = time.monotonic()
    t0 = hal.read().t_s
    plant0 = hal.truth()["t_s"]
    w1 = time.monotonic()
    time.sleep(0.05)
    w2 = time.monotonic()
    t1 = hal.read().t_s
    plant1 = hal.truth()["t_s"]
    w3 = time.monotonic()
    # the plant advanced by the wall time between the reads, to one period either way (it steps in whole
    # periods): bounded by wall clock readings taken around the calls, so load cannot make it flake;
    # the exact catch-up arithmetic is tested with a fake clock
    period = hal.period_s
    for dt in (t1 - t0, plant1 - plant0):
        assert (w2 - w1) - period <= dt <= (w3 - w0) + period, (dt, w2 - w1, w3 - w0)
    assert w0 - period <= t0 <= w1 + period  # t_s is on the monotonic clock
    hal.close()


def test_backend_selection_by_name_and_bad_options(cfg):
    hal = make_backend("sim", cfg, seed=2, start="home")
    assert isinstance(hal, SimHal) and hal.seed == 2
    with pytest.raises(UserError, match="clock"):
        SimHal(cfg, clock="wall")
    with pytest.raises(UserError, match="profile"):
        SimHal(cfg, profile="brutal")
    with pytest.raises(UserError, match="override"):
        SimHal(cfg, overrides={"no_such_parameter": 1.0})


def test_mismatched_parameters_within_ranges_and_reproducible(cfg):
    from pneu.sim.params import SPECS, SimParams
    a = SimParams(cfg, "mismatched", 9)
    b = SimParams(cfg, "mismatched", 9)
    n = SimParams(cfg, "nominal", 9)
    for spec in SPECS:
        va, vb = np.asarray(a.values[spec.name]), np.asarray(b.values[spec.name])
        assert np.array_equal(va, vb)
        if spec.lo != spec.hi:
            assert not np.array_equal(va, np.asarray(n.values[spec.name])), spec.name
    fc = np.asarray(a.values["coulomb_n"])
    assert np.all((fc >= 8.0 * 0.7) & (fc <= 8.0 * 1.3))
    db = np.asarray(a.values["dead_band"])
    assert np.all((db >= 0) & (db <= 0.05))
    assert np.allclose(n.values["dead_volume_a_m3"], cfg.cylinders.dead_volume_a_cm3 * 1e-6)


def test_valve_hysteresis_is_a_backlash_band(cfg):
    cal = Calibration(cfg)

    def cmd(volts):  # the command the DAC really outputs, as a fraction of half range
        return (float(cal.dac_to_volts(cal.volts_to_dac(volts))) - 5.0) / 5.0

    hal = SimHal(cfg, start="home", overrides={"valve_hysteresis": 0.01, "null_offset": 0.0})
    hal.start()
    for volts, expected in ((6.0, cmd(6.0) - 0.01),        # rising: lags by the half-width
                            (5.96, cmd(6.0) - 0.01),       # back by 0.008: inside the band, holds
                            (5.5, cmd(5.5) + 0.01)):       # well back: follows from above
        hal.write([volts, 5.0, 5.0], False)
        hal.write([volts, 5.0, 5.0], False)                # (acts one tick late)
        assert hal.x[layout.X_HYS] == pytest.approx(expected, abs=1e-12)


def test_mismatched_draws_stay_finite_and_assembled(cfg):
    """20 seeds of the mismatched profile under random valve commands: no NaN, constraints held."""
    rng = np.random.default_rng(0)
    for seed in range(20):
        hal = SimHal(cfg, profile="mismatched", seed=seed, start="random")
        hal.start()
        for k in range(500):
            if k % 50 == 0:
                u = rng.uniform(2.0, 8.0, size=3)
            hal.write(u, False)
        assert np.all(np.isfinite(hal.x))
        tr = hal.truth()
        assert tr["constraint_residual_m"] <= 1e-9
        assert np.all(tr["chamber_pa"] > 0.5e5) and np.all(tr["chamber_pa"] < 8.0e5)
        assert np.all((tr["pistons_mm"] > -5.0) & (tr["pistons_mm"] < 505.0))
        hal.close()


def test_realtime_catch_up_is_bounded_after_a_long_pause(cfg, monkeypatch):
    """A caller that stops reading for 5 s does not get a 5 s integration burst in one read(): the plant
    integrates at most 1 s and skips the rest, and t_s still tells the caller's monotonic time."""
    import pneu.sim.backend as backend
    now = [1000.0]
    monkeypatch.setattr(backend.time, "monotonic", lambda: now[0])
    hal = SimHal(cfg, clock="realtime", start="home")
    hal.start()
    hal.read()
    plant0 = hal.truth()["t_s"]
    now[0] += 0.0105
    fb = hal.read()
    assert hal.truth()["t_s"] - plant0 == pytest.approx(0.0105, abs=1e-4)   # whole 0.1 ms sub-steps
    assert fb.t_s == pytest.approx(now[0], abs=1e-4)
    now[0] += 5.0
    fb = hal.read()
    assert hal.truth()["t_s"] - plant0 == pytest.approx(1.0105, abs=2e-4)
    assert fb.t_s == pytest.approx(now[0], abs=1e-4)
    hal.close()


def test_hard_profile_line_delay_and_heavier_friction(cfg):
    from pneu.sim.params import SimParams
    hard = SimParams(cfg, "hard", 5)
    mism = SimParams(cfg, "mismatched", 5)
    assert hard.line_delay_s == 0.003 and mism.line_delay_s == 0.0
    fc = np.asarray(hard.values["coulomb_n"])
    assert np.all((fc >= 8.0 * 1.5 * 0.7) & (fc <= 8.0 * 1.5 * 1.3))
    c = np.asarray(hard.values["sonic_conductance_m3_per_s_pa"]) / cfg.valves.sonic_conductance_m3_per_s_pa
    assert np.all((c >= 0.8) & (c <= 1.2))
    hal = SimHal(cfg, profile="hard", seed=5, start="home", overrides={"null_offset": 0.0})
    hal.start()
    moved_at = None
    for k in range(8):
        hal.write([10.0, 5.0, 5.0], False)
        assert list(hal.applied_codes) == [4095, 2048, 2048]        # the DAC itself is not delayed
        if moved_at is None and abs(hal.truth()["spool"][0]) > 1e-3:
            moved_at = k
    assert moved_at == 4            # 1 tick of ZOH + 3 ticks of line delay
    hal.write([10.0, 5.0, 5.0], False)
    hal.safe()                      # safe() is not delayed
    hal.advance(10)
    assert abs(hal.truth()["spool"][0]) < 0.05
