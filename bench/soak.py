#!/usr/bin/env python3
"""Soak (issue 8 item 6, `make soak`, not CI): jobs back to back on the simulated rig in real time.

    bench/soak.py [--minutes 30] [--fuzz 100000] [--job sample:circle] [--seed 1]

A real pneud (``--hal sim --clock realtime``, two processes, SCHED_FIFO when permitted) homes once, then
prints the job again and again until the time is up, while one thread polls ``status`` at 100 Hz
(round-trip times) and another sends ``--fuzz`` bad requests (tests/faults/fuzz.py) spread over the
run, each of which must come back as an error. At the end it prints a table: jobs done / failed,
faults, late and missed ticks, lateness percentiles and the longest tick gap (from the loop's own
statistics), the status round trip, the fuzz count and its failures, and the resident memory of the
API, loop and preparation processes at the start (after homing) and at the end.
Exit code 0 when no job failed, no fault tripped, every bad request got its error and every status
poll was answered.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "faults"))

from pneu.daemon.client import Client, DaemonError  # noqa: E402


def rss_kib(pid: int) -> int:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


def children(pid: int) -> list[int]:
    try:
        return [int(p) for p in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    except OSError:
        return []


class Poller(threading.Thread):
    """status at 100 Hz on its own socket; records round trips (ms) and unanswered polls."""

    def __init__(self, endpoint: str, rate_hz: float = 100.0):
        super().__init__(daemon=True)
        self.endpoint, self.dt = endpoint, 1.0 / rate_hz
        self.rtt_ms: list[float] = []
        self.lost = 0
        self.stop = False

    def run(self):
        c = Client(self.endpoint, 2.0)
        nxt = time.monotonic()
        while not self.stop:
            t0 = time.perf_counter()
            try:
                c.call("status")
                self.rtt_ms.append((time.perf_counter() - t0) * 1e3)
            except DaemonError:
                self.lost += 1
            nxt += self.dt
            time.sleep(max(0.0, nxt - time.monotonic()))
        c.close()


class Fuzzer(threading.Thread):
    """``count`` bad requests spread evenly over ``seconds``, in batches of 50; counts wrong replies."""

    def __init__(self, endpoint: str, count: int, seconds: float, seed: int):
        super().__init__(daemon=True)
        self.endpoint, self.count, self.seconds, self.seed = endpoint, count, seconds, seed
        self.sent = 0
        self.wrong = 0
        self.unanswered = 0
        self.stop = False

    def run(self):
        import zmq
        from fuzz import BadRequests
        gen = BadRequests(self.seed, exclude=("order",))  # pause/abort are valid mid-print
        s = zmq.Context.instance().socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(self.endpoint)
        batch = 50
        period = self.seconds * batch / max(self.count, 1)
        nxt = time.monotonic()
        while self.sent < self.count and not self.stop:
            n = min(batch, self.count - self.sent)
            for _ in range(n):
                s.send_multipart(gen.next()[1])
            self.sent += n
            for _ in range(n):
                if not s.poll(10000):
                    self.unanswered += 1
                    continue
                rep = json.loads(s.recv_multipart()[1])
                if rep.get("ok") is not False or rep["error"]["code"] == "internal":
                    self.wrong += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        s.close()


def home(client, faults: list, attempts: int = 3):
    """Home (reset and retry after a fault, recording it); the READY status, or None."""
    for _ in range(attempts):
        client.call("home")
        while True:
            st = client.call("status")
            if st["homed"] and st["state"] == "READY" and not st["moving"]:
                return st
            if st["state"] == "FAULT":
                faults.append(st["fault"]["message"])
                client.call("reset")
                break
            time.sleep(0.2)
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--fuzz", type=int, default=100_000, help="bad requests sent over the run")
    ap.add_argument("--job", default="sample:circle")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    from pneu import config
    from pneu.cli.cmd_export import load_any
    cfg = config.default()
    job_bytes = json.dumps(load_any(args.job, cfg).to_dict()).encode()
    tmp = Path(tempfile.mkdtemp(prefix="pneu-soak-"))
    endpoint = f"ipc://{tmp}/cmd.sock"
    log = open(tmp / "pneud.log", "w")
    env = dict(os.environ)
    env.pop("PNEU_ENDPOINT", None)
    proc = subprocess.Popen([sys.executable, "-m", "pneu.daemon.main", "--hal", "sim", "--clock", "realtime",
                             "--start", "home", "--seed", str(args.seed), "--runtime-dir", str(tmp),
                             "--state-dir", str(tmp / "state")], stdout=log, stderr=subprocess.STDOUT,
                            cwd=REPO, env=env, start_new_session=True)
    client = Client(endpoint, 10.0)
    try:
        t_end = time.monotonic() + 60
        while True:
            try:
                client.call("ping", timeout_s=0.5)
                break
            except DaemonError:
                if time.monotonic() > t_end or proc.poll() is not None:
                    print(open(tmp / "pneud.log").read()[-2000:])
                    return 2
        print(f"soak: pneud up ({tmp}); homing ...", flush=True)
        homing_faults = []
        st = home(client, homing_faults)
        if st is None:
            print(f"soak: homing failed 3 times: {homing_faults}")
            return 1
        api_pid = st["rt"]["api_pid"]
        loop_pid = st["rt"]["loop_pid"]
        prep_pids = [p for p in children(api_pid) if p != loop_pid]
        pids = {"api": api_pid, "loop": loop_pid, **{f"prepare{i or ''}": p for i, p in enumerate(prep_pids)}}
        rss0 = {k: rss_kib(p) for k, p in pids.items()}
        ticks0 = st["loop"]
        seconds = args.minutes * 60.0
        poller = Poller(endpoint)
        fuzzer = Fuzzer(endpoint, args.fuzz, seconds * 0.95, args.seed)
        poller.start()
        fuzzer.start()
        t_stop = time.monotonic() + seconds
        done = failed = 0
        messages = []
        while time.monotonic() < t_stop:
            res = client.call("submit", {"name": f"soak{done + failed + 1}"}, frames=[job_bytes], timeout_s=60)
            jid = res["job_id"]
            while True:
                time.sleep(0.25)
                rec = {r["id"]: r for r in client.call("jobs")["jobs"]}[jid]
                if rec["state"] in ("done", "failed", "aborted", "interrupted", "cancelled"):
                    break
            if rec["state"] == "done":
                done += 1
            else:
                failed += 1
                messages.append(f"job {jid}: {rec['state']}: {rec.get('message')}")
                st = client.call("status")
                if st["state"] in ("FAULT", "ESTOP"):
                    client.call("reset")
                    if home(client, homing_faults) is None:
                        messages.append(f"homing failed 3 times: {homing_faults[-3:]}")
                        break
            print(f"soak: {time.monotonic() - (t_stop - seconds):7.0f} s  jobs done {done} failed {failed}  "
                  f"fuzz {fuzzer.sent}", flush=True)
        fuzzer.stop = True
        fuzzer.join(30)
        poller.stop = True
        poller.join(5)
        st = client.call("status")
        rss1 = {k: rss_kib(p) for k, p in pids.items()}
        lp = st["loop"]
        rtt = np.array(poller.rtt_ms) if poller.rtt_ms else np.zeros(1)
        rows = [
            ("duration", f"{args.minutes:g} min real time, job {args.job}"),
            ("jobs done / failed", f"{done} / {failed}"),
            ("faults / estops", f"{lp['faults']} / {lp['estops']}"),
            ("faults while homing", f"{len(homing_faults)}"),
            ("ticks", f"{lp['ticks'] - ticks0['ticks']}"),
            ("late ticks (> 0.5 ms)", f"{lp['late_ticks'] - ticks0['late_ticks']}"),
            ("missed ticks", f"{lp['missed_ticks'] - ticks0['missed_ticks']}"),
            ("lateness p50/p99/p99.9/max us", "/".join(str(lp["lateness_us"][k]) for k in ("p50", "p99", "p99.9", "max"))),
            ("longest tick gap", f"{lp['max_gap_us'] / 1e3:.2f} ms"),
            ("status polls / unanswered", f"{len(poller.rtt_ms)} / {poller.lost}"),
            ("status round trip p50/p99/max", f"{np.percentile(rtt, 50):.2f} / {np.percentile(rtt, 99):.2f} / "
                                              f"{rtt.max():.2f} ms"),
            ("bad requests sent / wrong / unanswered", f"{fuzzer.sent} / {fuzzer.wrong} / {fuzzer.unanswered}"),
            ("telemetry drops", f"{st['telemetry']['drops']}"),
        ]
        for k in pids:
            rows.append((f"RSS {k} start -> end", f"{rss0[k] / 1024:.1f} -> {rss1[k] / 1024:.1f} MiB "
                                                 f"({(rss1[k] - rss0[k]) / 1024:+.1f})"))
        w = max(len(r[0]) for r in rows)
        print("\n| measure | value |\n|---|---|")
        for k, v in rows:
            print(f"| {k:<{w}} | {v} |")
        for m in messages[:10] + [f"homing: {h}" for h in homing_faults[:5]]:
            print("  " + m)
        ok = failed == 0 and lp["faults"] == 0 and fuzzer.wrong == 0 and fuzzer.unanswered == 0 and poller.lost == 0
        return 0 if ok else 1
    finally:
        try:
            client.call("shutdown", timeout_s=2.0)
            proc.wait(10)
        except Exception:
            pass
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait(5)
        client.close()
        log.close()


if __name__ == "__main__":
    sys.exit(main())
