"""Identification on the simulated rig (a short slice of bench/bench_identify.py: one profile, one seed,
the fast steps), the result file, and the controller and pneud using what was identified."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
import yaml

import pneu.cli.main  # noqa: F401  imported at collection: cmd_warm binds sys.stderr as a default argument, and a
# first import under capsys would leave later tests printing to its closed stream
from pneu import identified
from pneu.errors import ConfigError
from pneu.hal import make_backend
from pneu.identify.rig import HeadlessRig
from pneu.identify.run import SupplyNotConfirmed, identify
from pneu.identify.truth import rows
from pneu.kinematics import DeltaKinematics
from simrig import identify_on_sim


@pytest.fixture(scope="module")
def cfg():
    from pneu import config
    return config.default()


@pytest.fixture(scope="module")
def slice_result(cfg):
    """sensors, valves, breakaway and friction (no end-stop poses) on the mismatched rig, seed 2."""
    data, raws, params, _ = identify_on_sim("mismatched", 2, ["sensors", "valves", "breakaway", "friction"], cfg,
                                            hal_name="sim mismatched 2")
    slice_raws.update(raws)
    return data, params


slice_raws: dict = {}  # the slice's raw step data, for the figures


def test_the_figures_the_fit_and_the_identified_model_overlaid(slice_result, cfg, tmp_path):
    """``--plots``: the friction-velocity curve with its fit and the valve flow map from the slice; the chamber
    fill steps (the chambers step, on the same plant) with the identified model's pressure overlaid: the
    chamber equation forward from the measured pressure with the identified null, overlap, hysteresis,
    exponent and C of the valves step and the chambers step's V0 and dead time. Measured on mismatched
    seeds 2-3 (the CLI's run): its rise over the 55 ms after the dead time within -3..+10 % of the measured
    on the A fills, 6-25 % above it on the B fills (here up to +36 %: the valves step's edge at these
    0.01-0.04 openings and the closed-centre leaks the overlay leaves out). What is asserted is that the
    overlay is the model's and of the measurement's size (0.6-1.6x its rise): a figure that says where the
    identified model and the rig part, not a second acceptance test of the values."""
    from pneu.identify.plots import draw, fill_model_bar
    data, _ = slice_result
    files = draw(data, slice_raws, tmp_path / "slice", cfg)
    assert sorted(p.rsplit("/", 1)[-1] for p in files) == ["friction_velocity.png", "valve_flow_map.png"]
    ch, ch_raws, _, _ = identify_on_sim("mismatched", 2, ["chambers"], cfg, known=data)
    full = {**data, **ch}
    files = draw(full, {"chambers": ch_raws["chambers"]}, tmp_path / "chambers", cfg)
    assert [p.rsplit("/", 1)[-1] for p in files] == ["step_responses.png"]
    from pathlib import Path
    assert all(Path(p).stat().st_size > 20_000 for p in files)  # a drawn figure, not an empty canvas
    for (side, i), r in ch_raws["chambers"].items():
        row = 0 if side == "a" else 1
        k0 = int(r["starts"][-1])
        model = fill_model_bar(full, cfg, r["rec"], k0, i, row, 60)
        meas = r["rec"]["p_bar"][k0:k0 + 61, i, row]
        lag = int(round(full["chambers"]["delay_s"][i] / cfg.control.period_s))
        assert np.isnan(model[:lag]).all() and model[lag] == pytest.approx(meas[lag])  # silent for the dead time
        rise = meas[-5:].mean() - meas[lag]
        ratio = (model[-5:].mean() - model[lag]) / rise
        assert rise > 0.2 and 0.6 <= ratio <= 1.6, (side, i, ratio)
    # a file without the valve values: no model to overlay (the figure falls back to the fill's slope)
    assert fill_model_bar({"chambers": ch["chambers"]}, cfg, r["rec"], k0, i, row, 60) is None


def test_fast_steps_within_issue_tolerances(slice_result):
    data, params = slice_result
    rs = rows(data, params)
    names = {r["name"] for r in rs}
    assert names == {"null_offset", "dead_band", "sonic_conductance", "coulomb", "viscous", "breakaway",
                     "pressure_noise"}
    # the issue's tolerances, except the sonic conductance per valve and direction: it scatters by up to
    # +-16 % (bench/bench_identify.py, mismatched seeds 1-8; docs/identify.md, "Measured"), so 20 % here and
    # the 10 % target open; the one C the controller takes, the mean of the six, within the 10 %
    bad = [r for r in rs if not (r["ok"] or (r["name"] == "sonic_conductance" and abs(r["error"]) <= 0.20))]
    assert not bad, bad
    c_rows = [r for r in rs if r["name"] == "sonic_conductance"]
    c_mean = np.mean([r["identified"] for r in c_rows]) / np.mean([r["truth"] for r in c_rows])
    assert abs(c_mean - 1.0) <= 0.10, c_mean
    assert data["meta"]["rig_time_s"] < 90.0  # these four steps' share of the 3 minutes


def test_identification_on_a_rig_wired_the_other_way(cfg):
    """valves.positive_v_fills_chamber: b (a command above centre fills chamber B): the steps command and
    read back in the identification's own terms, a fraction toward filling A (identify.programs
    command_volts / command_fraction), so the same plant draw reads the same values, and the null offset
    reaches the controller in volts by the wiring. (Before, the steps ignored the wiring: the chambers
    step stopped on its window in the first pose, every fill of A filling B.)"""
    from pneu.identify import programs as P
    wired_b = cfg.with_overrides({"valves": {"positive_v_fills_chamber": "b"}})
    assert P.command_volts(wired_b, 0.2) == pytest.approx(cfg.valves.centre_v - 0.2 * 5.0)
    assert P.command_fraction(wired_b, P.command_volts(wired_b, 0.2)) == pytest.approx(0.2)
    data, _, params, _ = identify_on_sim("mismatched", 2, ["valves"], wired_b)
    rs = [r for r in rows(data, params) if r["name"] in ("null_offset", "dead_band")]
    assert rs and all(r["ok"] for r in rs), rs
    volts_a = identified.null_offset_v(data, cfg)
    assert np.any(volts_a != 0.0)  # a trusted null to compare
    np.testing.assert_allclose(identified.null_offset_v(data, wired_b), -volts_a)


def test_the_result_validates_and_round_trips_with_history(slice_result, cfg, tmp_path):
    data, _ = slice_result
    p1 = identified.save(data, tmp_path)
    assert identified.load(p1) == data
    later = yaml.safe_load(yaml.safe_dump(data))
    later["meta"]["date"] = "2099-01-01T00:00:00Z"
    later["friction"]["coulomb_n"] = [x * 1.3 for x in data["friction"]["coulomb_n"]]
    identified.save(later, tmp_path)
    hist = list((tmp_path / "history").glob("identified-*.yaml"))
    assert len(hist) == 1 and identified.load(hist[0]) == data
    from pneu.identify.report import show
    text = show(tmp_path, cfg)
    assert "Coulomb friction on A rose 30 %" in text and "check lubrication" in text
    # and what the controller takes from it, per group, with the reason
    assert "- chambers: nominal (not measured)" in text and "- valves: identified (per valve: A used" in text


def test_strict_validation_one_line_errors(slice_result, tmp_path):
    data, _ = slice_result
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["valves"]["dead_bnd"] = [0.0, 0.0, 0.0]
    (tmp_path / "identified.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"identified.yaml: valves.dead_bnd: unknown key$"):
        identified.load(tmp_path / "identified.yaml")
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["friction"]["coulomb_n"] = [1.0, "x", 2.0]
    (tmp_path / "identified.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"friction.coulomb_n\[1\]: expected a finite number"):
        identified.load(tmp_path / "identified.yaml")
    del bad["meta"]
    (tmp_path / "identified.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="meta: missing section"):
        identified.load(tmp_path / "identified.yaml")


def test_flow_steps_need_the_supply_confirmed(cfg):
    rig = types.SimpleNamespace(elapsed_s=0.0)
    with pytest.raises(SupplyNotConfirmed, match="--supply-on"):
        identify(rig, cfg, ["valves"], supply_confirmed=False)


def test_controller_uses_the_identified_values(slice_result, cfg):
    """A changed value in the file changes what the controller computes: the dead band and friction
    parameters through the applied config, the null offset as a shift of the whole command."""
    from pneu.control import controller as C
    data, _ = slice_result
    ident = yaml.safe_load(yaml.safe_dump(data))
    # the controller's band is the overlap plus the spool's backlash: what a command leaving the centre
    # must pass before the valve opens; the overlap taken two of its sigmas low (an over-estimated band
    # opens the valve by the excess at every departure from the centre)
    ident["valves"]["dead_band"] = [0.039, 0.011, 0.025]
    ident["valves"]["valve_hysteresis"] = [0.002, 0.0, 0.001]
    ident["valves"]["dead_band_sigma"] = [0.001, 0.001, 0.001]
    ident["valves"]["null_offset"] = [0.01, -0.02, 0.0]
    ident["valves"]["null_offset_sigma"] = [0.001, 0.001, 0.001]
    applied = identified.apply(cfg, ident)
    kin = DeltaKinematics.from_config(cfg)
    ctrl = C.Controller(applied, kin, "best")
    assert ctrl.params[C.P_DEADBAND] == pytest.approx(0.024)  # the config's one number: the mean
    np.testing.assert_allclose(identified.dead_band(ident, applied), [0.039, 0.009, 0.024])
    # a band within two sigmas of zero: the skip takes the backlash alone
    tiny = yaml.safe_load(yaml.safe_dump(ident))
    tiny["valves"]["dead_band"] = [0.0015, 0.011, 0.025]
    tiny["valves"]["dead_band_sigma"] = [0.001, 0.001, 0.001]
    np.testing.assert_allclose(identified.dead_band(tiny, applied), [0.002, 0.009, 0.024])
    fc0 = np.mean(np.array(ident["friction"]["coulomb_n"])
                  - cfg.control.friction_coulomb_per_bar_n * np.array(ident["friction"]["pressure_sum_bar"]))
    assert ctrl.params[C.P_FC] == pytest.approx(fc0)
    assert ctrl.params[C.P_FVISC] == pytest.approx(np.mean(ident["friction"]["viscous_n_s_per_m"]))
    # the same state through a controller without and with the null offsets: outputs differ by exactly them
    from pneu.hal.base import Feedback
    fb = Feedback()
    fb.pistons_mm[:] = 250.0
    fb.pressures_bar[:] = [[3.0, 3.2], [3.1, 3.0], [3.0, 3.0]]
    ref = np.array([250.5, 249.5, 250.0])
    outs = []
    for null in (np.zeros(3), identified.null_offset_v(ident, applied)):
        c = C.Controller(applied, kin, "best")
        c.dead_band[:] = identified.dead_band(ident, applied)
        c.null_offset_v[:] = null
        c.reset(fb)
        outs.append(c.step(fb, ref, np.zeros(3), np.zeros(3), cfg.control.period_s).copy())
    np.testing.assert_allclose(outs[1] - outs[0], [0.05, -0.1, 0.0], atol=1e-12)
    # a valve whose null is known worse than half the issue's 0.01 tolerance: its null is not applied
    ident["valves"]["null_offset_sigma"][1] = 0.006
    np.testing.assert_allclose(identified.null_offset_v(ident, applied), [0.05, 0.0, 0.0])
    # a file of an earlier pneu (no backlash recorded): a band within the hysteresis plus 2 sigma keeps its null at 0
    old = yaml.safe_load(yaml.safe_dump(ident))
    del old["valves"]["valve_hysteresis"], old["valves"]["flow_map_exponent"]
    old["valves"]["null_offset_sigma"][1] = 0.001
    old["valves"]["dead_band"][1] = 0.004
    np.testing.assert_allclose(identified.null_offset_v(old, applied), [0.05, 0.0, 0.0])
    # the per-valve dead band reaches the command: a wider band on one valve moves only that valve's output
    wide = C.Controller(applied, kin, "best")
    wide.dead_band[:] = identified.dead_band(ident, applied)
    wide.dead_band[2] = 0.08
    wide.reset(fb)
    u_wide = wide.step(fb, ref, np.zeros(3), np.zeros(3), cfg.control.period_s).copy()
    narrow = C.Controller(applied, kin, "best")
    narrow.dead_band[:] = identified.dead_band(ident, applied)
    narrow.reset(fb)
    u_narrow = narrow.step(fb, ref, np.zeros(3), np.zeros(3), cfg.control.period_s).copy()
    assert u_wide[0] == u_narrow[0] and u_wide[1] == u_narrow[1]


def test_pneud_loads_the_file_and_applies_it(slice_result, cfg, tmp_path):
    """pneud's loader (Daemon._load_identified) on a state directory with a file, one without, one broken."""
    from pneu.daemon.api import Daemon
    data, _ = slice_result
    ident = yaml.safe_load(yaml.safe_dump(data))
    ident["valves"]["dead_band"] = [0.033, 0.033, 0.033]
    ident["valves"]["dead_band_sigma"] = [0.001, 0.001, 0.001]
    ident["valves"]["valve_hysteresis"] = [0.0, 0.0, 0.0]
    ident["valves"]["null_offset_sigma"] = [0.001, 0.001, 0.001]
    identified.save(ident, tmp_path)
    d = types.SimpleNamespace(cfg=cfg)
    Daemon._load_identified(d, tmp_path)
    assert d.identified["meta"]["date"] == data["meta"]["date"]
    # what status.identified.groups reports: per group used or nominal, and why (no chambers measured here)
    assert d.identified_groups["valves"]["use"] and d.identified_groups["chambers"] == {"use": False, "why": "not measured"}
    assert d.cfg.control.valve_dead_band == pytest.approx(0.031)  # two sigmas low (identified.BAND_SIGMAS)
    np.testing.assert_allclose(d.dead_band, [0.031, 0.031, 0.031])
    np.testing.assert_allclose(d.null_offset_v, np.array(ident["valves"]["null_offset"]) * 5.0)
    empty = types.SimpleNamespace(cfg=cfg)
    Daemon._load_identified(empty, tmp_path / "none")
    assert empty.identified is None and empty.cfg is cfg and not empty.null_offset_v.any()
    (tmp_path / "identified.yaml").write_text("meta: [1]\n")
    with pytest.raises(ConfigError, match="meta: expected a mapping"):
        Daemon._load_identified(types.SimpleNamespace(cfg=cfg), tmp_path)


