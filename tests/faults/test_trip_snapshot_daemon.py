"""The trip snapshot end to end: a real pneud (two processes) on the simulated rig prints sample:circle, an
encoder freezes mid-print (as in test_injected_faults), and the faulted job's record, as `pneuctl jobs
--json` prints it, carries the last 200 ticks before the trip, ending at the trip tick, with the frozen
encoder's margin crossing 1 there and the valves centred; the snapshot's file sits beside the job's
telemetry and `pneuctl plot-run` draws it."""

from __future__ import annotations

import json

import numpy as np

from pneu.cli.main import main as pneuctl
from pneu.planning import samples
from test_injected_faults import ARM_EXTRUDING_TICKS, SIM


def _col(trip, name):
    return np.array([np.nan if v is None else v for v in trip["columns"][name]], dtype=float)


def test_faulted_job_record_carries_the_trip_snapshot(pneud, tmp_path, capsys):
    from pneu import config

    env = {"PNEU_TRUTH_FILE": str(tmp_path / "truth.f64"), "PNEU_TEST_FAULTS": "encoder_frozen:axis=0",
           "PNEU_FAULT_ARM_EXTRUDING": str(ARM_EXTRUDING_TICKS)}
    d = pneud(SIM, env=env)
    d.home()
    job = samples.load("circle", config.default())
    job_id = d.call("submit", {"name": "circle"}, frames=[json.dumps(job.to_dict()).encode()], timeout_s=60)["job_id"]
    d.wait(lambda s: s["state"] == "FAULT", 120, "FAULT", poll_s=0.01)
    d.wait(lambda s: d.job(job_id)["state"] == "failed", 30, "the job record to fail")
    capsys.readouterr()
    assert pneuctl(["jobs", "--json", "--endpoint", d.endpoint]) == 0
    jobs = json.loads(capsys.readouterr().out)
    rec = {r["id"]: r for r in jobs}[job_id]
    trip = rec["trip"]
    assert trip["fault"]["kind"] == "encoder_frozen" and trip["fault"]["axis"] == 0
    assert trip["fault"]["message"] in rec["message"]
    # 200 consecutive ticks of the loop, the trip tick last
    assert trip["ticks"] == 200 and trip["trip_row"] == 199
    seq = _col(trip, "seq")
    assert np.all(np.diff(seq) == 1) and seq[-1] == trip["trip_seq"]
    state = _col(trip, "state")
    assert state[-1] == 5 and np.all(state[:-1] == 3)  # FAULT in the trip tick, PRINTING before it
    # the frozen encoder's rule crosses its threshold at the trip tick, not before
    stat, thr = _col(trip, "statistic"), _col(trip, "threshold")
    assert np.all(stat[:-1] < thr[:-1]) and stat[-1] >= thr[-1]
    assert trip["columns"]["margin_check"][-1].startswith("frozen")
    # the valves are centred and the extruder off in the trip tick
    for ax in "abc":
        assert _col(trip, f"u_{ax}")[-1] == 5.0
    assert _col(trip, "extrude")[-1] == 0.0
    # the frozen axis: its reading stops changing while the reference moves on
    y_a, ref_a = _col(trip, "y_a"), _col(trip, "q_ref_a")
    assert np.ptp(y_a[-3:]) == 0.0 and np.ptp(ref_a[-20:]) > 0.0
    # the rows before the trip are the job's telemetry file's last rows
    from pneu.daemon import telemetry
    tel = telemetry.read(rec["telemetry"])
    assert np.array_equal(tel["seq"][-199:], seq[:-1])
    y_snap = np.column_stack([_col(trip, f"y_{a}") for a in "abc"])[:-1]
    assert np.abs(tel.columns("y_a", "y_b", "y_c")[-199:] - y_snap).max() < 1e-6
    # kept whole beside the telemetry, and drawn by plot-run from the .tel file and from the jobs listing
    with open(trip["file"]) as fh:
        assert json.load(fh)["columns"]["seq"] == trip["columns"]["seq"]
    out = tmp_path / "plots"
    assert pneuctl(["plot-run", rec["telemetry"], "--out", str(out)]) == 0
    assert (out / "trip_snapshot.png").stat().st_size > 10_000
    listing = tmp_path / "jobs.json"
    listing.write_text(json.dumps(jobs))
    assert pneuctl(["plot-run", str(listing), "--job", str(job_id), "--out", str(tmp_path / "p2")]) == 0
    assert (tmp_path / "p2" / "trip_snapshot.png").exists()
