"""Bad input on the command socket (issue 8 item 4): PNEU_FUZZ_COUNT seeded bad requests (default 5000
in CI; bench/soak.py and `make soak` send 100,000) at a running pneud on the simulated rig. Every one is
answered with an error object (oversized envelopes with `too_large`), nothing changes state or moves,
the daemon keeps answering and the API process's memory stays bounded."""

from __future__ import annotations

import json
import os
import time

import zmq

from fuzz import BadRequests

CODES = {"bad_json", "bad_envelope", "too_large", "unsupported_version", "unknown_command", "bad_args",
         "wrong_state", "not_homed", "not_found"}
BATCH = 100


def rss_kib(pid: int) -> int:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def fuzz(endpoint: str, count: int, seed: int = 1, timeout_s: float = 20.0) -> dict:
    """Send ``count`` bad requests in pipelined batches; returns per-family and per-code counts and any
    reply that was not an error. Raises AssertionError when a batch is not fully answered in time."""
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(endpoint)
    gen = BadRequests(seed)
    fams, codes, wrong = {}, {}, []
    sent = 0
    try:
        while sent < count:
            n = min(BATCH, count - sent)
            batch = [gen.next() for _ in range(n)]
            for fam, frames in batch:
                s.send_multipart(frames)
                fams[fam] = fams.get(fam, 0) + 1
            sent += n
            for i in range(n):
                if not s.poll(int(timeout_s * 1000)):
                    raise AssertionError(f"request {sent - n + i} of {count} ({batch[i][0]}) got no reply")
                frames = s.recv_multipart()
                assert frames[0] == b"" and len(frames) == 2, frames[:3]
                rep = json.loads(frames[1])
                if rep.get("ok") is not False or rep.get("v") != 1 or rep["error"]["code"] not in CODES:
                    wrong.append((batch[i][0], batch[i][1][-1][:200], rep))
                else:
                    codes[rep["error"]["code"]] = codes.get(rep["error"]["code"], 0) + 1
    finally:
        s.close()
    return {"families": fams, "codes": codes, "wrong": wrong, "sent": sent}


def test_fuzz_every_bad_request_answered_daemon_unharmed(pneud):
    count = int(os.environ.get("PNEU_FUZZ_COUNT", "5000"))
    d = pneud(["--hal", "sim", "--clock", "realtime", "--start", "home", "--seed", "2"])
    st0 = d.call("status")
    api_pid = st0["rt"]["api_pid"]
    fuzz(d.endpoint, 500, seed=99)  # warm the allocator and the JSON paths before measuring memory
    rss0 = rss_kib(api_pid)
    t0 = time.monotonic()
    res = fuzz(d.endpoint, count, seed=1)
    wall = time.monotonic() - t0
    rss1 = rss_kib(api_pid)
    assert res["wrong"] == [], res["wrong"][:5]
    assert sum(res["codes"].values()) == count
    assert set(res["families"]) >= {"bytes", "json_broken", "json_not_object", "envelope", "args", "order",
                                    "submit", "wire"}
    assert {"bad_json", "bad_envelope", "unsupported_version", "unknown_command", "bad_args", "wrong_state",
            "not_homed", "not_found"} <= set(res["codes"])
    st1 = d.call("status")
    assert st1["state"] == "SAFE" and st1["fault"] is None and st1["job"] is None and not st1["homed"]
    assert st1["valves_v"] == [5.0, 5.0, 5.0] and st1["extrude"] is False
    assert st1["rt"]["api_pid"] == api_pid and st1["rt"]["loop_pid"] == st0["rt"]["loop_pid"]
    assert d.call("jobs")["jobs"] == []  # no bad request created a job
    assert d.call("ping")["pong"] is True
    # bounded memory: allowance of 16 MiB for allocator slack however long the run
    assert rss1 - rss0 < 16 * 1024, (rss0, rss1)
    print(f"fuzz: {count} requests in {wall:.1f} s, RSS {rss0} -> {rss1} KiB, codes {res['codes']}")