def test_cli_dry_run_and_bad_arguments(capsys, tmp_path):
    main = pneu.cli.main.main
    assert main(["identify", "--dry-run", "--state-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for step in ("sensors", "valves", "chambers", "breakaway", "friction"):
        assert step in out
    # the closed-loop window is the following-error allowance (auto: 10.56 mm unidentified) + 1 mm
    assert "closed-loop axes within +-11.56 mm of their references" in out
    assert main(["identify", "--only", "valvs", "--dry-run"]) == 2
    assert "--only 'valvs': unknown step" in capsys.readouterr().err
    assert main(["identify", "--show", "--state-dir", str(tmp_path)]) == 2
    assert "no identification yet" in capsys.readouterr().err


def test_the_plausibility_bounds_take_the_identified_rig_quantities(slice_result, cfg):
    """docs/security.md, "Fault checks from physics": the noise, breakaway, null band and least flow the
    fault checks are built from come from the identification when it measured them, through the one
    place pneud applies it (identified.apply), and the envelope's thresholds follow from the noise."""
    from pneu.rt import plausibility as PL
    data, _ = slice_result
    ident = yaml.safe_load(yaml.safe_dump(data))
    ident["sensors"]["pressure_noise_bar"] = [[0.004, 0.006], [0.005, 0.0055], [0.0045, 0.005]]
    ident["breakaway"]["breakaway_n"] = [30.0, 25.0, 35.0]
    ident["valves"].update(dead_band=[0.02, 0.03, 0.01], dead_band_sigma=[0.001, 0.002, 0.001],
                           null_offset=[0.01, -0.015, 0.0], null_offset_sigma=[0.001, 0.001, 0.001],
                           flow_fit_rms=[0.02, 0.03, 0.02])
    applied = identified.apply(cfg, ident)
    s = applied.safety
    assert s.pressure_noise_bar == pytest.approx(0.006)
    assert s.frozen_breakaway_n == pytest.approx([39.0, 32.5, 45.5])
    assert s.valve_null_band == pytest.approx(0.03 + 0.006 + 0.015 + 0.003)   # valve B is the widest
    c = np.concatenate([ident["valves"]["sonic_conductance_pos_m3_per_s_pa"],
                        ident["valves"]["sonic_conductance_neg_m3_per_s_pa"]])
    assert s.valve_flow_gain_lo == pytest.approx(c.min() / applied.valves.sonic_conductance_m3_per_s_pa * 0.91)
    par = PL.Plausibility(applied).par
    assert par[PL._P_PRESSURE_NOISE_BAR] == pytest.approx(0.006)
    assert par[PL._P_FROZEN_BREAKAWAY_A_N:PL._P_FROZEN_BREAKAWAY_A_N + 3] == pytest.approx([39.0, 32.5, 45.5])
    # the following-error allowance (auto) is the held piston's, on the largest identified breakaway x 1.3:
    # 80 N -> 45.5 N takes 34.5 N x 1.52 / (1.766 kg x 10000 s^-2) = 2.97 mm off the unidentified 10.56 mm
    from pneu.rt.safety import SafetyMonitor, following_error_min_mm
    assert following_error_min_mm(cfg) - following_error_min_mm(applied) == pytest.approx(2.97, abs=0.01)
    assert SafetyMonitor(applied).fe_min_mm == pytest.approx(following_error_min_mm(applied))
    # valve 4.73 sqrt(2) sigma_p, supply 7 sqrt(2) sigma_p, common mode 14 sigma_p
    assert par[PL._P_VALVE_RESIDUAL_BAR] == pytest.approx(4.728 * math.sqrt(2) * 0.006, rel=1e-3)
    assert par[PL._P_SUPPLY_RESIDUAL_BAR] == pytest.approx(7.0 * math.sqrt(2) * 0.006)
    assert par[PL._P_SUPPLY_COMMON_BAR] == pytest.approx(14.0 * 0.006)
    # unidentified: the config's defaults
    base = PL.Plausibility(cfg).par
    assert base[PL._P_PRESSURE_NOISE_BAR] == cfg.safety.pressure_noise_bar == 0.0225
    assert base[PL._P_SUPPLY_COMMON_BAR] == pytest.approx(0.315)
    # the stuck sensor's runs from the quietest sensor: identified 0.004 bar less three relative sigmas
    rel = ident["sensors"]["pressure_noise_rel_sigma"]
    assert s.pressure_noise_min_bar == pytest.approx(0.004 * (1.0 - 3.0 * rel))
    assert PL.Plausibility(applied).chance_repeat_ticks == PL.chance_repeat_ticks(s.pressure_noise_min_bar, 10 / 4096, 7.0)
    assert base[PL._P_STUCK_SIBLING_TICKS] == PL.Plausibility(cfg).chance_repeat_ticks == 16  # 0.005 bar: 2 codes


def test_a_value_known_worse_than_its_tolerance_is_not_applied(slice_result, cfg):
    """The trust gate: a value whose 1-sigma exceeds issue 16's tolerance keeps the config's nominal, per
    group (and per valve for the null offset and dead band), and the summary says so in words."""
    data, _ = slice_result
    ident = yaml.safe_load(yaml.safe_dump(data))
    ident["valves"]["dead_band"] = [0.03, 0.03, 0.03]
    ident["valves"]["valve_hysteresis"] = [0.0, 0.0, 0.0]
    ident["valves"]["dead_band_sigma"] = [0.001, 0.012, 0.001]  # B: 40 % of its band
    ident["valves"]["null_offset"] = [0.01, 0.01, 0.01]
    ident["valves"]["null_offset_sigma"] = [0.001, 0.001, 0.008]  # C: above half the 0.01 tolerance
    ident["valves"]["sonic_conductance_rel_sigma"] = [0.02, 0.25, 0.02]
    ident["chambers"] = {"dead_volume_a_cm3": [6.0, 6.0, 6.0], "dead_volume_b_cm3": [9.0, 9.0, 9.0],
                         "dead_volume_a_sigma_cm3": [0.5, 0.5, 0.5], "dead_volume_b_sigma_cm3": [4.0, 4.0, 4.0],
                         "delay_s": [0.004] * 3}
    identified.validate(ident, "test")
    # a valve whose edges are not known well enough keeps both the nominal band and a zero null
    np.testing.assert_allclose(identified.dead_band(ident, cfg), [0.028, cfg.control.valve_dead_band, cfg.control.valve_dead_band])
    np.testing.assert_allclose(identified.null_offset_v(ident, cfg), [0.05, 0.0, 0.0])
    applied = identified.apply(cfg, ident)
    # C: 25 % sigma on B -> the config's; chambers: the B mean's sigma 4/sqrt(3)/9 = 26 % -> the config's
    assert applied.valves.sonic_conductance_m3_per_s_pa == cfg.valves.sonic_conductance_m3_per_s_pa
    assert applied.cylinders.dead_volume_a_cm3 == cfg.cylinders.dead_volume_a_cm3 == 5.0
    assert applied.cylinders.dead_volume_b_cm3 == 5.0
    lines = dict(line.split(": ", 1) for line in identified.summary(ident, cfg))
    assert lines["conductance"].startswith("nominal (relative sigma up to 25.0 %")
    assert lines["chambers"].startswith("nominal (") and "B 26 %" in lines["chambers"]
    assert "B nominal" in lines["valves"] and "C nominal" in lines["valves"] and "A used" in lines["valves"]
    # once the sigmas are small, the same values are applied
    ident["valves"]["sonic_conductance_rel_sigma"] = [0.02] * 3
    ident["chambers"]["dead_volume_b_sigma_cm3"] = [0.5] * 3
    applied = identified.apply(cfg, ident)
    assert applied.cylinders.dead_volume_b_cm3 == 9.0
    c = np.mean(ident["valves"]["sonic_conductance_pos_m3_per_s_pa"] + ident["valves"]["sonic_conductance_neg_m3_per_s_pa"])
    assert applied.valves.sonic_conductance_m3_per_s_pa == pytest.approx(c)
    # a file of an earlier pneu (no recorded uncertainty for C) validates, and its C is not applied
    del ident["valves"]["sonic_conductance_rel_sigma"]
    identified.validate(ident, "test")
    assert identified.apply(cfg, ident).valves.sonic_conductance_m3_per_s_pa == cfg.valves.sonic_conductance_m3_per_s_pa


def test_verification_rejects_values_that_make_the_rig_track_worse(slice_result, cfg):
    """The verification step on the simulated rig (mismatched seed 2): a deliberately wrong identification
    (C at 3x the plant's, dead volumes 6x) with small stated sigmas passes the trust gate; the rig's
    verification path then decides each group by how it tracks: C tracks worse and is not applied (the
    inverted valve model then opens the spool a third of what the demanded rate needs: the pressure loop
    at a third of its bandwidth), and the running controller holds what the verification kept. (C at 40 %
    is not such a value on this plant: it raises the pressure loop's gain 2.5x, which the plant's real
    delay, shorter than the config's unidentified 5 ms bound, allows, and the path tracks better.)"""
    from pneu.identify.verify import verify
    data, params = slice_result
    ident = yaml.safe_load(yaml.safe_dump(data))
    c_true = float(np.mean(params.values["sonic_conductance_m3_per_s_pa"]))
    ident["valves"]["sonic_conductance_pos_m3_per_s_pa"] = [3.0 * c_true] * 3
    ident["valves"]["sonic_conductance_neg_m3_per_s_pa"] = [3.0 * c_true] * 3
    ident["valves"]["sonic_conductance_rel_sigma"] = [0.01] * 3
    ident["chambers"] = {"dead_volume_a_cm3": [30.0] * 3, "dead_volume_b_cm3": [30.0] * 3,
                         "dead_volume_a_sigma_cm3": [0.5] * 3, "dead_volume_b_sigma_cm3": [0.5] * 3,
                         "delay_s": [0.0] * 3}  # no dead time measured: the line-delay range stays the config's
    assert identified.trust(ident, cfg)["conductance"][0] and identified.trust(ident, cfg)["chambers"][0]
    assert identified.line_delay_s(ident, cfg) is None
    kin = DeltaKinematics.from_config(cfg)
    hal = make_backend("sim", cfg, profile="mismatched", seed=2, clock="virtual", start="home")
    rig = HeadlessRig(cfg, kin, hal)
    try:
        section, _ = verify(rig, {k: v for k, v in ident.items() if k != "meta"})
    finally:
        rig.close()
    trials = {tuple(t["groups"]): t for t in section["trials"]}
    base = trials[()]
    assert 0.0 < base["rms_mm"] < 1.0
    assert "conductance" not in section["applied"]
    # C was tried on top of the groups kept before it, and tracked worse than without it
    worse = [(trials[g[:-1]], t) for g, t in trials.items() if g and g[-1] == "conductance"]
    assert len(worse) == 1
    assert all(t["rms_mm"] > ref["rms_mm"] or t["max_mm"] > ref["max_mm"] for ref, t in worse), section["trials"]
    # the 6x dead volumes are judged by the same rule on their own trial (kept only if they tracked better):
    # with the pressure loop at its phase-margin bandwidth they do (measured RMS 0.0765 -> 0.0654 mm: larger
    # volumes raise the inverted valve model's gain), so the figure-eight keeps them; a harmful value is C's
    ref, t = [(trials[g[:-1]], t) for g, t in trials.items() if g and g[-1] == "chambers"][0]
    assert ("chambers" in section["applied"]) == (t["rms_mm"] < ref["rms_mm"] and t["max_mm"] <= ref["max_mm"])
    ident["verification"] = section
    identified.validate(ident, "test")
    applied = identified.apply(cfg, ident)
    assert applied.valves.sonic_conductance_m3_per_s_pa == cfg.valves.sonic_conductance_m3_per_s_pa
    assert "tracked worse with it" in dict(s.split(": ", 1) for s in identified.summary(ident, cfg))["conductance"]
    # the running controller holds what the verification kept (here the nominal C and volumes)
    from pneu.control.controller import Controller
    expect = Controller(applied, kin, "best")
    np.testing.assert_allclose(rig.controller.model.pneumatics, expect.model.pneumatics)


def test_every_verification_lap_carries_the_measured_line_delay(cfg, monkeypatch):
    """The line delay the chambers step measured is in every lap the verification compares, the nominal
    ones included: a group is kept for its own effect, never for the delay's (a trial that alone had the
    delay would be credited with the pressure loop's faster bandwidth)."""
    from pneu.identify import verify as V
    laps = []

    def lap(rig, prg, q0, ident, parts=None):
        applied = identified.apply(cfg, ident)
        laps.append((tuple(ident["verification"]["applied"]), applied.valves.line_delay_max_s))
        return {"rms_mm": 0.1, "max_mm": 0.3}  # no group improves: the nominal values are kept

    monkeypatch.setattr(V, "tracking", lap)
    rig = types.SimpleNamespace(cfg=cfg, kin=DeltaKinematics.from_config(cfg), use_values=lambda v: None)
    ident = {"chambers": {"delay_s": [0.0062, 0.0075, 0.0070], "dead_volume_a_cm3": [5.0] * 3,
                          "dead_volume_b_cm3": [5.0] * 3, "dead_volume_a_sigma_cm3": [0.1] * 3,
                          "dead_volume_b_sigma_cm3": [0.1] * 3}}
    section, _ = V.verify(rig, ident)
    line = identified.line_delay_s(ident, cfg)
    assert line == pytest.approx(0.0075 - 0.001 - 2.2282e-3 - 0.001, abs=1e-7)
    assert [g for g, _ in laps] == [(), (), (), ("chambers",)]  # warm-up, two nominal, the trusted group
    assert all(d == pytest.approx(line + cfg.control.period_s) for _, d in laps)  # not the config's 5 ms
    assert section["applied"] == []


def test_the_stribeck_speed_reaches_the_feed_forward_only_where_a_steady_pass_saw_it(slice_result, cfg):
    """The steady passes at 30-100 mm/s carry no Stribeck term for a v_s of a few mm/s (exp(-(30/2)^2)): the
    fit's v_s there is its grid end, and the feed-forward keeps the config's on such an axis; an axis with a
    steady pass within 1.5 v_s gives its own."""
    data, _ = slice_result
    ident = yaml.safe_load(yaml.safe_dump(data))
    ident["friction"]["stribeck_speed_mm_s"] = [2.0, 2.0, 20.0]
    ident["friction"]["steady_speeds_mm_s"] = [[30.0, 70.0, 100.0], [30.0, 70.0, 100.0], [12.0, 30.0, 70.0]]
    nominal = cfg.control.friction_stribeck_speed_mm_s
    assert identified.stribeck_speed_mm_s(ident, cfg) == pytest.approx((2 * nominal + 20.0) / 3)
    ident["friction"]["steady_speeds_mm_s"][2] = [40.0, 70.0]  # 40 > 1.5 x 20: not seen either
    assert identified.stribeck_speed_mm_s(ident, cfg) == pytest.approx(nominal)
    ident["friction"]["steady_speeds_mm_s"] = [[3.0], [2.5], [12.0]]
    assert identified.stribeck_speed_mm_s(ident, cfg) == pytest.approx(8.0)
    del ident["friction"]["steady_speeds_mm_s"]  # a file of an earlier pneu: not known what the fit saw
    assert identified.stribeck_speed_mm_s(ident, cfg) == pytest.approx(nominal)
    ident.pop("verification", None)
    if identified.trust(ident, cfg)["friction"][0]:
        assert identified.apply(cfg, ident).control.friction_stribeck_speed_mm_s == pytest.approx(nominal)


def test_a_group_is_kept_only_if_no_part_of_the_verification_path_tracks_worse():
    """verify.keeps on numbers: the whole path's RMS must drop by more than the nominal laps' difference,
    and neither the print-speed lap, the stop, the slow line nor the vertical move may end worse than the
    worse of the two nominal laps, in RMS or maximum."""
    from pneu.identify.verify import _pair, _plus, keeps

    def lap(rms, mx, stop_rms, stop_max, slow_rms=0.08):
        return {"rms_mm": rms, "max_mm": mx, "parts": {
            "figure-eight": {"rms_mm": rms, "max_mm": mx}, "stop": {"rms_mm": stop_rms, "max_mm": stop_max},
            "slow": {"rms_mm": slow_rms, "max_mm": 0.2}, "vertical": {"rms_mm": 0.07, "max_mm": 0.2}}}

    ref, rep = _pair(lap(0.076, 0.40, 0.106, 0.137), lap(0.079, 0.36, 0.126, 0.168))
    assert ref["rms_mm"] == 0.079 and rep["rms_mm"] == pytest.approx(0.003)
    assert ref["parts"]["stop"] == {"rms_mm": 0.126, "max_mm": 0.168}
    assert keeps(lap(0.069, 0.29, 0.122, 0.147), ref, rep) == (True, "better")
    # the same lap with its stop held 0.13 mm off: better overall, worse where a print's stops are
    assert keeps(lap(0.069, 0.29, 0.130, 0.147), ref, rep) == (False, "stop: RMS higher")
    assert keeps(lap(0.069, 0.29, 0.120, 0.170), ref, rep) == (False, "stop: maximum higher")
    assert keeps(lap(0.069, 0.29, 0.12, 0.15, slow_rms=0.09), ref, rep) == (False, "slow: RMS higher")
    # within the repeatability: not an improvement
    assert keeps(lap(0.0765, 0.29, 0.10, 0.12), ref, rep)[0] is False
    assert keeps(lap(0.070, 0.41, 0.10, 0.12), ref, rep) == (False, "maximum higher")
    # after a kept group its lap (plus the repeatability) is the reference for the next
    nxt = _plus(lap(0.069, 0.29, 0.122, 0.147), rep)
    assert nxt["rms_mm"] == pytest.approx(0.072) and nxt["parts"]["stop"]["rms_mm"] == pytest.approx(0.142)
    assert keeps(lap(0.0685, 0.29, 0.12, 0.14), nxt, rep)[0] is True
    assert keeps(lap(0.0695, 0.29, 0.12, 0.14), nxt, rep)[0] is False


def test_the_verification_path_has_its_parts_within_the_step_budget(cfg):
    """The path's parts cover it in order, its references stay within the joint speed limit, and seven laps
    (warm-up, two nominal, four groups) fit the step's minute."""
    from pneu.identify.verify import path_program
    kin = DeltaKinematics.from_config(cfg)
    prg, q0, parts = path_program(cfg, kin)
    n = prg.q_ref_mm.shape[0]
    assert list(parts) == ["figure-eight", "stop", "slow", "vertical"]
    cover = np.sum([m.astype(int) for m in parts.values()], axis=0)
    assert (cover == 1).all()
    dt = cfg.control.period_s
    assert 7 * n * dt < 55.0
    speed = np.abs(np.diff(prg.q_ref_mm, axis=0)).max() / dt
    assert speed <= cfg.limits.max_joint_speed_mm_s
    np.testing.assert_allclose(prg.q_ref_mm[0], q0)
    # the stop and the holds are standstill
    stop = prg.q_ref_mm[parts["stop"]]
    assert np.abs(stop - stop[0]).max() < 1e-9
