"""Headless runs (the daemon's loop, pneu.rt.headless) on the simulated rig in virtual time: tracking
bound, safety, pneuctl sim. A non-finite controller output: tests/daemon/test_headless.py."""

import json

import numpy as np
import pytest

from pneu.cli.main import main
from pneu.rt.headless import run_virtual
from pneu.control.report import build_report
from pneu.job import Job, Layer, Segment

sim = pytest.importorskip("pneu.sim.backend")


def _short_job(z=-300.0):
    """A 2-second job: a 40 mm print line, a quarter circle of 30 mm radius, a travel back."""
    line = np.array([[-20.0, 0.0, z], [20.0, 0.0, z]])
    t = np.linspace(0.0, np.pi / 2, 48)
    arc = np.stack([20.0 + 30.0 * np.sin(t), 30.0 - 30.0 * np.cos(t), np.full_like(t, z)], axis=1)
    arc[0] = line[-1]
    back = np.array([arc[-1], [-20.0, 0.0, z]])
    return Job("short", [Layer(z, [Segment("print", line), Segment("print", arc), Segment("travel", back)])])


@pytest.fixture(scope="module")
def runs(cfg, kin):
    out = {}
    for scheme in ("best", "thesis"):
        hal = sim.SimHal(cfg, profile="nominal", seed=3, clock="virtual", start="home")
        result = run_virtual(_short_job(), hal, cfg, kin, scheme=scheme, following_error=False)
        out[scheme] = (result, build_report(result, cfg, kin, "short", "nominal", 3), hal)
    hal = sim.SimHal(cfg, profile="mismatched", seed=3, clock="virtual", start="home")
    result = run_virtual(_short_job(), hal, cfg, kin, scheme="best", following_error=False)
    out["best_mismatched"] = (result, build_report(result, cfg, kin, "short", "mismatched", 3), hal)
    return out


def test_best_scheme_tracks_a_short_job_within_the_bound(runs):
    result, report, _ = runs["best"]
    assert report["completed"] and not report["faults"]
    assert result.ticks == result.traj.n
    # issue 5's nominal target: max <= 0.5 mm, RMS <= 0.2 mm (measured on this job, seed 3: 0.41 / 0.13 mm;
    # seeds 1-4: 0.39-0.43 / 0.13-0.14; the thesis scheme ~6 / ~4 mm); the warm-up in front is not evaluated
    assert report["end_effector_error"]["max_mm"] < 0.5
    assert report["end_effector_error"]["rms_mm"] < 0.2
    assert report["true_platform_error"]["max_mm"] < 0.5
    for axis in "ABC":
        assert report["axis_error"][axis]["max_mm"] < 0.4
    assert report["saturation"]["any_axis_s"] < 0.05


def test_best_scheme_tracks_within_the_bound_on_a_mismatched_plant(runs):
    # issue 5's mismatched target: max <= 1.0 mm (friction +-30 %, sensor offsets, valve null offsets drawn
    # from seed 3); measured 0.49 / 0.17 mm (seeds 1-4: 0.27-0.73 mm max, RMS <= 0.19 mm)
    result, report, _ = runs["best_mismatched"]
    assert report["completed"] and not report["faults"]
    assert report["end_effector_error"]["max_mm"] < 1.0
    assert report["end_effector_error"]["rms_mm"] < 0.25
    assert report["true_platform_error"]["max_mm"] < 1.0


def test_best_scheme_beats_the_thesis_scheme(runs):
    best, thesis = runs["best"][1], runs["thesis"][1]
    assert best["end_effector_error"]["rms_mm"] < 0.1 * thesis["end_effector_error"]["rms_mm"]
    assert best["end_effector_error"]["max_mm"] < thesis["end_effector_error"]["max_mm"]


def test_report_numbers_are_consistent(runs, cfg):
    result, report, _ = runs["best"]
    traj = result.traj
    job = traj.layer >= 0
    assert report["duration_s"] == pytest.approx((job.sum() - 1) * cfg.control.period_s)
    assert report["path_length_mm"] == pytest.approx(40.0 + 2 * np.pi * 30 / 4 + np.hypot(70.0, 30.0), rel=0.01)
    assert report["average_path_speed_mm_s"] == pytest.approx(report["path_length_mm"] / report["duration_s"])
    tel = result.telemetry
    assert np.array_equal(tel["extrude"], traj.extrude[:result.ticks])
    assert np.allclose(tel["q_ref_mm"], traj.q_mm[:result.ticks])


def test_supply_loss_stops_with_valves_centred_and_extruder_off(cfg, kin):
    # the loop's plausibility check names it within a few ticks, long before the following error would
    # (0.425 s); FERROR trips themselves: tests/rt/test_headless.py
    hal = sim.SimHal(cfg, profile="nominal", seed=3, clock="virtual", start="home")
    hal.inject("supply_lost", at_s=0.3)
    result = run_virtual(_short_job(), hal, cfg, kin, scheme="best")
    assert result.faults and result.faults[0]["kind"] == "supply_lost"
    assert 0.3 < result.faults[0]["t_s"] < 0.35
    assert result.ticks < result.traj.n
    truth = hal.truth()
    assert np.array_equal(truth["valve_codes"], np.full(3, hal.cal.centre_code))
    assert truth["extruder_on"] is False


def test_pneuctl_sim_writes_report_and_plots(tmp_path, cfg):
    job_path = tmp_path / "short.json"
    from pneu import job as jobmod
    jobmod.save(_short_job(), job_path)
    report_path = tmp_path / "out" / "report.json"
    rc = main(["sim", str(job_path), "--report", str(report_path), "--plots", str(tmp_path / "plots"),
               "--seed", "3"])
    assert rc == 0
    report = json.loads(report_path.read_text())
    for key in ("duration_s", "path_length_mm", "average_path_speed_mm_s", "axis_error", "end_effector_error",
                "true_platform_error", "saturation", "faults"):
        assert key in report
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["axis_A.png", "axis_B.png", "axis_C.png",
                                                                       "end_effector.png"]


def test_pneuctl_sim_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["sim", "sample:nonesuch", "--report", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown sample 'nonesuch'" in err[0]
    assert main(["sim", str(tmp_path / "missing.json"), "--report", str(tmp_path / "r.json")]) == 2
    assert main(["sim", "sample:circle", "--report", str(tmp_path / "r.json"), "--speed", "0"]) == 2
