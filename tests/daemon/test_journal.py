"""The journal's failure paths (pneu.daemon.jobs, pneu.fsutil): a write that fails leaves the old file and
no debris; a corrupt journal is kept for inspection; another version's journal is never overwritten."""

from __future__ import annotations

import json
import os

import pytest

from pneu.daemon import jobs
from pneu.fsutil import atomic_write


def test_atomic_write_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "journal.json"
    atomic_write(path, "old")

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="No space"):
        atomic_write(path, "new")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["journal.json"]


def test_corrupt_journal_is_kept_and_ids_do_not_reuse_stored_jobs(tmp_path):
    q = jobs.JobQueue(tmp_path)
    for name in ("a", "b", "c"):
        rec = q.new(name)
        q.job_file(rec.id).write_text("{}")
    (tmp_path / "journal.json").write_text('{"format": "pneu-journal", "vers')  # torn by hand, not by us
    q2 = jobs.JobQueue(tmp_path)
    kept = list(tmp_path.glob("journal.corrupt-*"))
    assert len(kept) == 1 and kept[0].read_text().endswith('"vers')
    assert q2.records == [] and q2.new("d").id == 4  # jobs/1-3.json belong to the lost records


def test_journal_of_another_version_is_kept_not_overwritten(tmp_path):
    other = {"format": "pneu-journal", "version": 99, "next_id": 8, "jobs": [{"id": 7, "name": "future"}]}
    (tmp_path / "journal.json").write_text(json.dumps(other))
    (tmp_path / "jobs").mkdir()
    (tmp_path / "jobs" / "7.json").write_text("{}")
    q = jobs.JobQueue(tmp_path)
    kept = list(tmp_path.glob("journal.v99-*"))
    assert len(kept) == 1 and json.loads(kept[0].read_text()) == other
    assert q.records == [] and q.new("x").id == 8
    doc = json.loads((tmp_path / "journal.json").read_text())
    assert doc["version"] == jobs.VERSION and [r["name"] for r in doc["jobs"]] == ["x"]


def test_unfinished_records_become_interrupted_and_finished_ones_are_pruned(tmp_path, monkeypatch):
    monkeypatch.setattr(jobs, "KEEP_FINISHED", 3)
    q = jobs.JobQueue(tmp_path)
    for k in range(5):
        q.update(q.new(f"done{k}"), state="done")
    run = q.new("running")
    q.update(run, state="running", layer=2, layers=5)
    waiting = q.new("waiting")
    q.update(waiting, state="queued")
    q2 = jobs.JobQueue(tmp_path)
    states = {r.name: r.state for r in q2.records}
    # a queued job's prepared path died with the old process: interrupted too, or it would block the queue
    assert states == {"done2": "done", "done3": "done", "done4": "done", "running": "interrupted",
                      "waiting": "interrupted"}
    rec = q2.get(run.id)
    assert "interrupted at layer 2 of 5" in rec.message and f"pneuctl jobs --resume {run.id}" in rec.message
    assert "interrupted before it started" in q2.get(waiting.id).message
    assert q2.next_queued() is None


def test_trip_snapshots_stay_whole_in_their_files_and_in_the_newest_records(tmp_path):
    """A faulted job's snapshot goes to telemetry/<id>.trip.json and its record; the journal keeps the columns
    of the KEEP_TRIPS newest only (it is rewritten at every layer change), the file and the fault for all."""
    q = jobs.JobQueue(tmp_path)
    n = jobs.KEEP_TRIPS + 3
    for k in range(n):
        rec = q.new(f"job{k}")
        trip = {"ticks": 2, "fault": {"kind": "encoder_frozen"}, "columns": {"seq": [10.0 * k, 10.0 * k + 1]}}
        q.store_trip(rec, trip)
        q.update(rec, state=jobs.JobState.FAILED)
    doc = json.loads((tmp_path / "journal.json").read_text())
    trips = [r["trip"] for r in doc["jobs"]]
    assert [("columns" in t) for t in trips] == [False] * 3 + [True] * jobs.KEEP_TRIPS
    for k, t in enumerate(trips):
        assert t["fault"]["kind"] == "encoder_frozen"
        whole = json.loads(open(t["file"]).read())
        assert whole["columns"]["seq"] == [10.0 * k, 10.0 * k + 1]
    again = jobs.JobQueue(tmp_path)  # a restart reads them back
    assert again.get(n).trip["columns"]["seq"] == [10.0 * (n - 1), 10.0 * (n - 1) + 1]
