"""The loop-delay design rules (pneu.control.delay, docs/control.md 2.3) with numbers, and the outer loop's
delay predictor they set."""

import math

import numpy as np
import pytest

from pneu import identified
from pneu.control import delay
from pneu.control.controller import BEST_FEATURES, P_PL_HZ, P_PRED_N, PRED_MAX, Controller
from pneu.hal.base import Feedback


def _with(cfg, **valves):
    return cfg.with_overrides({"valves": valves})


def test_spool_delay_is_the_low_frequency_phase_of_the_second_order_lag():
    # 100 Hz, zeta 0.7: 2 * 0.7 / (2 pi 100) = 2.228 ms; its phase matches the lag's at 5 Hz within 0.1 deg
    t = identified.spool_delay_s(100.0)
    assert t == pytest.approx(2.2282e-3, rel=1e-4)
    w, wn, z = 2 * math.pi * 5.0, 2 * math.pi * 100.0, 0.7
    lag_phase = math.atan2(2 * z * w / wn, 1 - (w / wn) ** 2)
    assert math.degrees(abs(lag_phase - w * t)) < 0.1


def test_loop_delays_of_the_default_config(cfg):
    # ZOH 0.5 + tick 1 + spool 2.228 + line + speed filter 0.455 (outer) / sensor 1.0 (pressure), ms
    outer, pressure = delay.loop_delays_s(cfg, 0.0)
    assert outer == pytest.approx(4.183e-3, abs=1e-6)
    assert pressure == pytest.approx(4.728e-3, abs=1e-6)
    outer5, pressure5 = delay.loop_delays_s(cfg, 0.005)
    assert outer5 - outer == pytest.approx(0.005) and pressure5 - pressure == pytest.approx(0.005)


def test_pressure_loop_bandwidth_from_the_phase_margin_on_the_longest_delay(cfg):
    # unidentified: line up to 5 ms, T_p = 9.728 ms; 60 deg margin: f_p = 30 / (360 * 9.728 ms) = 8.57 Hz
    assert cfg.valves.line_delay_max_s == 0.005 and cfg.control.pressure_loop_margin_deg == 60.0
    f = delay.pressure_loop_hz(cfg)
    assert f == pytest.approx(8.566, abs=1e-3)
    _, t_p = delay.loop_delays_s(cfg, 0.005)
    assert 90.0 - 360.0 * f * t_p == pytest.approx(60.0)
    # a rig known to have no line delay: T_p = 4.728 ms -> 17.62 Hz; a 3 ms line (the hard profile's): 11.3 Hz
    assert delay.pressure_loop_hz(_with(cfg, line_delay_min_s=0.0, line_delay_max_s=0.0)) == pytest.approx(17.62, abs=0.01)
    assert delay.pressure_loop_hz(_with(cfg, line_delay_min_s=0.003, line_delay_max_s=0.003)) == pytest.approx(10.78, abs=0.01)
    # never above the configured ceiling: no margin asked, 90 / (360 * 4.728 ms) = 52.9 Hz -> 20 Hz
    no_margin = cfg.with_overrides({"control": {"pressure_loop_margin_deg": 0.0},
                                    "valves": {"line_delay_min_s": 0.0, "line_delay_max_s": 0.0}})
    assert delay.pressure_loop_hz(no_margin) == cfg.control.pressure_loop_hz == 20.0


def test_predictor_horizon_is_the_shortest_delay_in_ticks(cfg):
    assert delay.predictor_ticks(cfg, PRED_MAX - 1) == 4  # 4.18 ms: no line delay is certain
    assert delay.predictor_ticks(_with(cfg, line_delay_min_s=0.003), PRED_MAX - 1) == 7  # 7.18 ms
    assert delay.predictor_ticks(_with(cfg, line_delay_min_s=0.02, line_delay_max_s=0.02), 10) == 10  # capped
    ctl = Controller(cfg, kin=_kin(cfg))
    assert ctl.params[P_PRED_N] == 4 and ctl.params[P_PL_HZ] == pytest.approx(8.566, abs=1e-3)
    off = Controller(cfg, _kin(cfg), features=tuple(f for f in BEST_FEATURES if f != "delay_predictor"))
    assert off.params[P_PRED_N] == 0
    assert Controller(cfg, _kin(cfg), "thesis").params[P_PRED_N] == 0  # the thesis scheme as written


