#!/usr/bin/env python3
"""pneud on the simulated rig in real time: tick lateness and compute time, status round trip.

    bench/bench_daemon.py [--duration 600]

A real pneud (two processes, SCHED_FIFO when permitted) homes the simulated rig and prints a long job
of stacked circles; a third of the way in, a 100,000-point job is submitted and validated and its
trajectory prepared while the first one prints; `status` is polled at 100 Hz all along. Reported from
the printing job's full-rate telemetry (every tick of the job): wake-up lateness p50/p99/p99.9/max,
tick compute (HAL read -> HAL write, plant included) p50/p99/max, late and missed ticks; and the status
round-trip percentiles measured by the client, also split out for the preparation window.
Targets (issue 6): lateness p99.9 <= 150 us, max <= 1 ms on an idle machine; compute p99 <= 150 us;
status p99 <= 5 ms. This machine is shared: the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from pneu import config  # noqa: E402
from pneu.daemon import telemetry  # noqa: E402
from pneu.daemon.client import Client  # noqa: E402
from pneud_run import circles_job, start_pneud, stop_pneud, timing_config, wait_homed  # noqa: E402


def pct(x, qs=(50, 99, 99.9)):
    x = np.asarray(x, dtype=float)
    return {f"p{q:g}": round(float(np.percentile(x, q)), 1) for q in qs} | {"max": round(float(x.max()), 1)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of printing measured (default 600)")
    ap.add_argument("--spin-us", type=float, default=None, help="override daemon.spin_s (us)")
    ap.add_argument("--rt-cpu", type=int, default=None, help="override daemon.rt_cpu (-1 = no pinning)")
    args = ap.parse_args()
    cfg = config.load()
    tmp = Path(tempfile.mkdtemp(prefix="pneu-bench-"))
    print("note: daemon.watchdog_max_gap_s relaxed to 5 s and limits.following_error_min_mm to 30 mm for this "
          "measurement of timing (gaps are reported below)")
    keys = {}
    if args.spin_us is not None:
        keys["spin_s"] = args.spin_us * 1e-6
    if args.rt_cpu is not None:
        keys["rt_cpu"] = args.rt_cpu
    cfg_path, doc = timing_config(tmp, **keys)
    print(f"daemon.spin_s {doc['daemon']['spin_s'] * 1e6:g} us, daemon.rt_cpu {doc['daemon']['rt_cpu']}")
    proc, log, client = start_pneud(tmp, cfg_path, "--clock", "realtime")
    try:
        wait_homed(client, tries=600)
        time.sleep(8.0)  # the park move
        from pneu import job as jobmod
        from pneu.control import trajectory
        from pneu.kinematics import DeltaKinematics
        two = jobmod.from_dict(circles_job("probe", 2, 629, 50.0, cfg.bed.z_mm, 0.3))
        per_layer_s = trajectory.build(two, cfg, DeltaKinematics.from_config(cfg)).duration_s / 2
        # 1.5x: the per-layer estimate of a 2-layer job includes its approach; the run is aborted at the end
        layers = int(np.ceil(1.5 * (args.duration + 20.0) / per_layer_s)) + 1
        long_job = circles_job("bench-long", layers, 629, 50.0, cfg.bed.z_mm, 0.3)
        res = client.call("submit", {"name": "bench-long"}, frames=[json.dumps(long_job).encode()], timeout_s=120)
        long_id = res["job_id"]
        while client.call("status")["state"] != "PRINTING":
            time.sleep(0.05)
        big = json.dumps(circles_job("bench-100k", 20, 5000, 60.0, cfg.bed.z_mm, 0.3)).encode()
        rtt, t_rtt = [], []
        t0 = time.monotonic()
        submitted = prep_start = prep_end = stopped = None
        big_id = None
        next_poll = t0
        while time.monotonic() - t0 < args.duration:
            now = time.monotonic()
            if submitted is None and now - t0 > args.duration / 3:
                prep_start = time.monotonic()
                # from a thread would be the same: the daemon answers status while it validates this
                client2 = Client(f"ipc://{tmp}/cmd.sock", 300.0)
                client2.sock.send_multipart([json.dumps({"v": 1, "id": 1, "cmd": "submit",
                                                         "args": {"name": "bench-100k"}}).encode(), big])
                submitted = client2
            if submitted is not None and big_id is None and submitted.sock.poll(0):
                big_id = json.loads(submitted.sock.recv())["result"]["job_id"]
            if big_id is not None and prep_end is None:
                pass
            a = time.perf_counter()
            st = client.call("status")
            rtt.append((time.perf_counter() - a) * 1e3)
            t_rtt.append(now - t0)
            if st["state"] != "PRINTING":  # report what was measured up to here, and why it ended
                stopped = f"{st['state']} after {now - t0:.1f} s: {st['fault']['message'] if st['fault'] else ''}"
                break
            if big_id is not None and prep_end is None:
                rec = {r["id"]: r for r in st and client.call("jobs")["jobs"]}[big_id]
                if rec["state"] == "queued":
                    prep_end = time.monotonic()
            next_poll += 0.01
            time.sleep(max(0.0, next_poll - time.monotonic()))
        status = client.call("status")
        if stopped is None:
            client.call("abort")
        while {r["id"]: r for r in client.call("jobs")["jobs"]}[long_id]["state"] not in ("aborted", "done", "failed"):
            time.sleep(0.1)
        rec = {r["id"]: r for r in client.call("jobs")["jobs"]}[long_id]
        tel = telemetry.read(rec["telemetry"])
        printing = tel["state"] == 3
        late, comp = tel["late_us"][printing], tel["compute_us"][printing]
        own = comp - tel["read_us"][printing]  # the daemon's share: controller, checks, rings
        rtt = np.array(rtt)
        t_rtt = np.array(t_rtt)
        in_prep = (t_rtt >= (prep_start or 0) - t0) & (t_rtt <= ((prep_end or time.monotonic()) - t0))
        print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} "
              f"{os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}; SCHED_FIFO {status['rt']['sched_fifo']}, "
              f"mlockall {status['rt']['mlockall']}")
        print(f"printing ticks recorded {printing.sum()} (telemetry drops {tel.drops}), duration {args.duration:g} s")
        if stopped:
            print(f"the print ended early: {stopped} (the numbers below cover the run up to there)")
        print(f"tick wake-up lateness us: {pct(late)}  (target p99.9 <= 150, max <= 1000)")
        print(f"tick compute us (read->write, plant incl.): {pct(comp)}  (target p99 <= 150)")
        print(f"tick compute us without hal.read (controller + safety + rings): {pct(own)}")
        print(f"late ticks (> {cfg.daemon.late_threshold_s * 1e6:g} us) {int((late > cfg.daemon.late_threshold_s * 1e6).sum())}, "
              f"missed ticks (whole run) {status['loop']['missed_ticks']}, max gap {status['loop']['max_gap_us']} us")
        print(f"status round trip ms ({len(rtt)} polls at 100 Hz): {pct(rtt)}  (target p99 <= 5)")
        if prep_end:
            print(f"100k-point job: validated + prepared in {prep_end - prep_start:.2f} s while printing; "
                  f"status round trip ms in that window: {pct(rtt[in_prep])}")
        print(f"median lateness {np.median(late):.1f} us, median compute {np.median(comp):.1f} us, "
              f"median status {np.median(rtt):.3f} ms")
        return 0 if stopped is None else 1
    finally:
        stop_pneud(client, proc, log)


if __name__ == "__main__":
    sys.exit(main())
