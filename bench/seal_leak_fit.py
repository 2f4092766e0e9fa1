#!/usr/bin/env python3
"""Is the piston seal's leak between chambers A and B identifiable from the chamber step's fills (issue 16,
a diagnostic, never a fix)?

Runs the sensors, valves and chambers steps on (profile, seed) headless, keeps every fill's rows of the
dead-volume fit (pneu.identify.steps.chambers) and, from the same windows of the same record, the seal's
leak form into the chamber: laminar, the other chamber's pressure less this one's (PLANT.md 1.3: "a small
one between chambers A and B"), or an ISO 6358 orifice, signed (PLANT.md 1.1). Then it fits each chamber's
rows again with one more column, the seal's conductance free (no prior: PLANT.md gives no magnitude),
either per chamber ("own") or one per axis shared by its chambers A and B with the flow's sign flipped
("shared", the same seal), and prints per variant the dead volumes against SimHal.params, V0's sigma, the
fitted conductance with its sigma and the correlation of its estimate with V0's (from the covariance).

    bench/seal_leak_fit.py --profiles mismatched,hard,stiction --seeds 1-8
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import cliargs  # noqa: E402

NAMES = ("A1", "B1", "C1", "A2", "B2", "C2")
FORMS = ("laminar", "orifice")
MODES = ("none", "own", "shared")
TOL = 0.20   # issue 16's dead-volume tolerance


def seal_forms(cx, rec, win, axis, ch):
    """The seal's leak into chamber ch over the window: (p_o - p) in Pa (laminar) and the signed ISO 6358
    orifice flow per unit sonic conductance (kg/s per m^3/(s Pa)), each the window's mean."""
    from pneu.identify import estimators as E
    a, b = win
    p = rec["p_bar"][a:b, axis, :] * 1e5 + cx.p_amb
    p_this, p_o = p[:, ch], p[:, 1 - ch]
    up, dn = np.maximum(p_this, p_o), np.minimum(p_this, p_o)
    orifice = np.sign(p_o - p_this) * E.fill_normaliser(up, dn, cx.b, cx.t_k)
    return float(np.mean(p_o - p_this)), float(np.mean(orifice))


def capture(profile, seed):
    """Per chamber (A1 B1 C1, then A2 B2 C2) the chamber fit's rows, the two seal forms per row over the
    same N(p_s, p), the valve's C; the plant's dead volumes (m^3) and seal conductances; the step's
    section."""
    from pneu import config
    from pneu.hal import make_backend
    from pneu.identify import steps
    from pneu.identify.rig import HeadlessRig
    from pneu.identify.run import identify
    from pneu.kinematics import DeltaKinematics
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    forms, fits = {}, []
    leak_form, dv_fit = steps._exhaust_leak_form, steps._dead_volume_fit

    def leak_form_and_seal(cx, rec, win, axis, ch):
        # called once per row, in the order chambers() appends the rows of chamber (axis, ch)
        g_out = leak_form(cx, rec, win, axis, ch)
        forms.setdefault((axis, ch), []).append((*seal_forms(cx, rec, win, axis, ch), g_out))
        return g_out

    def fit_and_keep(cx, rows, n_levels, v_nominal, c_valve):
        fits.append((rows.copy(), n_levels, v_nominal, c_valve))
        return dv_fit(cx, rows, n_levels, v_nominal, c_valve)

    steps._exhaust_leak_form, steps._dead_volume_fit = leak_form_and_seal, fit_and_keep
    hal = make_backend("sim", cfg, profile=profile, seed=seed, clock="virtual", start="home")
    rig = HeadlessRig(cfg, kin, hal)
    try:
        data, _ = identify(rig, cfg, ["sensors", "valves", "chambers"], supply_confirmed=True,
                           hal_name=f"sim {profile} {seed}", out=io.StringIO())
    finally:
        rig.close()
        steps._exhaust_leak_form, steps._dead_volume_fit = leak_form, dv_fit
    chambers = []
    for k, (rows, n_levels, v_nominal, c_valve) in enumerate(fits):   # chambers(): side a, b; axis 0-2
        axis, ch = k % 3, k // 3
        f = np.array(forms[(axis, ch)])
        if f.shape[0] != rows.shape[0]:
            raise RuntimeError(f"chamber {NAMES[k]}: {f.shape[0]} windows seen, {rows.shape[0]} rows fitted")
        # the rows hold the exhaust leak's form / N(p_s, p); the same N divides the seal's forms
        per_n = rows[:, 6] / f[:, 2]
        chambers.append({"rows": rows, "seal": f[:, :2] * per_n[:, None], "n_levels": n_levels,
                         "v_nominal": v_nominal, "c_valve": c_valve})
    pv = hal.params.values
    truth = [pv["dead_volume_a_m3"][i] for i in range(3)] + [pv["dead_volume_b_m3"][i] for i in range(3)]
    return steps.Context(cfg), chambers, truth, list(pv["seal_leak_m3_per_s_pa"]), data["chambers"]


