"""`reorder`: a waiting job moves in the queue, and the queue starts jobs in the new order."""

from __future__ import annotations

import json

import pytest

from pneu.daemon.client import DaemonError
from pneu.daemon.jobs import JobQueue
from pneu.planning import samples


def test_move_waiting_orders_only_waiting_jobs(tmp_path):
    q = JobQueue(tmp_path)
    recs = [q.new(f"j{i}") for i in range(1, 5)]
    q.update(recs[0], state="done")
    for r in recs[1:]:
        q.update(r, state="queued")
    assert q.move_waiting(recs[3], 1) == 1
    assert [r.id for r in q.records] == [1, 4, 2, 3]
    assert q.move_waiting(recs[3], 99) == 3  # clamped to the end of the waiting jobs
    assert [r.id for r in q.records] == [1, 2, 3, 4]
    assert q.next_queued().id == 2
    assert [r["id"] for r in json.loads((tmp_path / "journal.json").read_text())["jobs"]] == [1, 2, 3, 4]


def test_reorder_changes_which_job_starts_first(pneud, cfg):
    d = pneud()
    data = json.dumps(samples.load("circle", cfg).to_dict()).encode()
    ids = [d.call("submit", {"name": f"c{i}"}, frames=[data])["job_id"] for i in range(3)]
    d.wait(lambda s: all(d.job(i)["state"] == "queued" for i in ids), 30, "jobs prepared")
    assert d.call("reorder", {"job_id": ids[2], "position": 1}) == {"job_id": ids[2], "position": 1}
    assert [r["id"] for r in d.call("jobs")["jobs"]] == [ids[2], ids[0], ids[1]]
    d.home()
    d.wait(lambda s: d.job(ids[2])["state"] in ("running", "done"), 60, "the moved job to start")
    assert d.job(ids[0])["started_utc"] is None or d.job(ids[0])["started_utc"] > d.job(ids[2])["started_utc"]
    with pytest.raises(DaemonError) as err:
        d.call("reorder", {"job_id": 99, "position": 1})
    assert err.value.code == "not_found"
    d.wait(lambda s: d.job(ids[2])["state"] == "done", 60, "the moved job to end")
    with pytest.raises(DaemonError) as err:
        d.call("reorder", {"job_id": ids[2], "position": 1})
    assert err.value.code == "wrong_state" and "only waiting jobs move" in str(err.value)


def test_error_replies_echo_the_request_id(pneud):
    """A refusal raised while dispatching (not while parsing) still carries the request's id, so a client
    with several requests in flight on one DEALER socket can match it."""
    import zmq
    d = pneud()
    s = zmq.Context.instance().socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(d.endpoint)
    try:
        s.send_multipart([b"", json.dumps({"v": 1, "id": 7, "cmd": "cancel", "args": {"job_id": 99}}).encode()])
        s.send_multipart([b"", json.dumps({"v": 1, "id": "x8", "cmd": "pause"}).encode()])
        assert s.poll(10_000) and s.poll(10_000)
        replies = [json.loads(s.recv_multipart()[-1]) for _ in range(2)]
        assert [(r["id"], r["ok"], r["error"]["code"]) for r in replies] == [(7, False, "not_found"),
                                                                          ("x8", False, "wrong_state")]
    finally:
        s.close()
