"""Physics tests of the second plant family (profiles "stiction", "stiction-mismatched"; pneu.sim.stiction).

Stick-slip: with all three sliders held, the rods' forces follow from the platform's statics alone, so an
extra pneumatic force dF_i = A d(p_A - p_B)_i on slider i is exactly what its friction has to hold. Below
the breakaway level of its direction the piston must stay within the encoder's resolution (1 um); above it
must slide the way the force pushes. Valves centred inside a 5 % dead band, no leak: the chambers are
closed, so nothing but the friction decides.
"""

import math

import numpy as np
import pytest

from pneu.sim import layout
from pneu.sim import params as P
from pneu.sim.stiction import nozzle, orifice_constants

# closed chambers: no flow through the centred spool, no edge leak, adiabatic walls
CLOSED = dict(edge_leak=0.0, dead_band=0.05, null_offset=0.0, wall_heat_w_m2k=0.0, valve_hysteresis=0.0)
FC_POS, FC_NEG, K_BRK = 30.0, 12.0, 1.5   # per direction on purpose: breakaway 45 N toward +y, 18 N toward -y


def _stiction_sim(make_sim, **extra):
    hal = make_sim(profile="stiction", seed=1, start="home",
                   overrides=dict(CLOSED, coulomb_pos_n=FC_POS, coulomb_neg_n=FC_NEG, breakaway_ratio_stick=K_BRK,
                                  **extra))
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    return hal


def _push(hal, extra_force_n):
    """Set the chamber masses so that p_A - p_B balances gravity (frictionless statics) plus extra_force_n / A."""
    sc, ax, x = hal.params.scalars, hal.params.axis, hal.x
    dp = hal.static_pressure_difference_pa() + np.asarray(extra_force_n) / sc[layout.SC_AREA]
    y = x[layout.X_Q:layout.X_Q + 3] - sc[layout.SC_ORIGIN]
    v_a = ax[layout.AX_V0A] + sc[layout.SC_AREA] * y
    v_b = ax[layout.AX_V0B] + sc[layout.SC_AREA] * (sc[layout.SC_STROKE] - y)
    p_a, p_b = 4.5e5 + 0.5 * dp, 4.5e5 - 0.5 * dp
    x[layout.X_MA:layout.X_MA + 3] = p_a * v_a / (sc[layout.SC_R] * x[layout.X_TA:layout.X_TA + 3])
    x[layout.X_MB:layout.X_MB + 3] = p_b * v_b / (sc[layout.SC_R] * x[layout.X_TB:layout.X_TB + 3])


def _run(hal, ticks):
    y0 = hal.truth()["pistons_mm"].copy()
    c0 = hal.read().counts.copy()
    worst_y, worst_c = np.zeros(3), np.zeros(3, dtype=np.int64)
    for _ in range(ticks):
        hal.write([5.0, 5.0, 5.0], False)
        fb = hal.read()
        worst_y = np.maximum(worst_y, np.abs(hal.truth()["pistons_mm"] - y0))
        worst_c = np.maximum(worst_c, np.abs(fb.counts - c0))
    return worst_y, worst_c, hal.truth()["pistons_mm"] - y0


def test_stuck_pistons_hold_within_the_encoder_resolution_below_breakaway(make_sim):
    """90 % of breakaway toward +y on A, toward -y on B (the weaker direction), 50 % on C: for 0.5 s none of
    the three moves 1 um (true position) or more than 1 count (a position right at a count boundary)."""
    hal = _stiction_sim(make_sim)
    hal.advance(20)                       # settle into stick at rest
    _push(hal, [0.9 * K_BRK * FC_POS, -0.9 * K_BRK * FC_NEG, 0.5 * K_BRK * FC_POS])
    worst_y, worst_c, _ = _run(hal, 500)
    assert np.all(worst_y < 1e-3), worst_y
    assert np.all(worst_c <= 1), worst_c
    tr = hal.truth()
    assert np.all(tr["stuck"])
    # the friction really carries the extra force (friction opposes +v: positive = pushing toward -y)
    np.testing.assert_allclose(-tr["friction_n"], [-0.9 * K_BRK * FC_POS, 0.9 * K_BRK * FC_NEG,
                                                   -0.5 * K_BRK * FC_POS], rtol=0.02, atol=0.05)


