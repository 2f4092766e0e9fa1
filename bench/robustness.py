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
    bench/robustness.py --set safety.frozen_window_ticks=8 ...       what-if: which check trips next (a
                                                                       diagnostic, never a fix)
    bench/robustness.py --profiles stiction-mismatched --truth line   the identified case's stand-in: each
                                                                       seed's true line delay in the config
    bench/robustness.py --profiles mismatched --truth all    a perfect identification: every value pneud
                                                                       takes from identified.yaml, true
    bench/robustness.py --identify --profiles mismatched,hard,stiction --samples circle,sphere --json out.json
    bench/robustness.py --identify --identified-from bench_identify.json ...   reuse its identifications

--identify (issue 16): per profile and seed the identification once, headless (`pneuctl identify --sim`'s
steps on a HeadlessRig, as bench/bench_identify.py runs it), then every selected sample twice on the same
plant draw: with the default config and with what pneud applies from that identified.yaml
(pneu.identified.apply, the per-valve null offsets and dead bands). The plant is always drawn from the
config as read (it must not see identified values); the loop, its controller and its plausibility checks run
on the applied config, as in pneud. Per cell (profile x sample): the seeds better in both max and RMS with
the identified values, the worst max and RMS of each, the false trips of each. ``--identified-from F.json``
takes the identifications of an earlier bench_identify or --identify run for the same profile and seed
(their measured sections; the verification is repeated with the code as it is unless --keep-verification).
``--noise-runs K`` prints each (seed, sample, config) on K realisations of the sensors' noise on the same
plant draw (SimHal's noise_seed; the seed's own first) and compares their medians: a single print's maximum
moves by its noise alone (mismatched, circle and sphere, seeds 1-8, 4 realisations: median 3.8 %, at most
13 %; hard 7.8 %, at most 22 %), more than some of the differences a single comparison counts.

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
sys.path.insert(0, str(Path(__file__).resolve().parent))
import cliargs  # noqa: E402

PROFILES = ("nominal", "mismatched", "hard", "stiction", "stiction-mismatched")
SEEDS = tuple(range(1, 9))


def _loop_module():
    """The module whose RtLoop builds the Plausibility checker (pneu.rt.loop after the move, else pneu.rt.loop)."""
    try:
        import pneu.rt.loop as loop_mod  # noqa: F401
    except ImportError:
        import pneu.rt.loop as loop_mod
    return loop_mod


def _bad_input(message: str):
    """A user's mistake: one line on stderr, exit code 2 (as pneuctl's), nothing run."""
    print(f"robustness.py: {message}", file=sys.stderr)
    raise SystemExit(2)


def _with(cfg, settings):
    """A new configuration: ``cfg`` with ``section.key=value`` what-if settings, validated as rig.yaml is.
    ``cfg`` itself is left as it was (config.default() is one object per process: a run that changed it
    would change every later run's plant and loop)."""
    over: dict[str, dict] = {}
    data = cfg.as_dict()
    for item in settings:
        path, _, value = item.partition("=")
        sec_name, _, key = path.partition(".")
        values = data.get(sec_name)
        if values is None or key not in values:
            _bad_input(f"--set {item}: config section {sec_name!r} has no key {key!r}")
        if isinstance(values[key], list):
            over.setdefault(sec_name, {})[key] = [float(x) for x in value.split(",")]
        else:
            over.setdefault(sec_name, {})[key] = (type(values[key])(float(value)) if not isinstance(values[key], str)
                                                  else value)
    if not over:
        return cfg
    from pneu.errors import ConfigError
    try:
        return cfg.with_overrides(over)
    except ConfigError as exc:
        _bad_input(f"--set: {exc}")


TRUTH = ("line", "all")


def truth_settings(cfg, profile, seed, level) -> tuple:
    """The identified-case stand-in: the plant's true values (SimParams) as ``--set`` items. "line": each
    seed's true valve-to-chamber line delay as both ends of the configured range (what identify's chambers
    step measures within a tick, pneu.identified.line_delay_s). "all" adds nothing here: see
    :func:`oracle`."""
    from pneu.sim.params import SimParams
    if level not in TRUTH:
        _bad_input(f"--truth {level!r}: use one of {', '.join(TRUTH)}")
    p = SimParams(cfg, profile, seed)
    return (f"valves.line_delay_min_s={p.line_delay_s}", f"valves.line_delay_max_s={p.line_delay_s}")


