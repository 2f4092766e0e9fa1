"""pneud as users run it: two processes, the ZeroMQ API, pneuctl. Virtual clock + toy rig for speed,
one real-time run, and the simulated rig for the sample cuboid."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

from pneu.cli.main import main as pneuctl
from pneu.daemon import telemetry
from pneu.daemon.client import Client, DaemonError
from pneu.planning import samples


def _job_bytes(cfg, name="circle"):
    return json.dumps(samples.load(name, cfg).to_dict()).encode()


def test_print_end_to_end_with_pneuctl(pneud, capsys):
    d = pneud()
    rc = pneuctl(["print", "sample:circle", "--endpoint", d.endpoint])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "homing" in out.err and "job 1 accepted: 469 points, 1 layers" in out.err
    assert "%  layer 1/1" in out.err  # progress lines (not a tty)
    assert "job 1 (circle): done" in out.out and "piston tracking error max" in out.out
    rec = d.job(1)
    assert rec["state"] == "done" and rec["percent"] == 100.0
    tel = telemetry.read(rec["telemetry"])
    assert tel.drops == 0 and rec["summary"]["telemetry_drops"] == 0
    # every planned sample of the path was executed and recorded, one row per tick, in sequence
    assert len(tel.data) == rec["summary"]["samples"] >= rec["summary"]["planned_s"] * 1000 - 2
    assert np.all(np.diff(tel["seq"]) == 1)
    err = np.abs(tel.columns("q_ref_a", "q_ref_b", "q_ref_c") - tel.columns("y_a", "y_b", "y_c")).max(axis=0)
    assert np.allclose(err, rec["summary"]["following_error_max_mm"], atol=1e-3)
    assert err.max() < 3.0  # inside the standstill FERROR: nothing tripped
    assert tel["extrude"].sum() > 0.5 * len(tel.data)  # the circle is printed, not travelled
    # every kernel was compiled (or loaded) in the loop process's warm-up, none inside a tick
    assert "numba compiled" not in d.log_text()


def test_status_json_reports_endpoints_and_loop_stats(pneud, capsys):
    d = pneud()
    assert pneuctl(["status", "--json", "--endpoint", d.endpoint]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["endpoints"] == {"command": d.endpoint, "telemetry": d.endpoint.replace("cmd.sock", "telemetry.sock")}
    assert st["state"] == "SAFE" and st["homed"] is False and st["protocol"] == 1
    assert st["loop"]["period_s"] == 0.001 and st["loop"]["clock"] == "virtual" and st["loop"]["ticks"] > 0
    assert set(st["loop"]["lateness_us"]) == {"p50", "p99", "p99.9", "max"}
    assert os.stat(d.endpoint[len("ipc://"):]).st_mode & 0o777 == 0o660
    assert pneuctl(["status", "--endpoint", d.endpoint]) == 0
    assert "following-error watch 10.56 mm at standstill + 0.05 s x reference speed (auto" in capsys.readouterr().out
    assert pneuctl(["monitor", "--count", "2", "--rate-hz", "20", "--endpoint", d.endpoint]) == 0
    mon = capsys.readouterr().out
    assert mon.count("state SAFE") == 2 and mon.count("  A: y ") == 2 and "lateness p99" in mon


def test_missing_daemon_is_one_line_exit_2(tmp_path, capsys):
    rc = pneuctl(["status", "--endpoint", f"ipc://{tmp_path}/none.sock"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "no answer from pneud" in err


# A job's path streamed through a 1024-row spool and a 1024-row path ring: every job below is many times
# longer, so the preparation process builds it ahead while it prints, under back-pressure (issue 18).
STREAMED = ("--hal", "toyrig:ToyRig", "--clock", "virtual", "--controller", "fallback",
            "--spool-samples", "1024", "--path-ring-samples", "1024")


def test_pause_resume_abort_estop_mid_print(pneud, cfg):
    d = pneud(STREAMED)
    d.home()
    job = samples.load("circle", cfg)
    res = d.call("submit", {"name": "c"}, frames=[json.dumps(job.to_dict()).encode()])
    jid = res["job_id"]
    d.wait(lambda s: s["state"] == "PRINTING" and s["job"] and s["job"]["percent"] > 20, 60, "printing 20%")
    assert d.call("pause")["state"] == "PAUSED"
    st = d.wait(lambda s: s["rate"] == 0.0, 10, "rate ramped to 0")
    held = st["job"]["percent"]
    time.sleep(0.3)
    st = d.call("status")
    assert st["state"] == "PAUSED" and st["job"]["percent"] == held and st["extrude"] is False
    assert d.call("resume")["state"] == "PRINTING"
    d.wait(lambda s: s["job"] and s["job"]["percent"] > held + 5, 30, "progress after resume")
    assert d.call("override", {"factor": 0.5})["state"] == "PRINTING"
    d.wait(lambda s: abs(s["rate"] - 0.5) < 1e-9, 10, "override ramp")
    d.call("abort")
    d.wait(lambda s: s["state"] == "READY", 30, "abort to READY")
    # the loop is READY first; the API process closes the job record on its next pump
    d.wait(lambda s: d.job(jid)["state"] == "aborted", 10, "job record aborted")
    rec = d.job(jid)
    assert rec["state"] == "aborted" and "aborted at layer 1 of 1" in rec["message"]
    # the pause really held: in the telemetry the path index stood still for a while at the held point
    tel = telemetry.read(rec["telemetry"])
    idx = tel["index"]
    still = np.diff(idx) == 0
    assert still.sum() > 200  # >= 0.2 s of hold at 1 kHz
    assert np.all(np.diff(idx) >= 0)  # never went backwards: pause decelerates along the path
    assert tel["extrude"][-1] == 0
    # ESTOP mid print: latched, valves centred, job failed; reset -> SAFE
    res = d.call("submit", {"name": "c2"}, frames=[json.dumps(job.to_dict()).encode()])
    d.wait(lambda s: s["state"] == "PRINTING" and s["job"] and s["job"]["percent"] > 10, 60, "second print")
    d.call("estop")
    st = d.call("status")
    assert st["state"] == "ESTOP"
    time.sleep(0.2)
    st = d.call("status")
    assert st["valves_v"] == [5.0, 5.0, 5.0] and st["extrude"] is False
    with pytest.raises(DaemonError) as exc:
        d.call("home")
    assert exc.value.code == "wrong_state"
    d.wait(lambda s: d.job(res["job_id"])["state"] == "failed", 10, "job failed")
    assert "emergency stop" in d.job(res["job_id"])["message"]
    assert d.call("reset")["state"] == "SAFE"


def test_bad_jobs_refused_before_motion(pneud, capsys, tmp_path, cfg):
    d = pneud()
    d.home()
    doc = samples.load("circle", cfg).to_dict()
    doc["layers"][0]["segments"][0]["points"][3] = [0.0, 0.0, 5000.0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    rc = pneuctl(["print", str(bad), "--endpoint", d.endpoint])
    err = capsys.readouterr().err
    assert rc == 2
    assert "layer 1 segment 1 point 4" in err and "out of reach" in err
    doc = samples.load("circle", cfg).to_dict()
    doc["version"] = 7
    with pytest.raises(DaemonError) as exc:
        d.call("submit", {}, frames=[json.dumps(doc).encode()])
    assert exc.value.code == "job_invalid" and "version" in str(exc.value)
    st = d.call("status")
    assert st["state"] == "READY" and st["job"] is None  # nothing moved on
    assert [r["state"] for r in d.call("jobs")["jobs"]] == ["failed", "failed"]


def test_malformed_messages_each_get_an_error(pneud):
    d = pneud()
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.REQ)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.RCVTIMEO, 5000)
    s.connect(d.endpoint)
    rng = np.random.default_rng(5)
    cases = [b"", b"{", b"[]", b"null", b'{"v":2,"cmd":"status"}', b'{"v":1}', b'{"v":1,"cmd":"fly"}',
             b'{"v":1,"cmd":"override","args":{"factor":"fast"}}', b'{"v":1,"cmd":"override","args":{}}',
             b'{"v":1,"cmd":"override","args":{"factor":9}}', b'{"v":1,"cmd":"move","args":{"y_mm":[1,2]}}',
             b'{"v":1,"cmd":"status","args":{"x":1}}', b'{"v":1,"cmd":"status","zzz":1}', b"\xff\xfe",
             b'{"v":1,"cmd":"submit","args":{}}', b'{"v":1,"cmd":"cancel","args":{"job_id":99}}',
             b'{"v":1,"cmd":"override","args":{"factor":NaN}}', b"[" * 100000]
    cases += [bytes(rng.integers(0, 256, int(rng.integers(1, 300))).astype(np.uint8)) for _ in range(200)]
    codes = set()
    for body in cases:
        s.send(body)
        rep = json.loads(s.recv())
        assert rep["ok"] is False and rep["v"] == 1, body[:80]
        codes.add(rep["error"]["code"])
    assert {"bad_json", "bad_envelope", "unsupported_version", "unknown_command", "bad_args", "not_found"} <= codes
    s.close()
    assert d.call("ping")["pong"] is True


def test_message_size_limit_drops_oversized(pneud, tmp_path):
    import yaml
    from pneu import config
    data = yaml.safe_load(open(config.default_path()))
    data["daemon"]["max_message_bytes"] = 4096
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    d = pneud(["--config", str(path), "--hal", "toyrig:ToyRig", "--clock", "virtual", "--controller", "fallback"])
    big = Client(d.endpoint, 0.5)
    with pytest.raises(DaemonError):
        big.call("status", {}, frames=[b"x" * 10000])
    big.close()
    assert d.call("ping")["pong"] is True  # dropped, and the daemon is unharmed


def test_journal_survives_kill_and_resumes_from_layer(pneud, tmp_path, cfg, capsys):
    state = tmp_path / "state"
    d = pneud(STREAMED, state_dir=state)
    d.home()
    res = d.call("submit", {"name": "cuboid"}, frames=[_job_bytes(cfg, "cuboid")], timeout_s=60)
    assert res["layers"] == 3
    d.wait(lambda s: s["job"] and s["job"]["layer"] >= 2, 120, "layer 2")
    loop_pid = d.call("status")["rt"]["loop_pid"]
    children = [int(p) for p in (open(f"/proc/{d.proc.pid}/task/{d.proc.pid}/children").read().split()
                                 if os.path.exists(f"/proc/{d.proc.pid}") else [])]
    os.kill(d.proc.pid, signal.SIGKILL)  # the API process dies mid-print
    d.proc.wait(5)
    for pid in [loop_pid] + children:  # PDEATHSIG: the loop centres the valves and exits, preparation too
        for _ in range(100):
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"child {pid} outlived the API process")
    journal = json.loads((state / "journal.json").read_text())
    rec = journal["jobs"][0]
    assert rec["state"] == "running" and rec["layer"] >= 2  # durable progress at the crash
    d.stop()
    (tmp_path / "cmd.sock").unlink(missing_ok=True)
    d2 = pneud(STREAMED, state_dir=state)
    jobs = d2.call("jobs")["jobs"]
    assert jobs[0]["state"] == "interrupted" and jobs[0]["layer"] == rec["layer"]
    assert f"pneuctl jobs --resume {jobs[0]['id']}" in jobs[0]["message"]
    d2.home()
    assert pneuctl(["jobs", "--resume", str(jobs[0]["id"]), "--endpoint", d2.endpoint]) == 0
    res = {"job_id": jobs[0]["id"] + 1}
    d2.wait(lambda s: d2.job(res["job_id"])["state"] == "done", 120, "resumed job done")
    done = d2.job(res["job_id"])
    assert done["resumed_from"] == jobs[0]["id"] and done["start_layer"] == rec["layer"]
    assert f"queued again as job {res['job_id']} from layer {rec['layer']}" in capsys.readouterr().out
    tel = telemetry.read(done["telemetry"])
    printed_layers = set(np.unique(tel["layer"][tel["extrude"] > 0.5]).astype(int))
    assert printed_layers == set(range(rec["layer"] - 1, 3))  # 0-based: only the interrupted layer onward


def test_realtime_loop_statistics(pneud):
    d = pneud(["--hal", "toyrig:ToyRig", "--clock", "realtime", "--controller", "fallback"])
    time.sleep(1.5)
    st = d.call("status")
    loop = st["loop"]
    assert loop["clock"] == "realtime"
    assert abs(loop["ticks"] - 1000 * loop["elapsed_s"]) <= 5 + loop["missed_ticks"]
    # the statistics exist and are ordered; how small they are is measured in bench/bench_daemon.py, not here
    for stat in ("lateness_us", "compute_us"):
        q = loop[stat]
        # the percentiles are the upper edges of 1 us histogram bins, the max is exact: 1 us of slack
        assert q["p50"] is not None and 0 <= q["p50"] <= q["p99"] <= q["p99.9"] <= q["max"] + 1.0, (stat, q)
    rt_ = st["rt"]
    assert rt_["sched_fifo"] == (not rt_["warnings"] or "SCHED_FIFO" not in " ".join(rt_["warnings"]))
    loop_pid, api_pid = rt_["loop_pid"], rt_["api_pid"]
    assert (os.sched_getscheduler(loop_pid) == os.SCHED_FIFO) == rt_["sched_fifo"]
    cpus = os.sched_getaffinity(api_pid) | os.sched_getaffinity(loop_pid)
    if rt_["cpu"] >= 0 and rt_["cpu"] in cpus and len(cpus) > 1:
        # the loop alone on its CPU: the API process keeps off it
        assert os.sched_getaffinity(loop_pid) == {rt_["cpu"]}
        assert rt_["cpu"] not in os.sched_getaffinity(api_pid)


def test_best_effort_daemon_asks_for_no_priority_pinning_or_spin(pneud):
    """pneud --best-effort (what `pneuctl print --sim` starts): a simulated rig beside a rig daemon must
    never compete with it for a real-time CPU."""
    d = pneud(["--hal", "toyrig:ToyRig", "--clock", "realtime", "--controller", "fallback", "--best-effort"])
    time.sleep(0.5)
    rt_ = d.call("status")["rt"]
    assert rt_["sched_fifo"] is False and rt_["cpu"] == -1 and rt_["spin_us"] == 0.0
    assert any("best effort" in w for w in rt_["warnings"])
    assert os.sched_getscheduler(rt_["loop_pid"]) == os.SCHED_OTHER
    assert os.sched_getaffinity(rt_["loop_pid"]) == os.sched_getaffinity(0)


def test_cuboid_on_the_simulated_rig(pneud, capsys):
    """The done criterion: pneud on the simulated rig (random start, unknown encoder offsets) homes and
    prints sample:cuboid to the end under the project's controller; virtual clock for CI speed."""
    d = pneud(["--hal", "sim", "--clock", "virtual", "--seed", "3"])
    rc = pneuctl(["print", "sample:cuboid", "--endpoint", d.endpoint])
    out = capsys.readouterr()
    assert rc == 0, out.err + d.log_text()[-2000:]
    rec = d.job(1)
    assert rec["state"] == "done" and rec["layers"] == 3 and rec["layer"] == 3
    st = d.call("status")
    assert all(abs(s - 500.0) < 3.0 for s in st["homing"]["stroke_mm"])  # both stops of every axis found
    # FERROR's allowance as the loop holds it: derived from the rig quantities (auto), 10.56 mm unidentified
    assert st["following_error"]["derived"] is True and st["following_error"]["per_mm_s"] == 0.05
    assert abs(st["following_error"]["min_mm"] - 10.557) < 0.01
    tel = telemetry.read(rec["telemetry"])
    assert tel.drops == 0 and set(np.unique(tel["layer"][tel["extrude"] > 0.5]).astype(int)) == {0, 1, 2}
    fe = np.array(rec["summary"]["following_error_max_mm"])
    assert fe.max() < 3.0  # never near the FERROR trip
    # how near each plausibility check came to a trip over the path, in the summary and its printout
    from pneu.rt.states import MARGIN_NAMES
    m = rec["summary"]["plausibility_margins"]
    assert list(m) == list(MARGIN_NAMES) and all(0.0 <= v < 1.0 for v in m.values()) and max(m.values()) > 0.1
    top = max(m, key=m.get)
    assert f"plausibility: closest to a trip {top} {m[top]:.2f}" in out.out
    # the simulated rig's compiled plant and the controller live in the loop process only: neither the API
    # process nor the preparation process maps the JIT compiler's library (~60-80 MB each, bench_stream)
    kids = subprocess.run(["pgrep", "-P", str(d.proc.pid)], capture_output=True, text=True).stdout.split()
    maps = {pid: Path(f"/proc/{pid}/maps").read_text() for pid in [str(d.proc.pid)] + kids}
    with_llvm = [pid for pid, text in maps.items() if "libllvmlite" in text]
    assert st["rt"]["api_pid"] == d.proc.pid and len(kids) == 2  # the loop and the preparation process
    assert with_llvm == [str(st["rt"]["loop_pid"])]


