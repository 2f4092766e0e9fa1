"""Physics acceptance tests of the simulated rig (PLANT.md 1.5, 3.3; issue 4 item 5)."""

import numpy as np
import pytest

from pneu.sim import layout
from conftest import LOSSLESS


def test_energy_conserved_with_valves_closed_and_no_friction(make_sim):
    """Closed valves, no leakage, no friction, adiabatic walls: kinetic + gravity + gas internal energy is
    conserved. Bound: |dE| <= 2e-5 J over 2 s (Heun at 0.1 ms plus the per-tick velocity projection),
    while ~0.1 J moves between the forms."""
    hal = make_sim(start="random", seed=5, overrides=LOSSLESS)
    hal.start()
    hal.x[layout.X_MA] *= 1.3       # out of balance: the pneumatic springs set the mechanism oscillating
    hal.x[layout.X_MB + 1] *= 1.2
    e0 = hal.energy_j()
    drift, kinetic = [], []
    for _ in range(2000):
        hal.write([5.0, 5.0, 5.0], False)
        e = hal.energy_j()
        drift.append(e["total"] - e0["total"])
        kinetic.append(e["kinetic"])
    assert max(kinetic) > 0.05
    assert np.max(np.abs(drift)) <= 2e-5
    assert np.all(np.abs(hal.truth()["end_stop_n"]) == 0.0)  # the test never touched a stop


def test_constraint_residual_below_1e9_m_under_hard_driving(make_sim):
    hal = make_sim(profile="mismatched", seed=11, start="random")
    hal.start()
    worst = 0.0
    t = np.arange(3000) * 1e-3
    for k in range(3000):
        u = 5.0 + 3.0 * np.sin(2 * np.pi * np.array([1.3, 2.1, 0.7]) * t[k] + np.array([0.0, 1.0, 2.0]))
        hal.write(u, False)
        worst = max(worst, hal.truth()["constraint_residual_m"])
    assert worst <= 1e-9
    assert np.ptp(hal.truth()["pistons_mm"]) > 1.0  # it really moved


def _balance_pressure_difference_pa(hal, kin):
    """Independent statics from the rod forces: platform sum_i T_i s_hat_i = -W_p z (T = rod tension),
    slider i along its guide A dp_i + T_i s_hat_i.u_i - W_s u_i.z = 0 (rod mass split half to each end)."""
    sc, ax = hal.params.scalars, hal.params.axis
    truth = hal.truth()
    p_mm = truth["platform_mm"]
    d_mm = kin.d_from_piston(truth["pistons_mm"])
    rods = kin.rod_vectors(p_mm, d_mm)       # s_i = B_i - C_i (mm)
    rods = np.asarray(rods).reshape(3, 3)
    s_hat = rods / np.linalg.norm(rods, axis=1, keepdims=True)
    g = sc[layout.SC_G]
    w_p = (sc[layout.SC_MP] + 1.5 * sc[layout.SC_MR]) * g
    w_s = (ax[layout.AX_MS] + 0.5 * sc[layout.SC_MR]) * g
    tension = np.linalg.solve(s_hat.T, np.array([0.0, 0.0, -w_p]))
    u = kin.d0
    return (w_s * u[:, 2] - tension * np.einsum("ij,ij->i", s_hat, u)) / sc[layout.SC_AREA]


def _set_pressures(hal, p_a, p_b):
    sc, ax, x = hal.params.scalars, hal.params.axis, hal.x
    y = x[layout.X_Q:layout.X_Q + 3] - sc[layout.SC_ORIGIN]
    v_a = ax[layout.AX_V0A] + sc[layout.SC_AREA] * y
    v_b = ax[layout.AX_V0B] + sc[layout.SC_AREA] * (sc[layout.SC_STROKE] - y)
    x[layout.X_MA:layout.X_MA + 3] = p_a * v_a / (sc[layout.SC_R] * x[layout.X_TA:layout.X_TA + 3])
    x[layout.X_MB:layout.X_MB + 3] = p_b * v_b / (sc[layout.SC_R] * x[layout.X_TB:layout.X_TB + 3])


def test_static_equilibrium_against_gravity(make_sim, kin):
    hal = make_sim(profile="mismatched", seed=2, start="random", overrides=LOSSLESS)
    hal.start()
    dp = _balance_pressure_difference_pa(hal, kin)
    np.testing.assert_allclose(hal.static_pressure_difference_pa(), dp, rtol=1e-9)
    assert np.all(np.abs(dp) > 1e4)   # gravity needs a real pressure difference (~0.2-0.3 bar)
    _set_pressures(hal, 4.0e5 + dp / 2, 4.0e5 - dp / 2)
    p0 = hal.truth()["platform_mm"]
    hal.advance(1000)
    assert np.max(np.abs(hal.truth()["platform_mm"] - p0)) < 1e-3   # held to 1 um for 1 s
    # contrast: equal pressures let it sag by millimetres
    hal2 = make_sim(profile="mismatched", seed=2, start="random", overrides=LOSSLESS)
    hal2.start()
    _set_pressures(hal2, np.full(3, 4.0e5), np.full(3, 4.0e5))
    hal2.advance(200)
    assert np.max(np.abs(hal2.truth()["platform_mm"] - p0)) > 1.0