def test_pistons_break_away_above_breakaway_in_the_direction_pushed_and_stop_again(make_sim):
    """1.2x the breakaway toward -y on A (21.6 N > 18 N) slides A up; the same 21.6 N toward +y on B is below
    its 45 N breakaway and B holds. The closed chambers act as a spring, so A comes to rest again (stuck)."""
    hal = _stiction_sim(make_sim)
    hal.advance(20)
    force = 1.2 * K_BRK * FC_NEG
    _push(hal, [-force, force, 0.0])
    worst_y, _, moved = _run(hal, 800)
    assert moved[0] < -0.1, moved                # slid toward -y by more than 0.1 mm
    assert worst_y[1] < 1e-3 and worst_y[2] < 1e-3, worst_y
    tr = hal.truth()
    assert tr["stuck"][0] and abs(tr["piston_speed_mm_s"][0]) < 1e-3  # stopped and held again


def test_orifice_flow_matches_the_nozzle_formula_by_hand(cfg):
    """PLANT.md 1.2 with its printed constants (C1 = 0.04042, C2 = 0.15617, Pcr = 0.528) for Cd Av = 1.97 mm^2,
    p_up = 7.013 bar abs, T = 293 K: choked 3.26 g/s; at r = 0.8 (5.61 bar downstream) C2 r^(1/k)
    sqrt(1 - r^((k-1)/k)) = 0.15617 * 0.8528 * 0.2484 -> 2.67 g/s. Tolerance 0.1 % (the printed constants
    have 4-5 digits)."""
    c1, c2, pcr, lam = orifice_constants(1.4, 287.0, 0.995)
    assert c1 == pytest.approx(0.04042, rel=2e-4) and c2 == pytest.approx(0.15617, rel=2e-4)
    assert pcr == pytest.approx(0.5283, rel=2e-4)
    cda, p_up, st = 1.97e-6, 7.013e5, math.sqrt(293.0)
    args = (c1, c2, pcr, 0.995, lam, 1 / 1.4)
    choked_hand = 1.97e-6 * 0.04042 * 7.013e5 / 17.1172
    assert nozzle(cda, p_up, 2.0e5, st, *args) == pytest.approx(choked_hand, rel=1e-3)
    assert choked_hand == pytest.approx(3.26e-3, rel=2e-3)   # PLANT.md 1.3: ~3.3 g/s choked
    sub_hand = 1.97e-6 * 7.013e5 / 17.1172 * 0.15617 * 0.8 ** (1 / 1.4) * math.sqrt(1 - 0.8 ** (0.4 / 1.4))
    assert nozzle(cda, p_up, 0.8 * p_up, st, *args) == pytest.approx(sub_hand, rel=1e-3)
    assert sub_hand == pytest.approx(2.67e-3, rel=2e-3)
    # continuous at the choke and at the laminar transition, zero at zero drop
    for r in (pcr, 0.995):
        assert nozzle(cda, p_up, r * (1 - 1e-9) * p_up, st, *args) == pytest.approx(
            nozzle(cda, p_up, r * (1 + 1e-9) * p_up, st, *args), rel=1e-5)
    assert nozzle(cda, p_up, p_up, st, *args) == 0.0


def test_plant_fills_a_chamber_at_the_choked_orifice_flow(make_sim):
    """Spool held fully open toward A (a fault's forced spool) with chamber A at 2 bar abs: over one 1 ms tick
    the air mass of A grows by gain_PA Cd Av C1 p_s / sqrt(T_s) (choked: 2/7 < 0.528), the supply node's
    droop averaged over the tick. Tolerance 1 % (the supply node and chamber pressure move within the tick)."""
    hal = _stiction_sim(make_sim)
    hal.advance(5)
    sc, ax, x = hal.params.scalars, hal.params.axis, hal.x
    y = x[layout.X_Q] - sc[layout.SC_ORIGIN]
    v_a = ax[layout.AX_V0A, 0] + sc[layout.SC_AREA] * y
    x[layout.X_MA] = 2.0e5 * v_a / (sc[layout.SC_R] * x[layout.X_TA])
    x[layout.X_S] = 1.0
    hal._forced_s[0] = 1.0
    m0, ps0 = x[layout.X_MA], x[layout.X_PS]
    hal.advance(1)
    ps = 0.5 * (ps0 + x[layout.X_PS])
    c1 = sc[layout.SC_OR_C1]
    hand = ax[layout.AX_OR_PA, 0] * ax[layout.AX_OR_CDA, 0] * c1 * ps / math.sqrt(sc[layout.SC_TSUP]) * 1e-3
    assert (x[layout.X_MA] - m0) == pytest.approx(hand, rel=0.01)