def oracle(rig_cfg, profile, seed):
    """A perfect identification's stand-in (--truth all): every value the controller and the fault checks
    take from identified.yaml (pneu.identified.overrides, null_offset_v, dead_band) set to the plant's true
    one, for the loop only (the plant stays drawn from the config as read). What identification can give
    at best: if this does not track better than the default config, no measurement will."""
    from pneu.identify.truth import _conductance_truth, _second_family
    from pneu.sim.params import SimParams
    p = SimParams(rig_cfg, profile, seed)
    pv = p.values
    c = np.mean([_conductance_truth(pv, i, d, p) for i in range(3) for d in ("pos", "neg")])
    if _second_family(p):
        fc0 = 0.5 * (np.asarray(pv["coulomb_pos_n"]) + np.asarray(pv["coulomb_neg_n"]))
        visc, ratio, vs = pv["viscous_stick_n_s_m"], pv["breakaway_ratio_stick"], pv["stribeck_stick_m_s"]
    else:
        fc0 = np.asarray(pv["coulomb_n"])  # its pressure term stays the config's k per bar
        visc, ratio, vs = pv["viscous_n_s_m"], pv["breakaway_ratio"], pv["stribeck_m_s"]
    over = {
        "valves": {"sonic_conductance_m3_per_s_pa": float(c), "line_delay_min_s": float(p.line_delay_s),
                   "line_delay_max_s": float(p.line_delay_s)},
        "cylinders": {"dead_volume_a_cm3": float(np.mean(pv["dead_volume_a_m3"]) * 1e6),
                      "dead_volume_b_cm3": float(np.mean(pv["dead_volume_b_m3"]) * 1e6)},
        "control": {"valve_dead_band": float(np.mean(pv["dead_band"])),
                    "friction_coulomb_n": float(max(0.0, np.mean(fc0))),
                    "friction_viscous_n_s_per_m": float(np.mean(visc)),
                    "friction_stribeck_speed_mm_s": float(min(100.0, max(1.0, 1e3 * np.mean(vs)))),
                    "friction_breakaway_ratio": float(max(1.0, min(np.mean(ratio), rig_cfg.control.friction_breakaway_ratio)))},
        "safety": {"pressure_noise_bar": float(max(1e-4, pv["pressure_noise_bar"]))},
    }
    half = 0.5 * (rig_cfg.valves.max_v - rig_cfg.valves.min_v)
    extra = {"null_offset_v": np.asarray(pv["null_offset"], dtype=float) * half,
             "dead_band": np.asarray(pv["dead_band"], dtype=float)}
    return rig_cfg.with_overrides(over), extra


def run_one(case) -> dict:
    """One fault-free print on (hal, profile, seed, sample[, what-if settings]); a plain dict for JSON and for
    the table."""
    hal_name, profile, seed, name = case[:4]
    settings = case[4] if len(case) > 4 else ()
    truth = case[5] if len(case) > 5 else None
    ident = case[6] if len(case) > 6 else None  # an identified.yaml mapping: the loop runs on what pneud applies
    noise = case[7] if len(case) > 7 else None  # another sensor-noise realisation on the same plant draw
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
        rig_cfg = config.default()
        if truth == "line":
            settings = truth_settings(rig_cfg, profile, seed, truth) + tuple(settings)
        rig_cfg = _with(rig_cfg, settings)
        kin = DeltaKinematics.from_config(rig_cfg)
        job = samples.load(name, rig_cfg)
        # the plant is drawn around the config as read, whatever the loop runs on
        hal = virtual_hal(rig_cfg, hal_name, profile=profile, seed=seed, noise_seed=noise)
        cfg, extra = rig_cfg, {}
        if truth == "all":
            cfg, extra = oracle(rig_cfg, profile, seed)
        if ident is not None:
            from pneu import identified
            cfg = identified.apply(rig_cfg, ident)
            extra = {"null_offset_v": identified.null_offset_v(ident, rig_cfg),
                     "dead_band": identified.dead_band(ident, rig_cfg)}
        t0 = time.perf_counter()
        try:
            res = run_headless(job, hal, cfg, kin, **extra)
        finally:
            hal.close()
        wall = time.perf_counter() - t0
    finally:
        loop_mod.Plausibility = base
    rep = build_report(res, cfg, kin, job_name=name, profile=profile, seed=seed)
    tel = res.telemetry
    # the standstill allowance this print needed: its largest |q_ref - y| less the per-speed part of FERROR
    need = np.abs(tel["q_ref_mm"] - tel["q_mm"]) - cfg.limits.following_error_per_mm_s * np.abs(tel["qd_ref_mm_s"])
    fe_need_mm = float(need.max()) if need.size else 0.0
    worst = made[-1].worst if made else np.zeros(len(MARGIN_NAMES))
    k = int(np.argmax(worst))
    fault = res.faults[0] if res.faults else None
    return {"hal": hal_name, "profile": profile, "seed": seed, "sample": name, "truth": truth, "noise": noise,
            "ticks": int(res.telemetry["t_s"].shape[0]), "completed": fault is None,
            "trip": None if fault is None else {"kind": fault["kind"], "message": fault["message"],
                                                "t_s": fault["t_s"]},
            "ee_max_mm": float(rep["end_effector_error"]["max_mm"]),
            "ee_rms_mm": float(rep["end_effector_error"]["rms_mm"]),
            "true_max_mm": float(rep.get("true_platform_error", {}).get("max_mm", float("nan"))),
            "closest_margin": float(worst[k]), "closest_check": MARGIN_NAMES[k], "fe_need_mm": fe_need_mm,
            "margins": dict(zip(MARGIN_NAMES, map(float, worst))), "wall_s": wall,
            "config": "default" if ident is None else "identified",
            "applied": None if ident is None else _applied(ident, rig_cfg)}


