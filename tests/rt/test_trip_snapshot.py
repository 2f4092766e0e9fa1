"""The trip snapshot (pneu.rt.snapshot) of headless runs with a fault injected into the simulated rig: the
last 200 ticks of the loop's telemetry ring ending at the trip tick, the signals as the run's own telemetry
recorded them, the tripped check's statistic crossing its threshold exactly at the trip tick, the valves
centred in it; for a plausibility fault (the loop's per-tick margin) and for the safety monitor's checks
(recomputed from the recorded signals, equal to the fault's own evidence at the trip)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneu.control.report import build_report
from pneu.rt.headless import run_headless
from pneu.rt.snapshot import SNAPSHOT_TICKS, cut_rows
from pneu.rt.states import MARGIN_NAMES, State

from test_headless import _square_job

sim = pytest.importorskip("pneu.sim.backend")


def _col(snap, name):
    return np.array([np.nan if v is None else v for v in snap["columns"][name]], dtype=float)


def _check_common(res, cfg):
    """What every snapshot must show; returns it."""
    assert len(res.faults) == 1
    snap = res.trip_snapshot
    assert snap is not None and snap["fault"]["kind"] == res.faults[0]["kind"]
    assert snap["fault"]["message"] == res.faults[0]["message"]
    # 200 consecutive ticks, the trip tick last
    assert snap["ticks"] == SNAPSHOT_TICKS and snap["trip_row"] == SNAPSHOT_TICKS - 1
    seq = _col(snap, "seq")
    assert np.array_equal(np.diff(seq), np.ones(SNAPSHOT_TICKS - 1)) and seq[-1] == snap["trip_seq"]
    state = _col(snap, "state")
    assert state[-1] == State.FAULT and np.all(state[:-1] == State.PRINTING)
    # the valves centred and the extruder off in the trip tick itself
    for ax in "abc":
        assert _col(snap, f"u_{ax}")[-1] == cfg.valves.centre_v
    assert _col(snap, "extrude")[-1] == 0.0
    # the rows before the trip are the run's own last telemetry rows (the trip tick is not one of those)
    tel = res.telemetry
    y = np.column_stack([_col(snap, f"y_{ax}") for ax in "abc"])[:-1]
    u = np.column_stack([_col(snap, f"u_{ax}") for ax in "abc"])[:-1]
    q_ref = np.column_stack([_col(snap, f"q_ref_{ax}") for ax in "abc"])[:-1]
    assert np.abs(y - tel["q_mm"][-(SNAPSHOT_TICKS - 1):]).max() < 1e-6
    assert np.abs(u - tel["valve_v"][-(SNAPSHOT_TICKS - 1):]).max() < 1e-6
    assert np.abs(q_ref - tel["q_ref_mm"][-(SNAPSHOT_TICKS - 1):]).max() < 1e-6
    # the statistic starts the window under its threshold and is at or over it at the trip (a check that
    # asks for persistence, the frozen encoder's balances, may stand over it for a few ticks first)
    stat, thr = _col(snap, "statistic"), _col(snap, "threshold")
    assert np.all(np.isfinite(stat)) and np.all(np.isfinite(thr))
    assert stat[0] < thr[0] and stat[-1] >= thr[-1]
    # JSON as it stands in the job record and the sim report (NaN never appears: null instead)
    json.dumps(snap, allow_nan=False)
    return snap


def test_plausibility_trip_snapshot_carries_the_loops_margin(cfg, kin):
    hal = sim.SimHal(cfg, seed=3, start="home")
    hal.inject("supply_lost", at_s=0.5)
    res = run_headless(_square_job(), hal, cfg, kin)
    snap = _check_common(res, cfg)
    assert snap["fault"]["kind"] == "supply_lost"
    assert snap["statistic"]["unit"] == "1" and "plausibility margin" in snap["statistic"]["name"]
    assert np.all(_col(snap, "threshold") == 1.0)
    checks = snap["columns"]["margin_check"]
    assert all(c in MARGIN_NAMES for c in checks)
    assert checks[-1].startswith("supply")  # the closest check at the trip is the one that tripped
    # the supply's fall shows in the recorded pressures: the mean at the trip is below its value 200 ms before
    p = np.column_stack([_col(snap, f"p{c}_{ax}") for c in "12" for ax in "abc"])
    assert p[-1].mean() < p[0].mean()


def test_encoder_jump_snapshot_statistic_is_the_faults_evidence(cfg, kin):
    hal = sim.SimHal(cfg, seed=3, start="home")
    hal.inject("encoder_jump", at_s=0.5, axis=1, counts=-7000)
    res = run_headless(_square_job(), hal, cfg, kin)
    snap = _check_common(res, cfg)
    f = snap["fault"]
    assert f["kind"] == "encoder_jump" and f["axis"] == 1
    stat, thr = _col(snap, "statistic"), _col(snap, "threshold")
    assert stat[-1] == pytest.approx(f["value"], abs=1e-6) and thr[-1] == pytest.approx(f["limit"], abs=1e-6)
    assert stat[-1] == pytest.approx(7000 * cfg.sensors.encoder_resolution_um * 1e-3, rel=0.01)


def test_following_error_snapshot_recomputes_the_loops_limit(cfg, kin):
    """FERROR's statistic and its speed-dependent threshold, recomputed from the recorded reference and
    pistons, are the loop's own numbers at the trip tick."""
    tight = cfg.with_overrides({"limits": {"following_error_min_mm": 0.15, "following_error_per_mm_s": 0.002}})
    res = run_headless(_square_job(), sim.SimHal(tight, seed=1, start="home"), tight, kin)
    assert res.faults and res.faults[0]["kind"] == "following_error"
    snap = res.trip_snapshot
    f = snap["fault"]
    stat, thr = _col(snap, "statistic"), _col(snap, "threshold")
    assert stat[-1] == pytest.approx(f["value"], abs=1e-6) and thr[-1] == pytest.approx(f["limit"], abs=1e-6)
    # the loop's own numbers trip strictly; the snapshot's columns are rounded (pneu.rt.snapshot), so at the
    # trip tick they may be equal
    assert f["value"] > f["limit"]
    assert stat[-1] >= thr[-1] and np.all(stat[:-1] <= thr[:-1])
    assert np.ptp(thr) > 0.0  # the allowance follows the reference speed


