"""Bit-identity of `pneuctl sim` across a refactoring: the five samples x profiles x seeds, run through the
headless path exactly as `pneuctl sim` runs it (config, load_job, SimHal in virtual time from home,
run_virtual, build_report), each report stored with a SHA-256 of every per-tick array (pistons, reference,
valve commands, pressure differences, the rest of the telemetry and the simulated rig's true platform).

    python bench/compare_reports.py --out baseline.json                # record
    python bench/compare_reports.py --compare baseline.json            # run again, report identity per run
    python bench/compare_reports.py --only circle,sphere --seeds 1 ... # a subset

``--compare`` runs the runs stored in FILE (or the subset named) and prints, per run, whether the report
and every array hash are identical; exit 1 if any differ or a stored run could not be run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

SAMPLES = ("circle", "sphere", "cuboid", "polyhedron", "complex")
PROFILES = ("nominal", "mismatched")
SEEDS = (1, 2)
WALL_CLOCK_COLUMNS = ("late_us", "compute_us", "read_us")  # of a trip snapshot (pneu.rt.snapshot)


def _run_virtual():
    """The headless runner `pneuctl sim` uses, wherever the code layout keeps it."""
    try:
        from pneu.rt.headless import run_virtual
    except ImportError:
        from pneu.control.loop import run_virtual
    return run_virtual


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha256()
    h.update(str(a.dtype).encode())
    h.update(repr(a.shape).encode())
    h.update(a.tobytes())
    return h.hexdigest()


def run_one(sample: str, profile: str, seed: int) -> dict:
    """One `pneuctl sim sample:NAME --profile P --seed N` (scheme best, speed 1), with array hashes."""
    from pneu import config
    from pneu.control.report import build_report
    from pneu.kinematics import DeltaKinematics
    from pneu.planning.inputs import load_job
    from pneu.sim.backend import SimHal

    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    name = f"sample:{sample}"
    job = load_job(name, cfg, kin)
    hal = SimHal(cfg, profile=profile, seed=seed, clock="virtual", start="home")
    t0 = time.perf_counter()
    try:
        result = _run_virtual()(job, hal, cfg, kin, scheme="best", speed_scale=1.0)
    finally:
        hal.close()
    wall_s = time.perf_counter() - t0
    report = build_report(result, cfg, kin, job_name=name, profile=profile, seed=seed)
    trip = report.get("trip_snapshot")
    if trip is not None:  # the tick's wall-clock timings are this machine's, not the run's: not compared
        trip["columns"] = {k: v for k, v in trip["columns"].items() if k not in WALL_CLOCK_COLUMNS}
    arrays = {k: _digest(v) for k, v in sorted(result.telemetry.items())}
    if result.truth_platform_mm is not None:
        arrays["truth_platform_mm"] = _digest(result.truth_platform_mm)
    # round-trip through JSON so a stored report and a fresh one compare the same way
    return {"sample": sample, "profile": profile, "seed": seed, "ticks": result.ticks,
            "report": json.loads(json.dumps(report)), "arrays": arrays, "wall_s": round(wall_s, 1)}


def _key(r: dict) -> str:
    return f"{r['sample']}/{r['profile']}/seed{r['seed']}"


def _plan(args) -> list[tuple[str, str, int]]:
    samples = args.only.split(",") if args.only else list(SAMPLES)
    return [(s, p, n) for s in samples for p in args.profiles.split(",") for n in args.seeds]


def _diff(old: dict, new: dict) -> list[str]:
    out = []
    if old["report"] != new["report"]:
        keys = sorted(k for k in set(old["report"]) | set(new["report"])
                      if old["report"].get(k) != new["report"].get(k))
        out.append("report differs in " + ", ".join(keys))
    for k in sorted(set(old["arrays"]) | set(new["arrays"])):
        if old["arrays"].get(k) != new["arrays"].get(k):
            out.append(f"array {k} differs")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="write the runs here (JSON); with --compare, the fresh runs")
    ap.add_argument("--compare", help="a file written by --out: run its runs again and compare")
    ap.add_argument("--only", help="comma-separated samples (default: all five)")
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    args = ap.parse_args(argv)
    if not args.out and not args.compare:
        ap.error("give --out FILE (record) or --compare FILE")

    stored = {}
    if args.compare:
        stored = {_key(r): r for r in json.loads(Path(args.compare).read_text())["runs"]}
        plan = [(r["sample"], r["profile"], r["seed"]) for r in stored.values()]
        if args.only or args.seeds != list(SEEDS) or args.profiles != ",".join(PROFILES):
            wanted = set(_plan(args))
            plan = [p for p in plan if p in wanted]
    else:
        plan = _plan(args)

    runs, bad = [], 0
    for sample, profile, seed in plan:
        r = run_one(sample, profile, seed)
        runs.append(r)
        line = f"{_key(r)}: {r['ticks']} ticks, {r['wall_s']} s"
        if args.compare:
            d = _diff(stored[_key(r)], r)
            bad += bool(d)
            line += "  IDENTICAL" if not d else "  DIFFERENT: " + "; ".join(d)
        print(line, flush=True)
        if args.out:  # written after every run, so a long record survives an interruption
            Path(args.out).write_text(json.dumps({"runs": runs}, indent=1))
    if args.compare:
        print(f"{len(runs) - bad} of {len(runs)} runs bit-identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