def _applied(ident, cfg) -> dict:
    """What pneud takes from ``ident``: the groups used, and the values the controller ends up with."""
    from pneu import identified
    app = identified.apply(cfg, ident)
    return {"groups": [g for g, d in identified.decisions(ident, cfg).items() if d["use"]],
            "null_offset_v": [float(x) for x in identified.null_offset_v(ident, cfg)],
            "dead_band": [float(x) for x in identified.dead_band(ident, cfg)],
            "line_delay_max_s": float(app.valves.line_delay_max_s),
            "overrides": identified.overrides(ident, cfg)}


def identify_one(case) -> dict:
    """The identification of (hal, profile, seed) headless, every step (or ``steps``); the identified.yaml
    mapping, plain (picklable, JSON)."""
    import io

    from pneu import config
    from pneu.identify.rig import HeadlessRig
    from pneu.identify.run import identify, select
    from pneu.kinematics import DeltaKinematics
    from pneu.rt.headless import virtual_hal
    hal_name, profile, seed, steps = case
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    hal = virtual_hal(cfg, hal_name, profile=profile, seed=seed)
    rig = HeadlessRig(cfg, kin, hal)
    from pneu.identify.rig import ExperimentFault
    t0 = time.perf_counter()
    error = None
    try:
        data, _ = identify(rig, cfg, select(steps), supply_confirmed=True, hal_name=f"{hal_name} {profile} {seed}",
                           out=io.StringIO())
    except ExperimentFault as exc:  # a trip in an experiment is a result of the benchmark (valves centred), not its end
        data, error = None, str(exc)
    finally:
        rig.close()
    return {"hal": hal_name, "profile": profile, "seed": seed, "identified": data, "error": error,
            "wall_s": time.perf_counter() - t0}


def reverify_one(case) -> dict:
    """An earlier identification's measured sections with the verification repeated (fresh rig, same plant
    draw) by the code as it is now."""
    from pneu import config
    from pneu.identify.rig import HeadlessRig
    from pneu.identify.run import _plain
    from pneu.identify.verify import verify
    from pneu.kinematics import DeltaKinematics
    from pneu.rt.headless import virtual_hal
    hal_name, profile, seed, data = case
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    measured = {k: v for k, v in data.items() if k not in ("meta", "verification")}
    hal = virtual_hal(cfg, hal_name, profile=profile, seed=seed)
    rig = HeadlessRig(cfg, kin, hal)
    t0, t_rig = time.perf_counter(), rig.elapsed_s
    try:
        section, _ = verify(rig, measured)
        verify_rig_s = rig.elapsed_s - t_rig
    finally:
        rig.close()
    return {"hal": hal_name, "profile": profile, "seed": seed, "identified": {**data, "verification": _plain(section)},
            "verify_rig_s": round(verify_rig_s, 2), "wall_s": time.perf_counter() - t0}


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


