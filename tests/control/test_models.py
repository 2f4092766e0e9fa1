"""The controller's manipulator model against finite differences of the kinematics (PLANT.md 3.2)."""

import math

import numpy as np
import pytest

from pneu.control import models
from pneu.control.models import ManipulatorModel, stribeck_force, valve_opening_for_rate

POSES_MM = [(0.0, 0.0, -300.0), (40.0, -25.0, -330.0), (-60.0, 35.0, -420.0), (10.0, 70.0, -260.0)]


@pytest.fixture(scope="module")
def model(cfg, kin):
    return ManipulatorModel(cfg, kin)


def _platform(kin, q):
    return kin.forward_pistons(q) * 1e-3  # m


def test_compiled_forward_kinematics_and_jacobian_match_the_kinematics_module(model, kin):
    for p in POSES_MM:
        q = kin.inverse_pistons(np.array(p))
        _, _, p_model = model.terms(q, np.zeros(3))
        assert np.abs(p_model - np.array(p)).max() < 1e-9


def test_gravity_is_the_gradient_of_the_lumped_potential(model, kin, cfg):
    g = cfg.masses.gravity_m_per_s2
    for p in POSES_MM:
        q = kin.inverse_pistons(np.array(p))

        def potential(qq):
            z_sliders = (kin.d_from_piston(qq) * kin.d0[:, 2]).sum() * 1e-3
            return model.slider_mass_kg * g * z_sliders + model.platform_mass_kg * g * _platform(kin, qq)[2]

        h = 1e-3  # mm
        grad = np.array([(potential(q + h * e) - potential(q - h * e)) / (2 * h * 1e-3) for e in np.eye(3)])
        _, n, _ = model.terms(q, np.zeros(3))  # at rest N = G
        assert np.abs(n - grad).max() < 1e-5
        assert -18.0 < n.min() and n.max() < -8.0  # |G_i| ~ 9-15 N near the bed, acting upward (PLANT.md 3.2)


def test_mass_matrix_gives_the_kinetic_energy(model, kin):
    rng = np.random.default_rng(3)
    for p in POSES_MM:
        q = kin.inverse_pistons(np.array(p))
        m, _, _ = model.terms(q, np.zeros(3))
        assert np.allclose(m, m.T) and np.linalg.eigvalsh(m).min() > 0
        qd = rng.normal(size=3) * 0.05  # m/s
        h = 1e-6
        pd = (_platform(kin, q + qd * h * 1e3) - _platform(kin, q - qd * h * 1e3)) / (2 * h)
        t_direct = 0.5 * model.slider_mass_kg * qd @ qd + 0.5 * model.platform_mass_kg * pd @ pd
        assert 0.5 * qd @ m @ qd == pytest.approx(t_direct, rel=1e-6)
    # PLANT.md 3.2 magnitudes at the top/middle of the stroke
    m, _, _ = model.terms(kin.inverse_pistons(np.array([0.0, 0.0, -300.0])), np.zeros(3))
    assert 1.9 < m[0, 0] < 2.3


def test_coriolis_term_matches_the_platform_acceleration_of_a_constant_speed_joint_motion(model, kin):
    # q(t) = q0 + q' t has q'' = 0, so tau - G = m_p' J^-T p'' (virtual work), p'' by finite differences
    for p in POSES_MM:
        q0 = kin.inverse_pistons(np.array(p))
        qd_mm_s = np.array([150.0, -80.0, 40.0])
        h = 1e-3
        pdd = (_platform(kin, q0 + qd_mm_s * h) - 2 * _platform(kin, q0) + _platform(kin, q0 - qd_mm_s * h)) / h ** 2
        jac = kin.jacobian(np.array(p))
        expected = model.platform_mass_kg * np.linalg.solve(jac.T, pdd)
        _, n_moving, _ = model.terms(q0, qd_mm_s)
        _, n_rest, _ = model.terms(q0, np.zeros(3))
        assert np.abs((n_moving - n_rest) - expected).max() < 1e-5
        assert np.abs(n_moving - n_rest).max() > 1e-4  # the term is not trivially zero here


def test_joint_force_adds_inertia(model, kin):
    q = kin.inverse_pistons(np.array([0.0, 0.0, -300.0]))
    m, n, _ = model.terms(q, np.zeros(3))
    qdd = np.array([1000.0, -500.0, 200.0])
    assert np.allclose(model.joint_force(q, np.zeros(3), qdd), m @ (qdd * 1e-3) + n)
    with pytest.raises(ValueError, match="no assembly"):
        model.terms(np.array([5.0, 5.0, 5.0]), np.zeros(3))


def test_stribeck_curve_shape():
    fc, ratio, vs, visc = 22.0, 1.45, 0.015, 60.0
    assert stribeck_force(0.0, fc, ratio, vs, visc) == 0.0
    for v in (0.001, 0.01, 0.05, 0.3):
        assert stribeck_force(-v, fc, ratio, vs, visc) == pytest.approx(-stribeck_force(v, fc, ratio, vs, visc))
    # near breakaway just above the tanh width, Coulomb + viscous far above the Stribeck speed
    assert stribeck_force(0.003, fc, ratio, vs, visc) == pytest.approx(
        fc * (1 + 0.45 * math.exp(-0.04)) * math.tanh(4.0) + visc * 0.003, rel=1e-12)
    assert stribeck_force(0.3, fc, ratio, vs, visc) == pytest.approx(fc + visc * 0.3, rel=1e-6)


def test_valve_inversion_reproduces_the_requested_pressure_rate(model):
    pn = model.pneumatics
    k, rt, ps, pa, temp, c, b, area, v0a, v0b, stroke = pn
    p_a, p_b, y, v = 4.2e5, 3.9e5, 0.2, 0.03
    va, vb = v0a + area * y, v0b + area * (stroke - y)
    for rate in (2e5, -3e5, 0.0):
        a, gain = valve_opening_for_rate(pn, y, v, p_a, p_b, rate)
        assert -1.0 <= a <= 1.0
        # forward model of the chamber equations at that opening
        if a >= 0:
            flow = a * (models.iso6358_flow(c, b, ps, p_a, temp, 0.05) / va
                        + models.iso6358_flow(c, b, p_b, pa, temp, 0.05) / vb)
        else:
            flow = a * (models.iso6358_flow(c, b, p_a, pa, temp, 0.05) / va
                        + models.iso6358_flow(c, b, ps, p_b, temp, 0.05) / vb)
        produced = k * rt * flow - k * area * v * (p_a / va + p_b / vb)
        assert produced == pytest.approx(rate, abs=1.0)
    # a demand beyond the valve saturates at full opening
    a, _ = valve_opening_for_rate(pn, y, 0.0, p_a, p_b, 1e9)
    assert a == 1.0