def _block(cx, c, form):
    """One chamber's weighted equations as chambers()' fit builds them (pneu.identify.steps._dead_volume_fit:
    V0, K_j, D_k, the exhaust edge's leak) and the weighted seal column (its sign: flow into the chamber)."""
    lv, r, mo, x, se, pose, g_out = c["rows"].T[:7]
    lv, pose = lv.astype(int), pose.astype(int)
    cols = [r] + [-(lv == j).astype(float) for j in range(c["n_levels"])]
    cols += [-(pose == k).astype(float) for k in np.unique(pose)]
    with_fills = np.isin(pose, np.unique(pose[lv >= 0]))
    cols.append(np.where(with_fills, g_out, 0.0))
    # like the exhaust leak, D_k holds the seal's flow at the hold; the column its change over a fill
    seal = np.where(with_fills, -c["seal"][:, FORMS.index(form)], 0.0)
    y = -cx.area_m2 * x * r - mo
    wt = 1.0 / np.maximum((c["v_nominal"] + cx.area_m2 * x) * se, 1e-30)
    return np.column_stack(cols) * wt[:, None], y * wt, seal * wt


def fit(cx, chambers, form, mode):
    """Joint weighted least squares over ``chambers`` (one, or an axis's A and B for "shared"), each with
    its exhaust-leak prior (steps.EXHAUST_LEAK_FRACTION); per chamber (V0, sigma, G, G sigma, corr(V0, G))
    in m^3, and kappa R T G (the column's coefficient) in the form's units."""
    from pneu.identify.steps import EXHAUST_LEAK_FRACTION
    parts = [_block(cx, c, form) for c in chambers]
    widths = [p[0].shape[1] for p in parts]
    n_seal = {"none": 0, "own": len(parts), "shared": 1}[mode]
    n_cols = sum(widths) + n_seal
    rows_a, rows_y, v0_at, leak_at = [], [], [], []
    off = 0
    for bi, ((aw, yw, sw), w) in enumerate(zip(parts, widths)):
        m = np.zeros((aw.shape[0], n_cols))
        m[:, off:off + w] = aw
        if mode != "none":
            m[:, sum(widths) + (bi if mode == "own" else 0)] = sw
        rows_a.append(m)
        rows_y.append(yw)
        v0_at.append(off)
        leak_at.append(off + w - 1)
        off += w
    f_mean, f_sigma = EXHAUST_LEAK_FRACTION
    for bi, c in enumerate(chambers):
        prior = np.zeros(n_cols)
        prior[leak_at[bi]] = 1.0 / (f_sigma * cx.kappa * cx.rt * c["c_valve"])
        rows_a.append(prior[None])
        rows_y.append(np.array([f_mean / f_sigma]))
    a, y = np.vstack(rows_a), np.concatenate(rows_y)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = y - a @ coef
    chi2 = max(1.0, float(res @ res) / max(1, len(y) - n_cols))
    cov = np.linalg.pinv(a.T @ a) * chi2
    out = []
    for bi in range(len(chambers)):
        i0 = v0_at[bi]
        d = {"v0": float(coef[i0]), "sigma": math.sqrt(max(cov[i0, i0], 0.0))}
        if mode != "none":
            js = sum(widths) + (bi if mode == "own" else 0)
            d.update(g=float(coef[js]), g_sigma=math.sqrt(max(cov[js, js], 0.0)),
                     corr=float(cov[i0, js] / math.sqrt(max(cov[i0, i0] * cov[js, js], 1e-300))))
        out.append(d)
    return out