def noise_medians(rows) -> list[dict]:
    """One row per (hal, profile, seed, sample, config) from its noise realisations: completed only if every
    realisation completed (the first trip kept), max and RMS the medians of the completed ones, their range
    kept beside them. A single realisation is its own row."""
    groups = collections.OrderedDict()
    for r in rows:
        groups.setdefault((r["hal"], r["profile"], r["seed"], r["sample"], r["config"]), []).append(r)
    out = []
    for rs in groups.values():
        if len(rs) == 1:
            out.append(rs[0])
            continue
        done = [r for r in rs if r["completed"]]
        trips = [r for r in rs if not r["completed"]]
        med = lambda k: float(np.median([r[k] for r in done])) if done else float("nan")
        out.append({**rs[0], "noise": [r.get("noise") for r in rs], "completed": not trips,
                    "trip": trips[0]["trip"] if trips else None,
                    "ee_max_mm": med("ee_max_mm"), "ee_rms_mm": med("ee_rms_mm"),
                    "ee_max_range_mm": [min(r["ee_max_mm"] for r in done), max(r["ee_max_mm"] for r in done)] if done else None,
                    "ee_rms_range_mm": [min(r["ee_rms_mm"] for r in done), max(r["ee_rms_mm"] for r in done)] if done else None})
    return out


def identify_cells(rows) -> list[dict]:
    """Per (profile, sample): default -> identified over the same seeds (same plant draws); several noise
    realisations of a print compared by their medians (noise_medians)."""
    rows = noise_medians(rows)
    pairs = collections.OrderedDict()
    for r in rows:
        pairs.setdefault((r["hal"], r["profile"], r["sample"]), {}).setdefault(r["seed"], {})[r["config"]] = r
    out = []
    for (hal, profile, sample), by_seed in pairs.items():
        seeds = sorted(s for s, d in by_seed.items() if "default" in d and "identified" in d)
        b = [by_seed[s]["default"] for s in seeds]
        a = [by_seed[s]["identified"] for s in seeds]
        done = [(x, y) for x, y in zip(b, a) if x["completed"] and y["completed"]]
        better = [x["seed"] for x, y in done if y["ee_max_mm"] < x["ee_max_mm"] and y["ee_rms_mm"] < x["ee_rms_mm"]]
        worse = [x["seed"] for x, y in done if y["ee_max_mm"] > x["ee_max_mm"] or y["ee_rms_mm"] > x["ee_rms_mm"]]
        trips = lambda rs: dict(collections.Counter(r["trip"]["kind"] for r in rs if not r["completed"]))
        worst = lambda rs, k: max((r[k] for r in rs if r["completed"]), default=float("nan"))
        out.append({"hal": hal, "profile": profile, "sample": sample, "seeds": seeds, "better_both": better,
                    "worse_either": worse, "before_max_mm": worst(b, "ee_max_mm"), "before_rms_mm": worst(b, "ee_rms_mm"),
                    "after_max_mm": worst(a, "ee_max_mm"), "after_rms_mm": worst(a, "ee_rms_mm"),
                    "trips_before": trips(b), "trips_after": trips(a)})
    return out


