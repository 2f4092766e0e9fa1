#!/usr/bin/env python3
"""pneu-web beside a printing pneud: is the loop any worse with 10 browsers watching than with none?

    bench/bench_web.py [--phase-s 15] [--rounds 2] [--clients 10]

A real pneud on the simulated rig (real-time clock, the rig's configuration with its loop at SCHED_FIFO
but, on this shared 2-core machine, neither pinned nor spinning) homes and prints a long job of stacked
circles, with pneu-web running beside it. The run alternates phases of ``--phase-s`` seconds: "none" (no
browser connected) and "10 clients" (``--clients`` browser-like WebSocket clients, in a separate process,
each receiving every push: status and the decimated points, as the page does), ``--rounds`` times, so a
drift of the machine's load hits both alike. Full-rate samples are streamed in both phases, since the
benchmark itself reads them. Per phase, from the job's full-rate telemetry (every tick): tick compute
(HAL read -> HAL write) and wake-up lateness p50/p99/max; the status round trip measured by a pneuctl-like
client at 20 Hz; pneu-web's own CPU time (utime + stime from /proc). Medians over the rounds, side by
side, with the ratio clients/none. The machine's load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from pneud_run import NOTE, circles_job, start_pneud, stop_pneud, timing_config, wait_homed  # noqa: E402

from pneu import config  # noqa: E402
from pneu.daemon import telemetry  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# ---------------------------------------------------------------------- the browser-like clients
async def _clients(url: str, n: int, duration_s: float) -> dict:
    import aiohttp
    counts = [[0, 0] for _ in range(n)]  # messages, points after the first second
    settle_s = 1.0  # a new browser first gets the whole plot window at once: not the steady rate

    async def one(k, session):
        async with session.ws_connect(url + "/ws") as ws:
            t_start = time.monotonic()
            t_end = t_start + duration_s
            while time.monotonic() < t_end:
                try:
                    msg = await ws.receive(timeout=max(0.05, t_end - time.monotonic()))
                except asyncio.TimeoutError:
                    break
                if msg.type != aiohttp.WSMsgType.TEXT:
                    break
                m = json.loads(msg.data)  # the page parses every message too
                if time.monotonic() - t_start >= settle_s:
                    counts[k][0] += 1
                    counts[k][1] += len(m.get("points", {}).get("t_s", ()))

    async with aiohttp.ClientSession() as session:
        await asyncio.gather(*(one(k, session) for k in range(n)))
    span = duration_s - settle_s
    return {"messages_per_s": [c[0] / span for c in counts], "points_per_s": [c[1] / span for c in counts]}


def clients_main(url: str, n: int, duration_s: float) -> None:
    print(json.dumps(asyncio.run(_clients(url, n, duration_s))), flush=True)


# ---------------------------------------------------------------------- the run
def pct(x):
    x = np.asarray(x, dtype=float)
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--phase-s", type=float, default=15.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--clients-only", nargs=3, metavar=("URL", "N", "SECONDS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.clients_only:
        clients_main(args.clients_only[0], int(args.clients_only[1]), float(args.clients_only[2]))
        return 0

    cfg = config.load()
    tmp = Path(tempfile.mkdtemp(prefix="pneu-bench-web-"))
    cfg_path, _ = timing_config(tmp, rt_cpu=-1, spin_s=0.0)
    print(f"note: {NOTE}; loop at SCHED_FIFO, rt_cpu -1, spin_s 0 (shared machine)")
    pneud, log, client = start_pneud(tmp, cfg_path, "--start", "home")
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    weblog = open(tmp / "web.log", "w")
    web = subprocess.Popen([sys.executable, "-m", "pneu.web.main", "--runtime-dir", str(tmp), "--port", str(port),
                            "--config", str(cfg_path)], stdout=weblog, stderr=subprocess.STDOUT, cwd=REPO)
    try:
        wait_homed(client)
        total_s = 2 * args.rounds * args.phase_s + 30.0
        layers = int(np.ceil(total_s / 3.2)) + 2  # ~3.4 s per 629-point layer of r = 50 mm (bench_daemon)
        job = circles_job("bench-web", layers, 629, 50.0, cfg.bed.z_mm, 0.3)
        job_id = client.call("submit", {"name": "bench-web"}, frames=[json.dumps(job).encode()], timeout_s=120)["job_id"]
        while client.call("status")["state"] != "PRINTING":
            time.sleep(0.05)
        client.call("stream", {"on": True})  # in both phases: the benchmark itself reads the samples
        time.sleep(2.0)
        phases = []
        for r in range(args.rounds):
            for kind in ("none", "clients"):
                probe = None
                if kind == "clients":
                    probe = subprocess.Popen([sys.executable, __file__, "--clients-only", url, str(args.clients),
                                              str(args.phase_s + 1.0)], stdout=subprocess.PIPE, cwd=REPO)
                    time.sleep(1.0)  # connected, first window sent
                st = client.call("status")
                tick0, c0, t0 = st["loop"]["ticks"], cpu_s(web.pid), time.monotonic()
                rtt = []
                while time.monotonic() - t0 < args.phase_s:
                    a = time.perf_counter()
                    st = client.call("status")
                    rtt.append((time.perf_counter() - a) * 1e3)
                    if st["state"] != "PRINTING":
                        raise SystemExit(f"the print ended: {st['state']} {st['fault']}")
                    time.sleep(0.05)
                tick1, c1, t1 = st["loop"]["ticks"], cpu_s(web.pid), time.monotonic()
                ph = {"kind": kind, "ticks": (tick0, tick1), "rtt": rtt, "web_cpu": (c1 - c0) / (t1 - t0)}
                if probe is not None:
                    out, _ = probe.communicate(timeout=60)
                    ph["clients"] = json.loads(out)
                phases.append(ph)
        client.call("abort")
        while {r["id"]: r for r in client.call("jobs")["jobs"]}[job_id]["state"] not in ("aborted", "done", "failed"):
            time.sleep(0.1)
        rec = {r["id"]: r for r in client.call("jobs")["jobs"]}[job_id]
        tel = telemetry.read(rec["telemetry"])
        seq = tel["seq"]
        load = os.getloadavg()
        print(f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
              f"{args.rounds} rounds of {args.phase_s:g} s per phase; telemetry drops {tel.drops}")
        rows = {}
        for ph in phases:
            sel = (seq >= ph["ticks"][0]) & (seq < ph["ticks"][1])
            comp, late = pct(tel["compute_us"][sel]), pct(tel["late_us"][sel])
            rt = pct(ph["rtt"])
            row = {"compute p50 us": comp["p50"], "compute p99 us": comp["p99"], "compute max us": comp["max"],
                   "lateness p50 us": late["p50"], "lateness p99 us": late["p99"], "lateness max us": late["max"],
                   "status p50 ms": rt["p50"], "status p99 ms": rt["p99"], "pneu-web CPU %": 100 * ph["web_cpu"],
                   "ticks": int(sel.sum())}
            if "clients" in ph:
                row["msgs/s per client"] = float(np.median(ph["clients"]["messages_per_s"]))
                row["points/s per client"] = float(np.median(ph["clients"]["points_per_s"]))
            rows.setdefault(ph["kind"], []).append(row)
        keys = list(rows["clients"][0])
        print(f"{'quantity':<22} {'none':>10} {str(args.clients) + ' clients':>12} {'ratio':>7}   (median of rounds)")
        for k in keys:
            a = float(np.median([r[k] for r in rows["none"]])) if k in rows["none"][0] else float("nan")
            b = float(np.median([r[k] for r in rows["clients"]]))
            ratio = b / a if a and np.isfinite(a) else float("nan")
            print(f"{k:<22} {a:>10.3f} {b:>12.3f} {ratio:>7.2f}")
        print("per round: " + json.dumps(rows))
        return 0
    finally:
        web.send_signal(signal.SIGINT)
        try:
            web.wait(10)
        except subprocess.TimeoutExpired:
            web.kill()
        stop_pneud(client, pneud, log)
        weblog.close()


if __name__ == "__main__":
    sys.exit(main())