def test_config_refuses_a_line_delay_range_upside_down(cfg):
    from pneu.errors import ConfigError
    with pytest.raises(ConfigError, match="line_delay_min_s"):
        _with(cfg, line_delay_min_s=0.004, line_delay_max_s=0.001)


def test_identified_dead_time_sets_both_bounds_within_a_tick(cfg):
    # a measured command-to-pressure dead time of 7.5 ms on the slowest axis: less tick 1 + spool 2.228 +
    # sensor 1 ms leaves a 3.27 ms line
    ident = {"chambers": {"delay_s": [0.0062, 0.0075, 0.0070], "dead_volume_a_cm3": [5.0] * 3,
                          "dead_volume_b_cm3": [5.0] * 3, "dead_volume_a_sigma_cm3": [9.0] * 3,
                          "dead_volume_b_sigma_cm3": [9.0] * 3}}  # volumes untrusted: only the delay is used
    line = identified.line_delay_s(ident, cfg)
    assert line == pytest.approx(0.0075 - 0.001 - 2.2282e-3 - 0.001, abs=1e-7)
    over = identified.overrides(ident, cfg)["valves"]
    assert over["line_delay_min_s"] == pytest.approx(line - 0.001) and over["line_delay_max_s"] == pytest.approx(line + 0.001)
    applied = identified.apply(cfg, ident)
    assert delay.predictor_ticks(applied, PRED_MAX - 1) == 6  # 4.18 + 2.27 ms
    # T_p = ZOH + the measured 7.5 ms + one tick of measurement doubt = 9.0 ms: 30 / (360 * 9 ms) = 9.26 Hz
    assert delay.pressure_loop_hz(applied) == pytest.approx(9.2593, abs=1e-4)
    # a dead time shorter than the known terms: no line (not negative); nothing measured: no override
    assert identified.line_delay_s({"chambers": {"delay_s": [0.003, 0.003, 0.003]}}, cfg) == 0.0
    assert identified.line_delay_s({}, cfg) is None
    assert identified.line_delay_s({"chambers": {"delay_s": [float("nan"), 0.005, 0.005]}}, cfg) is None


def _kin(cfg):
    from pneu.kinematics import DeltaKinematics
    return DeltaKinematics.from_config(cfg)


def test_predictor_integrates_the_commands_still_in_flight(cfg, kin):
    """0.5 mm behind a reference at rest: the first tick's command u1 = K_P e + K_I e dt is the only one
    in flight on the second tick, so the PD sees the state it will produce, y + u1 dt^2 / 2 and
    v + u1 dt: its demand is K_P u1 dt^2 / 2 + K_D u1 dt lower than the plain PD's (the same controller
    without the predictor, same inputs), which is M times that in force."""
    from pneu.control.models import ManipulatorModel
    q = kin.inverse_pistons(np.array([0.0, 0.0, -300.0]))
    fb = Feedback()
    fb.pistons_mm[:] = q
    fb.pressures_bar[:] = 3.5
    dt, c = cfg.control.period_s, cfg.control
    dp = {}
    for name, feats in (("on", BEST_FEATURES), ("off", tuple(f for f in BEST_FEATURES if f != "delay_predictor"))):
        ctl = Controller(cfg, kin, features=feats)
        ctl.reset(fb)
        ctl.step(fb, q + 0.5, np.zeros(3), np.zeros(3), dt)
        ctl.step(fb, q + 0.5, np.zeros(3), np.zeros(3), dt)
        dp[name] = ctl.dp_ref_bar.copy()
    e = 0.5e-3
    u1 = c.outer_kp_per_s2 * e + c.outer_ki_per_s3 * e * dt  # 5.005 m/s^2
    du = -(c.outer_kp_per_s2 * 0.5 * u1 * dt * dt + c.outer_kd_per_s * u1 * dt)  # -0.5756 m/s^2
    assert du == pytest.approx(-0.5756, abs=1e-4)
    model = ManipulatorModel(cfg, kin)
    m, _, _ = model.terms(q, np.zeros(3))
    expect = m @ np.full(3, du) / model.piston_area_m2 * 1e-5
    assert dp["on"] - dp["off"] == pytest.approx(expect, abs=1e-9)