def test_sim_report_carries_the_snapshot_only_after_a_trip(cfg, kin):
    hal = sim.SimHal(cfg, seed=3, start="home")
    hal.inject("supply_lost", at_s=0.5)
    res = run_headless(_square_job(), hal, cfg, kin)
    report = build_report(res, cfg, kin)
    assert report["trip_snapshot"] is res.trip_snapshot
    clean = run_headless(_square_job(), sim.SimHal(cfg, seed=3, start="home"), cfg, kin)
    assert clean.trip_snapshot is None and "trip_snapshot" not in build_report(clean, cfg, kin)


def test_cut_rows_leaves_out_rows_the_ring_overwrote():
    """A reader that comes late gets the rows still in the ring, never a newer row in an older one's place."""
    ring = np.zeros((8, 30))
    for seq in range(20):  # the writer is at head 20: rows 12..19 are in the ring
        ring[seq % 8, 0] = seq
    rows = cut_rows(ring, head=20, last_seq=15, n=200)
    assert rows[:, 0].tolist() == [12.0, 13.0, 14.0, 15.0]
    ring[13 % 8, 0] = 21  # overwritten while being read
    assert cut_rows(ring, head=20, last_seq=15, n=200)[:, 0].tolist() == [12.0, 14.0, 15.0]
    assert len(cut_rows(ring, head=20, last_seq=5, n=200)) == 0


def test_plot_run_draws_a_sim_reports_snapshot_and_refuses_a_file_without_one(cfg, kin, tmp_path, capsys):
    from pneu.cli.main import main as pneuctl

    hal = sim.SimHal(cfg, seed=3, start="home")
    hal.inject("encoder_jump", at_s=0.5, axis=0, counts=5000)
    report = build_report(run_headless(_square_job(), hal, cfg, kin), cfg, kin)
    path = tmp_path / "r.json"
    path.write_text(json.dumps(report))
    assert pneuctl(["plot-run", str(path), "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "trip_snapshot.png").stat().st_size > 10_000
    del report["trip_snapshot"]
    path.write_text(json.dumps(report))
    capsys.readouterr()
    assert pneuctl(["plot-run", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "r.json" in err[0] and "no trip snapshot" in err[0]
    path.write_text("{not json")
    assert pneuctl(["plot-run", str(path)]) == 2
    assert "not a JSON file" in capsys.readouterr().err
