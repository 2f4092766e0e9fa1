#!/usr/bin/env python3
"""Simulated-rig speed without a controller (issue 4 target: >= 50x real time, a 70 s print < 1.5 s).

Numbers, each the median of several runs of 10 s of plant time with moving valve commands:
- plant: the plant kernel alone, one call per 1 ms tick (10 sub-steps of 0.1 ms each), no sensors or DAC;
- hal:   the whole per-tick path a control loop pays, SimHal.read() + SimHal.write() (calibration included);
- hal+truth: read() + write() + the true platform position per tick, once through platform_mm_into()
  (the allocation-free accessor for logs) and once through truth()["platform_mm"] (the full ground truth);
- first call: time of the first kernel call in this process (JIT compile, or loading numba's disk cache).
Both plant families side by side, interleaved run by run: "mismatched" (LuGre / ISO 6358, pneu.sim.plant)
and "stiction-mismatched" (stick-slip / orifice, pneu.sim.stiction), with the second's ratio to the first.
Wall-clock medians on a shared 2-core machine; CPU time (time.process_time) is printed alongside because
other jobs share the cores, and the load average is printed with them.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time

import numpy as np

from pneu import config
from pneu.sim.backend import SimHal

TICKS = 10_000           # 10 s of plant time per run
TRUTH_TICKS = 2_000      # truth() is slow; 2 s of plant time is enough for its median
PRINT_S = 70.0           # the reference job length of the target


def _commands(n):
    t = np.arange(n) * 1e-3
    phase = np.array([0.0, 2.1, 4.2])
    return 5.0 + 0.8 * np.sin(2 * np.pi * 0.7 * t[:, None] + phase)


def _timed(fn, n):
    w0, c0 = time.perf_counter(), time.process_time()
    fn(n)
    return (time.perf_counter() - w0) / n * 1e6, (time.process_time() - c0) / n * 1e6


PROFILES = ("mismatched", "stiction-mismatched")


def _cases(profile: str):
    cfg = config.default()
    t0 = time.perf_counter()
    hal = SimHal(cfg, profile=profile, seed=1, start="home")
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    hal.write([5.0, 5.0, 5.0], False)   # first kernel call: compile or load from cache
    first_call_s = time.perf_counter() - t0
    hal.read()
    u = _commands(TICKS)
    u_v, step, n_sub, read, write = hal._u_v, hal._step, hal.n_sub, hal.read, hal.write
    log = np.zeros((TICKS, 3))

    def plant(n):
        for k in range(n):
            u_v[:] = u[k]           # command straight into the plant's DAC voltage buffer
            step(n_sub)

    def hal_path(n):
        for k in range(n):
            read()
            write(u[k], False)

    def hal_platform_into(n):
        into = hal.platform_mm_into
        for k in range(n):
            read()
            write(u[k], False)
            into(log[k])

    def hal_truth(n):
        truth = hal.truth
        for k in range(n):
            read()
            write(u[k], False)
            log[k] = truth()["platform_mm"]

    cases = (("plant", plant, TICKS), ("hal", hal_path, TICKS), ("hal+platform_mm_into", hal_platform_into, TICKS),
             ("hal+truth()", hal_truth, TRUTH_TICKS))
    return hal, cases, first_call_s


def main(repeats: int = 5) -> dict:
    made = {p: _cases(p) for p in PROFILES}
    times = {(p, name): ([], []) for p in PROFILES for name, _, _ in made[p][1]}
    load = []
    for _ in range(repeats):
        load.append(os.getloadavg()[0])
        for p in PROFILES:           # interleaved, so both families see the same machine load
            for name, fn, n in made[p][1]:
                wall, cpu = _timed(fn, n)
                times[(p, name)][0].append(wall)
                times[(p, name)][1].append(cpu)
    out = {}
    for p in PROFILES:
        hal, cases, first_call_s = made[p]
        out[p] = _summary(p, hal, {name: times[(p, name)] for name, _, _ in cases}, first_call_s, load, repeats)
        hal.close()
    base, other = PROFILES
    for name in out[base]["cases"]:
        a, b = out[base]["cases"][name], out[other]["cases"][name]
        print(f"sim {name:21s}: {other} / {base} = {b['cpu_us_per_tick'] / a['cpu_us_per_tick']:.2f}x cpu, "
              f"{b['us_per_tick'] / a['us_per_tick']:.2f}x wall")
    return out


def _summary(profile, hal, times, first_call_s, load, repeats) -> dict:
    residual = hal.truth()["constraint_residual_m"]
    res = {}
    for name, (wall, cpu) in times.items():
        per_tick_us = statistics.median(wall)
        cpu_us = statistics.median(cpu)
        res[name] = {"us_per_tick": per_tick_us, "cpu_us_per_tick": cpu_us,
                     "x_real_time": 1e3 / per_tick_us, "x_real_time_cpu": 1e3 / cpu_us,
                     "print_70s_s": per_tick_us * 1e-6 * PRINT_S * 1e3}
    out = {"cases": res, "first_call_s": first_call_s, "substeps_per_tick": hal.n_sub,
           "constraint_residual_m": residual, "load_average_1min": load}
    print(f"-- {profile}")
    for name in times:
        r = res[name]
        print(f"sim {name:21s}: {r['us_per_tick']:6.1f} us/tick wall ({r['cpu_us_per_tick']:5.1f} cpu)  "
              f"{r['x_real_time']:5.1f}x real time wall ({r['x_real_time_cpu']:5.1f}x cpu)  "
              f"70 s print in {r['print_70s_s']:.2f} s wall  (median of {repeats})")
    print(f"sim: {hal.n_sub} sub-steps per 1 ms tick; first kernel call {first_call_s:.2f} s (compile or cache load); "
          f"constraint residual {residual:.1e} m; 1-min load average during the runs "
          f"{min(load):.2f}-{max(load):.2f} on {os.cpu_count()} cores")
    return out


if __name__ == "__main__":
    json.dump(main(), sys.stdout if "--json" in sys.argv else open("/dev/null", "w"))
