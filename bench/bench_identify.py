"""Identification on the simulated rig against its truth, and tracking before / after (issue 16).

For each profile and seed: `pneuctl identify --sim`'s steps headless (pneu.identify.run.identify on a
HeadlessRig), the identified values against SimHal.params with issue 16's tolerances (pneu.identify.truth),
then one `pneuctl sim`-style run of a sample job on a fresh rig of the same profile and seed with the
default config and one with the identified values applied (pneu.identified.apply + the null offsets):
end-effector error max / RMS and the faults (false trips) of each.

    python bench/bench_identify.py [--profiles mismatched,hard] [--seeds 1-8] [--job sample:circle] [--out F.json]
    python bench/bench_identify.py --reverify F.json --out G.json   verification and tracking again, on F's measurements

--reverify takes an earlier run's measured sections (everything but its verification) and repeats only the
verification step (on a fresh rig of the same profile and seed) and the after-tracking, with the code as it
is now; the truth rows and the default-config tracking are F's (they do not depend on the verification).
"""

from __future__ import annotations

import argparse
import io
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cliargs  # noqa: E402


def track(rig_cfg, cfg, kin, job, profile, seed, null_offset_v=None, dead_band=None):
    """One run of ``job`` on the simulated rig drawn from ``rig_cfg`` (the configuration as read: the
    plant's parameters are drawn around its nominal values, so it must not see identified values) with the
    loop and controller on ``cfg`` (the identified values applied, or the same config)."""
    from pneu.control.report import build_report
    from pneu.rt.headless import run_headless
    from pneu.sim.backend import SimHal
    hal = SimHal(rig_cfg, profile=profile, seed=seed, clock="virtual", start="home")
    try:
        res = run_headless(job, hal, cfg, kin, null_offset_v=null_offset_v, dead_band=dead_band)
    finally:
        hal.close()
    rep = build_report(res, cfg, kin, job_name="bench", profile=profile, seed=seed)
    ee = rep["end_effector_error"]
    return {"max_mm": ee["max_mm"], "rms_mm": ee["rms_mm"], "faults": [f["message"] for f in rep["faults"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profiles", default="mismatched,hard,stiction")
    ap.add_argument("--seeds", type=cliargs.seeds, default=list(range(1, 9)), help="e.g. 1-8 or 1,3")
    ap.add_argument("--job", default="sample:circle")
    ap.add_argument("--out", default="bench_identify.json")
    ap.add_argument("--reverify", metavar="F.json", help="repeat the verification and the after-tracking on F's measurements")
    args = ap.parse_args(argv)
    if args.reverify:
        return reverify(args)
    from pneu import config, identified
    from pneu.hal import make_backend
    from pneu.identify.rig import HeadlessRig
    from pneu.identify.run import identify
    from pneu.identify.steps import STEPS
    from pneu.identify.truth import rows
    from pneu.kinematics import DeltaKinematics
    from pneu.planning.inputs import load_job

    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    job = load_job(args.job, cfg, kin)
    results = []
    for profile in args.profiles.split(","):
        for seed in args.seeds:
            t0 = time.perf_counter()
            hal = make_backend("sim", cfg, profile=profile, seed=seed, clock="virtual", start="home")
            rig = HeadlessRig(cfg, kin, hal)
            log = io.StringIO()
            try:
                data, _ = identify(rig, cfg, list(STEPS), supply_confirmed=True, hal_name=f"sim {profile} {seed}",
                                   out=log)
                error = None
            except Exception as exc:  # a trip in an experiment is a result of the benchmark, not its end
                data, error = None, f"{type(exc).__name__}: {exc}"
            finally:
                rig.close()
            entry = {"profile": profile, "seed": seed, "error": error, "cpu_s": None}
            # each step's rig time from identify's progress lines ("<step>: done in <s> s of rig time")
            entry["step_rig_s"] = {m.group(1): float(m.group(2)) for m in
                                   re.finditer(r"^\s+(\w+): done in ([0-9.]+) s of rig time", log.getvalue(), re.M)}
            if data is not None:
                entry["rig_time_s"] = data["meta"]["rig_time_s"]
                entry["rows"] = rows(data, hal.params)
                entry["identified"] = data
                entry["applied"] = [g for g, d in identified.decisions(data, cfg).items() if d["use"]]
                entry["before"] = track(cfg, cfg, kin, job, profile, seed)
                entry["after"] = track(cfg, identified.apply(cfg, data), kin, job, profile, seed,
                                       identified.null_offset_v(data, cfg), identified.dead_band(data, cfg))
            entry["cpu_s"] = round(time.perf_counter() - t0, 1)
            results.append(entry)
            ok = sum(r["ok"] for r in entry.get("rows", []))
            print(f"{profile} seed {seed}: {ok}/{len(entry.get('rows', []))} within tolerance, "
                  f"rig {entry.get('rig_time_s', 0):.1f} s, applied {entry.get('applied')}, before {entry.get('before')}, after {entry.get('after')}"
                  + (f", ERROR {error}" if error else ""), flush=True)
            with open(args.out, "w") as f:
                json.dump(results, f, indent=1)
    summarize(results)
    return 0


def reverify(args) -> int:
    from pneu import config, identified
    from pneu.hal import make_backend
    from pneu.identify.rig import HeadlessRig
    from pneu.identify.run import _plain
    from pneu.identify.verify import verify
    from pneu.kinematics import DeltaKinematics
    from pneu.planning.inputs import load_job

    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    job = load_job(args.job, cfg, kin)
    results = []
    for entry in json.load(open(args.reverify)):
        if entry.get("identified") is None:
            results.append(entry)
            continue
        t0 = time.perf_counter()
        measured = {k: v for k, v in entry["identified"].items() if k not in ("meta", "verification")}
        hal = make_backend("sim", cfg, profile=entry["profile"], seed=entry["seed"], clock="virtual", start="home")
        rig = HeadlessRig(cfg, kin, hal)
        try:
            t_rig = rig.elapsed_s
            section, _ = verify(rig, measured)
            verify_rig_s = rig.elapsed_s - t_rig
        finally:
            rig.close()
        data = {**entry["identified"], "verification": _plain(section)}
        entry = {**entry, "identified": data, "verify_rig_s": round(verify_rig_s, 2),
                 "applied": [g for g, d in identified.decisions(data, cfg).items() if d["use"]],
                 "after": track(cfg, identified.apply(cfg, data), kin, job, entry["profile"], entry["seed"],
                                identified.null_offset_v(data, cfg), identified.dead_band(data, cfg)),
                 "reverify_cpu_s": round(time.perf_counter() - t0, 1)}
        results.append(entry)
        print(f"{entry['profile']} seed {entry['seed']}: verification {verify_rig_s:.1f} s, applied {entry['applied']}, "
              f"before {entry['before']}, after {entry['after']}", flush=True)
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    summarize(results)
    return 0


def summarize(results) -> None:
    """Worst error per value kind and profile; the tracking table."""
    print("\n| profile | value | rows within tolerance | worst error |\n|---|---|---|---|")
    for profile in sorted({r["profile"] for r in results}):
        rs = [x for r in results if r["profile"] == profile for x in r.get("rows", [])]
        for name in dict.fromkeys(x["name"] for x in rs):
            sel = [x for x in rs if x["name"] == name]
            worst = max(sel, key=lambda x: x.get("score", abs(x["error"]) / x["tolerance"]))
            err = f"{worst['error']:+.4f}" if worst["kind"] == "abs" else f"{100 * worst['error']:+.1f} %"
            print(f"| {profile} | {name} | {sum(x['ok'] for x in sel)}/{len(sel)} | {err} ({worst['axis']}) |")
    steps = [r["step_rig_s"] for r in results if r.get("step_rig_s")]
    if steps:
        names = list(dict.fromkeys(k for s in steps for k in s))
        print("\nrig time per step, min-max s: " + ", ".join(
            f"{n} {min(s[n] for s in steps if n in s):.1f}-{max(s[n] for s in steps if n in s):.1f}" for n in names))
    totals = [r["rig_time_s"] for r in results if r.get("rig_time_s")]
    if totals:
        print(f"whole identification: {min(totals):.1f}-{max(totals):.1f} s of rig time over {len(totals)} runs")
    print("\n| profile | seed | before max / RMS mm | after max / RMS mm | applied | faults before / after |\n"
          "|---|---|---|---|---|---|")
    for r in results:
        if "before" in r:
            b, a = r["before"], r["after"]
            print(f"| {r['profile']} | {r['seed']} | {b['max_mm']:.3f} / {b['rms_mm']:.3f} | {a['max_mm']:.3f} / "
                  f"{a['rms_mm']:.3f} | {', '.join(r['applied']) or 'none'} | {'; '.join(b['faults']) or 0} / "
                  f"{'; '.join(a['faults']) or 0} |")
        else:
            print(f"| {r['profile']} | {r['seed']} | - | - | - | identification stopped: {r['error']} |")


if __name__ == "__main__":
    sys.exit(main())
