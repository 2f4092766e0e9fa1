"""pneud's job queue as a client sees it: a job behind a running one waits and then runs, a waiting job can
be cancelled (and only a waiting one), and an internal move goes where it is told within the soft limits."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneu.daemon.client import DaemonError
from pneu.planning import samples


def _submit(d, cfg, name):
    body = json.dumps(samples.load("circle", cfg).to_dict()).encode()
    return d.call("submit", {"name": name}, frames=[body], timeout_s=60)["job_id"]


def test_job_behind_a_running_one_waits_then_runs(pneud, cfg):
    d = pneud()
    d.home()
    first, second = _submit(d, cfg, "first"), _submit(d, cfg, "second")
    d.wait(lambda s: d.job(first)["state"] == "running", 60, "first running")
    assert d.job(second)["state"] in ("preparing", "queued")  # not started while the first prints
    assert d.call("status")["queue"]["waiting"] == 1
    d.wait(lambda s: d.job(second)["state"] == "running", 120, "second running")
    a, b = d.job(first), d.job(second)
    assert a["state"] == "done" and a["finished_utc"] <= b["started_utc"]
    d.wait(lambda s: d.job(second)["state"] == "done", 120, "second done")
    assert d.call("status")["queue"]["waiting"] == 0


def test_cancel_a_waiting_job_only(pneud, cfg):
    d = pneud()
    d.home()
    ids = [_submit(d, cfg, n) for n in ("a", "b", "c")]
    d.wait(lambda s: d.job(ids[0])["state"] == "running", 60, "a running")
    assert d.call("cancel", {"job_id": ids[1]}) == {"job_id": ids[1], "state": "cancelled"}
    with pytest.raises(DaemonError) as exc:
        d.call("cancel", {"job_id": ids[0]})  # running: abort it instead
    assert exc.value.code == "wrong_state"
    with pytest.raises(DaemonError) as exc:
        d.call("cancel", {"job_id": 999})
    assert exc.value.code == "not_found"
    d.wait(lambda s: d.job(ids[2])["state"] == "done", 240, "c done")
    states = [d.job(i)["state"] for i in ids]
    assert states == ["done", "cancelled", "done"]
    assert d.job(ids[1])["telemetry"] in (None, "")  # never ran


def test_move_goes_to_the_target_and_refuses_outside_the_soft_limits(pneud, cfg):
    d = pneud()
    d.home()
    st0 = d.call("status")
    target = np.array(st0["reference_mm"]) + np.array([20.0, -15.0, 10.0])
    d.call("move", {"y_mm": target.tolist()})
    st = d.wait(lambda s: not s["moving"] and np.abs(np.subtract(s["reference_mm"], target)).max() < 1e-6,
                60, "move done")
    assert st["state"] == "READY"
    assert np.abs(np.subtract(st["pistons_mm"], target)).max() < 1.0  # held there by the loop
    lim = cfg.limits
    for bad in ([lim.soft_max_y_mm + 1.0, 250.0, 250.0], [250.0, lim.soft_min_y_mm - 1.0, 250.0]):
        with pytest.raises(DaemonError) as exc:
            d.call("move", {"y_mm": bad})
        assert exc.value.code == "bad_args" and "y_mm must lie in" in str(exc.value)
    assert np.abs(np.subtract(d.call("status")["reference_mm"], target)).max() < 1e-6  # nothing moved
