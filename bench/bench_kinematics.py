#!/usr/bin/env python3
"""IK and FK throughput on 1,000,000 reachable points (issue 2 target: >= 5 M points/s each).

Prints the median of several runs; the machine is shared, so medians, not best cases.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

from pneu.kinematics import DeltaKinematics


def workspace_points(kin, n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    have = 0
    while have < n:
        p = np.column_stack([rng.uniform(-300, 300, n), rng.uniform(-300, 300, n), rng.uniform(-750, -50, n)])
        p = p[kin.reachable(p)]
        out.append(p)
        have += len(p)
    return np.concatenate(out)[:n]


def main(repeats: int = 7) -> dict:
    kin = DeltaKinematics.from_config()
    p = workspace_points(kin, 1_000_000)
    ik, fk = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        d = kin.inverse(p)
        t1 = time.perf_counter()
        back = kin.forward(d)
        t2 = time.perf_counter()
        ik.append(t1 - t0)
        fk.append(t2 - t1)
    err = float(np.abs(back - p).max())
    res = {"points": len(p), "ik_mpts_s": len(p) / statistics.median(ik) / 1e6,
           "fk_mpts_s": len(p) / statistics.median(fk) / 1e6, "max_round_trip_error_mm": err}
    print(f"kinematics: {res['points']} points  IK {res['ik_mpts_s']:.2f} M/s  FK {res['fk_mpts_s']:.2f} M/s "
          f"(median of {repeats})  max round-trip error {err:.2e} mm")
    return res


if __name__ == "__main__":
    json.dump(main(), sys.stdout if "--json" in sys.argv else open("/dev/null", "w"))
