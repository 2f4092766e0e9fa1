#!/usr/bin/env python3
"""Robustness matrix (issue 15): the five samples x {nominal, mismatched, hard, stiction,
stiction-mismatched} x seeds 1-8, fault-free, through the daemon's own loop headless
(pneu.rt.headless.run_headless, scheme "best", default config), on the simulated rig's two plant
families or on a third-party plant (``--hal module:Class``). No fault is injected, so every trip is a false
trip.

Per run: completed or the trip (fault kind, message, time), end-effector max / RMS error (pneu.control.report's
end_effector_error: the platform from the encoders vs the path, after the approach and settle window; the
true platform's max error alongside in the JSON), and the closest plausibility margin (the
largest statistic / threshold of any check of pneu.rt.plausibility over the path, >= 1 trips; read
from the checker the loop itself runs, as bench/false_trips.py does). Per cell (profile x sample, over the
seeds): runs completed, false trips by cause, the worst max and RMS error of the completed runs, the
closest margin and its check.

    bench/robustness.py                                     the whole matrix (200 prints), markdown on stdout
    bench/robustness.py --profiles stiction --seeds 1,2 --samples circle
    bench/robustness.py --hal thirdparty.simple_plant:SimplePlant --profiles nominal   (with tests/ on PYTHONPATH)
    bench/robustness.py --jobs 2 --json out.json
    bench/robustness.py --set safety.frozen_delay_ticks=8 ...        what-if: which check trips next (a
                                                                       diagnostic, never a fix)
    bench/robustness.py --profiles stiction-mismatched --truth line   the identified case's stand-in: each
                                                                       seed's true line delay in the config

Not in CI (minutes of CPU); tests/sim/test_robustness_slice.py runs a small slice of it.
"""

from __future__ import annotations

import argparse
import collections
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PROFILES = ("nominal", "mismatched", "hard", "stiction", "stiction-mismatched")
SEEDS = tuple(range(1, 9))


def _loop_module():
    """The module whose RtLoop builds the Plausibility checker (pneu.rt.loop after the move, else pneu.rt.loop)."""
    try:
        import pneu.rt.loop as loop_mod  # noqa: F401
    except ImportError:
        import pneu.rt.loop as loop_mod
    return loop_mod


def _with(cfg, settings):
    """cfg with ``section.key=value`` what-if settings (bench only: the Section's values replaced by a copy)."""
    for item in settings:
        path, _, value = item.partition("=")
        sec_name, _, key = path.partition(".")
        sec = getattr(cfg, sec_name)
        values = sec.as_dict()
        if key not in values:
            raise SystemExit(f"--set {item}: config section {sec_name!r} has no key {key!r}")
        if isinstance(values[key], list):
            values[key] = [float(x) for x in value.split(",")]
        else:
            values[key] = type(values[key])(float(value)) if not isinstance(values[key], str) else value
        object.__setattr__(sec, "_values", values)
    return cfg


TRUTH = ("line",)


def truth_settings(cfg, profile, seed, level) -> tuple:
    """The identified-case stand-in: the plant's true values (SimParams) as ``--set`` items. "line": each
    seed's true valve-to-chamber line delay as both ends of the configured range (what identify's chambers
    step measures within a tick, pneu.identified.line_delay_s)."""
    from pneu.sim.params import SimParams
    if level not in TRUTH:
        raise SystemExit(f"--truth {level!r}: use one of {', '.join(TRUTH)}")
    p = SimParams(cfg, profile, seed)
    return (f"valves.line_delay_min_s={p.line_delay_s}", f"valves.line_delay_max_s={p.line_delay_s}")


def run_one(case) -> dict:
    """One fault-free print on (hal, profile, seed, sample[, what-if settings]); a plain dict for JSON and for
    the table."""
    hal_name, profile, seed, name = case[:4]
    settings = case[4] if len(case) > 4 else ()
    truth = case[5] if len(case) > 5 else None
    from pneu import config
    from pneu.control.report import build_report
    from pneu.rt.headless import run_headless, virtual_hal
    from pneu.rt.states import MARGIN_NAMES
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import samples

    loop_mod = _loop_module()
    base = loop_mod.Plausibility
    made = []

    class Watched(base):
        """The loop's checker, made known here: its ``worst`` holds each check's largest margin of the path."""

        def __init__(self, cfg):
            super().__init__(cfg)
            made.append(self)

    loop_mod.Plausibility = Watched
    try:
        cfg = config.default()
        if truth:
            settings = truth_settings(cfg, profile, seed, truth) + tuple(settings)
        cfg = _with(cfg, settings)
        kin = DeltaKinematics.from_config(cfg)
        job = samples.load(name, cfg)
        hal = virtual_hal(cfg, hal_name, profile=profile, seed=seed)
        t0 = time.perf_counter()
        try:
            res = run_headless(job, hal, cfg, kin)
        finally:
            hal.close()
        wall = time.perf_counter() - t0
    finally:
        loop_mod.Plausibility = base
    rep = build_report(res, cfg, kin, job_name=name, profile=profile, seed=seed)
    worst = made[-1].worst if made else np.zeros(len(MARGIN_NAMES))
    k = int(np.argmax(worst))
    fault = res.faults[0] if res.faults else None
    return {"hal": hal_name, "profile": profile, "seed": seed, "sample": name, "truth": truth,
            "ticks": int(res.telemetry["t_s"].shape[0]), "completed": fault is None,
            "trip": None if fault is None else {"kind": fault["kind"], "message": fault["message"],
                                                "t_s": fault["t_s"]},
            "ee_max_mm": float(rep["end_effector_error"]["max_mm"]),
            "ee_rms_mm": float(rep["end_effector_error"]["rms_mm"]),
            "true_max_mm": float(rep.get("true_platform_error", {}).get("max_mm", float("nan"))),
            "closest_margin": float(worst[k]), "closest_check": MARGIN_NAMES[k],
            "margins": dict(zip(MARGIN_NAMES, map(float, worst))), "wall_s": wall}


