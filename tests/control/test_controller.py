"""The controller block on its own: bumpless take-over, saturation, anti-windup (Eq. 5.2 / Fig. 5.2)."""

import numpy as np
import pytest

from pneu.control.controller import BEST_FEATURES, FEATURES, Controller
from pneu.control.models import ManipulatorModel
from pneu.hal.base import Feedback

BED_MM = np.array([0.0, 0.0, -300.0])


def _feedback(q_mm, dp_bar, mean_bar=3.5):
    fb = Feedback()
    fb.pistons_mm[:] = q_mm
    fb.pressures_bar[:, 0] = mean_bar + 0.5 * np.asarray(dp_bar)
    fb.pressures_bar[:, 1] = mean_bar - 0.5 * np.asarray(dp_bar)
    return fb


def _accel_for_pressure(model, q, dp_bar):
    """The reference acceleration whose inverse dynamics asks for the pressure differences dp_bar."""
    m, n, _ = model.terms(q, np.zeros(3))
    return np.linalg.solve(m, model.piston_area_m2 * np.asarray(dp_bar) * 1e5 - n) * 1e3


@pytest.mark.parametrize("scheme", ["thesis", "best"])
def test_first_output_is_the_centre_voltage_bumpless(cfg, kin, scheme):
    ctl = Controller(cfg, kin, scheme)
    q = kin.inverse_pistons(BED_MM)
    fb = _feedback(q + 0.3, [0.4, -0.2, 0.1])  # off the reference and off the hold pressure
    ctl.reset(fb)
    out = ctl.step(fb, q, np.zeros(3), np.zeros(3), cfg.control.period_s)
    assert np.array_equal(out, np.full(3, cfg.valves.centre_v))
    # taking over a machine at rest on the reference with the holding pressures: it stays near centre
    model = ManipulatorModel(cfg, kin)
    _, n, _ = model.terms(q, np.zeros(3))
    hold = _feedback(q, n / model.piston_area_m2 * 1e-5)
    ctl.reset(hold)
    outs = [ctl.step(hold, q, np.zeros(3), np.zeros(3), cfg.control.period_s).copy() for _ in range(20)]
    assert np.abs(np.array(outs) - cfg.valves.centre_v).max() < 0.5
    assert ctl.step(hold, q, np.zeros(3), np.zeros(3), 1e-3) is out  # the preallocated output array


def test_thesis_pi_antiwindup_on_a_saturating_toy_integrator(cfg, kin):
    """Toy plant: dP' = 2 bar/s per volt of valve opening, dP physically clamped to +-0.3 bar.

    Phase 1 asks for 1 bar (unreachable: the output saturates at 10 V and the error persists),
    phase 2 asks for 0 bar. With back-calculation (Fig. 5.2) the integrator is held near the
    saturation limit and the valve leaves 10 V almost at once; without it (K_b = 0) the integrator
    winds up and the valve stays saturated long after the demand dropped.
    """
    q = kin.inverse_pistons(BED_MM)
    model = ManipulatorModel(cfg, kin)
    dt = cfg.control.period_s

    def run(kb):
        c = cfg.with_overrides({"control": {"inner_kb_per_s": kb, "inner_kp_v_per_bar": 2.0,
                                            "inner_ki_v_per_bar_s": 40.0}})
        ctl = Controller(c, kin, "thesis")
        dp = np.zeros(3)
        ctl.reset(_feedback(q, dp))
        high, zero = _accel_for_pressure(model, q, [1.0] * 3), _accel_for_pressure(model, q, [0.0] * 3)
        outs = []
        for k in range(1500):
            fb = _feedback(q, dp)
            u = ctl.step(fb, q, np.zeros(3), high if k < 1000 else zero, dt).copy()
            outs.append((u[0], ctl.saturated[0], ctl.dp_ref_bar[0]))
            dp = np.clip(dp + dt * 2.0 * (u - 5.0), -0.3, 0.3)
        return np.array(outs)

    with_bc, without = run(50.0), run(0.0)
    assert with_bc[900, 2] == pytest.approx(1.0, abs=1e-6) and with_bc[1200, 2] == pytest.approx(0.0, abs=1e-6)
    assert with_bc[999, 0] == 10.0 and with_bc[999, 1] and without[999, 1]
    leave_bc = int(np.argmax(~with_bc[1000:, 1].astype(bool)))
    leave_none = int(np.argmax(~without[1000:, 1].astype(bool)))
    assert leave_bc <= 5  # ms after the demand dropped
    assert leave_none >= 100 or not (~without[1000:, 1].astype(bool)).any()


