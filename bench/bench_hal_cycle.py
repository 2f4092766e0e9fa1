#!/usr/bin/env python3
"""One full PciHal read + write cycle on the register emulators: Python-side cost per tick (issue 7 target <= 150 us).

A tick is read() (latch 3 counters, scan 6 pressures with tag checks, DI) plus write() (3 codes + strobe; the
extruder toggles every 100 ticks so the DO path is exercised). The emulators' own work is included, so this is
an upper bound on the Python cost with cards. Printed: median and p99 per cycle, with the emulators' access log
off (as a daemon would run) and on (as the tests run), and the register accesses per tick.

Also printed: the measured cost of one 2-byte pread on a tmpfs file, times the I/O-port accesses per tick, as an
estimate of the syscall share on the real cards (each I/O-port register access is one pread/pwrite through sysfs;
the kernel's port access itself is not included).
"""

from __future__ import annotations

import gc
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np

from pneu import config
from pneu.drivers.pcihal import EmulatedPciHal


def cycle_times(log: bool, n: int = 20000, warmup: int = 500) -> tuple[np.ndarray, int]:
    cfg = config.default()
    hal = EmulatedPciHal(cfg, analog_in=None, log=log)
    hal.cards.ai.input_v[:6] = [3.0, 2.0, 3.1, 2.1, 3.2, 2.2]
    hal.start()
    ctr = hal.cards.counter
    valves = np.array([5.5, 4.5, 5.2])
    times = np.empty(n)
    perf = time.perf_counter
    gc.disable()  # as the daemon's loop does: no collector pauses inside a tick
    try:
        for i in range(warmup + n):
            ctr.move(0, 3)
            t0 = perf()
            hal.read()
            hal.write(valves, (i // 100) & 1 == 1)
            t1 = perf()
            if i >= warmup:
                times[i - warmup] = t1 - t0
            if log and i % 1000 == 0:
                hal.cards.clear_logs()
        hal.cards.clear_logs()
        hal.read()
        hal.write(valves, False)
        accesses = sum(len(r.log or []) for r in (hal.cards.ao, hal.cards.ai, hal.cards.counter.mite,
                                                  hal.cards.counter.tio))
        io_accesses = sum(len(r.log or []) for r in (hal.cards.ao, hal.cards.ai))
    finally:
        gc.enable()
        hal.close()
    return times * 1e6, (accesses, io_accesses)


def pread_cost_us(n: int = 20000) -> float:
    with tempfile.NamedTemporaryFile(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as fh:
        fh.write(bytes(32))
        fh.flush()
        fd = os.open(fh.name, os.O_RDWR)
        try:
            samples = []
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(n):
                    os.pread(fd, 2, 6)
                samples.append((time.perf_counter() - t0) / n * 1e6)
        finally:
            os.close(fd)
    return statistics.median(samples)


def main() -> dict:
    res = {}
    for log in (False, True):
        t, (accesses, io_accesses) = cycle_times(log)
        key = "log_on" if log else "log_off"
        res[key] = {"median_us": float(np.median(t)), "p90_us": float(np.percentile(t, 90)),
                    "p99_us": float(np.percentile(t, 99)), "cycles": len(t)}
        print(f"hal cycle (read+write, emulators, access log {'on ' if log else 'off'}): "
              f"median {res[key]['median_us']:.1f} us  p90 {res[key]['p90_us']:.1f} us  p99 {res[key]['p99_us']:.1f} us"
              f"  over {len(t)} cycles (target <= 150 us; p99 includes preemption on a loaded machine)")
    res["register_accesses_per_tick"] = accesses
    res["io_port_accesses_per_tick"] = io_accesses
    res["pread_2_bytes_us"] = pread_cost_us()
    print(f"register accesses per tick: {accesses} ({io_accesses} on the I/O-port cards); one 2-byte pread "
          f"{res['pread_2_bytes_us']:.2f} us -> ~{io_accesses * res['pread_2_bytes_us']:.0f} us of syscalls "
          f"per tick on the real cards (estimate)")
    return res


if __name__ == "__main__":
    out = main()
    if "--json" in sys.argv:
        json.dump(out, sys.stdout)
