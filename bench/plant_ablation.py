#!/usr/bin/env python3
"""Plant ablation (issue 15, a diagnostic, never a fix): which drawn plant parameter breaks the tracking.

One print of a sample on (profile, seed), then the same print with single groups of drawn parameters put
back to their nominal values (the values of the profile's nominal twin: "stiction" for
"stiction-mismatched", "nominal" for "mismatched" and "hard"), through the daemon's loop headless
(pneu.rt.headless.run_headless, default config, scheme "best", following-error watch off so that every
variant runs to the end and its error can be compared). Per variant: end-effector max / RMS (mm), and the
axis that reached the largest error with its time.

    bench/plant_ablation.py --profile stiction-mismatched --seed 2 --sample circle
    bench/plant_ablation.py --profile hard --seed 1 --groups line_delay,friction
    bench/plant_ablation.py --profile stiction-mismatched --seed 2 --only line_delay,noise   (several reset)
    bench/plant_ablation.py ... --groups none --set control.pressure_loop_hz=12   (what-if on the controller's
                                                                                 config, the plant as drawn)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

NOMINAL_TWIN = {"stiction-mismatched": "stiction", "mismatched": "nominal", "hard": "nominal",
                "stiction": "stiction", "nominal": "nominal"}

# groups of plant parameters (pneu.sim.params names) reset together
GROUPS = {
    "line_delay": ("line_delay_s",),
    "noise": ("pressure_noise_bar",),
    "dead_band": ("dead_band",),
    "null_offset": ("null_offset",),
    "flow_map_exponent": ("flow_map_exponent",),
    "edge_gains": ("edge_gain_pa", "edge_gain_ar", "edge_gain_pb", "edge_gain_br"),
    "orifice_area": ("orifice_cd_area_m2",),
    "spool_lag": ("spool_lag_s",),
    "stick_friction": ("coulomb_pos_n", "coulomb_neg_n", "breakaway_ratio_stick", "stribeck_stick_m_s",
                       "viscous_stick_n_s_m"),
    "stick_coulomb": ("coulomb_pos_n", "coulomb_neg_n"),
    "stick_breakaway": ("breakaway_ratio_stick",),
    "stick_stribeck": ("stribeck_stick_m_s",),
    "stick_viscous": ("viscous_stick_n_s_m",),
    "friction_asymmetry": (),  # special: both directions at their per-axis mean
    "friction": ("coulomb_n", "coulomb_per_pa", "viscous_n_s_m", "breakaway_ratio", "stribeck_m_s"),
    "conductance": ("sonic_conductance_m3_per_s_pa", "critical_pressure_ratio"),
    "sensor_offsets": ("pressure_offset_bar", "pressure_gain"),
    "spool": ("spool_bandwidth_hz", "spool_damping", "valve_hysteresis"),
    "volumes": ("dead_volume_a_m3", "dead_volume_b_m3"),
    "masses": ("slider_mass_kg", "platform_mass_kg", "rod_pair_mass_kg"),
    "supply": ("regulator_pa", "supply_line_conductance_m3_per_s_pa"),
}
STICTION_ONLY = {"stick_coulomb", "stick_breakaway", "stick_stribeck", "stick_viscous", "flow_map_exponent", "edge_gains", "orifice_area", "spool_lag", "stick_friction",
                 "friction_asymmetry"}
FIRST_ONLY = {"friction", "conductance", "spool"}


def overrides_for(cfg, profile, seed, groups) -> dict:
    """The pneu.sim.params overrides that put ``groups`` back to the nominal twin's values."""
    from pneu.sim.params import SimParams
    drawn = SimParams(cfg, profile, seed).values
    twin = SimParams(cfg, NOMINAL_TWIN[profile], seed).values
    out = {}
    for g in groups:
        if g == "friction_asymmetry":
            mean = 0.5 * (np.asarray(drawn["coulomb_pos_n"]) + np.asarray(drawn["coulomb_neg_n"]))
            out["coulomb_pos_n"] = mean
            out["coulomb_neg_n"] = mean
            continue
        for name in GROUPS[g]:
            if name in twin:
                out[name] = twin[name]
    # spool bandwidth is stored in rad/s inside SimParams' axis block but its value dict keeps Hz
    return out


def run(profile, seed, sample, overrides, settings=()) -> dict:
    from pneu import config
    from pneu.control.report import build_report
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import samples
    from pneu.rt.headless import run_headless
    from pneu.sim.backend import SimHal

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from robustness import _with

    cfg = _with(config.default(), settings)
    kin = DeltaKinematics.from_config(cfg)
    job = samples.load(sample, cfg)
    hal = SimHal(cfg, profile=profile, seed=seed, clock="virtual", start="home", overrides=overrides)
    try:
        res = run_headless(job, hal, cfg, kin, following_error=False)
    finally:
        hal.close()
    rep = build_report(res, cfg, kin, job_name=sample, profile=profile, seed=seed)
    axes = rep["axis_error"]
    worst_axis = max(axes, key=lambda a: axes[a]["max_mm"])
    return {"max": rep["end_effector_error"]["max_mm"], "rms": rep["end_effector_error"]["rms_mm"],
            "axis": worst_axis, "axis_max": axes[worst_axis]["max_mm"],
            "t_worst": rep.get("worst", {}).get("t_s", float("nan")), "faults": res.faults}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="stiction-mismatched")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--sample", default="circle")
    ap.add_argument("--groups", help="comma list of groups to reset one at a time (default: all that apply)")
    ap.add_argument("--only", help="reset these groups together (one variant) instead")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    a = ap.parse_args(argv)
    from pneu import config
    from pneu.planning import samples
    cfg = config.default()
    if a.profile not in NOMINAL_TWIN:
        print(f"plant_ablation: unknown profile {a.profile!r}: use {', '.join(NOMINAL_TWIN)}", file=sys.stderr)
        return 2
    if a.sample not in samples.NAMES:
        print(f"plant_ablation: unknown sample {a.sample!r}: use {', '.join(samples.NAMES)}", file=sys.stderr)
        return 2
    stiction = a.profile.startswith("stiction")
    if a.only:
        variants = [("reset " + a.only, a.only.split(","))]
    else:
        names = [] if a.groups == "none" else a.groups.split(",") if a.groups else [
            g for g in GROUPS if (g not in STICTION_ONLY or stiction) and (g not in FIRST_ONLY or not stiction)]
        variants = [("as drawn", [])] + [("reset " + g, [g]) for g in names]
    unknown = {g for _, gs in variants for g in gs} - set(GROUPS)
    if unknown:
        print(f"plant_ablation: unknown group {sorted(unknown)[0]!r}: use {', '.join(GROUPS)}", file=sys.stderr)
        return 2
    print(f"{a.profile} seed {a.seed} {a.sample} {' '.join(a.set)}")
    print("| variant | EE max mm | EE RMS mm | worst axis (max mm) |")
    print("|---|---|---|---|")
    for label, gs in variants:
        t0 = time.perf_counter()
        r = run(a.profile, a.seed, a.sample, overrides_for(cfg, a.profile, a.seed, gs), tuple(a.set))
        note = f" fault {r['faults'][0]['kind']}" if r["faults"] else ""
        print(f"| {label} | {r['max']:.3f} | {r['rms']:.3f} | {r['axis']} ({r['axis_max']:.3f}){note} |  "
              f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
