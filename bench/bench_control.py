#!/usr/bin/env python3
"""Controller cost per tick and the tracking table (thesis scheme vs best) on the simulated rig.

    bench/bench_control.py                 step cost + the five-sample table, both profiles
    bench/bench_control.py --quick         step cost + the table without the 365 s complex sample
    bench/bench_control.py --ablation      also: each best-scheme option switched off/on, circle + cuboid
                                           (--no-table: only that)
    bench/bench_control.py --json out.json also write every number as JSON

The table is what docs/control.md quotes. Errors are the end-effector error (FK of the measured pistons vs
the reference, thesis 6.3) over the evaluation window of pneu.control.report (job start .. end of run).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pneu import config  # noqa: E402
from pneu.control.controller import BEST_FEATURES, FEATURES, Controller  # noqa: E402
from pneu.rt.headless import run_virtual  # noqa: E402
from pneu.control.report import build_report  # noqa: E402
from pneu.hal.base import Feedback  # noqa: E402
from pneu.kinematics import DeltaKinematics  # noqa: E402
from pneu.planning import samples  # noqa: E402

THESIS_SIM_MAX_MM = {"circle": 0.6, "sphere": 1.0, "cuboid": 0.6, "polyhedron": 1.3, "complex": 1.2}


def step_cost(cfg, kin, scheme: str, n: int = 20000):
    ctl = Controller(cfg, kin, scheme)
    q0 = kin.inverse_pistons(np.array([0.0, 0.0, -300.0]))
    fb = Feedback()
    fb.pistons_mm[:] = q0
    fb.pressures_bar[:] = [[3.4, 3.7]] * 3
    ctl.reset(fb)
    rng = np.random.default_rng(0)
    noise = rng.normal(scale=0.001, size=(n, 3))
    qd = np.array([30.0, -20.0, -10.0])
    qdd = np.array([300.0, -100.0, 50.0])
    times = np.empty(n)
    for k in range(n):
        fb.pistons_mm[:] = q0 + noise[k]
        t0 = time.perf_counter()
        ctl.step(fb, q0, qd, qdd, 1e-3)
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6), float(np.percentile(times, 99) * 1e6)


def tick_cost(cfg, kin, n: int = 5000):
    """The daemon loop's tick (RtLoop.step_virtual) holding on the SimHal: what every headless run costs."""
    from pneu.rt import shm
    from pneu.rt.headless import bring_up
    from pneu.rt.loop import RtLoop
    from pneu.sim.backend import SimHal
    hal = SimHal(cfg, profile="nominal", seed=0, clock="virtual", start="home")
    bring_up(hal)
    loop = RtLoop(cfg, kin, shm.Shared(256, 1024), hal, Controller(cfg, kin, "best"), virtual=True)
    loop.adopt_zero(hal.zero_counts.copy())
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        loop.step_virtual()
        times[k] = time.perf_counter() - t0
    hal.safe()
    return float(np.median(times) * 1e6), float(np.percentile(times, 99) * 1e6)


