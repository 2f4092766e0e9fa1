"""Headless runs through the daemon's loop (pneu.rt.headless) against a bare read -> controller -> write
loop on the same simulated rig: the loop's machinery (path ring, mailbox, fractional index at rate 1, extruder
rule, safety checks) must not change the control result. Then streaming, faults and the FERROR switch."""

from __future__ import annotations

import numpy as np
import pytest

from pneu.control.controller import Controller
from pneu.control.report import build_report
from pneu.control.trajectory import build
from pneu.rt.headless import bring_up, run_headless
from pneu.job import Job, Layer, Segment
from pneu.planning import samples

sim = pytest.importorskip("pneu.sim.backend")

# measured when this test was written (circle nominal seed 3, square mismatched seed 2): the end-effector
# error of the two loops agreed exactly tick for tick (difference 0.0 mm; the encoders' 1 um quantisation
# absorbs the ~1e-10 V differences from the controller's dt, period vs timestamp difference)
EE_DIFF_BOUND_MM = 0.02


def _square_job(z=-300.0):
    """A cuboid-like job: two layers of a 30 mm square outline, travel in between."""
    sq = np.array([[-15.0, -15.0], [15.0, -15.0], [15.0, 15.0], [-15.0, 15.0], [-15.0, -15.0]])
    layers = []
    for i, h in enumerate((0.0, 0.4)):
        zz = z + h
        pts = np.column_stack([sq, np.full(len(sq), zz)])
        segs = [Segment("print", pts)]
        if i == 0:
            segs.append(Segment("travel", np.array([pts[-1], [-15.0, -15.0, zz + 0.4]])))
        layers.append(Layer(zz, segs))
    return Job("square", layers)


def _bare_loop(job, hal, cfg, kin, scheme="best"):
    """Reference: sample k of the trajectory at tick k, read -> Controller.step -> write, nothing else."""
    bring_up(hal)
    fb = hal.read()
    traj = build(job, cfg, kin, start_q_mm=fb.pistons_mm.copy())
    ctl = Controller(cfg, kin, scheme)
    ctl.reset(hal.read())
    q = np.zeros((traj.n, 3))
    truth = np.zeros((traj.n, 3))
    ext = np.zeros(traj.n, dtype=bool)
    for k in range(traj.n):
        fb = hal.read()
        u = ctl.step(fb, traj.q_mm[k], traj.qd_mm_s[k], traj.qdd_mm_s2[k], cfg.control.period_s)
        hal.write(u, bool(traj.extrude[k]))
        q[k] = fb.pistons_mm
        truth[k] = hal.platform_mm()
        ext[k] = traj.extrude[k]
    hal.safe()
    return traj, q, ext, truth


def _ee_error(kin, traj, q):
    return np.linalg.norm(kin.forward_pistons(q, check=False) - traj.p_mm[:len(q)], axis=1)


@pytest.mark.parametrize("name, profile, seed", [("circle", "nominal", 3), ("square", "mismatched", 2)])
def test_headless_equals_a_bare_loop(cfg, kin, name, profile, seed):
    job = samples.load(name, cfg) if name != "square" else _square_job()
    traj_ref, q_ref, ext_ref, truth_ref = _bare_loop(job, sim.SimHal(cfg, profile=profile, seed=seed, start="home"), cfg, kin)
    hal = sim.SimHal(cfg, profile=profile, seed=seed, start="home")
    res = run_headless(job, hal, cfg, kin, following_error=False)
    assert not res.faults
    tel = res.telemetry
    assert res.ticks == traj_ref.n == res.traj.n  # same duration, tick for tick
    assert np.array_equal(res.traj.q_mm, traj_ref.q_mm)
    # row k is sample k: the daemon's index lands exactly on the samples at rate 1
    assert np.abs(tel["q_ref_mm"] - traj_ref.q_mm).max() < 1e-9
    assert np.array_equal(tel["qd_ref_mm_s"][1:], traj_ref.qd_mm_s[1:])
    assert np.array_equal(tel["extrude"], ext_ref)  # the daemon's extruder rule at rate 1 = the job's mask
    assert ext_ref.any()
    e_head, e_ref = _ee_error(kin, res.traj, tel["q_mm"]), _ee_error(kin, traj_ref, q_ref)
    assert np.abs(e_head - e_ref).max() < EE_DIFF_BOUND_MM
    rep = build_report(res, cfg, kin, name, profile, seed)
    assert rep["completed"]
    assert rep["end_effector_error"]["max_mm"] < 0.6  # and it tracks (controller's own bound: docs/control.md)
    np.testing.assert_allclose(np.diff(tel["t_s"]), cfg.control.period_s, atol=1e-12)
    # ground truth per tick (the true platform, not FK of the encoders), and the run leaves the rig safe
    assert res.truth_platform_mm.shape == (res.ticks, 3)
    assert np.abs(res.truth_platform_mm - truth_ref).max() < EE_DIFF_BOUND_MM
    assert rep["true_platform_error"]["max_mm"] < 1.0
    assert np.array_equal(hal.applied_codes, np.full(3, hal.cal.centre_code)) and not hal.extruder_on