def test_full_valve_step_speed_and_pressure_rise_in_physical_range(make_sim):
    """PLANT.md 1.5: speed ~0.5-2 m/s at full opening; pressure time constants of ms to tens of ms."""
    hal = make_sim(start="home")
    hal.start()
    speeds = []
    for _ in range(800):
        hal.write([10.0, 10.0, 10.0], False)
        tr = hal.truth()
        speeds.append(tr["piston_speed_mm_s"].copy())
    speeds = np.array(speeds)
    assert 500.0 <= speeds[:, 0].max() <= 2000.0
    tr = hal.truth()
    assert np.all(tr["pistons_mm"] > 499.0)                          # at the lower stop
    p = tr["chamber_pa"]
    assert np.all(p[:, 0] > 6.5e5) and np.all(p[:, 1] < 1.3e5)       # A at supply, B at ambient
    # reverse the valve: B (dead volume only) fills in a few ms; A (full stroke volume) exhausts choked
    trace, temps, spool = [], [], []
    for _ in range(40):
        hal.write([0.0, 0.0, 0.0], False)
        tr = hal.truth()
        trace.append(tr["chamber_pa"][0].copy())
        temps.append(tr["chamber_temperature_k"][0].copy())
        spool.append(tr["spool"][0])
    trace, temps = np.array(trace), np.array(temps)
    pb0 = trace[0, 1]
    rise_ms = np.argmax(trace[:, 1] > pb0 + 0.63 * (hal.truth()["supply_pa"] - pb0))
    assert 2 <= rise_ms <= 15            # ms, including ~3 ms of spool travel from +1 to -1 (100 Hz)
    # with the spool fully open (ticks 6..8) the slopes match the orifice + energy balance by hand:
    # filling  dp_B/dt = kappa R T_s mdot / V_B,  discharging  dp_A/dt = -kappa R T_A mdot / V_A,
    # mdot from ISO 6358 (1.1): B subsonic at r = p_B/p_s, A choked (r = 1/7 < b)
    sc, ax = hal.params.scalars, hal.params.axis
    k, rgas, c, b = sc[layout.SC_KAPPA], sc[layout.SC_R], ax[layout.AX_CMAX, 0], ax[layout.AX_B, 0]
    y = hal.truth()["pistons_mm"][0] * 1e-3
    v_a = ax[layout.AX_V0A, 0] + sc[layout.SC_AREA] * y
    v_b = ax[layout.AX_V0B, 0] + sc[layout.SC_AREA] * max(0.0, sc[layout.SC_STROKE] - y)
    assert min(spool[5:9]) == -1.0
    p_s = hal.truth()["supply_pa"]
    r = trace[6, 1] / p_s
    mdot_in = c * (1 + ax[layout.AX_LEAK, 0]) * 1.185 * p_s * np.sqrt(293.15 / sc[layout.SC_TSUP]) * np.sqrt(1 - ((r - b) / (1 - b)) ** 2)
    slope_b = (trace[7, 1] - trace[5, 1]) / 2e-3
    assert abs(slope_b / (k * rgas * sc[layout.SC_TSUP] * mdot_in / v_b) - 1.0) < 0.1
    mdot_out = c * (1 + ax[layout.AX_LEAK, 0]) * 1.185 * trace[6, 0] * np.sqrt(293.15 / temps[6, 0])
    slope_a = (trace[8, 0] - trace[4, 0]) / 4e-3
    assert abs(slope_a / (-k * rgas * temps[6, 0] * mdot_out / v_a) - 1.0) < 0.1


def test_end_stops_hold_at_full_speed(make_sim):
    hal = make_sim(start="home")
    hal.start()
    y_max, y_min = 0.0, 1e9
    for _ in range(600):
        hal.write([10.0, 10.0, 10.0], False)
        y = hal.truth()["pistons_mm"]
        y_max = max(y_max, y.max())
    assert 500.0 < y_max <= 503.0                       # penetration of a few mm at most, no tunnelling
    assert abs(hal.truth()["pistons_mm"][0] - 500.0) < 1.0
    assert abs(hal.truth()["end_stop_n"][0]) > 100.0    # the stop carries the pneumatic force
    # upper stop: one axis driven up at full opening while the others hold
    hal2 = make_sim(start="home")
    hal2.start()
    for _ in range(800):
        hal2.write([0.0, 5.0, 5.0], False)
        y_min = min(y_min, hal2.truth()["pistons_mm"][0])
    assert -3.0 <= y_min < 0.0
    assert abs(hal2.truth()["pistons_mm"][0]) < 1.0


