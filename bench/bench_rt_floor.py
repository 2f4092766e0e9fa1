#!/usr/bin/env python3
"""The machine's own wake-up floor: a bare Python loop with nothing in it, for comparison with pneud.

    bench/bench_rt_floor.py [--seconds 20] [--rounds 3] [--spin-us 0,300]

Each round runs one loop per spin setting (alternating, so slow drifts of a shared machine hit both):
clock_nanosleep(TIMER_ABSTIME) to each 1 ms deadline through pneu.rt.linux (waking ``spin`` early and
spinning to it when spin > 0), SCHED_FIFO + mlockall + pinned to the last CPU when permitted, ~300
Python operations of work per tick. It prints the wake-up lateness percentiles per run and the
median over rounds. pneud cannot wake better than this loop does on the same machine: bench_daemon.py's
lateness tail beyond this floor is the daemon's, the rest is the machine's (on this project's VM the
hypervisor stalls even SCHED_FIFO for milliseconds).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def one(seconds: float, spin_us: float) -> dict:
    sys.path.insert(0, str(REPO))
    from pneu.rt import linux
    linux.lock_memory()
    fifo, _ = linux.set_fifo(80)
    linux.set_affinity((os.cpu_count() or 1) - 1)
    n = int(seconds * 1000)
    late = np.empty(n, dtype=np.int64)
    period = 1_000_000
    spin_ns = int(spin_us * 1000)
    d = linux.monotonic_ns() + period
    for k in range(n):
        linux.wait_until_ns(d, spin_ns)
        late[k] = linux.monotonic_ns() - d
        x = 0
        for j in range(300):
            x += j
        d += period
        behind = linux.monotonic_ns() - d
        if behind > 0:  # skip missed deadlines as pneud does
            d += (behind // period + 1) * period
    us = late / 1e3
    return {"fifo": fifo, "p50": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "p99.9": float(np.percentile(us, 99.9)), "max": float(us.max())}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--spin-us", default="0,300")
    ap.add_argument("--child", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        r = one(args.seconds, args.child)
        print(" ".join(f"{k}={v}" for k, v in r.items()))
        return 0
    spins = [float(s) for s in args.spin_us.split(",")]
    res: dict[float, list[dict]] = {s: [] for s in spins}
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    for r in range(args.rounds):
        for s in spins:  # a fresh process per run: its own scheduling class and page locks
            out = subprocess.run([sys.executable, __file__, "--seconds", str(args.seconds), "--child", str(s)],
                                 capture_output=True, text=True, check=True).stdout.split()
            d = {k: (v == "True" if k == "fifo" else float(v)) for k, v in (w.split("=") for w in out)}
            res[s].append(d)
            print(f"round {r + 1} spin {s:g} us: SCHED_FIFO {d['fifo']}, lateness p50 {d['p50']:.1f} "
                  f"p99 {d['p99']:.1f} p99.9 {d['p99.9']:.1f} max {d['max']:.0f} us", flush=True)
    for s in spins:
        med = {k: float(np.median([d[k] for d in res[s]])) for k in ("p50", "p99", "p99.9", "max")}
        print(f"spin {s:g} us, median of {args.rounds} runs of {args.seconds:g} s: p50 {med['p50']:.1f} "
              f"p99 {med['p99']:.1f} p99.9 {med['p99.9']:.1f} max {med['max']:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