def test_small_path_ring_streams_the_same_run(cfg, kin):
    """A 1024-sample ring (the circle's path is ~8x longer): fed ahead between ticks, identical result."""
    job = samples.load("circle", cfg)
    big = run_headless(job, sim.SimHal(cfg, seed=5, start="home"), cfg, kin)
    small = run_headless(job, sim.SimHal(cfg, seed=5, start="home"), cfg, kin, path_ring_samples=1024)
    assert big.traj.n > 7 * 1024
    assert not small.faults and small.ticks == big.ticks == big.traj.n
    for key in ("q_ref_mm", "qd_ref_mm_s", "q_mm", "valve_v", "extrude"):
        assert np.array_equal(small.telemetry[key], big.telemetry[key]), key


def test_following_error_trip_ends_the_run_safe(cfg, kin):
    hal = sim.SimHal(cfg, seed=3, start="home")
    hal.inject("supply_lost", at_s=0.3)
    res = run_headless(_square_job(), hal, cfg, kin)
    assert len(res.faults) == 1
    f = res.faults[0]
    # named by the plausibility check since issue 8 (it used to show up later as a following error)
    assert f["kind"] == "supply_lost" and "supply pressure lost" in f["message"]
    assert 0.3 < f["t_s"] < 1.0 and res.ticks < res.traj.n
    assert res.telemetry["t_s"][-1] < f["t_s"]  # the trip's tick is not a telemetry row
    truth = hal.truth()
    assert np.array_equal(truth["valve_codes"], np.full(3, hal.cal.centre_code)) and truth["extruder_on"] is False


def test_following_error_switch_only_widens_ferror(cfg, kin):
    """With a 0.05 mm FERROR the best scheme trips at once; following_error=False finishes the same run and
    the soft limits still apply."""
    tight = cfg.with_overrides({"limits": {"following_error_min_mm": 0.05, "following_error_per_mm_s": 0.0}})
    job = _square_job()
    tripped = run_headless(job, sim.SimHal(tight, seed=1, start="home"), tight, kin)
    assert tripped.faults and tripped.faults[0]["kind"] == "following_error"
    assert tripped.ticks < tripped.traj.n // 2
    free = run_headless(job, sim.SimHal(tight, seed=1, start="home"), tight, kin, following_error=False)
    assert not free.faults and free.ticks == free.traj.n
    soft = tight.with_overrides({"limits": {"soft_max_y_mm": 200.0}})  # the start pose (~243 mm) is beyond it
    out = run_headless(job, sim.SimHal(soft, seed=1, start="home"), soft, kin, following_error=False)
    assert out.faults and out.faults[0]["kind"] == "soft_limit" and out.ticks == 0


def test_run_virtual_is_the_headless_daemon_loop(cfg, kin):
    """`pneuctl sim`'s entry point, run_virtual, is run_headless with its options passed through (scheme,
    FERROR switch, truth, speed scale): the telemetry is the same array for array."""
    from pneu.rt.headless import run_virtual
    job = _square_job()
    a = run_virtual(job, sim.SimHal(cfg, profile="mismatched", seed=2, start="home"), cfg, kin, scheme="thesis",
                    record_truth=False, following_error=False, speed_scale=0.8)
    b = run_headless(job, sim.SimHal(cfg, profile="mismatched", seed=2, start="home"), cfg, kin, scheme="thesis",
                     record_truth=False, following_error=False, speed_scale=0.8)
    assert a.scheme == "thesis" and a.truth_platform_mm is None and not a.faults
    assert a.ticks == b.ticks == a.traj.n
    for key in a.telemetry:
        assert np.array_equal(a.telemetry[key], b.telemetry[key]), key


def test_non_finite_reference_trips_the_loop_with_outputs_safe(cfg, kin):
    """A reference that turns NaN at sample 50 (extruder on from sample 1): the controller's output is not
    finite, the HAL refuses it, the loop trips in that tick with valves centred and the extruder off."""
    from pneu.control.trajectory import hold
    hal = sim.SimHal(cfg, seed=3, start="home")
    bring_up(hal)
    traj = hold(hal.read().pistons_mm, 200, cfg, kin)
    traj.extrude[1:] = True
    traj.q_mm[50:] = np.nan
    res = run_headless(traj, hal, cfg, kin)
    assert [f["kind"] for f in res.faults] == ["hal"]
    # the loop interpolates between samples k and k+1 (f = 0 at rate 1, but 0 * NaN is NaN): the NaN at
    # sample 50 reaches the reference in tick 49, which trips and is not a row
    assert res.ticks == 49 and res.telemetry["extrude"][1:].all()
    assert np.isfinite(res.telemetry["valve_v"]).all()
    assert np.array_equal(hal.applied_codes, np.full(3, hal.cal.centre_code)) and not hal.extruder_on