def _drive_and_record(hal, ticks):
    area = hal.params.scalars[layout.SC_AREA]
    ys, vs, taus = [], [], []
    for k in range(ticks):
        u = 5.0 + 1.5 * np.sin(2 * np.pi * np.array([1.0, 1.7, 2.3]) * k * 1e-3)
        hal.write(u, False)
        tr = hal.truth()
        ys.append(tr["pistons_mm"])
        vs.append(tr["piston_speed_mm_s"])
        taus.append(area * (tr["chamber_pa"][:, 0] - tr["chamber_pa"][:, 1]))
    return np.array(ys), np.array(vs), np.array(taus)


@pytest.mark.parametrize("rod_kg", [0.0, 0.15])
def test_lumped_controller_model_matches_plant_up_to_rod_inertia(cfg, rod_kg):
    """PLANT.md 3.3 acceptance 3: with matched parameters and no friction, the controller's lumped model
    (pneu.control.models, J^-1 based) reproduces the joint forces of this multibody plant (no J^-1). With
    massless rods the two models are the same mechanics: agreement to the finite-difference error of the
    acceleration. With rods the gap is the exact-vs-lumped rod inertia, of order m_r |q''|."""
    models = pytest.importorskip("pneu.control.models")
    from pneu.kinematics import DeltaKinematics
    from pneu.sim.backend import SimHal
    rig = cfg.with_overrides({"masses": {"rod_pair_mass_kg": rod_kg}})
    model = models.ManipulatorModel(rig, DeltaKinematics.from_config(rig))
    hal = SimHal(rig, start="home", overrides=LOSSLESS)
    hal.start()
    ys, vs, taus = _drive_and_record(hal, 600)
    acc = (vs[2:] - vs[:-2]) / 2e-3                      # central difference, mm/s^2
    gap = np.array([model.joint_force(ys[k], vs[k], acc[k - 1]) - taus[k] for k in range(1, len(ys) - 1)])
    assert np.abs(taus).max() > 20.0 and np.abs(acc).max() > 5000.0   # a real dynamic test, not statics
    if rod_kg == 0.0:
        assert np.abs(gap).max() < 0.02                  # N, out of ~30 N
    else:
        assert 0.1 < np.abs(gap).max() <= rod_kg * np.abs(acc).max() * 1e-3


def test_chamber_gas_relaxes_to_wall_temperature_with_the_thermal_time_constant(make_sim):
    """PLANT.md 1.4 (thermal chamber): gas 30 K above the wall cools as m cv dT/dt = h A_w (T_w - T), so
    T - T_w decays with tau = m cv / (h A_w) while the pressure follows p = m R T / V."""
    hal = make_sim(start="home", overrides=dict(leak_fraction=0.0, seal_leak_m3_per_s_pa=0.0, dead_band=0.05,
                                                null_offset=0.0))
    hal.start()
    sc, ax, x = hal.params.scalars, hal.params.axis, hal.x
    t_w = sc[layout.SC_TWALL]
    x[layout.X_TA] = x[layout.X_TB] = t_w + 30.0                  # axis A's gas, both chambers; the friction holds it
    y = x[layout.X_Q] - sc[layout.SC_ORIGIN]
    v_a = ax[layout.AX_V0A, 0] + sc[layout.SC_AREA] * y
    a_wall = 2 * sc[layout.SC_AREA] + np.pi * sc[layout.SC_BORE] * v_a / sc[layout.SC_AREA]
    cv = sc[layout.SC_R] / (sc[layout.SC_KAPPA] - 1)
    tau = x[layout.X_MA] * cv / (sc[layout.SC_HWALL] * a_wall)
    assert 0.3 < tau < 3.0                              # ~1 s, as PLANT.md's estimate
    n = int(round(tau / 1e-3))
    hal.advance(n)
    excess = hal.truth()["chamber_temperature_k"][0, 0] - t_w
    assert excess == pytest.approx(30.0 * np.exp(-1.0), rel=0.05)
    p = hal.truth()["chamber_pa"][0, 0]
    v_now = ax[layout.AX_V0A, 0] + sc[layout.SC_AREA] * (x[layout.X_Q] - sc[layout.SC_ORIGIN])
    assert p == pytest.approx(x[layout.X_MA] * sc[layout.SC_R] * (t_w + excess) / v_now, rel=1e-12)
