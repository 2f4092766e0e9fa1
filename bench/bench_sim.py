#!/usr/bin/env python3
"""Simulated-rig speed without a controller (issue 4 target: >= 50x real time, a 70 s print < 1.5 s).

Three numbers, each the median of several runs of 10 s of plant time with moving valve commands:
- plant: the numba sub-step kernel alone, one call per 1 ms tick (10 sub-steps of 0.1 ms each);
- hal:   the whole per-tick path a control loop pays, SimHal.read() + SimHal.write() (calibration included);
- first call: time of the first kernel call in this process (JIT compile, or loading numba's disk cache).
Wall-clock medians on a shared 2-core machine; CPU time is printed alongside because other jobs share it.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

from pneu import config
from pneu.sim.backend import SimHal

TICKS = 10_000           # 10 s of plant time per run
PRINT_S = 70.0           # the reference job length of the target


def _commands(n):
    t = np.arange(n) * 1e-3
    phase = np.array([0.0, 2.1, 4.2])
    return 5.0 + 0.8 * np.sin(2 * np.pi * 0.7 * t[:, None] + phase)


def main(repeats: int = 5) -> dict:
    cfg = config.default()
    t0 = time.perf_counter()
    hal = SimHal(cfg, profile="mismatched", seed=1, start="home")
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    hal.write([5.0, 5.0, 5.0], False)   # first kernel call: compile or load from cache
    first_call_s = time.perf_counter() - t0
    hal.read()
    u = _commands(TICKS)
    plant_wall, plant_cpu, hal_wall, hal_cpu = [], [], [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for k in range(TICKS):
            hal._u_v[:] = u[k]      # command straight into the plant's DAC voltage buffer
            hal._step(hal.n_sub)
        plant_wall.append(time.perf_counter() - w0)
        plant_cpu.append(time.process_time() - c0)
        w0, c0 = time.perf_counter(), time.process_time()
        for k in range(TICKS):
            hal.read()
            hal.write(u[k], False)
        hal_wall.append(time.perf_counter() - w0)
        hal_cpu.append(time.process_time() - c0)
    residual = hal.truth()["constraint_residual_m"]
    res = {}
    for name, wall, cpu in (("plant", plant_wall, plant_cpu), ("hal", hal_wall, hal_cpu)):
        per_tick_us = statistics.median(wall) / TICKS * 1e6
        cpu_us = statistics.median(cpu) / TICKS * 1e6
        res[name] = {"us_per_tick": per_tick_us, "cpu_us_per_tick": cpu_us,
                     "x_real_time": 1e3 / per_tick_us, "x_real_time_cpu": 1e3 / cpu_us,
                     "print_70s_s": per_tick_us * 1e-6 * PRINT_S * 1e3}
    res["first_call_s"] = first_call_s
    res["substeps_per_tick"] = hal.n_sub
    res["constraint_residual_m"] = residual
    for name in ("plant", "hal"):
        r = res[name]
        print(f"sim {name:5s}: {r['us_per_tick']:6.1f} us/tick wall ({r['cpu_us_per_tick']:5.1f} cpu)  "
              f"{r['x_real_time']:5.1f}x real time wall ({r['x_real_time_cpu']:5.1f}x cpu)  "
              f"70 s print in {r['print_70s_s']:.2f} s wall  (median of {repeats})")
    print(f"sim: {hal.n_sub} sub-steps per 1 ms tick; first kernel call {first_call_s:.2f} s (compile or cache load); "
          f"constraint residual {residual:.1e} m")
    hal.close()
    return res


if __name__ == "__main__":
    json.dump(main(), sys.stdout if "--json" in sys.argv else open("/dev/null", "w"))