def test_energy_conserved_with_closed_valves_and_no_friction(make_sim):
    """As the first family's test: closed chambers, no leak, no friction, adiabatic walls; the pneumatic
    springs swing the mechanism; kinetic + gravity + gas internal energy drifts < 2e-5 J over 2 s, and the
    air masses do not change at all (no edge is open, no leak)."""
    hal = make_sim(profile="stiction", seed=5, start="random", overrides=dict(CLOSED, friction_on=0.0))
    hal.start()
    hal.x[layout.X_MA] *= 1.3
    hal.x[layout.X_MB + 1] *= 1.2
    masses0 = np.r_[hal.x[layout.X_MA:layout.X_MA + 3], hal.x[layout.X_MB:layout.X_MB + 3]].copy()
    e0 = hal.energy_j()["total"]
    drift, kinetic = [], []
    for _ in range(2000):
        hal.write([5.0, 5.0, 5.0], False)
        e = hal.energy_j()
        drift.append(e["total"] - e0)
        kinetic.append(e["kinetic"])
    assert max(kinetic) > 0.05
    assert np.max(np.abs(drift)) <= 2e-5
    np.testing.assert_array_equal(np.r_[hal.x[layout.X_MA:layout.X_MA + 3], hal.x[layout.X_MB:layout.X_MB + 3]], masses0)


def test_friction_only_dissipates_and_brings_the_mechanism_to_rest(make_sim):
    """Same closed system with stick-slip friction on: the total energy never rises (beyond the 2e-5 J
    integration tolerance), and within 2 s every piston is stuck and at rest."""
    hal = make_sim(profile="stiction", seed=5, start="random", overrides=dict(CLOSED))
    hal.start()
    hal.x[layout.X_MA] *= 1.3
    hal.x[layout.X_MB + 1] *= 1.2
    e_prev = hal.energy_j()["total"]
    rises = []
    for _ in range(2000):
        hal.write([5.0, 5.0, 5.0], False)
        e = hal.energy_j()["total"]
        rises.append(e - e_prev)
        e_prev = e
    assert max(rises) <= 2e-5
    tr = hal.truth()
    assert np.all(tr["stuck"]) and np.all(np.abs(tr["piston_speed_mm_s"]) < 1e-3)
    assert tr["constraint_residual_m"] <= 1e-9


def test_profile_draws_stay_in_their_ranges_and_keep_the_first_family_draws(cfg):
    """stiction-mismatched: every drawn value inside its stated range, per axis and direction, different per
    seed; the first family's other parameters are the mismatched profile's draws for the same seed; noise up
    to 3x the nominal 0.0075 bar, line delay 0-5 ms. The first family's profiles leave the family slots 0."""
    for seed in (1, 2, 3):
        p = P.SimParams(cfg, "stiction-mismatched", seed)
        m = P.SimParams(cfg, "mismatched", seed)
        for spec in P.STICTION_SPECS:
            v = np.asarray(p.values[spec.name])
            nominal = spec.nominal(cfg) if callable(spec.nominal) else spec.nominal
            lo, hi = (nominal * (1 + spec.lo), nominal * (1 + spec.hi)) if spec.rel else (spec.lo, spec.hi)
            assert np.all((v >= lo) & (v <= hi)), spec.name
        assert not np.allclose(p.values["coulomb_pos_n"], p.values["coulomb_neg_n"])
        assert 0.005 <= p.pressure_noise_bar <= 0.0225 and 0.0 <= p.line_delay_s <= 0.005
        for name in ("slider_mass_kg", "dead_band", "null_offset", "pressure_offset_bar", "dead_volume_a_m3"):
            np.testing.assert_array_equal(p.values[name], m.values[name])
        assert p.scalars[layout.SC_FAMILY] == 1.0 and m.scalars[layout.SC_FAMILY] == 0.0
        assert np.all(m.axis[layout.AX_KF_POS:] == 0.0)
    a, b = (P.SimParams(cfg, "stiction-mismatched", s).values["coulomb_pos_n"] for s in (1, 2))
    assert not np.allclose(a, b)
    nominal = P.SimParams(cfg, "stiction", 7)
    assert nominal.values["coulomb_pos_n"].tolist() == [18.0] * 3 and nominal.line_delay_s == 0.0