def variants(cx, chambers):
    """{(form, mode): six per-chamber results (A1 B1 C1 A2 B2 C2)}."""
    out = {}
    for form in FORMS:
        for mode in MODES:
            if mode == "none" and form != FORMS[0]:
                continue
            if mode == "shared":
                res = [None] * 6
                for i in range(3):
                    res[i], res[3 + i] = fit(cx, [chambers[i], chambers[3 + i]], form, mode)
            else:
                res = [fit(cx, [c], form, mode)[0] for c in chambers]
            out[(form, mode)] = res
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default="mismatched,hard,stiction")
    ap.add_argument("--seeds", type=cliargs.seeds, default=list(range(1, 9)), help="e.g. 1-8 or 1,3")
    ap.add_argument("--verbose", action="store_true", help="every chamber's line, not only the summary")
    args = ap.parse_args(argv)
    from pneu.sim.params import PROFILES
    profiles = [p.strip() for p in args.profiles.split(",")]
    for p in profiles:
        if p not in PROFILES:
            ap.error(f"--profiles: unknown profile {p!r} (one of {', '.join(PROFILES)})")
    for profile in profiles:
        tally = {}
        for seed in args.seeds:
            cx, chambers, truth, seal_truth, ident = capture(profile, seed)
            krt = cx.kappa * cx.rt
            # the "none" variant is the step's own fit: it must give the step's own numbers
            got = [ident["dead_volume_a_cm3"][i] for i in range(3)] + [ident["dead_volume_b_cm3"][i] for i in range(3)]
            for key, res in variants(cx, chambers).items():
                t = tally.setdefault(key, {"err": [], "sig": [], "corr": [], "neg": 0, "n_g": 0, "ratio": [], "miss": []})
                for k, d in enumerate(res):
                    if key[1] == "none" and abs(round(max(d["v0"], 0.0) * 1e6, 3) - got[k]) > 2e-3:
                        raise RuntimeError(f"{profile} {seed} {NAMES[k]}: refit {d['v0'] * 1e6:.3f} != step's {got[k]}")
                    e = (max(d["v0"], 0.0) - truth[k]) / truth[k]
                    t["err"].append(e)
                    t["sig"].append(d["sigma"] / truth[k])
                    if abs(e) > TOL:
                        t["miss"].append(f"{seed}{NAMES[k]} {e:+.0%}")
                    line = f"{profile} {seed} {key[0]:7s} {key[1]:6s} {NAMES[k]} V0 {e:+6.1%} sigma {d['sigma'] / truth[k]:5.1%}"
                    if "g" in d:
                        t["corr"].append(d["corr"])
                        if key[1] == "own" or k < 3:   # "shared": one conductance per axis, counted once
                            t["n_g"] += 1
                            t["neg"] += d["g"] < 0
                            if key[0] == "orifice":   # the simulated seal is an ISO 6358 orifice: comparable
                                t["ratio"].append(d["g"] / krt / seal_truth[k % 3])
                        line += f" kRT G {d['g']:+.2e} +- {d['g_sigma']:.1e} corr(V0, G) {d['corr']:+.2f}"
                    if args.verbose:
                        print(line)
            print(f"{profile} seed {seed} done", file=sys.stderr, flush=True)
        for (form, mode), t in tally.items():
            e = np.array(t["err"])
            s = (f"{profile:19s} {form:7s} {mode:6s} dead volume within {TOL:.0%}: {np.sum(np.abs(e) <= TOL)}/{e.size}, "
                 f"worst {e[np.argmax(np.abs(e))]:+.0%}, median |err| {np.median(np.abs(e)):.1%}, median sigma "
                 f"{np.median(t['sig']):.1%}")
            if t["corr"]:
                s += f", median |corr(V0, G)| {np.median(np.abs(t['corr'])):.2f}, G < 0 in {t['neg']}/{t['n_g']}"
            if t["ratio"]:
                s += f", G / truth median {np.median(t['ratio']):.2f} (10-90 % {np.percentile(t['ratio'], 10):.1f} .. {np.percentile(t['ratio'], 90):.1f})"
            print(s)
            print(f"{'':19s}   misses: {', '.join(t['miss']) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
