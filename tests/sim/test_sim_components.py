"""Component laws of the plant, checked against their formulas (PLANT.md 1.1, 1.3, 2.1)."""

import math

import numpy as np
import pytest

from pneu.sim.friction import advance_bristle, force, levels
from pneu.sim.valve import RHO0, T0, edge_flow, iso6358, opening, temperature_factor

C, B, R_LAM = 3.9e-9, 0.3, 0.995


def test_iso6358_branches_and_continuity():
    p_up = 7.013e5
    f = temperature_factor(293.15)
    choked = C * RHO0 * p_up
    assert iso6358(C, B, R_LAM, p_up, 1.0e5, f) == pytest.approx(choked, rel=1e-15)
    assert iso6358(C, B, R_LAM, p_up, B * p_up, f) == pytest.approx(choked, rel=1e-15)
    r = 0.7
    assert iso6358(C, B, R_LAM, p_up, r * p_up, f) == pytest.approx(
        choked * math.sqrt(1 - ((r - B) / (1 - B)) ** 2), rel=1e-14)
    # PLANT.md 1.3: qnN = 100 l/min at 7.013 -> 6.013 bar abs for C = 3.9e-9, b = 0.3 (ANR density 1.185)
    q_l_min = iso6358(C, B, R_LAM, 7.013e5, 6.013e5, f) / RHO0 * 1000 * 60
    assert q_l_min == pytest.approx(100.0, rel=0.02)
    # the laminar branch meets the subsonic one at r_lam and goes to zero linearly at r = 1
    below = iso6358(C, B, R_LAM, p_up, (R_LAM - 1e-9) * p_up, f)
    above = iso6358(C, B, R_LAM, p_up, (R_LAM + 1e-9) * p_up, f)
    assert above == pytest.approx(below, rel=1e-6)
    assert iso6358(C, B, R_LAM, p_up, p_up, f) == 0.0
    half = iso6358(C, B, R_LAM, p_up, (1 - (1 - R_LAM) / 2) * p_up, f)
    assert half == pytest.approx(above / 2, rel=1e-5)
    flows = [iso6358(C, B, R_LAM, p_up, r * p_up, f) for r in np.linspace(0, 1, 2001)]
    assert np.all(np.diff(flows) <= 1e-18)            # never more flow with less pressure drop
    # hot upstream air flows less: sqrt(T0 / T)
    assert iso6358(C, B, R_LAM, p_up, 1e5, temperature_factor(2 * T0)) == pytest.approx(choked / math.sqrt(2))


def test_edge_flow_follows_the_pressure_difference():
    f1, f2 = temperature_factor(293.0), temperature_factor(320.0)
    m, t_up = edge_flow(C, B, R_LAM, 6e5, 293.0, f1, 3e5, 320.0, f2)
    assert m > 0 and t_up == 293.0
    m2, t_up2 = edge_flow(C, B, R_LAM, 3e5, 320.0, f2, 6e5, 293.0, f1)
    assert m2 == -m and t_up2 == 293.0


def test_spool_opening_dead_band():
    assert opening(0.02, 0.02) == 0.0 and opening(-0.5, 0.02) == 0.0
    assert opening(0.51, 0.02) == pytest.approx(0.5)
    assert opening(1.0, 0.02) == 1.0


def test_lugre_steady_state_is_the_stribeck_curve_and_stick_is_a_spring():
    fc0, fcp, kbrk, vs, s0, s1, s2 = 8.0, 2e-5, 1.45, 0.015, 3e5, 900.0, 60.0
    p_atm = 1.013e5
    fc, fs = levels(fc0, fcp, kbrk, 0.0, 0.0, 0.05, 0.1, 4e5, 4.5e5, p_atm, 0.01, 20.0)
    assert fc == pytest.approx(fc0 + fcp * (8.5e5 - 2 * p_atm) + 0.01 * 20.0)
    assert fs == pytest.approx(kbrk * fc)
    for v in (0.002, 0.015, 0.1, 1.0, -0.05):
        z = 0.0
        for _ in range(20000):
            z = advance_bristle(z, v, fc, fs, vs, s0, 1e-4)
        f, zdot = force(v, z, fc, fs, vs, s0, s1, s2)
        g = fc + (fs - fc) * math.exp(-(v / vs) ** 2)
        assert zdot == pytest.approx(0.0, abs=1e-9)
        assert f == pytest.approx(math.copysign(g, v) + s2 * v, rel=1e-9)
    # at rest the bristles are a spring: F = sigma0 z, and z follows a small displacement exactly
    f, _ = force(0.0, 1e-5, fc, fs, vs, s0, s1, s2)
    assert f == pytest.approx(s0 * 1e-5)
    assert advance_bristle(0.0, 0.0, fc, fs, vs, s0, 1e-4) == 0.0