def identify_markdown(table, rows) -> str:
    lines = ["| profile | sample | seeds better in max and RMS | worse in max or RMS (seeds) | worst max before -> after (mm) "
             "| worst RMS before -> after (mm) | false trips default / identified |", "|---|---|---|---|---|---|---|"]
    for c in table:
        trips = lambda d: ", ".join(f"{k}: {v}" for k, v in sorted(d.items())) or "0"
        lines.append(f"| {c['profile']} | {c['sample']} | {len(c['better_both'])}/{len(c['seeds'])} "
                     f"| {', '.join(map(str, c['worse_either'])) or '-'} | {c['before_max_mm']:.3f} -> {c['after_max_mm']:.3f} "
                     f"| {c['before_rms_mm']:.3f} -> {c['after_rms_mm']:.3f} | {trips(c['trips_before'])} / {trips(c['trips_after'])} |")
    merged = noise_medians(rows)
    k = max((len(r["noise"]) for r in merged if isinstance(r.get("noise"), list)), default=1)
    unit = "mm" if k == 1 else f"mm, medians of {k} noise realisations"
    lines += ["", f"| profile | seed | sample | default max / RMS ({unit}) | identified max / RMS ({unit}) | groups used |",
              "|---|---|---|---|---|---|"]
    by = {(r["profile"], r["seed"], r["sample"], r["config"]): r for r in merged}
    for (profile, seed, sample, conf), r in by.items():
        if conf != "default" or (profile, seed, sample, "identified") not in by:
            continue
        a = by[(profile, seed, sample, "identified")]
        fmt = lambda x: (f"{x['ee_max_mm']:.3f} / {x['ee_rms_mm']:.3f}" if x["completed"] else f"trip {x['trip']['kind']}")
        flag = "" if not (r["completed"] and a["completed"]) else (
            " (better)" if a["ee_max_mm"] < r["ee_max_mm"] and a["ee_rms_mm"] < r["ee_rms_mm"] else
            " (worse)" if a["ee_max_mm"] > r["ee_max_mm"] or a["ee_rms_mm"] > r["ee_rms_mm"] else "")
        lines.append(f"| {profile} | {seed} | {sample} | {fmt(r)} | {fmt(a)}{flag} | {', '.join(a['applied']['groups']) or 'none'} |")
    return "\n".join(lines)


def _each(fn, cases, jobs):
    """fn over cases, in ``jobs`` spawned processes when more than one; results as they finish."""
    if jobs > 1:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(jobs) as pool:
            yield from pool.imap_unordered(fn, cases, chunksize=1)
    else:
        yield from map(fn, cases)


def identify_unit(case) -> tuple[dict, list]:
    """One (hal, profile, seed): its identification (made, reused, or reused with the verification repeated),
    then every sample with the default config and with the identification applied."""
    hal, profile, seed, samples_, settings, steps, earlier, keep, noise_runs = case
    if earlier is None:
        ident = identify_one((hal, profile, seed, steps))
    elif keep:
        ident = {"hal": hal, "profile": profile, "seed": seed, "identified": earlier, "wall_s": 0.0}
    else:
        ident = reverify_one((hal, profile, seed, earlier))
    # a stopped identification leaves nothing to apply: the default runs alone, the stop in the identifications
    configs = ((None,),) if ident["identified"] is None else ((None,), (None, ident["identified"]))
    # realisation 0 is the seed's own noise; the others draw the sensors' noise anew on the same plant
    rows = [run_one((hal, profile, seed, name, settings) + extra + (None,) * (2 - len(extra)) + (k or None,))
            for name in samples_ for extra in configs for k in range(noise_runs)]
    return ident, rows


def _unit_done(ident, t0) -> str:
    """The progress line of one finished (profile, seed) of --identify."""
    return (f"{ident['profile']} seed {ident['seed']} done ({time.perf_counter() - t0:.0f} s)"
            + (f": identification stopped: {ident['error']}" if ident.get("error") else ""))


def main_identify(a) -> int:
    """--identify: the identification once per (profile, seed), then each sample with and without it; the
    JSON is rewritten after every (profile, seed), seeds interleaved across the profiles."""
    t0 = time.perf_counter()
    profiles, seeds = a.profiles.split(","), a.seeds
    keys = [(a.hal, p, s) for s in seeds for p in profiles]
    earlier = {}
    if a.identified_from:
        earlier = a.earlier  # read and checked by _check_inputs
        missing = [k for k in keys if k not in earlier]
        for k in missing:
            print(f"--identified-from {a.identified_from}: no identification for {k}: left out", flush=True)
        keys = [k for k in keys if k in earlier]
    units = [k + (a.samples.split(","), tuple(a.set), a.steps, earlier.get(k), a.keep_verification, a.noise_runs)
             for k in keys]
    idents, rows = [], []

    def save():
        rows.sort(key=lambda r: (PROFILES.index(r["profile"]) if r["profile"] in PROFILES else 99, r["sample"],
                                 r["seed"], r["config"], r.get("noise") or 0))
        table = identify_cells(rows)
        if a.json:
            Path(a.json).write_text(json.dumps({"identifications": idents, "rows": rows, "cells": table}, indent=1))
        return table

    for ident, got in _each(identify_unit, units, a.jobs):
        idents.append(ident)
        rows.extend(got)
        save()
        print(_unit_done(ident, t0), flush=True)
    table = save()
    print(identify_markdown(table, rows))
    stopped = [f"{i['profile']} seed {i['seed']}: {i['error']}" for i in idents if i.get("error")]
    if stopped:
        print("identifications stopped (their seeds have the default runs only):\n  " + "\n  ".join(stopped))
    print(f"({len(idents)} identifications and {len(rows)} runs in {time.perf_counter() - t0:.0f} s wall)")
    return 0 if all(r["completed"] for r in rows) else 1


