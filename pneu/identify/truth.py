"""Identified values against the simulated rig's true parameters (SimHal.params), with issue 16's
tolerances. What "true" means where the plant has more structure than the identified model:

- Coulomb: the plant's level F_C0 + f_cp (p_A + p_B - 2 p_atm) at the pressure sum the friction passes ran
  at (pneu.sim.friction.levels, without its small guide term mu |N| and the zero-mean ripple);
- breakaway: K_brk times that level at the breakaway's pressure sum;
- null offset: the spool fraction s_off (PLANT.md 1.3), absolute tolerance 0.01;
- dead band: the spool overlap d (PLANT.md 1.3), 20 % of it but never less than one DAC code (10 V / 4096
  on the 5 V half range: 0.00049 of it, PLANT.md 5). Every command the valve gets, the experiment's pulses
  and the controller's dead-band skip, is a whole code, so a band known to less than one code changes no
  command the rig can issue, and the pulses cannot resolve it (their levels are codes; the edge fit's grid
  is 0.0005). 20 % of a 0.0002 overlap would ask for 0.00004, a tenth of a code.

The second plant family (profiles "stiction", "stiction-mismatched", pneu.sim.stiction) has its own
friction and valve parameters: Coulomb per direction without pressure dependence (the friction passes
measure the mean of the two directions: truth = (F_C+ + F_C-)/2), breakaway K_brk times that, its own
viscous coefficient; the valve's C at full opening per side from Cd Av (C = Cd Av C1 / (rho0 sqrt(T0)),
PLANT.md 1.2) times the mean area gain of the two edges that side opens (P->A and B->R; A->R and P->B).
Its flow map is progressive (area ~ a^n, n 1-1.5), so a C fitted at openings of 0.15-0.22 reads lower
than the full-opening value by about a^(n-1): that row shows the model mismatch, not noise.
"""

from __future__ import annotations

import numpy as np

from pneu.hal.calibration import DAC_CODES

# one DAC code as a fraction of the valve's half range (PCI-1720U 12 bit on 0-10 V, the MPYE's centre 5 V
# with 5 V either way: thesis Table 2.1, PLANT.md 5)
COMMAND_STEP = 10.0 / DAC_CODES / 5.0
ABS_FLOORS = {"dead_band": COMMAND_STEP}  # relative tolerances with an absolute floor (see above)

TOLERANCES = {"null_offset": ("abs", 0.01), "dead_band": ("rel", 0.20), "sonic_conductance": ("rel", 0.10),
              "dead_volume": ("rel", 0.20), "coulomb": ("rel", 0.15), "breakaway": ("rel", 0.20),
              "viscous": ("rel", 0.30), "pressure_noise": ("rel", 0.20)}


def _second_family(params) -> bool:
    return getattr(params, "profile", "") in ("stiction", "stiction-mismatched")


def _conductance_truth(pv, i, side, params):
    """C at full opening of valve ``i`` on side "pos" or "neg" (m^3/(s Pa))."""
    if not _second_family(params):
        return pv["sonic_conductance_m3_per_s_pa"][i]
    import math
    from pneu.sim.stiction import orifice_constants
    c1 = orifice_constants(1.4, 287.0, 0.995)[0]
    c = pv["orifice_cd_area_m2"][i] * c1 / (1.185 * math.sqrt(293.15))
    gains = ("edge_gain_pa", "edge_gain_br") if side == "pos" else ("edge_gain_ar", "edge_gain_pb")
    return c * 0.5 * (pv[gains[0]][i] + pv[gains[1]][i])


def rows(ident: dict, params) -> list[dict]:
    """One row per value and axis: name, axis, truth, identified, error (abs or relative), tolerance, ok."""
    pv = params.values
    second = _second_family(params)
    out = []

    def add(name, axis, truth, value):
        kind, tol = TOLERANCES[name]
        err = value - truth if kind == "abs" else (value - truth) / truth if truth else float("inf")
        # how far outside its tolerance (<= 1: within); a floored relative row is within if either holds
        score = abs(err) / tol
        if name in ABS_FLOORS:
            score = min(score, abs(value - truth) / ABS_FLOORS[name])
        row = {"name": name, "axis": axis, "truth": float(truth), "identified": float(value),
               "error": float(err), "kind": kind, "tolerance": tol, "ok": bool(score <= 1.0), "score": float(score)}
        if name in ABS_FLOORS:
            row["abs_floor"] = ABS_FLOORS[name]
        out.append(row)

    v = ident.get("valves")
    if v:
        for i in range(3):
            add("null_offset", "ABC"[i], pv["null_offset"][i], v["null_offset"][i])
            add("dead_band", "ABC"[i], pv["dead_band"][i], v["dead_band"][i])
            for d in ("pos", "neg"):
                add("sonic_conductance", f"{'ABC'[i]}{'+' if d == 'pos' else '-'}",
                    _conductance_truth(pv, i, d, params), v[f"sonic_conductance_{d}_m3_per_s_pa"][i])
    c = ident.get("chambers")
    if c:
        for i in range(3):
            add("dead_volume", f"{'ABC'[i]}1", pv["dead_volume_a_m3"][i] * 1e6, c["dead_volume_a_cm3"][i])
            add("dead_volume", f"{'ABC'[i]}2", pv["dead_volume_b_m3"][i] * 1e6, c["dead_volume_b_cm3"][i])
    f = ident.get("friction")
    if f:
        for i in range(3):
            if second:
                level = 0.5 * (pv["coulomb_pos_n"][i] + pv["coulomb_neg_n"][i])
                visc = pv["viscous_stick_n_s_m"][i]
            else:
                level = pv["coulomb_n"][i] + pv["coulomb_per_pa"][i] * f["pressure_sum_bar"][i] * 1e5
                visc = pv["viscous_n_s_m"][i]
            add("coulomb", "ABC"[i], level, f["coulomb_n"][i])
            add("viscous", "ABC"[i], visc, f["viscous_n_s_per_m"][i])
    b = ident.get("breakaway")
    if b:
        for i in range(3):
            if second:
                fs = pv["breakaway_ratio_stick"][i] * 0.5 * (pv["coulomb_pos_n"][i] + pv["coulomb_neg_n"][i])
            else:
                fs = pv["breakaway_ratio"][i] * (pv["coulomb_n"][i] + pv["coulomb_per_pa"][i] * b["pressure_sum_bar"][i] * 1e5)
            add("breakaway", "ABC"[i], fs, b["breakaway_n"][i])
    s = ident.get("sensors")
    if s:
        sig = np.asarray(s["pressure_noise_bar"])
        for i in range(3):
            for j in range(2):
                add("pressure_noise", f"{'ABC'[i]}{j + 1}", pv["pressure_noise_bar"], sig[i, j])
    return out


def table(rs: list[dict]) -> str:
    lines = ["| value | axis | truth | identified | error | tolerance | ok |", "|---|---|---|---|---|---|---|"]
    for r in rs:
        err = f"{r['error']:+.4f}" if r["kind"] == "abs" else f"{100 * r['error']:+.1f} %"
        tol = f"{r['tolerance']}" if r["kind"] == "abs" else f"{100 * r['tolerance']:.0f} %"
        if "abs_floor" in r:
            tol += f" (>= {r['abs_floor']:.5f})"
        lines.append(f"| {r['name']} | {r['axis']} | {r['truth']:.4g} | {r['identified']:.4g} | {err} | {tol} | "
                     f"{'yes' if r['ok'] else 'NO'} |")
    return "\n".join(lines)