def test_systemd_notify_ready_and_watchdog(tmp_path, monkeypatch, pneud):
    import socket
    path = str(tmp_path / "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(20)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "400000")  # pings every 0.2 s while the loop ticks
    d = pneud()
    got = []
    t_end = time.monotonic() + 20
    while time.monotonic() < t_end and sum(m == b"WATCHDOG=1" for m in got) < 3:
        got.append(srv.recv(200))
    assert got[0].startswith(b"READY=1\nSTATUS=listening on " + d.endpoint.encode())
    assert sum(m == b"WATCHDOG=1" for m in got) >= 3
    srv.close()


def test_print_sim_embedded_daemon(capsys):
    rc = pneuctl(["print", "--sim", "--fast", "sample:circle", "--quiet"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "job 1 (circle): done" in out.out


def test_path_streams_through_a_small_ring_exactly(pneud, cfg, kin):
    """A path 7x longer than the shared ring and the spool: the loop executes exactly the samples of the
    whole-job build, in order, though the preparation process built them group by group while it printed."""
    from pneu.control import trajectory
    d = pneud(STREAMED)
    d.home()
    d.wait(lambda s: not s["moving"], 60, "park")
    job = samples.load("circle", cfg)
    res = d.call("submit", {"name": "ring"}, frames=[json.dumps(job.to_dict()).encode()])
    d.wait(lambda s: d.job(res["job_id"])["state"] in ("done", "failed"), 120, "print")
    rec = d.job(res["job_id"])
    assert rec["state"] == "done", rec["message"]
    traj = trajectory.build(samples.load("circle", cfg), cfg, kin)
    assert traj.n > 7 * 1024
    tel = telemetry.read(rec["telemetry"])
    idx = tel["index"]
    # virtual clock, rate 1: the index advances by exactly 1 per tick over approach + job
    assert np.all(np.diff(idx) == 1.0)
    # the job starts at the park pose (no approach move): tick k of the run executes sample k (sample 0
    # is the hold pose the run starts from; the final sample is the hold the loop stays at)
    k = idx.astype(int)
    assert k[0] == 1 and k[-1] == traj.n - 2 and len(k) == traj.n - 2
    q_ref = tel.columns("q_ref_a", "q_ref_b", "q_ref_c")
    assert np.abs(q_ref - traj.q_mm[k]).max() < 1e-9  # sample for sample the prepared path
    assert np.array_equal(tel["extrude"] > 0.5, traj.extrude[k])


def test_sigterm_mid_print_stops_cleanly_and_journals(pneud, cfg):
    d = pneud()
    d.home()
    res = d.call("submit", {"name": "c"}, frames=[_job_bytes(cfg, "cuboid")], timeout_s=60)
    d.wait(lambda s: s["state"] == "PRINTING" and s["job"] and s["job"]["percent"] > 5, 60, "printing")
    loop_pid = d.call("status")["rt"]["loop_pid"]
    d.proc.send_signal(signal.SIGTERM)
    assert d.proc.wait(20) == 0  # a clean stop, not a crash
    with pytest.raises(ProcessLookupError):
        os.kill(loop_pid, 0)
    journal = json.loads((d.state_dir / "journal.json").read_text())
    rec = {r["id"]: r for r in journal["jobs"]}[res["job_id"]]
    assert rec["state"] == "interrupted" and rec["layer"] >= 1 and "--resume" in rec["message"]
    assert "job 1 interrupted" in d.log_text()


def test_full_rate_samples_on_request(pneud):
    from pneu.daemon.client import subscribe
    from pneu.rt.shm import TEL_FIELDS
    d = pneud()
    st = d.call("status")
    sub = subscribe(st["endpoints"]["telemetry"], topics=(b"samples",))
    time.sleep(0.3)  # let the subscription reach the publisher
    assert d.call("stream", {"on": True})["stream"] is True
    seqs = []
    t_end = time.monotonic() + 10
    while len(seqs) < 5000 and time.monotonic() < t_end:
        if sub.poll(1000):
            topic, hdr, body = sub.recv_multipart()
            h = json.loads(hdr)
            assert topic == b"samples" and h["fields"] == list(TEL_FIELDS)
            rows = np.frombuffer(body, dtype="<f8").reshape(h["n"], len(TEL_FIELDS))
            assert rows[0, 0] == h["first_seq"]
            seqs.extend(rows[:, 0].tolist())
    d.call("stream", {"on": False})
    sub.close()
    assert len(seqs) >= 5000 and np.all(np.diff(seqs) == 1)  # every tick, in order, none lost