def _check_inputs(a) -> None:
    """The backend, its profiles, the samples and the --set keys, before anything runs (a worker would
    meet them as a traceback)."""
    from pneu import config
    from pneu.errors import UserError
    from pneu.hal import backend_class
    from pneu.planning import samples
    try:
        backend_class(a.hal)
    except UserError as exc:
        _bad_input(f"--hal: {exc}")
    unknown = [n for n in a.samples.split(",") if n not in samples.NAMES]
    if unknown:
        _bad_input(f"--samples: unknown sample {unknown[0]!r}: use one of {', '.join(samples.NAMES)}")
    if a.hal == "sim":
        unknown = [p for p in a.profiles.split(",") if p not in PROFILES]
        if unknown:
            _bad_input(f"--profiles: unknown profile {unknown[0]!r}: use one of {', '.join(PROFILES)}")
    _with(config.default(), tuple(a.set))
    if a.identified_from:
        a.earlier = _earlier_identifications(a.identified_from)


def _earlier_identifications(path: str) -> dict:
    """(hal, profile, seed) -> identified mapping from a bench_identify JSON (a list) or an earlier
    ``--identify`` run's (its ``identifications``); a file that is missing or not such JSON is one line."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        _bad_input(f"--identified-from {path}: {exc.__class__.__name__}: {exc}")
    if isinstance(data, dict):  # an earlier --identify run's JSON; bench_identify's is the list itself
        data = data.get("identifications", [])
    if not isinstance(data, list):
        _bad_input(f"--identified-from {path}: expected a list of identifications or an --identify run's JSON")
    try:
        return {(e.get("hal", "sim"), e["profile"], int(e["seed"])): e["identified"]
                for e in data if isinstance(e, dict) and e.get("identified")}
    except (KeyError, TypeError, ValueError) as exc:
        _bad_input(f"--identified-from {path}: an identification without its profile or seed ({exc})")


def main(argv=None) -> int:
    from pneu.planning import samples
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", default=",".join(samples.NAMES))
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--seeds", type=cliargs.seeds, default=list(SEEDS), help="e.g. 1-8 or 1,3")
    ap.add_argument("--hal", default="sim", help="sim, or a third-party virtual-clock backend module:Class")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes")
    ap.add_argument("--json", help="write every run's row here")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="what-if config setting (diagnostic: which check trips next)")
    ap.add_argument("--truth", choices=TRUTH, help="the identified-case stand-in: each seed's true line delay "
                    "(line), or every value identification gives, true, in the loop's config only (all)")
    ap.add_argument("--identify", action="store_true",
                    help="issue 16: each sample with the default config and with what pneud applies after identification")
    ap.add_argument("--steps", default=None, help="--identify: identification steps (identify's --only; default all)")
    ap.add_argument("--identified-from", metavar="F.json",
                    help="--identify: the identifications of an earlier bench_identify / --identify run")
    ap.add_argument("--keep-verification", action="store_true",
                    help="--identified-from: keep its verification instead of repeating it")
    ap.add_argument("--noise-runs", type=cliargs.positive_int, default=1, metavar="K",
                    help="--identify: each print on K sensor-noise realisations of the same plant draw (the seed's "
                         "own first), compared by their medians")
    a = ap.parse_args(argv)
    _check_inputs(a)
    if a.identify:
        return main_identify(a)
    cases = [c + (tuple(a.set), a.truth) for c in itertools.product([a.hal], a.profiles.split(","),
                                                            a.seeds,
                                                            a.samples.split(","))]
    t0 = time.perf_counter()
    rows = list(_each(run_one, cases, a.jobs))
    rows.sort(key=lambda r: (PROFILES.index(r["profile"]) if r["profile"] in PROFILES else 99, r["sample"],
                             r["seed"]))
    print(markdown(cells(rows)))
    print(f"({len(rows)} runs in {time.perf_counter() - t0:.0f} s wall)")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0 if all(r["completed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
