"""The client disconnecting mid-job (issue 8 item 1, policy in docs/security.md): jobs belong to the daemon.
`pneuctl print` killed with SIGKILL mid-print (it cannot abort the job) and a raw client that submits and
vanishes before its reply arrives: both jobs print to their end, the daemon keeps answering."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import zmq

from pneu import config
from pneu.daemon import protocol
from pneu.planning import samples

SIM = ["--hal", "sim", "--clock", "virtual", "--seed", "6", "--start", "home"]


def test_jobs_outlive_their_clients(pneud, tmp_path):
    d = pneud(SIM)
    d.home()
    env = dict(os.environ)
    env.pop("PNEU_ENDPOINT", None)
    cli = subprocess.Popen([sys.executable, "-m", "pneu.cli.main", "print", "sample:circle", "--endpoint", d.endpoint],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True)
    try:
        st = d.wait(lambda s: s["state"] == "PRINTING" and s["job"] and s["job"]["percent"] > 20, 120, "printing")
        jid = st["job"]["id"]
        os.killpg(cli.pid, signal.SIGKILL)
        assert cli.wait(10) == -signal.SIGKILL
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert d.call("ping")["pong"] is True
    d.wait(lambda s: d.job(jid)["state"] != "running", 120, "job end")
    rec = d.job(jid)
    assert rec["state"] == "done" and rec["percent"] == 100.0, rec
    # a raw client submits and closes its socket at once: the reply goes nowhere, the job still runs
    job = json.dumps(samples.load("circle", config.default()).to_dict()).encode()
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 1000)
    s.connect(d.endpoint)
    s.send_multipart([b"", protocol.request("submit", {"name": "orphan"}, 1), job])
    s.close()
    ctx.term()
    d.wait(lambda s: any(r["name"] == "orphan" and r["state"] == "done" for r in d.call("jobs")["jobs"]), 120,
           "orphan job done")
    assert d.call("status")["state"] == "READY"