def test_saturation_flag_and_range(cfg, kin):
    ctl = Controller(cfg, kin, "thesis")
    q = kin.inverse_pistons(BED_MM)
    fb = _feedback(q, [0.0, 0.0, 0.0])
    ctl.reset(fb)
    for _ in range(50):  # a 20 mm error asks for far more than the valve can give
        out = ctl.step(fb, q + np.array([20.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), 1e-3)
    assert out[0] == cfg.valves.max_v and ctl.saturated[0]
    assert (out >= cfg.valves.min_v).all() and (out <= cfg.valves.max_v).all()


def test_uses_the_real_elapsed_time(cfg, kin):
    """The thesis scheme's raw derivative divides by dt: the same 1 um step reads 10x faster at 0.1 ms."""
    q = kin.inverse_pistons(BED_MM)
    speeds = []
    for dt in (1e-3, 1e-4):
        ctl = Controller(cfg, kin, "thesis")
        fb = _feedback(q, [0.0] * 3)
        ctl.reset(fb)
        ctl.step(fb, q, np.zeros(3), np.zeros(3), dt)
        fb.pistons_mm[0] += 0.001
        ctl.step(fb, q, np.zeros(3), np.zeros(3), dt)
        speeds.append(ctl.velocity_mm_s[0])
    alpha = [1 - np.exp(-2 * np.pi * cfg.control.derivative_filter_hz * dt) for dt in (1e-3, 1e-4)]
    assert speeds[0] == pytest.approx(alpha[0] * 1.0, rel=1e-9)
    assert speeds[1] == pytest.approx(alpha[1] * 10.0, rel=1e-9)


def test_schemes_and_features_are_checked(cfg, kin):
    with pytest.raises(ValueError, match="scheme"):
        Controller(cfg, kin, "pid")
    with pytest.raises(ValueError, match="feature"):
        Controller(cfg, kin, "best", features=["telepathy"])
    assert Controller(cfg, kin, "best").features == BEST_FEATURES
    assert Controller(cfg, kin, "thesis").features == ()
    assert set(BEST_FEATURES) <= set(FEATURES)


def _friction_n(cfg, kin, qd_seq, qdd_seq):
    """Per tick, the friction feed-forward force (N, axis A) the best scheme adds for the reference speeds:
    the pressure-difference demand with the friction model on minus the same controller's with it off."""
    model = ManipulatorModel(cfg, kin)
    q = kin.inverse_pistons(BED_MM)
    on = Controller(cfg, kin, "best", features=("friction_ff", "friction_estimated_speed"))
    off = Controller(cfg, kin, "best", features=())
    fb = _feedback(q, [0.0, 0.0, 0.0])
    on.reset(fb)
    off.reset(fb)
    out = []
    for qd, qdd in zip(qd_seq, qdd_seq):
        ref_v, ref_a = np.array([qd, 0.0, 0.0]), np.array([qdd, 0.0, 0.0])
        on.step(fb, q, ref_v, ref_a, cfg.control.period_s)
        off.step(fb, q, ref_v, ref_a, cfg.control.period_s)
        out.append((on.dp_ref_bar[0] - off.dp_ref_bar[0]) * 1e5 * model.piston_area_m2)
    return np.array(out)


def test_friction_direction_leads_a_reversal_but_not_a_stop(cfg, kin):
    lead, dt = cfg.control.friction_lead_s, cfg.control.period_s
    assert lead > 0.0
    jerk = 1e5  # mm/s^3, a jerk-limited end of a deceleration: q_d' = j tau^2 / 2, q_d'' = -j tau
    tau = np.arange(30, -1, -1) * dt
    stop = _friction_n(cfg, kin, 0.5 * jerk * tau ** 2, -jerk * tau)
    # first order (q_d' + L q_d'') would turn negative once tau < 2L; the jerk term keeps it forward
    assert stop[2:].min() > -0.5 and stop[2] > 5.0
    # a reversal at constant deceleration a: the direction flips ~L before the reference speed crosses zero
    accel = 1000.0
    t = np.arange(-40, 41) * dt
    rev = _friction_n(cfg, kin, -accel * t, np.full(t.size, -accel))
    flip = t[np.flatnonzero(rev[2:] < 0.0)[0] + 2]
    assert flip == pytest.approx(-lead, abs=2 * dt)
    assert rev[2] > 5.0 and rev[-1] < -5.0
