"""The friction step's per-tick force balance (pneu.identify.steps.friction_estimate) on synthetic passes
built from the equations it inverts: A dP = M q'' + C q' + G + F(v) (PLANT.md 3.2, 2.1), with the errors a
rig has that the estimate must not take for friction: stick-slip in the slow passes whose slips read
below the steady curve (LuGre's lag on the falling branch), the model's masses 10 % low and its gravity
4 N off, sensor offsets, a ripple along the stroke, pressure noise and sensor lag, 1 um encoder counts.
And the step itself on the hard profile, whose every pass stick-slips."""

from __future__ import annotations


import numpy as np
import pytest

from pneu import config
from pneu.control.models import ManipulatorModel
from pneu.identify import estimators as E
from pneu.identify import programs as P
from pneu.identify import steps as S
from pneu.kinematics import DeltaKinematics
from simrig import identify_on_sim

F_C, SIGMA2, F_S, V_S = 30.0, 80.0, 45.0, 0.012       # N, N s/m, N, m/s: the steady curve (PLANT.md 2.2 ranges)


def steady_friction(v):
    v = np.abs(v)
    return F_C + (F_S - F_C) * np.exp(-(v / V_S) ** 2) + SIGMA2 * v


def _piston_speed(cfg, speed, direction, rng):
    """Piston speed per tick (m/s) and the pass's reference: the reference's ramps and cruise, the cruise of
    the slow passes replaced by stick-slip (stick half the period, slip with a sin^2 pulse of 4x the mean
    speed), the fast ones with a 5 % wobble."""
    accel = 0.25 * cfg.limits.max_joint_accel_mm_s2
    prg, cruise = P.constant_speed_pass(cfg, "synthetic", np.full(3, 210.0 if direction > 0 else 290.0),
                                        direction * S.FRICTION_STROKE_MM, speed, accel)
    dt = cfg.control.period_s
    v_ref = np.gradient(prg.q_ref_mm[:, 0]) / dt * 1e-3
    v = v_ref.copy()
    t = np.arange(v.size) * dt
    stick_slip = speed <= 30.0
    if stick_slip:
        period = 0.04 if speed > 20 else 0.06
        phase = (t % period) / period
        pulse = np.where(phase < 0.5, 0.0, 4.0 * np.sin(2 * np.pi * (phase - 0.5)) ** 2)
        v[cruise] = direction * speed * 1e-3 * pulse[cruise]
    else:
        v[cruise] *= 1.0 + 0.05 * np.sin(2 * np.pi * t[cruise] / 0.05 + rng.uniform(0, 6.28))
    return v, prg, cruise, stick_slip


def synthetic_passes(cfg, kin, rng, lag_below_n=4.0):
    """[(speed, direction, rec arrays, ref moving, cruise)] as friction_passes returns them."""
    model = ManipulatorModel(cfg, kin)
    dt = cfg.control.period_s
    area = model.piston_area_m2
    offsets_bar = np.array([[0.05, -0.03], [-0.04, 0.02], [0.0, 0.06]])   # per sensor (PLANT.md 5: +-0.15)
    passes = []
    for speed in (12.0, 30.0, 70.0, 100.0):
        for d in (1.0, -1.0):
            v1, prg, cruise, stick_slip = _piston_speed(cfg, speed, d, rng)
            n = v1.size
            q0 = prg.q_ref_mm[0, 0] * 1e-3
            q = q0 + np.concatenate([[0.0], np.cumsum(0.5 * (v1[1:] + v1[:-1])) * dt])
            a = np.gradient(v1) / dt
            qq = np.repeat(q[:, None], 3, axis=1)
            vv = np.repeat(v1[:, None], 3, axis=1)
            aa = np.repeat(a[:, None], 3, axis=1)
            force = np.zeros((n, 3))
            for k in range(n):
                m, nq, _ = model.terms(qq[k] * 1e3, vv[k] * 1e3)
                force[k] = 1.1 * (m @ aa[k]) + nq + 4.0   # the plant 10 % heavier, gravity 4 N more than the model
            fr = steady_friction(v1) * np.sign(v1)
            # slips on the falling branch read below the steady curve (LuGre's lag, PLANT.md 2.1)
            if stick_slip:
                low = (np.abs(v1) > 0) & (np.abs(v1) < 0.06)
                fr = fr - np.sign(v1) * lag_below_n * low
            fr += 1.5 * np.sin(2 * np.pi * q / 0.05) * np.sign(v1)          # ripple along the stroke
            sticking = v1 == 0.0
            fr[sticking] = 0.0                                                # held: the seal takes what is left
            force += fr[:, None]
            # the sensors: 1 ms lag (one tick late), offsets, noise; A (p_A - p_B) = force
            force_late = np.vstack([force[:1], force[:-1]])
            dp_bar = force_late / area / 1e5
            p = np.zeros((n, 3, 2))
            p[:, :, 0] = 4.0 + 0.5 * dp_bar + offsets_bar[:, 0]
            p[:, :, 1] = 4.0 - 0.5 * dp_bar + offsets_bar[:, 1]
            p += rng.normal(0.0, 0.01, p.shape)
            rec = {"t_s": np.arange(n) * dt, "q_mm": np.round(qq * 1e6) / 1e3, "p_bar": p,
                   "u_v": np.full((n, 3), 5.0)}
            ref_moving = np.zeros(n, dtype=bool)
            ref_moving[1:] = np.any(np.diff(prg.q_ref_mm, axis=0) != 0.0, axis=1)
            passes.append((speed, d, rec, ref_moving, cruise))
    return passes


