"""The identification's estimators on synthetic signals built from the plant equations they invert
(PLANT.md 1.1-1.4, 2.1): each recovers the parameters it was given, within the noise it was given, and
its stated sigma covers its error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneu.identify import estimators as E
from pneu.identify import steps as S


def _valve_pulses(rng, s_off, d, h, n, c_full, c0, noise_rel=0.01, floor=2e-12):
    """Pulses as the valve step plays them (from the centre, from beyond, wide) and their flows g(s)."""
    fine = np.arange(0.004, 0.0881, 0.006)
    back = np.arange(0.004, 0.0801, 0.012)
    wide = np.array([0.15, 0.25, 0.35, 0.45])
    s = np.concatenate([fine, -fine, back, -back, wide, -wide])
    kind_back = np.concatenate([np.zeros(2 * fine.size), np.ones(2 * back.size), np.zeros(2 * wide.size)]).astype(bool)
    approach = np.where(kind_back, -np.sign(s), np.sign(s))
    spool = s - approach * h - s_off            # the backlash leaves the spool h behind the command
    a_pos = np.maximum(0.0, (spool - d) / (1 - d)) ** n
    a_neg = np.maximum(0.0, (-spool - d) / (1 - d)) ** n
    g = c0 + c_full * (a_pos - a_neg)
    sig = np.hypot(floor, noise_rel * np.abs(g))
    return s, g + rng.normal(0.0, 1.0, s.size) * sig, 1.0 / sig ** 2, approach


@pytest.mark.parametrize("s_off, d, h, n", [(-0.013, 0.026, 0.001, 1.0), (0.004, 0.02, 0.0, 1.2),
                                            (0.008, 0.045, 0.0025, 1.4)])
def test_edge_fit_recovers_null_overlap_backlash_exponent_and_full_open_c(s_off, d, h, n):
    rng = np.random.default_rng(7)
    c_full = 4.0e-9
    s, g, w, ap = _valve_pulses(rng, s_off, d, h, n, c_full, c0=0.002 * c_full)
    fit = E.edge_fit(s, g, w, ap, 3.9e-9)
    assert abs(fit["null"] - s_off) <= 0.001
    assert abs(fit["band"] - d) <= 0.0015 and abs(fit["hysteresis"] - h) <= 0.001
    assert abs(fit["exponent"] - n) <= 0.05
    # C at full opening per side from openings <= 0.45: the exponent extrapolates it
    for c in (fit["c_pos"], fit["c_neg"]):
        assert abs(c / c_full - 1.0) <= 0.04
    assert abs(fit["null"] - s_off) <= 3.0 * fit["null_sigma"] + 0.0005


def test_edge_fit_without_overlap_says_its_null_is_uncertain():
    """No overlap and a backlash: the null is where the flow crosses the closed-centre flow, which the
    prior puts at zero; a real seal-leak flow of 0.4 % of C shifts it, and the sigma covers that."""
    rng = np.random.default_rng(3)
    c_full = 3.5e-9
    s, g, w, ap = _valve_pulses(rng, -0.004, 0.0002, 0.0017, 1.0, c_full, c0=0.004 * c_full)
    fit = E.edge_fit(s, g, w, ap, 3.9e-9)
    assert abs(fit["null"] + 0.004) <= 3.0 * fit["null_sigma"]
    assert abs(fit["null"] + 0.004) <= 0.01          # issue 16's tolerance
    assert fit["band"] + fit["hysteresis"] <= 0.004  # the edge met from the centre: overlap + backlash


def _leak_form(cx, p_pa):
    """The closed exhaust edge's flow per unit conductance over the fill normaliser, as the step's rows hold it."""
    return float(E.fill_normaliser(p_pa, cx.p_amb, cx.b, cx.t_k)) / float(E.fill_normaliser(cx.p_s, p_pa, cx.b, cx.t_k))


def test_dead_volume_fit_with_a_drift_that_differs_between_the_poses():
    """Rows as the chamber step builds them from the chamber equation: the same command levels at 15 mm
    and at 250 mm of swept length and centre slots at both and at 485 mm; a closed-centre drift per pose
    (leaks plus the wall's heat exchange, whose area grows 7x from the end to mid-stroke: PLANT.md 1.4).
    V0 is recovered; with one drift for all poses it is not."""
    from pneu import config
    cx = S.Context(config.default())
    rng = np.random.default_rng(11)
    v0 = 6.2e-6
    k_levels = np.array([0.8, 1.4, 2.0, 2.6, 3.2, 3.8]) * 1e-6   # kappa R T C a_j per unit N (m^3/s)
    drift = {0: 0.30e-6, 1: 0.55e-6, 2: 0.80e-6}                  # per pose (m^3/s per unit N)
    g_hold = _leak_form(cx, 5.2e5)                                 # no pressure rise: the leak is in the drift
    rows = []
    for pose, x, reps, fills in ((0, 0.015, 2, True), (1, 0.250, 1, True), (2, 0.485, 0, False)):
        vol = v0 + cx.area_m2 * x
        for lv in (list(range(6)) * reps if fills else []) + [-1] * 4:
            flow = (k_levels[lv] if lv >= 0 else 0.0) + drift[pose]
            motion = 0.02 * flow if x < 0.1 else 0.0
            r = (flow - motion) / vol
            se = 0.004 * abs(r) + 1e-4
            rows.append((lv, r + rng.normal(0, se), motion, x, se, pose, g_hold))
    rows = np.array(rows)
    c = config.default().valves.sonic_conductance_m3_per_s_pa
    got, sig = S._dead_volume_fit(cx, rows, 6, 5e-6, c)
    assert abs(got - v0) <= 3.0 * sig and abs(got / v0 - 1.0) <= 0.03, (got, sig)
    # the drift per pose matters: the same rows as if from one pose are biased by more than 20 %
    one = rows.copy()
    one[:, 5] = 0
    biased, _ = S._dead_volume_fit(cx, one, 6, 5e-6, c)
    assert abs(biased / v0 - 1.0) > 0.20, biased


def _leaky_rows(cx, v0, leak_c, seed):
    """One chamber's rows from the chamber equation with its valve's closed edges leaking leak_c (m^3/(s Pa))
    each, ISO 6358 orifices (PLANT.md 1.1, 1.3), from the supply in and to ambient out: each fill's window-mean pressure rises from the
    hold's by its rate times the time from its onset to the window's middle (30 ms of the 60 ms end fill,
    125 ms of the 250 ms mid fill), so the leak grows with the fill's own pressure rise, 2.5x more at the
    end (its rate is 10x the mid-stroke's over a quarter of the time)."""
    rng = np.random.default_rng(seed)
    krt = cx.kappa * cx.rt
    k_levels = krt * 3.9e-9 * np.array([0.008, 0.014, 0.020, 0.026, 0.032, 0.038])
    p_hold = {0: 5.0e5, 1: 5.1e5, 2: 5.2e5}
    other = {0: 0.4e-6, 1: 0.2e-6, 2: 0.5e-6}                      # seal, supply edge, heat: per pose
    rows = []
    for pose, x, reps, fills, tau_s in ((0, 0.015, 2, True, 0.030), (1, 0.250, 1, True, 0.125), (2, 0.485, 0, False, 0.0)):
        vol = v0 + cx.area_m2 * x
        for lv in (list(range(6)) * reps if fills else []) + [-1] * 4:
            p = p_hold[pose]
            for _ in range(20):   # the rate sets the mean pressure, which sets the leak
                n = float(E.fill_normaliser(cx.p_s, p, cx.b, cx.t_k))
                # the closed supply edge's leak in (the same C_leak: N(p_s, p) / N = 1), the exhaust's out
                lhs = (k_levels[lv] if lv >= 0 else 0.0) + other[pose] + krt * leak_c * (1.0 - _leak_form(cx, p))
                r = lhs / vol
                p = p_hold[pose] + (r * n * tau_s if lv >= 0 else 0.0)
            se = 0.004 * abs(r) + 1e-4
            rows.append((lv, r + rng.normal(0, se), 0.0, x, se, pose, _leak_form(cx, p)))
    return np.array(rows)


def test_dead_volume_fit_takes_the_closed_exhaust_edges_leak_rising_with_the_fills_pressure():
    """A 2.5 % of C leak per closed edge (PLANT.md 1.3: 1-3 %) makes the end fills read weak against the
    mid ones, as their pressure rises more: without the exhaust leak's term V0 reads high by 15 % (+6 % at
    1 %, +18 % at 3 %), with it (its conductance bounded by the prior 2 +- 1 % of C) within 5 % and its
    sigma; a 1 % and a 3 % leak, each at the prior's 1-sigma edge, within 10 %."""
    from pneu import config
    cx = S.Context(config.default())
    c = 3.9e-9
    v0 = 4.5e-6
    rows = _leaky_rows(cx, v0, 0.025 * c, 3)
    got, sig = S._dead_volume_fit(cx, rows, 6, 5e-6, c)
    assert abs(got / v0 - 1.0) <= 0.05 and abs(got - v0) <= 3.0 * sig, (got, sig)
    # without the term (its column zero: the prior alone sets a conductance that then acts on no row)
    blind_rows = rows.copy()
    blind_rows[:, 6] = 0.0
    blind, _ = S._dead_volume_fit(cx, blind_rows, 6, 5e-6, c)
    assert blind / v0 - 1.0 > 0.12, blind
    for frac in (0.01, 0.03):
        got, sig = S._dead_volume_fit(cx, _leaky_rows(cx, v0, frac * c, 4), 6, 5e-6, c)
        assert abs(got / v0 - 1.0) <= 0.10, (frac, got)


def test_stribeck_fit_weighted_and_on_two_steady_levels():
    v = np.array([0.07, 0.10])
    f_c, visc, f_s = 22.0, 55.0, 33.0
    f = f_c + visc * v + (f_s - f_c) * np.exp(-(v / 0.01) ** 2)
    fc, vi, _, _, fc_sig, vi_sig = E.stribeck_fit(v, f, f_s, np.array([0.3, 0.3]))
    assert fc == pytest.approx(f_c, abs=0.05) and vi == pytest.approx(visc, abs=1.0)
    # two levels, two unknowns: the sigma is the levels' propagated, sqrt(2) 0.3 N over 30 mm/s for sigma2
    assert vi_sig == pytest.approx(math.sqrt(2) * 0.3 / 0.03, rel=0.05)


def test_pose_moves_cruise_at_the_speed_bound_and_never_pass_it():
    from pneu import config
    from pneu.identify import programs as P
    from pneu.kinematics import DeltaKinematics
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    _, q_top = P.pose_with_piston(kin, 0, 15.0)
    p0, p1 = kin.forward_pistons(np.full(3, 250.0)), kin.forward_pistons(q_top)
    prg = P.task_move(cfg, kin, "test", p0, p1, 60.0, hold_s=0.0)
    dt = cfg.control.period_s
    speed = np.abs(np.diff(prg.q_ref_mm, axis=0)).max(axis=1) / dt
    assert speed.max() <= 60.0 * (1 + 1e-6)
    assert np.abs(prg.q_ref_mm[-1] - q_top).max() < 0.01
    # the longest piston travel (235 mm) at 60 mm/s plus the two 0.3 s ramps' half: ~4.2 s, against
    # 1.875 x 235 / 60 = 7.3 s for a quintic with the same peak
    travel = float(np.abs(q_top - 250.0).max())
    assert prg.n * dt <= 1.1 * (travel / 60.0 + 0.3)
    # a 2 mm move keeps its 0.3 s ramps (at a lower peak): no acceleration spike
    short = P.task_move(cfg, kin, "short", p0, kin.forward_pistons(np.array([252.0, 250.0, 250.0])), 60.0, hold_s=0.0)
    acc = np.abs(np.diff(short.q_ref_mm, n=2, axis=0)).max() / dt ** 2
    assert acc <= 0.5 * math.pi * (2.0 / 0.3) / 0.3 * 1.05


def test_chamber_slots_meet_every_fill_from_the_null_and_read_each_drift_over_its_fills_window():
    """Each fill slot of a chamber pose opens with every valve at the edge met from the centre on its fill's
    side (the spool's backlash then meets each fill command from the centre side: opening = command - h at
    both volumes, and the onset is the spool's response, not its travel across the overlap); the fills are
    the same commands at the end axes (60 ms) and at the mid-stroke axis (250 ms); the centre slots hold
    the null throughout and give each chamber a row over its fills' window."""
    from pneu import config
    dt = config.default().control.period_s
    null, band = np.array([0.004, -0.003, 0.001]), np.array([0.020, 0.011, 0.030])
    n_pre, n_end, n_mid = (int(round(t / dt)) for t in (S.APPROACH_S, S.END_FILL_S, S.MID_FILL_S))
    assert (n_pre, n_end, n_mid) == (9, 60, 250)
    slots, plan = S._chamber_slots(null, band, 0, 1, 2, n_pre, n_end, n_mid)
    assert len(slots) == 2 * S.FILL_EXTRA.size + S.N_CENTRE_SLOTS == 16
    fills = centres = 0
    for sl, rows in zip(slots, plan):
        assert sl.shape == (n_pre + n_mid, 3)
        if rows[0][2] < 0:           # centre slot: the null throughout, every chamber of the pose
            centres += 1
            np.testing.assert_array_equal(sl, np.repeat(null[None], n_pre + n_mid, axis=0))
            assert {(key, n) for key, n, _ in rows} == {(("a", 0), n_end), (("b", 0), n_end), (("a", 1), n_end),
                                                        (("b", 1), n_end), (("a", 2), n_mid), (("b", 2), n_mid)}
            continue
        fills += 1
        lv = rows[0][2]
        extra = S.FILL_EXTRA[lv]
        # upper-end axis 0 fills A, lower-end axis 1 fills B, for 60 ms, then closed loop (NaN)
        np.testing.assert_allclose(sl[n_pre:n_pre + n_end, 0], null[0] + band[0] + extra)
        np.testing.assert_allclose(sl[n_pre:n_pre + n_end, 1], null[1] - band[1] - extra)
        assert np.isnan(sl[n_pre + n_end:, :2]).all()
        side = rows[2][0][0]
        sign = 1.0 if side == "a" else -1.0
        np.testing.assert_allclose(sl[n_pre:, 2], null[2] + sign * (band[2] + extra))
        n_null = n_pre // 3         # the null first, then the edge (the backlash leaves the spool at the edge)
        np.testing.assert_array_equal(sl[:n_null], np.repeat(null[None], n_null, axis=0))
        np.testing.assert_allclose(sl[n_null:n_pre], np.repeat([[null[0] + band[0], null[1] - band[1],
                                                                 null[2] + sign * band[2]]], n_pre - n_null, axis=0))
        # the approach lies below an A fill and above a B fill by more than twice the largest backlash
        # (PLANT.md 5: h <= 0.003): the spool comes to every fill from the same side
        assert extra > 2 * 0.003
    assert (fills, centres) == (12, 4)
