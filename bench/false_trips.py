#!/usr/bin/env python3
"""False-trip matrix of the plausibility checks (issue 8): every fault-free print of the five samples on
the nominal, mismatched and hard profiles, seeds 1 to 8, through the daemon's own loop
(pneu.rt.headless.run_headless on a virtual-clock SimHal, scheme "best"). Each must end with no fault.

For every run the table gives the worst margin of each check of pneu.rt.plausibility: the largest
fault-free value of its statistic divided by its threshold (>= 1 would trip; MARGIN_NAMES). The margins are
read from the checker the loop itself runs (its ``worst``, kept by the checker's kernel over the path: what
pneud reports in every job's summary), so nothing else changes.

    bench/false_trips.py                      the whole matrix (120 prints, ~3 min on 2 cores)
    bench/false_trips.py --samples circle --profiles hard --seeds 1
    bench/false_trips.py --jobs 1 --json out.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import cliargs  # noqa: E402

PROFILES = ("nominal", "mismatched", "hard")
SEEDS = tuple(range(1, 9))  # seeds 1-2 alone missed a hard-profile false trip (docs/security.md)


def run_one(args):
    """One fault-free print; returns (profile, seed, sample, ticks, result, margins)."""
    profile, seed, name = args
    import pneu.rt.loop as loop_mod
    from pneu import config
    from pneu.rt import plausibility
    from pneu.rt.headless import run_headless
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import samples
    from pneu.sim.backend import SimHal

    made = []

    class Watched(plausibility.Plausibility):
        """The loop's checker, made known here: its ``worst`` holds each check's largest margin of the path."""

        def __init__(self, cfg):
            super().__init__(cfg)
            made.append(self)

    loop_mod.Plausibility = Watched
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    job = samples.load(name, cfg)
    hal = SimHal(cfg, profile=profile, seed=seed, clock="virtual", start="home")
    t0 = time.perf_counter()
    res = run_headless(job, hal, cfg, kin)
    wall = time.perf_counter() - t0
    ticks = int(res.telemetry["t_s"].shape[0])
    result = "ok" if not res.faults else f"FAULT {res.faults[0]['kind']}: {res.faults[0]['message']}"
    return profile, seed, name, ticks, result, made[-1].worst.tolist(), wall


def main() -> int:
    from pneu.rt.states import MARGIN_NAMES
    from pneu.planning import samples
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", default=",".join(samples.NAMES))
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--seeds", type=cliargs.seeds, default=list(SEEDS), help="e.g. 1-8 or 1,3")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args()
    cases = list(itertools.product(a.profiles.split(","), a.seeds,
                                   a.samples.split(",")))
    if a.jobs > 1:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(a.jobs) as pool:
            rows = pool.map(run_one, cases, chunksize=1)
    else:
        rows = [run_one(c) for c in cases]
    short = [n.replace("pressure_", "p_").replace("frozen_", "fz_") for n in MARGIN_NAMES]
    print("| profile | seed | sample | ticks | result | " + " | ".join(short) + " |")
    print("|---|---|---|---|---|" + "---|" * len(short))
    worst = np.zeros(len(MARGIN_NAMES))
    for profile, seed, name, ticks, result, m, _ in rows:
        worst = np.maximum(worst, m)
        print(f"| {profile} | {seed} | {name} | {ticks} | {result} | " + " | ".join(f"{v:.2f}" for v in m) + " |")
    print("| all | | | " + str(sum(r[3] for r in rows)) + " | "
          + ("ok" if all(r[4] == "ok" for r in rows) else "TRIPS") + " | "
          + " | ".join(f"**{v:.2f}**" for v in worst) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps([dict(zip(("profile", "seed", "sample", "ticks", "result", "margins",
                                                      "wall_s"), r)) for r in rows], indent=1))
    return 0 if all(r[4] == "ok" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