@pytest.fixture(scope="module")
def setup():
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    return cfg, kin


def test_the_balance_recovers_coulomb_and_viscous_through_stick_slip(setup):
    cfg, kin = setup
    rng = np.random.default_rng(7)
    passes = synthetic_passes(cfg, kin, rng)
    sec, raw = S.friction_estimate(cfg, kin, passes, np.full(3, F_S), 0.01)
    # the true level at the samples' mean pressure sum (8 bar here, taken out by the config's k)
    for i in range(3):
        assert sec["coulomb_n"][i] == pytest.approx(F_C, rel=0.03), sec
        assert sec["viscous_n_s_per_m"][i] == pytest.approx(SIGMA2, rel=0.10), sec
        # the stated sigmas cover the errors (3 sigma)
        assert abs(sec["coulomb_n"][i] - F_C) <= 3.0 * sec["coulomb_sigma_n"][i] + 0.05
        assert abs(sec["viscous_n_s_per_m"][i] - SIGMA2) <= 3.0 * sec["viscous_sigma_n_s_per_m"][i] + 0.5
        # below the linear range only the steady passes' cruise means (70 mm/s); the stick-slip passes
        # contribute their fast samples only
        v_lin = S.STRIBECK_SPEED_MAX_MM_S * np.sqrt(np.log(F_S / (cfg.sensors.pressure_full_scale_bar / 4096 * 1e5
                                                                   * ManipulatorModel(cfg, kin).piston_area_m2)))
        slow = [v for v in sec["speeds_mm_s"][i] if v < v_lin]
        assert slow and all(abs(v - 70.0) < 3.0 for v in slow), (slow, v_lin)
    # the derivative's half-width: the smallest whose inertia noise is below the pressure force's
    assert raw["derivative_half_width"] >= 1


def test_pass_means_read_the_stick_slip_high_where_the_balance_does_not(setup):
    """The method the balance replaces, the stroke mean of A (dP_down - dP_up)/2 per pass, on the same
    stick-slip passes: the slow passes' levels average the slips' lagging friction and their inertia, and
    the fit through them is off by more than the balance's."""
    cfg, kin = setup
    rng = np.random.default_rng(7)
    passes = synthetic_passes(cfg, kin, rng, lag_below_n=8.0)
    area = ManipulatorModel(cfg, kin).piston_area_m2
    levels = {}
    for speed, d, rec, _, cruise in passes:
        f = (rec["p_bar"][cruise, 0, 0] - rec["p_bar"][cruise, 0, 1]) * 1e5 * area
        levels.setdefault(speed, []).append(d * f.mean())
    speeds = sorted(levels)
    lv = np.array([0.5 * (levels[s][0] + levels[s][1]) for s in speeds])
    fc_old, visc_old, *_ = E.stribeck_fit(np.array(speeds) * 1e-3, lv, F_S)
    sec, _ = S.friction_estimate(cfg, kin, passes, np.full(3, F_S), 0.01)
    old_err = abs(visc_old - SIGMA2) / SIGMA2
    new_err = abs(sec["viscous_n_s_per_m"][0] - SIGMA2) / SIGMA2
    assert old_err > 0.3 and new_err < 0.1, (fc_old, visc_old, sec["coulomb_n"][0], sec["viscous_n_s_per_m"][0])