def run_case(cfg, kin, name, scheme, profile, seed, features=None):
    from pneu.sim.backend import SimHal
    job = samples.load(name, cfg)
    hal = SimHal(cfg, profile=profile, seed=seed, clock="virtual", start="home")
    t0 = time.perf_counter()
    result = run_virtual(job, hal, cfg, kin, scheme=scheme, following_error=False, features=features,
                         record_truth=True)
    wall = time.perf_counter() - t0
    rep = build_report(result, cfg, kin, name, profile, seed)
    rep["wall_s"] = wall
    return rep


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the long complex sample")
    ap.add_argument("--ablation", action="store_true", help="measure each option of the best scheme")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--samples", help="comma-separated sample names (default: all)")
    ap.add_argument("--no-table", action="store_true", help="skip the five-sample table (with --ablation)")
    args = ap.parse_args()
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    out: dict = {"step_cost_us": {}, "table": [], "ablation": []}

    Controller(cfg, kin, "best")  # compile outside the timing
    for scheme in ("thesis", "best"):
        med, p99 = step_cost(cfg, kin, scheme)
        out["step_cost_us"][scheme] = {"median": med, "p99": p99}
        print(f"controller step ({scheme}): median {med:.1f} us, p99 {p99:.1f} us")
    med, p99 = tick_cost(cfg, kin)
    out["loop_tick_with_sim_us"] = {"median": med, "p99": p99}
    print(f"RtLoop tick on SimHal (read + mailbox + reference + step + safety + write + telemetry row + plant 1 ms): median {med:.1f} us, p99 {p99:.1f} us")

    names = [] if args.no_table else (args.samples.split(",") if args.samples else list(samples.NAMES))
    if args.quick:
        names = [n for n in names if n != "complex"]
    print("\n| sample | thesis sim (ch. 6.2) max | profile | thesis scheme max / RMS | best max / RMS "
          "| best true-platform max | duration s | avg speed mm/s | best saturation s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        for profile in ("nominal", "mismatched"):
            reps = {s: run_case(cfg, kin, name, s, profile, args.seed) for s in ("thesis", "best")}
            t, b = reps["thesis"]["end_effector_error"], reps["best"]["end_effector_error"]
            print(f"| {name} | {THESIS_SIM_MAX_MM.get(name, float('nan')):.1f} | {profile} "
                  f"| {t['max_mm']:.2f} / {t['rms_mm']:.2f} | {b['max_mm']:.2f} / {b['rms_mm']:.2f} "
                  f"| {reps['best']['true_platform_error']['max_mm']:.2f} | {reps['best']['duration_s']:.1f} "
                  f"| {reps['best']['average_path_speed_mm_s']:.1f} | {reps['best']['saturation']['any_axis_s']:.2f} |",
                  flush=True)
            for s, rep in reps.items():
                out["table"].append({"sample": name, "profile": profile, "scheme": s,
                                     "end_effector_error": rep["end_effector_error"],
                                     "true_platform_error": rep["true_platform_error"],
                                     "axis_error": rep["axis_error"], "duration_s": rep["duration_s"],
                                     "average_path_speed_mm_s": rep["average_path_speed_mm_s"],
                                     "saturation_s": rep["saturation"]["any_axis_s"], "wall_s": rep["wall_s"]})

    if args.ablation:
        print("\nablation (nominal / mismatched, circle + cuboid): worst max and mean RMS of the end-effector error")
        variants = [("best", BEST_FEATURES, cfg)]
        variants += [(f"best - {f}", tuple(x for x in BEST_FEATURES if x != f), cfg) for f in BEST_FEATURES]
        variants += [(f"best + {f}", BEST_FEATURES + (f,), cfg) for f in FEATURES if f not in BEST_FEATURES]
        # the configuration-level choices: the warm-up before the job, the friction direction's lead, the
        # pressure loop's margin rule (docs/control.md 2.3)
        variants += [("best, no warm-up (prime_loops 0)", BEST_FEATURES,
                      cfg.with_overrides({"control": {"prime_loops": 0}})),
                     ("best, no friction lead (friction_lead_s 0)", BEST_FEATURES,
                      cfg.with_overrides({"control": {"friction_lead_s": 0.0}})),
                     ("best, pressure loop at its ceiling (pressure_loop_margin_deg 0)", BEST_FEATURES,
                      cfg.with_overrides({"control": {"pressure_loop_margin_deg": 0.0}}))]
        for label, feats, vcfg in variants:
            row = {"variant": label}
            for profile in ("nominal", "mismatched"):
                reps = [run_case(vcfg, kin, n, "best", profile, args.seed, features=feats)
                        for n in ("circle", "cuboid")]
                row[profile] = {"max_mm": max(r["end_effector_error"]["max_mm"] for r in reps),
                                "rms_mm": float(np.mean([r["end_effector_error"]["rms_mm"] for r in reps]))}
            out["ablation"].append(row)
            print(f"  {label:44s} nominal {row['nominal']['max_mm']:.2f} / {row['nominal']['rms_mm']:.2f}   "
                  f"mismatched {row['mismatched']['max_mm']:.2f} / {row['mismatched']['rms_mm']:.2f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