def cells(rows) -> list[dict]:
    """Per (profile, sample) over the seeds: completed, false trips by cause, worst errors, closest margin."""
    by = collections.OrderedDict()
    for r in rows:
        by.setdefault((r["hal"], r["profile"], r["sample"]), []).append(r)
    out = []
    for (hal, profile, sample), rs in by.items():
        done = [r for r in rs if r["completed"]]
        causes = collections.Counter(r["trip"]["kind"] for r in rs if not r["completed"])
        ok_margins = [r for r in done]
        closest = max(ok_margins, key=lambda r: r["closest_margin"]) if ok_margins else None
        out.append({"hal": hal, "profile": profile, "sample": sample, "runs": len(rs), "completed": len(done),
                    "false_trips": dict(causes),
                    "ee_max_mm": max((r["ee_max_mm"] for r in done), default=float("nan")),
                    "ee_rms_mm": max((r["ee_rms_mm"] for r in done), default=float("nan")),
                    "closest_margin": closest["closest_margin"] if closest else float("nan"),
                    "closest_check": closest["closest_check"] if closest else "-",
                    "first_trip_s": min((r["trip"]["t_s"] for r in rs if not r["completed"]), default=None),
                    "seeds": sorted(r["seed"] for r in rs)})
    return out


def markdown(table) -> str:
    lines = ["| plant | profile | sample | completed | false trips (cause: runs) | EE max (mm) | EE RMS (mm) "
             "| closest margin (check), completed runs |",
             "|---|---|---|---|---|---|---|---|"]
    for c in table:
        trips = ", ".join(f"{k}: {v}" for k, v in sorted(c["false_trips"].items())) or "0"
        margin = "-" if c["closest_check"] == "-" else f"{c['closest_margin']:.2f} ({c['closest_check']})"
        plant = "sim" if c["hal"] == "sim" else c["hal"]
        lines.append(f"| {plant} | {c['profile']} | {c['sample']} | {c['completed']}/{c['runs']} | {trips} "
                     f"| {c['ee_max_mm']:.3f} | {c['ee_rms_mm']:.3f} | {margin} |")
    total = sum(c["runs"] for c in table)
    done = sum(c["completed"] for c in table)
    lines.append(f"\n{done}/{total} prints completed, {total - done} false trips.")
    return "\n".join(lines)


def main(argv=None) -> int:
    from pneu.planning import samples
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", default=",".join(samples.NAMES))
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--seeds", default=",".join(str(s) for s in SEEDS))
    ap.add_argument("--hal", default="sim", help="sim, or a third-party virtual-clock backend module:Class")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes")
    ap.add_argument("--json", help="write every run's row here")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="what-if config setting (diagnostic: which check trips next)")
    ap.add_argument("--truth", choices=TRUTH, help="the identified-case stand-in: each seed's true line delay "
                    "in the config (line)")
    a = ap.parse_args(argv)
    cases = [c + (tuple(a.set), a.truth) for c in itertools.product([a.hal], a.profiles.split(","),
                                                            [int(s) for s in a.seeds.split(",")],
                                                            a.samples.split(","))]
    t0 = time.perf_counter()
    if a.jobs > 1:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(a.jobs) as pool:
            rows = pool.map(run_one, cases, chunksize=1)
    else:
        rows = [run_one(c) for c in cases]
    rows.sort(key=lambda r: (PROFILES.index(r["profile"]) if r["profile"] in PROFILES else 99, r["sample"],
                             r["seed"]))
    print(markdown(cells(rows)))
    print(f"({len(rows)} runs in {time.perf_counter() - t0:.0f} s wall)")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0 if all(r["completed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