def test_binned_levels_take_out_a_profile_along_the_stroke():
    """Two bins sampled at different places of a rippled stroke read the same level once the per-direction
    profile is fitted out; a direction-dependent offset (gravity's model error) cancels in the level."""
    rng = np.random.default_rng(3)
    q_all = rng.uniform(0.21, 0.29, 4000)
    ripple = lambda q: 2.0 * np.sin(2 * np.pi * q / 0.04)                  # noqa: E731
    samples = {}
    for d, bias in ((1.0, 3.0), (-1.0, -3.0)):
        # bin 0 everywhere along the stroke, bin 1 only near the ends (a speed ramp)
        q0 = q_all
        q1 = np.concatenate([rng.uniform(0.21, 0.215, 200), rng.uniform(0.285, 0.29, 200)])
        v = np.concatenate([np.full(q0.size, 0.1), np.full(q1.size, 0.09)])
        q = np.concatenate([q0, q1])
        f = 35.0 + ripple(q) + bias + rng.normal(0.0, 0.3, q.size)
        b = np.concatenate([np.zeros(q0.size, int), np.ones(q1.size, int)])
        samples[d] = (v, f, q, b)
    cen, lev, se, lab = E.binned_levels(samples, 7, 0.01)
    assert list(lab) == [1, 0]
    # the ends' bin read raw carries the ripple there (+1.8 N); with the 10 mm cells' profile out, what is
    # left is the ripple's variation inside its two cells (the samples fill half of each: +0.51 N)
    raw_end = \
        0.5 * (samples[1.0][1][samples[1.0][3] == 1].mean() + samples[-1.0][1][samples[-1.0][3] == 1].mean())
    assert raw_end - 35.0 > 1.5
    assert lev[0] == pytest.approx(35.0, abs=0.6) and lev[1] == pytest.approx(35.0, abs=0.1)
    assert np.all(se > 0.0)


def test_derivative_half_width_balances_quantisation_against_pressure_noise():
    # 2 kg, 1 um counts, 1 ms ticks: the inertia term's quantisation noise is 0.354 N at h = 1 and 0.088 N
    # at h = 2; the pressure force's after the triangle 0.61 and 0.41 of its per-sample sigma
    assert E.derivative_half_width(2.0, 1e-6, 0.7, 1e-3) == 1     # 0.354 <= 0.43
    assert E.derivative_half_width(2.0, 1e-6, 0.3, 1e-3) == 2     # 0.354 > 0.18, 0.088 <= 0.124
    assert E.derivative_half_width(2.0, 1e-6, 0.07, 1e-3) == 5
    w = E.triangle_kernel(3)
    assert w.sum() == pytest.approx(1.0) and w.size == 11


def test_the_step_on_the_hard_profile_within_tolerance():
    """The step on the hard profile (LuGre friction x1.5: every pass stick-slips), seed 4, after the
    steps it needs (sensors for the noise, valves for the breakaway's edges, breakaway for F_S)."""
    from pneu.identify.truth import rows
    data, _, params, log = identify_on_sim("hard", 4, ["sensors", "valves", "breakaway", "friction"])
    fr = [r for r in rows(data, params) if r["name"] in ("coulomb", "viscous")]
    assert len(fr) == 6 and all(r["ok"] for r in fr), fr
    f = data["friction"]
    for r in fr:
        i = "ABC".index(r["axis"])
        sig = f["coulomb_sigma_n"][i] if r["name"] == "coulomb" else f["viscous_sigma_n_s_per_m"][i]
        assert sig > 0.0
    # its rig time is the passes' (unchanged: the estimate needs no extra motion)
    import re
    step_s = float(re.search(r"friction: done in ([0-9.]+) s of rig time", log).group(1))
    assert step_s <= S.STEPS["friction"][1] + 1.0
