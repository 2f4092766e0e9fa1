"""The identification steps: each plans bounded programs (pneu.identify.programs), plays them on a rig
(pneu.identify.rig: the daemon's loop, in-process or through pneud) and inverts the plant equations on what
they recorded (pneu.identify.estimators). Methods, bounds and equations: docs/identify.md.

Every step returns (section dict for identified.yaml, raw dict for the figures). Steps that need an
earlier step's values (the valve edges) take them from ``known`` (this run's results, else the previous
identification, else the config's nominal values).
"""

from __future__ import annotations

import math

import numpy as np

from pneu.config import piston_area_m2
from pneu.identify import estimators as E
from pneu.identify import programs as P
from pneu.rt.program import Program

MID_MM = 250.0           # mid-stroke pose for the valve and friction experiments (all pistons equal)
TOP_MM = 15.0            # near the upper end: chamber A small (dead volume + 7.4 cm3)
BOTTOM_MM = 485.0        # near the lower end: chamber B small
# moves between poses: at the loop's own internal-move speed (motion.move_speed_mm_s, peak piston speed);
# a faster reference leaves no room under the joint speed limit for the slip after a sticking seal (the
# hard profile's pistons reached 250 mm/s on a 90 mm/s pose move)
PULSE_S = 0.060          # open-loop valve pulse ...
PULSE_SKIP_S = 0.012     # ... evaluated after this (DAC tick + spool + line delay + sensor lag, PLANT.md 1.3, 5)
RESTORE_S = 0.160        # closed-loop hold between pulses (pressures and position restored)
END_WINDOW_MM = 6.0        # open-loop room for the fill pulses near an end (inside the soft limits)
FRICTION_SPEEDS_MM_S = (12.0, 30.0, 70.0)  # and the print speed (limits.print_speed_mm_s, in friction()): the
# feed-forward is needed over the speeds prints use, and the top one carries the viscous term. Not faster:
# the joint limit must leave the controller room for the slip after a sticking start (the hard profile's
# pistons passed 250 mm/s in a 160 mm/s and in a 125 mm/s pass)
FRICTION_STROKE_MM = 80.0
STEADY_SPREAD = 1.0 / 3.0  # a pass slides steadily when its speed's spread is below a third of its speed

# the command past the identified edge ramps over the program from the first to the second: a fixed 0.015
# let the chambers' fill and their leaks balance below the breakaway of the hard profile's 1.5x seals (the
# force levelled at 22 N of a 73 N breakaway). The ramp's rate matters too: under a rising force LuGre
# creeps (PLANT.md 2.1's drift under sub-breakaway forces), and with soft bristles a slow ramp reaches the
# 2 mm stop before the force reaches F_S (to 0.08 in 4 s: -34 % on hard seed 5's axis A; to 0.16: -19 %)
BREAKAWAY_EXTRA = (0.008, 0.16)
BREAKAWAY_S = 4.0
BREAKAWAY_TRAVEL_MM = 2.0  # > the LuGre presliding before breakaway, F_S / sigma0 <= ~1 mm (PLANT.md 2.2: sigma0 >= 1e5 N/m, F_S <= ~100 N)
BRISTLE_STIFFNESS_MIN_N_M = 1e5   # the softest seal bristles (PLANT.md 2.2: sigma0 1e5-1e6 N/m): the pulses' release


class Context:
    """Rig constants the estimators need, from the config (SI)."""

    def __init__(self, cfg):
        self.cfg = cfg
        pn, cyl, val = cfg.pneumatics, cfg.cylinders, cfg.valves
        self.area_m2 = piston_area_m2(cfg)
        self.stroke_m = cyl.stroke_mm * 1e-3
        self.rt = pn.gas_constant_j_per_kg_k * pn.air_temperature_k
        self.kappa = pn.heat_ratio
        self.t_k = pn.air_temperature_k
        self.p_s = pn.supply_bar_abs * 1e5
        self.p_amb = pn.ambient_bar_abs * 1e5
        self.b = val.critical_pressure_ratio
        self.v0a = cyl.dead_volume_a_cm3 * 1e-6
        self.v0b = cyl.dead_volume_b_cm3 * 1e-6
        self.period_s = cfg.control.period_s
        self.lsb_bar = cfg.sensors.pressure_full_scale_bar / 4096.0

    def command_fraction(self, u_v):
        """Valve volts as the identification's command fraction (programs.command_fraction: positive
        toward filling A, whatever the wiring)."""
        return P.command_fraction(self.cfg, u_v)


def goto(rig, q_mm, name="pose"):
    """Move to piston positions (all equal for a scalar) along a straight platform line."""
    q0 = rig.pistons_mm()
    target = np.full(3, float(q_mm)) if np.ndim(q_mm) == 0 else np.asarray(q_mm, dtype=float)
    if np.abs(target - q0).max() > 0.05:
        kin = rig.kin
        rig.run(P.task_move(rig.cfg, kin, name, kin.forward_pistons(q0), kin.forward_pistons(target),
                            rig.cfg.motion.move_speed_mm_s))
    return rig.pistons_mm()


# ---------------------------------------------------------------------------------------------- sensors
def sensors(rig, known):
    """Sensors at rest: the pistons held still at mid-stroke for 1.5 s; noise sigma per pressure sensor and
    per encoder from third differences (estimators.noise_sigma). Held in closed loop, not with the valves
    centred: an unidentified null offset leaves a centred spool open and the piston drifts; the held
    chambers' pressures change by far less than the noise in one tick."""
    cx = Context(rig.cfg)
    hold = goto(rig, MID_MM)
    rec = rig.run(P.move(rig.cfg, "sensors at rest", hold, hold, 10.0, hold_s=1.5)).arrays()
    p = rec["p_bar"][100:]
    q = rec["q_mm"][100:]
    sig = np.zeros((3, 2))
    for i in range(3):
        for j in range(2):
            sig[i, j], rel = E.noise_sigma(p[:, i, j], cx.lsb_bar)
    enc = np.array([E.noise_sigma(q[:, i] * 1e3)[0] for i in range(3)])
    section = {"pressure_noise_bar": sig.round(6).tolist(), "pressure_noise_rel_sigma": round(rel, 4),
               "encoder_noise_um": enc.round(4).tolist(),
               "rest_pressure_bar": p.mean(axis=0).round(4).tolist()}
    return section, {"p_bar": p, "q_mm": q}


# ---------------------------------------------------------------------------------------------- pulses
def pulse_program(cfg, name, hold, levels, pulse_s=PULSE_S, restore_s=RESTORE_S, axes=(0, 1, 2),
                  window_mm=P.OPEN_WINDOW_MM):
    """Open-loop pulses of the given command fractions (rows: pulse, columns: axis; NaN = that axis stays
    closed loop), each followed by a closed-loop hold at ``hold``. Returns (program, pulse start ticks)."""
    dt = cfg.control.period_s
    n_p, n_r = int(round(pulse_s / dt)), int(round(restore_s / dt))
    levels = np.asarray(levels, dtype=float)
    n = levels.shape[0] * (n_p + n_r) + n_r
    q = np.repeat(np.asarray(hold, dtype=float)[None], n, axis=0)
    open_loop = np.zeros((n, 3), dtype=bool)
    valve_v = np.full((n, 3), cfg.valves.centre_v)
    starts = []
    for j, row in enumerate(levels):
        k0 = n_r + j * (n_p + n_r)
        starts.append(k0)
        for i in axes:
            if np.isfinite(row[i]):
                open_loop[k0:k0 + n_p, i] = True
                valve_v[k0:k0 + n_p, i] = P.command_volts(cfg, row[i])
    lim = cfg.limits
    lo = np.maximum(np.asarray(hold) - window_mm, lim.soft_min_y_mm)
    hi = np.minimum(np.asarray(hold) + window_mm, lim.soft_max_y_mm)
    # the window bounds the travel; the speed bound is the machine's joint speed limit (issue 16: never faster
    # than limits). A pulse's speed is not bounded tighter: a seal that sticks while the pulse builds its
    # pressure slips at up to (F_S - F_C)/m + A dp/m, so the hard profile's 1.5x friction passes 150 mm/s
    # inside its +-6 mm window near an end (measured: 151 mm/s, seed 1); the window stops it
    return (Program(cfg, name, q, open_loop, valve_v, lo, hi, cfg.limits.max_joint_speed_mm_s, needs_supply=True),
            np.array(starts))


def mass_flows(cx, r, v0a, v0b):
    """Chamber mass flows (kg/s, into A and into B) from the chamber equation (PLANT.md 1.4), adiabatic
    over a short pulse: m' = (V p' + kappa p V') / (kappa R T), V_A' = A y', V_B' = -A y'."""
    va = v0a + cx.area_m2 * r["y"]
    vb = v0b + cx.area_m2 * (cx.stroke_m - r["y"])
    k = cx.kappa
    ma = (va * r["dpa"] + k * r["pa"] * cx.area_m2 * r["dy"]) / (k * cx.rt)
    mb = (vb * r["dpb"] - k * r["pb"] * cx.area_m2 * r["dy"]) / (k * cx.rt)
    return ma, mb


def opening_flow(cx, r, ma, mb):
    """C a(s) per pulse (m^3/(s Pa)): the net flow through the two open edges divided by what one unit of
    conductance passes at these pressures (PLANT.md 1.1): positive side P->A and B->R, negative A->R and P->B."""
    net = ma - mb
    pos = E.fill_normaliser(cx.p_s, r["pa"], cx.b, cx.t_k) + E.fill_normaliser(r["pb"], cx.p_amb, cx.b, cx.t_k)
    neg = E.fill_normaliser(r["pa"], cx.p_amb, cx.b, cx.t_k) + E.fill_normaliser(cx.p_s, r["pb"], cx.b, cx.t_k)
    return np.where(net >= 0.0, net / pos, net / neg)


def pressure_noise_bound_bar(cfg, known) -> float:
    """sigma_p for a step's bounds: the largest sensor noise this run's sensors step measured, else the
    configured bound (safety.pressure_noise_bar)."""
    noise = (known.get("sensors") or {}).get("pressure_noise_bar")
    return float(np.max(noise)) if noise is not None else float(cfg.safety.pressure_noise_bar)


def release_rule(cfg, known):
    """(slack mm, compliance mm/N) of the pulses' release on travel (pneu.rt.program.ProgramPlayer; it adds
    the coast of the piston's speed at the pulse's start): a piston whose seal holds moves only by the
    bristles' presliding, at most dF / sigma0 for a change dF of the force on it (PLANT.md 2.1); the
    pressure force change is measured each tick, so the bound is the softest
    bristles' (BRISTLE_STIFFNESS_MIN_N_M) compliance times it, plus what the measurement may hide: noise_k
    sigmas of the force change's noise (four pressure readings, 2 sigma_p A, sigma_p the largest this run's
    sensors step measured, else the configured bound), the rods' share of the platform's inertia (its lumped
    mass m_p + 3 m_r / 2, PLANT.md 3.2, at the joint acceleration limit: an assumption, that the neighbours'
    pulses accelerate the platform no faster while their seals hold) and one encoder count."""
    m = cfg.masses
    rod_force_n = (m.platform_mass_kg + 1.5 * m.rod_pair_mass_kg) * cfg.limits.max_joint_accel_mm_s2 * 1e-3
    sigma_p_bar = pressure_noise_bound_bar(cfg, known)
    per_n_mm = 1e3 / BRISTLE_STIFFNESS_MIN_N_M
    noise_n = float(cfg.safety.noise_k) * 2.0 * sigma_p_bar * 1e5 * piston_area_m2(cfg)
    slack_mm = per_n_mm * (noise_n + rod_force_n) + cfg.sensors.encoder_resolution_um * 1e-3
    return slack_mm, per_n_mm


def sequence_program(cfg, name, hold, slots, restore_s=RESTORE_S, window_mm=P.OPEN_WINDOW_MM, release=None):
    """Open-loop command sequences, one per slot ((n_k, 3) command fractions; NaN = that axis closed loop
    at ``hold`` in that tick), each slot followed by a closed-loop hold at ``hold`` of ``restore_s``.
    ``release``: (slack mm, compliance mm/N) of the release on travel (release_rule), None for none.
    Returns (program, slot start ticks)."""
    dt = cfg.control.period_s
    n_r = int(round(restore_s / dt))
    n = sum(sl.shape[0] + n_r for sl in slots) + n_r
    q = np.repeat(np.asarray(hold, dtype=float)[None], n, axis=0)
    open_loop = np.zeros((n, 3), dtype=bool)
    valve_v = np.full((n, 3), cfg.valves.centre_v)
    starts, k0 = [], n_r
    for sl in slots:
        starts.append(k0)
        ok = np.isfinite(sl)
        open_loop[k0:k0 + sl.shape[0]] = ok
        valve_v[k0:k0 + sl.shape[0]] = np.where(ok, P.command_volts(cfg, np.nan_to_num(sl)), cfg.valves.centre_v)
        k0 += sl.shape[0] + n_r
    lim = cfg.limits
    lo = np.maximum(np.asarray(hold) - window_mm, lim.soft_min_y_mm)
    hi = np.minimum(np.asarray(hold) + window_mm, lim.soft_max_y_mm)
    # speed bound: the joint limit (see pulse_program)
    slack_mm, per_n_mm = release if release is not None else (np.inf, 0.0)
    return (Program(cfg, name, q, open_loop, valve_v, lo, hi, cfg.limits.max_joint_speed_mm_s, needs_supply=True,
                    release_slack_mm=slack_mm, release_mm_per_n=per_n_mm), np.array(starts))


def window_rates(cx, rec, windows):
    """Per pulse and axis, over its evaluation window ``windows[j][i]`` = (first, end) rows (or None): mean
    pressures (Pa abs), position (m), the slopes of p_A, p_B (Pa/s) and y (m/s) with the pressure slopes'
    standard errors (se_dpa, se_dpb), and the command (u, fraction of half range)."""
    t = rec["t_s"]
    keys = ("pa", "pb", "y", "dpa", "dpb", "dy", "u", "se_dpa", "se_dpb")
    out = {k: np.full((len(windows), 3), np.nan) for k in keys}
    for j, row in enumerate(windows):
        for i, win in enumerate(row):
            if win is None or win[1] > t.shape[0]:
                continue
            a, b = win
            tt = t[a:b]
            pa = rec["p_bar"][a:b, i, 0] * 1e5 + cx.p_amb
            pb = rec["p_bar"][a:b, i, 1] * 1e5 + cx.p_amb
            y = rec["q_mm"][a:b, i] * 1e-3
            out["pa"][j, i], out["pb"][j, i], out["y"][j, i] = pa.mean(), pb.mean(), y.mean()
            out["dpa"][j, i], out["se_dpa"][j, i] = E.slope(tt, pa)
            out["dpb"][j, i], out["se_dpb"][j, i] = E.slope(tt, pb)
            out["dy"][j, i] = E.slope(tt, y)[0]
            out["u"][j, i] = cx.command_fraction(rec["u_v"][b - 2, i])  # row k: the command written at tick k
    return out


# The valve pulses. Around centre, from the centre (the edge the controller meets leaving the hold) and
# come back to from beyond (a backlash shows as the difference: estimators.edge_fit); wide ones for C and
# the metering exponent, short so the piston stays within its window (at 0.45 the chamber pressures change
# ~25 bar/s; 36 ms move a held piston < 1 mm; one whose seal lets go slid 3.5 mm, mismatched seed 8, until
# the release on travel cut such pulses).
FINE_LEVELS = np.round(np.arange(0.004, 0.0881, 0.006), 4)        # 15 per side, from the centre
BACK_LEVELS = np.round(np.arange(0.004, 0.0801, 0.012), 4)        # 7 per side, from beyond
BACK_OVERSHOOT, BACK_S = 0.03, 0.012   # beyond by this for this long first (> 2 h, spool settled after it)
WIDE_LEVELS = (0.15, 0.25, 0.35, 0.45)
WIDE_PULSE_S = 0.036
# C and the metering exponent come from the wide pulses alone (the fine ones reach a <= 0.07), and one wide
# pulse's flow is known only to its two 24-sample slopes' noise: 6-9 % at 0.15, 1.5-2 % at 0.45 for the
# nominal 0.0225 bar sensors (stiction seed 4: each pulse off its noise-free value by 1-2 of those sigmas).
# With one pulse per level the shared exponent landed a grid step off (1.25 for 1.2) and took the overlap
# (-11..-21 %) and the extrapolated C (+10..+12 %) with it on the second family, whose noise-free pulses fit
# n = 1.2, the 0.02 overlap and C within +2.4..+4.4 %. The upper three levels (the least noise per pulse)
# repeat twice more, between the fine and the back pulses (+12 slots, +2.6 s of rig time). Two valves pulse
# wide in the same slot in 12 of the 65 slots (2 of 53 before); in one of them a released piston of
# stiction-mismatched seed 3 slid on out of its window (docs/identify.md, "Release on travel").
WIDE_REPEAT_LEVELS = (0.25, 0.35, 0.45)
WIDE_REPEATS = 2


def _valve_pulses():
    """The pulse list: (command fraction, kind) with kind "centre", "back" or "wide"."""
    repeats = [(sgn * lv, "wide") for _ in range(WIDE_REPEATS) for lv in WIDE_REPEAT_LEVELS for sgn in (1.0, -1.0)]
    pulses = [(0.0, "centre")]
    for lv in FINE_LEVELS:
        pulses += [(lv, "centre"), (-lv, "centre")]
    pulses += repeats
    for lv in BACK_LEVELS:
        pulses += [(lv, "back"), (-lv, "back")]
    for lv in WIDE_LEVELS:
        pulses += [(lv, "wide"), (-lv, "wide")]
    return pulses


def _pulse_ticks(cfg, level, kind):
    """(command sequence, evaluation window (first, end) relative to the slot start)."""
    dt = cfg.control.period_s
    skip = int(round(PULSE_SKIP_S / dt))
    if kind == "wide":
        n = int(round(WIDE_PULSE_S / dt))
        return np.full(n, level), (1 + skip, 1 + n)
    n = int(round(PULSE_S / dt))
    if kind == "centre":
        return np.full(n, level), (1 + skip, 1 + n)
    nb = int(round(BACK_S / dt))
    sign = 1.0 if level >= 0 else -1.0
    seq = np.concatenate([np.full(nb, level + sign * BACK_OVERSHOOT), np.full(n, level)])
    return seq, (1 + nb + skip, 1 + nb + n)


def pulse_approach(kinds, levels, u_prev):
    """How each pulse's command was reached: +1 from below, -1 from above, 0 not known (not fitted). A back
    pulse comes from its overshoot; any other from the hold's last command ``u_prev`` (fraction of the half
    range), which the controller's dead-band skip leaves anywhere within +-0.03..0.16 of the centre
    (mismatched seed 3 valve A: 20 of its 31 centre pulses came from above where "from the centre" said
    from below), so the backlash (PLANT.md 5) leaves the spool at the command -+ h by that command's side.
    A pulse within 2 h of it may have left the spool anywhere in the backlash."""
    step = np.asarray(levels, dtype=float) - np.asarray(u_prev, dtype=float)
    from_hold = np.where(np.abs(step) >= 2.0 * E.BACKLASH_MAX, np.sign(step), 0.0)
    return np.where(np.asarray(kinds) == "back", -np.sign(levels), from_hold)


def valves(rig, known):
    """Null offset, dead band, spool hysteresis, sonic conductance per valve and direction and the
    metering exponent, from open-loop pulses at mid-stroke (the flow against the command,
    estimators.edge_fit on C a(s)). A pulse whose seal let go is cut by the release on travel (release_rule)
    and left out of the fit (``pulses_cut`` per valve)."""
    cfg = rig.cfg
    cx = Context(cfg)
    hold = goto(rig, MID_MM)
    pulses = _valve_pulses()
    n_pulses = len(pulses)
    # the three valves pulse together; axis i's sequence is rotated so the axes do not push the same way at once
    order = [[(j + 7 * i) % n_pulses for i in range(3)] for j in range(n_pulses)]
    slots, rel_windows = [], []
    for row in order:
        seqs = [_pulse_ticks(cfg, *pulses[p]) for p in row]
        n = max(sq.size for sq, _ in seqs)
        sl = np.full((n, 3), np.nan)
        for i, (sq, _) in enumerate(seqs):
            sl[:sq.size, i] = sq
        slots.append(sl)
        rel_windows.append([w for _, w in seqs])
    prg, starts = sequence_program(cfg, "valve pulses", hold, slots, release=release_rule(cfg, known))
    rec = rig.run(prg).arrays()
    # a pulse whose seal let go was cut (released on travel): its flows mix a sliding piston's chamber
    # volumes and the centred valve's, so it does not enter the fit
    cut = np.array([[bool(rec["released"][k0:k0 + sl.shape[0], i].any()) for i in range(3)]
                    for k0, sl in zip(starts, slots)])
    windows = [[None if cut[j, i] else (k0 + a, k0 + b) for i, (a, b) in enumerate(rw)]
               for j, (k0, rw) in enumerate(zip(starts, rel_windows))]
    r = window_rates(cx, rec, windows)
    ma, mb = mass_flows(cx, r, cx.v0a, cx.v0b)
    g = opening_flow(cx, r, ma, mb)
    # the flow's variance per pulse: the two slopes' (pressure noise, at least the 12-bit floor's) and 2 %
    # of the flow for what the model leaves out (spool dynamics in the window, b, the chambers' temperatures)
    va = cx.v0a + cx.area_m2 * r["y"]
    vb = cx.v0b + cx.area_m2 * (cx.stroke_m - r["y"])
    norm = E.fill_normaliser(cx.p_s, r["pa"], cx.b, cx.t_k) + E.fill_normaliser(r["pb"], cx.p_amb, cx.b, cx.t_k)
    se_floor = _lsb_slope_se(cx, int(round((PULSE_S - PULSE_SKIP_S) / cx.period_s)))
    sd = np.hypot(va * np.maximum(r["se_dpa"], se_floor), vb * np.maximum(r["se_dpb"], se_floor)) / (cx.kappa * cx.rt) / norm
    var = sd ** 2 + (0.02 * g) ** 2
    kinds = np.array([[pulses[p][1] for p in row] for row in order])
    levels = np.array([[pulses[p][0] for p in row] for row in order])
    u_prev = np.array([cx.command_fraction(rec["u_v"][k0 - 1]) for k0 in starts])
    approach = pulse_approach(kinds, levels, u_prev)
    out = {k: [] for k in ("null_offset", "null_offset_sigma", "dead_band", "dead_band_sigma", "valve_hysteresis",
                           "flow_map_exponent", "sonic_conductance_pos_m3_per_s_pa", "sonic_conductance_neg_m3_per_s_pa",
                           "flow_fit_rms", "sonic_conductance_rel_sigma")}
    out["pulses_cut"] = cut.sum(axis=0).astype(int).tolist()
    raw = {"s": r["u"], "g": g, "kind": kinds, "fits": [], "cut": cut, "approach": approach}
    for i in range(3):
        ok = np.isfinite(g[:, i]) & np.isfinite(var[:, i]) & (approach[:, i] != 0)
        fit = E.edge_fit(r["u"][ok, i], g[ok, i], 1.0 / var[ok, i], approach[ok, i], cfg.valves.sonic_conductance_m3_per_s_pa)
        out["null_offset"].append(round(fit["null"], 5))
        out["null_offset_sigma"].append(round(fit["null_sigma"], 5))
        out["dead_band"].append(round(max(0.0, fit["band"]), 5))
        out["dead_band_sigma"].append(round(fit["band_sigma"], 5))
        out["valve_hysteresis"].append(round(fit["hysteresis"], 5))
        out["flow_map_exponent"].append(round(fit["exponent"], 3))
        out["sonic_conductance_pos_m3_per_s_pa"].append(float(f"{fit['c_pos']:.4g}"))
        out["sonic_conductance_neg_m3_per_s_pa"].append(float(f"{fit['c_neg']:.4g}"))
        out["sonic_conductance_rel_sigma"].append(round(fit["c_rel_sigma"], 4))
        # the residual relative to the full-open flow (the fault checks' flow-gain margin): over the pulses
        # beyond the edges, relative to each one's own flow
        n_ = fit["exponent"]
        model = (fit["c0"] + fit["k_hi"] * np.maximum(0.0, r["u"][ok, i] - fit["e_hi"]) ** n_
                 - fit["k_lo"] * np.maximum(0.0, fit["e_lo"] - r["u"][ok, i]) ** n_)
        wide = np.abs(levels[ok, i]) >= WIDE_LEVELS[0]
        rel = (g[ok, i][wide] - model[wide]) / np.abs(model[wide])
        out["flow_fit_rms"].append(float(f"{math.sqrt(float(np.mean(rel ** 2))):.3g}"))
        raw["fits"].append(fit)
    out["critical_pressure_ratio_assumed"] = cx.b
    return out, raw


def _valve_values(cfg, known):
    """(null, the edge's distance from it as met from the centre (overlap + hysteresis), C) per valve."""
    v = known.get("valves")
    if v:
        c = 0.5 * (np.array(v["sonic_conductance_pos_m3_per_s_pa"]) + np.array(v["sonic_conductance_neg_m3_per_s_pa"]))
        band = np.array(v["dead_band"]) + np.array(v.get("valve_hysteresis", [0.0] * 3))
        return np.array(v["null_offset"]), band, c
    return np.zeros(3), np.full(3, cfg.control.valve_dead_band), np.full(3, cfg.valves.sonic_conductance_m3_per_s_pa)


# ---------------------------------------------------------------------------------------------- chambers
FILL_EXTRA = np.array([0.010, 0.016, 0.022, 0.028, 0.034, 0.040])  # past the edge met from the centre
END_FILL_S = 0.060      # fill pulse into a chamber near its end (~12 cm3: up to ~0.6 bar in 60 ms)
# each slot opens with the valves at their null, a fill's then (after a third of it) at the edge met from
# the centre, for this long (the spool settles within ~8 ms at 80 Hz, zeta 0.7): the spool's backlash
# (PLANT.md 5, half-width h <= 0.003) then meets every fill command from the centre side, so the opening is
# command - h at both volumes, and the fill starts from the edge, closed.
# Straight from the hold the backlash kept wherever the hold's last command left it, up to 2 h = 0.006 apart
# on openings of 0.010-0.040 (the closed-loop hold commands past the band both ways): a different K_j per
# pulse that the fit reads as volume (mismatched seed 4 without sensor noise: dead volumes +34 / -16 / -18 %
# with a 0.0025 backlash, +11 / -14 / -5 % with none)
APPROACH_S = 0.009
ONSET_LEVELS = (0, 1, 2, 3, 4, 5)  # per pose, end fills at these FILL_EXTRA levels straight from the hold: the dead time
MID_FILL_S = 0.250      # the same commands into a mid-stroke chamber (~10x the volume): longer for the signal
CHAMBER_RESTORE_S = 0.160
CHAMBER_SETTLE_S = 1.0   # closed-loop hold after each pose move, before the fill slots (see chambers)
# the closed exhaust edge's leak, fraction of the valve's full-open C: PLANT.md 1.3's 1-3 % per edge as mean
# +- 1 sigma. The fill's own rise cannot tell it from V0 (the leak's rise with the pressure and the volume
# both scale with the fill's rate at every level), so its range bounds it; the fit tightens it where the
# data can
EXHAUST_LEAK_FRACTION = (0.02, 0.01)


def chamber_poses(kin):
    """The three poses of the chamber step: axis k 15 mm below its upper end, axis k+1 15 mm above its
    lower end, axis k+2 at mid-stroke, for k = 0, 1, 2 (every axis once at each)."""
    return [P.pose_with_pistons(kin, {k: TOP_MM, (k + 1) % 3: BOTTOM_MM, (k + 2) % 3: MID_MM}) for k in range(3)]


N_CENTRE_SLOTS = 4     # per pose: all valves at their null, the closed-centre (leak) rates at the hold


def _chamber_slot_order(n_levels):
    """The slots of one chamber pose: (kind, level, the mid-stroke axis's chamber), fills of A and B at the
    mid axis alternating and the centre slots spread over the program, so a slow drift after the pose move
    (the gas settling to the wall temperature, PLANT.md 1.4) falls on every kind of pulse alike."""
    fills = [("fill", j % n_levels, "a" if (j // n_levels + j) % 2 == 0 else "b") for j in range(2 * n_levels)]
    out, step = [], len(fills) // N_CENTRE_SLOTS
    for c in range(N_CENTRE_SLOTS):
        out.append(("centre", -1, ""))
        out += fills[c * step:(c + 1) * step]
    return out + fills[N_CENTRE_SLOTS * step:]


def _chamber_slots(null, band, top, bot, mid, n_pre, n_end, n_mid):
    """One pose's slots ((n_pre + max(n_end, n_mid), 3) command fractions, NaN = closed loop) and per slot
    the rows it gives: ((side, axis), window ticks, level or -1 for the closed centre)."""
    slots, plan = [], []
    n_slot = n_pre + max(n_end, n_mid)
    for kind, lv, side_mid in _chamber_slot_order(FILL_EXTRA.size):
        sl = np.full((n_slot, 3), np.nan)
        sl[:n_pre] = null           # the approach (APPROACH_S): the null in a centre slot, a fill's edge below
        if kind == "centre":   # closed centre: every chamber of the pose
            for i in range(3):
                sl[:, i] = null[i]
            # each chamber's drift over the window its fills are read in: near an end the drift scatters
            # from slot to slot by far more than a slope's error (the hold leaves the 12 cm3 chamber
            # differently off its leak balance: 0.03-0.15 per unit N over mismatched seed 1's four A1
            # slots), and over the whole 250 ms the four centre rows' errors were 11x smaller than that
            # scatter: they outweighed the fills (A1 -72 %)
            plan.append([(("a", top), n_end, -1), (("b", top), n_end, -1), (("a", bot), n_end, -1),
                         (("b", bot), n_end, -1), (("a", mid), n_mid, -1), (("b", mid), n_mid, -1)])
            slots.append(sl)
            continue
        # a fill's approach sits at the edge met from the centre, its fill 0.010-0.040 beyond (> 2 h): the
        # backlash meets the fill from the centre side, and the spool starts from the edge, so the onset is
        # the spool's response, not its travel across the overlap (from the null the second family's 0.02
        # overlap added 1.5-2 ms to every dead time: 5.3-6.0 ms measured against 3.7-4.2)
        # first the null, then the edge: reached from the centre the backlash leaves the spool at the edge
        # (reached from the hold's side it would sit up to 2 h beyond it, open: the onsets read 1 ms early)
        sgn = 1.0 if side_mid == "a" else -1.0
        n_null = n_pre // 3
        sl[n_null:n_pre, top], sl[n_null:n_pre, bot] = null[top] + band[top], null[bot] - band[bot]
        sl[n_null:n_pre, mid] = null[mid] + sgn * band[mid]
        sl[n_pre:n_pre + n_end, top] = null[top] + band[top] + FILL_EXTRA[lv]
        sl[n_pre:n_pre + n_end, bot] = null[bot] - band[bot] - FILL_EXTRA[lv]
        sl[n_pre:n_pre + n_mid, mid] = null[mid] + sgn * (band[mid] + FILL_EXTRA[lv])
        slots.append(sl)
        plan.append([(("a", top), n_end, lv), (("b", bot), n_end, lv), ((side_mid, mid), n_mid, lv)])
    return slots, plan


def chambers(rig, known):
    """Dead volumes of every chamber from fill pulses of the same commands with the chamber small (its
    piston 15 mm from that end) and large (mid-stroke), and the closed-centre drift at both. Per pulse the
    chamber equation (PLANT.md 1.4, adiabatic over a short pulse), divided by the fill normaliser
    N(p_s, p) of ISO 6358 (PLANT.md 1.1), reads

        (V0 + A x) p'/N + kappa p A y'/N = K_j + D_k

    x the chamber's swept length (y for A, L - y for B; the motion term with its sign for B). K_j =
    kappa R T C a_j is the open edge's flow at command level j (the same at both volumes: the valve's C,
    its edges and metering exponent cancel; 0 for the centre slots). D_k is the closed-centre drift at pose
    k, which the pose's centre slots measure: the closed edges' and the seal's leaks (PLANT.md 1.3-1.4) and
    the wall's heat exchange, (kappa - 1) h A_w (T_w - T) (PLANT.md 1.4), whose wall area A_w grows 7x from
    the end pose to mid-stroke and whose gas temperature the pose move leaves off the wall's (settling with
    tau = p V / ((kappa - 1) T h A_w), ~1 s): a drift that differs per pose by more than any function of
    the pressures holds (one drift for all poses, linear in p and p_o: -28 / -32 % on hard seed 3's A1 and
    B1 without sensor noise, -3 / -5 % with the walls adiabatic). Beside D_k the closed exhaust edge's
    leak, - kappa R T C_l N(p, p_amb) / N(p_s, p) (an ISO 6358 orifice to ambient, PLANT.md 1.1, 1.3;
    N(p, p_amb) the window's mean), which grows with the fill's own pressure rise (half of 0.15-0.6 bar
    near the end, of 0.05-0.25 bar at mid-stroke) and made the end fills read weak against the mid ones:
    V0 moves by (V0 + A x_end) / V0 = 2.1-3.1 times the difference, and mismatched seed 2 read V0 +10 /
    +3 / +4 / +25 / +14 / +38 % without the term, with the edges' leaks off -12 / -11 / -1 / +2 / 0 /
    +24 % (the last the seal's, below). The closed supply edge's leak in, C_l N(p_s, p) / N(p_s, p) = C_l,
    is in D_k. That rise scales with the fill's rate at every level, as the volume's term does, so the fill
    rows alone cannot tell C_l from V0: PLANT.md 1.3's 1-3 % of C per edge bounds it (a prior, 2 +- 1 %
    of the valves step's C: EXHAUST_LEAK_FRACTION), and V0's sigma carries that range. No other pressure
    terms: a term in p (or in p_o, which the 5/3 valve's coupled exhaust edge lowers with the level) is
    collinear with K_j and V0 and only trades against V0. What the fit leaves out: the seal's leak between
    the chambers, an orifice at nearly equal pressures whose flow turns steeply where a fill passes the
    other chamber's pressure (mismatched seed 2's C2 with both edges' leaks and the walls' heat off: +26 %
    with the seal, +2 % without; as a free column, laminar or orifice, per chamber or per axis, it is not
    identifiable from these fills and moves the misses rather than removing them: bench/seal_leak_fit.py,
    docs/identify.md "chambers"), and the fill's own heating lost to the wall (more over the mid fills:
    seed 2's A chambers with the edges' leaks off -12 / -11 / -1 %, and the walls adiabatic too 0 / -1 /
    +5 %). Weighted linear least squares for V0, the six K_j, the three D_k and C_l; V0's sigma from the
    covariance with the chi^2 per degree of freedom (at least 1).
    Three poses (chamber_poses): at each, one axis fills A near its upper end, one B near its lower end,
    the third both at mid-stroke. The command-to-pressure dead time from the onset of end fills that start
    straight from the hold (ONSET_LEVELS), as the controller's commands leave the spool."""
    cfg = rig.cfg
    cx = Context(cfg)
    null, band, c_valve = _valve_values(cfg, known)
    dt = cx.period_s
    skip = int(round(PULSE_SKIP_S / dt))
    n_end, n_mid = int(round(END_FILL_S / dt)), int(round(MID_FILL_S / dt))
    n_pre = int(round(APPROACH_S / dt))
    n_lv = FILL_EXTRA.size
    rows_ = {(sd, i): [] for sd in "ab" for i in range(3)}   # per pulse: level (-1 centre), r, motion, x, se, pose, leak
    delays = []
    raw = {}
    for k, (p_pose, q_pose) in enumerate(chamber_poses(rig.kin)):
        top, bot, mid = k, (k + 1) % 3, (k + 2) % 3
        hold = goto(rig, q_pose, f"chamber pose {k + 1}")
        slots, plan = _chamber_slots(null, band, top, bot, mid, n_pre, n_end, n_mid)
        # the dead time from end fills straight from the hold, as the controller's commands leave it (the
        # approach's start at the edge, or at the null, moves the onset by 1-2 ms either way); not in the
        # fit. Last: played first after the pose move, hard seeds 4 and 5 read 6.3 and 6.0 ms against true
        # totals of 7.2 and 7.1 (6.4 and 6.4 after a 1 s hold; cause not isolated)
        onset_slots = []
        for lv in ONSET_LEVELS:
            sl = np.full_like(slots[0], np.nan)
            sl[:n_end, top] = null[top] + band[top] + FILL_EXTRA[lv]
            sl[:n_end, bot] = null[bot] - band[bot] - FILL_EXTRA[lv]
            onset_slots.append(len(slots))
            slots.append(sl)
            plan.append([])
        # first a closed-loop hold of CHAMBER_SETTLE_S: the pose move leaves each chamber's gas off the wall's
        # temperature, and it settles with tau = m c_v / (h A_w) = p V / ((kappa - 1) T h A_w) (PLANT.md
        # 1.4: ~0.9 s for the 12 cm3 chamber, ~1.3 s at mid-stroke at h = 20 W/(m^2 K)), a drift that falls
        # through the first slots (mismatched seed 2's mid-stroke A1 with the edges' and the seal's leaks
        # off: 820, 210, 70, 95 x 1e-9 over its four centre slots)
        settle = np.full((int(round(CHAMBER_SETTLE_S / dt)), 3), np.nan)
        # a fill of the small chamber pushes the piston away from its end: 6 mm of room that way
        prg, starts = sequence_program(cfg, f"fill pulses, chamber pose {k + 1}", hold, [settle] + slots,
                                       restore_s=CHAMBER_RESTORE_S, window_mm=END_WINDOW_MM)
        starts = starts[1:]
        rec = rig.run(prg).arrays()
        for j in onset_slots:
            delays += [_onset(rec, starts[j], top, 0, dt), _onset(rec, starts[j], bot, 1, dt)]
        starts = np.asarray(starts) + n_pre   # where the fill (or centre) command begins
        # the figures: each chamber's fill pulses near its end
        fills = [starts[j] for j, (kind, _, _) in enumerate(_chamber_slot_order(n_lv)) if kind == "fill"]
        raw[("a", top)] = {"rec": rec, "starts": fills}
        raw[("b", bot)] = {"rec": rec, "starts": fills}
        for n_p in (n_end, n_mid):
            windows = [[(starts[j] + 1 + skip, starts[j] + 1 + n_p)] * 3 for j in range(len(slots))]
            r = window_rates(cx, rec, windows)
            n_w = n_p - skip
            se_floor = _lsb_slope_se(cx, n_w)
            for j, entries in enumerate(plan):
                for (side, i), n_e, lv in entries:
                    if n_e != n_p:
                        continue
                    ch = 0 if side == "a" else 1
                    p, dp, se = (r["pa"][j, i], r["dpa"][j, i], r["se_dpa"][j, i]) if ch == 0 \
                        else (r["pb"][j, i], r["dpb"][j, i], r["se_dpb"][j, i])
                    nn = float(E.fill_normaliser(cx.p_s, p, cx.b, cx.t_k))
                    x = r["y"][j, i] if ch == 0 else cx.stroke_m - r["y"][j, i]
                    motion = cx.kappa * p * cx.area_m2 * r["dy"][j, i] * (1.0 if ch == 0 else -1.0)
                    g_out = _exhaust_leak_form(cx, rec, windows[j][i], i, ch)
                    rows_[(side, i)].append((lv, dp / nn, motion / nn, x, max(se, se_floor) / nn, k, g_out / nn))
    out = {"delay_s": [0.0] * 3}
    for side in "ab":
        vols, sigs = [], []
        v_nom = cx.v0a if side == "a" else cx.v0b
        for i in range(3):
            v0, v0_sig = _dead_volume_fit(cx, np.array(rows_[(side, i)], dtype=float), n_lv, v_nom,
                                          float(c_valve[i]))
            vols.append(round(max(v0, 0.0) * 1e6, 3))
            sigs.append(round(v0_sig * 1e6, 3))
        out[f"dead_volume_{side}_cm3"] = vols
        out[f"dead_volume_{side}_sigma_cm3"] = sigs
    d = np.array(delays, dtype=float)
    out["delay_s"] = [round(float(np.nanmedian(d)), 4)] * 3
    goto(rig, MID_MM)
    return out, raw


def _lsb_slope_se(cx, n_samples):
    """Standard error of a least-squares slope (Pa/s) over n samples of the 12-bit floor's quantisation
    noise alone (uniform, LSB^2/12; PLANT.md 5): the least a slope's error can be."""
    span = n_samples * cx.period_s
    return cx.lsb_bar * 1e5 / math.sqrt(12.0) / (span * math.sqrt(n_samples / 12.0))


def _exhaust_leak_form(cx, rec, win, axis, ch):
    """The closed exhaust edge's flow per unit sonic conductance (kg/s per m^3/(s Pa)), chamber to ambient,
    an ISO 6358 orifice (PLANT.md 1.1, 1.3), averaged over the window's samples of the chamber's pressure."""
    a, b = win
    p = rec["p_bar"][a:b, axis, ch] * 1e5 + cx.p_amb
    return float(np.mean(E.fill_normaliser(p, cx.p_amb, cx.b, cx.t_k)))


def _dead_volume_fit(cx, rows, n_levels, v_nominal, c_valve):
    """V0 (m^3) and its sigma from one chamber's pulses (rows: level or -1, p'/N, motion/N, x, se(p')/N,
    pose, the exhaust edge's leak form / N; see chambers): weighted linear least squares for (V0, K_1..K_n,
    D per pose, the exhaust edge's leak conductance), the last with PLANT.md 1.3's range as its prior
    (EXHAUST_LEAK_FRACTION of the valve's full-open C, ``c_valve``)."""
    lv, r, mo, x, se, pose, g_out = rows.T
    lv = lv.astype(int)
    pose = pose.astype(int)
    cols = [r]
    for j in range(n_levels):
        cols.append(-(lv == j).astype(float))
    for k in np.unique(pose):
        cols.append(-(pose == k).astype(float))
    # kappa R T C_leak N(p, p_amb) / N(p_s, p) leaves the chamber at every row of the poses with fills (the
    # others' rows only set their own D_k); D_k holds it at the hold's pressure, this column its rise with
    # the fill's own pressure
    with_fills = np.isin(pose, np.unique(pose[lv >= 0]))
    cols.append(np.where(with_fills, g_out, 0.0))
    n = rows.shape[0]

    a = np.column_stack(cols)
    y = -cx.area_m2 * x * r - mo
    wt = 1.0 / np.maximum((v_nominal + cx.area_m2 * x) * se, 1e-30)   # 1/sigma of each equation
    aw, yw = a * wt[:, None], y * wt
    # the prior on the leak conductance as one more equation: kappa R T C_leak = kappa R T f C +- its sigma
    krt_c = cx.kappa * cx.rt * c_valve
    f_mean, f_sigma = EXHAUST_LEAK_FRACTION
    prior = np.zeros(a.shape[1])
    prior[-1] = 1.0 / (f_sigma * krt_c)
    aw = np.vstack([aw, prior])
    yw = np.append(yw, f_mean / f_sigma)
    coef, *_ = np.linalg.lstsq(aw, yw, rcond=None)
    res = yw - aw @ coef
    dof = max(1, n + 1 - a.shape[1])
    chi2 = max(1.0, float(res @ res) / dof)
    cov = np.linalg.pinv(aw.T @ aw) * chi2
    return float(coef[0]), math.sqrt(max(float(cov[0, 0]), 0.0))


def _onset(rec, k0, axis, chamber, dt):
    """Command-to-pressure dead time of one pulse: where a line fitted to the rise (ticks 6..25 after the
    command changed) crosses the pre-pulse level."""
    p = rec["p_bar"][:, axis, chamber]
    base = p[k0 - 20:k0 + 1].mean()
    t = np.arange(6, 26)
    b, _ = E.slope(t * dt, p[k0 + t])
    if abs(b) < 1e-9:
        return float("nan")
    a0 = p[k0 + t].mean() - b * (t * dt).mean()
    return float((base - a0) / b)


# ---------------------------------------------------------------------------------------------- friction
STRIBECK_SPEED_MAX_MM_S = 30.0   # the Stribeck speed's upper end for a DGC-25 (PLANT.md 2.2: 5-30 mm/s)
FRICTION_BIN_MM_S = 2.5          # speed bins of half the lower end (5 mm/s): they resolve the exponential
RELAX_LENGTHS = 3.0              # samples count once the run has slid this many bristle relaxation lengths
# (LuGre, PLANT.md 2.1: z relaxes to its steady value over a slid distance g(v)/sigma0 <= F_S/sigma0_min;
# after three the breakaway's excess F_S - F_C is down to e^-3 = 5 %)
RIPPLE_CELL_MM = 10.0            # the seals' ripple is correlated over centimetres (PLANT.md 2.2): 10 mm pieces
# of stroke are the independent units of a bin's standard error


def friction_passes(rig):
    """All three pistons down and up over the same FRICTION_STROKE_MM around mid-stroke at each speed;
    returns [(speed mm/s, direction +1 down / -1 up, recording arrays, reference moving per tick, cruise per
    tick)]."""
    cfg = rig.cfg
    lo_mm = MID_MM - 0.5 * FRICTION_STROKE_MM
    goto(rig, lo_mm)
    # speed ramps at a quarter of the joint acceleration limit: a sticking seal lags the ramp and then slips past
    # it; at half the limit the hard profile's slip at the end of a 100 mm/s pass tripped the following-error watch
    # (3.85 mm at a 17 mm/s reference, hard seed 1)
    accel = 0.25 * cfg.limits.max_joint_accel_mm_s2
    passes = []
    for v in FRICTION_SPEEDS_MM_S + (float(cfg.limits.print_speed_mm_s),):
        for direction in (1.0, -1.0):
            q0 = rig.pistons_mm()
            prg, cruise = P.constant_speed_pass(cfg, f"friction {v:.0f} mm/s {'down' if direction > 0 else 'up'}",
                                           q0, direction * FRICTION_STROKE_MM, v, accel)
            rec = rig.run(prg).arrays()
            n = rec["t_s"].shape[0]
            ref_moving = np.zeros(n, dtype=bool)
            ref_moving[1:] = np.any(np.diff(prg.q_ref_mm[:n], axis=0) != 0.0, axis=1)
            passes.append((v, direction, rec, ref_moving, cruise[:n]))
    return passes


def friction_estimate(cfg, kin, passes, f_s_n, sigma_p_bar):
    """Coulomb, viscous and (where seen) Stribeck friction per axis from the passes' per-tick force balance
    (docs/identify.md, "friction"). ``f_s_n`` (3,) the breakaway per axis, ``sigma_p_bar`` the pressure
    sensors' noise. Returns (section, raw)."""
    from pneu.control.models import ManipulatorModel
    model = ManipulatorModel(cfg, kin)
    cx = Context(cfg)
    dt = cx.period_s
    res_m = cfg.sensors.encoder_resolution_um * 1e-6
    force_sigma_n = math.sqrt(2.0) * sigma_p_bar * 1e5 * cx.area_m2       # A (p_A - p_B): two sensors' noise
    m_mid = model.terms(np.full(3, MID_MM), np.zeros(3))[0]
    h = E.derivative_half_width(float(np.max(np.diag(m_mid))), res_m, force_sigma_n, dt)
    window = 4 * h - 1                                   # samples in the smoothing triangle
    lag_ticks = int(round(cfg.sensors.pressure_lag_s / dt))
    v_min = res_m / (2.0 * h * dt)                       # less than one count over the window: not known to move
    f_s_n = np.asarray(f_s_n, dtype=float)
    relax_m = f_s_n / BRISTLE_STIFFNESS_MIN_N_M
    # above v_lin the Stribeck term, at most F_S exp(-(v / v_s,max)^2), is below one pressure LSB's force:
    # there the steady curve is F_C + sigma2 v whatever v_s is, and a sample's friction its steady value once
    # its run has relaxed (the bristle state follows a speed change within a relaxation length while g(v)
    # is flat)
    lsb_force_n = cx.lsb_bar * 1e5 * cx.area_m2
    v_lin = STRIBECK_SPEED_MAX_MM_S * 1e-3 * np.sqrt(np.log(np.maximum(f_s_n / lsb_force_n, math.e)))
    by = {(i, d): {"v": [], "f": [], "q": [], "ps": [], "b": []} for i in range(3) for d in (1.0, -1.0)}
    spreads = {}
    # bin labels: speed bins up to the joint speed limit, then one per pass speed (its down and up passes)
    n_speed_bins = int(math.ceil(cfg.limits.max_joint_speed_mm_s / FRICTION_BIN_MM_S)) + 1
    speeds = sorted({p[0] for p in passes})
    for speed, d, rec, ref_moving, cruise in passes:
        pass_no = speeds.index(speed)
        q_m = rec["q_mm"] * 1e-3
        force = (rec["p_bar"][:, :, 0] - rec["p_bar"][:, :, 1]) * 1e5 * cx.area_m2
        k, q, v, a, fp = E.smoothed_states(q_m, force, dt, h, lag_ticks)
        fric = np.empty_like(fp)
        for j in range(k.size):
            m, nq, _ = model.terms(q[j] * 1e3, v[j] * 1e3)
            fric[j] = fp[j] - m @ a[j] - nq
        psum = (rec["p_bar"][:, :, 0] + rec["p_bar"][:, :, 1])[k]
        # steadiness of the slide: the pistons' speeds over 10 ms windows of the cruise against its speed
        qc = rec["q_mm"][cruise]
        spread = np.std((qc[10:] - qc[:-10]) / (10 * dt), axis=0) / speed
        for i in range(3):
            vv = d * v[:, i]
            moving = (vv > v_min) & ref_moving[k]
            spreads[(speed, d, i)] = float(spread[i])
            steady_pass = spread[i] <= STEADY_SPREAD
            keep = moving & (E.slid_distance(vv, moving, dt) >= RELAX_LENGTHS * relax_m[i])
            # above v_lin: bins of the instantaneous speed. Below it only the cruise of a steady pass, as one
            # bin: in a stick-slip pass (and in the speed ramps, whose low speeds stick-slip as the slow passes
            # do) the samples lie on the falling branch of the Stribeck curve, where a slide is unstable and
            # the friction lags its steady value (LuGre's hysteresis, PLANT.md 2.1: low while the speed falls
            # towards a stick, high after it); a steady pass's speed wanders about its mean on that branch
            # too, and binned by instantaneous speed its low-speed samples read the lagging half of the loop,
            # while its mean over the cruise takes both halves (the lag cancels to first order)
            fast = vv >= v_lin[i]
            slow = steady_pass & cruise[k] & ~fast
            label = np.where(fast, np.minimum(np.floor(vv / (FRICTION_BIN_MM_S * 1e-3)), n_speed_bins - 1).astype(int),
                             n_speed_bins + pass_no)
            keep &= fast | slow
            b = by[(i, d)]
            b["v"].append(vv[keep])
            b["f"].append(d * fric[keep, i])
            b["q"].append(q[keep, i])
            b["ps"].append(psum[keep, i])
            b["b"].append(label[keep])
    out = {"coulomb_n": [], "coulomb_sigma_n": [], "viscous_n_s_per_m": [], "viscous_sigma_n_s_per_m": [],
           "stribeck_speed_mm_s": [], "friction_fit_rms_n": [], "pressure_sum_bar": [], "steady_speeds_mm_s": [],
           "levels_n": [], "speeds_mm_s": []}
    raw = {"v": [], "f": [], "se": [], "speed_spread": spreads, "derivative_half_width": h}
    for i in range(3):
        cat = {d: {key: np.concatenate(by[(i, d)][key]) for key in ("v", "f", "q", "ps", "b")} for d in (1.0, -1.0)}
        dn, up = cat[1.0], cat[-1.0]
        ps_all = np.concatenate([dn["ps"], up["ps"]])
        ps_mean = float(ps_all.mean()) if ps_all.size else 0.0
        # the Coulomb level rises with the pressure sum (F_C = F_C0 + k (P1 + P2), PLANT.md 2.1), and the sum
        # moves with the acceleration's force (the speed ramps, the slips): each sample is taken to the
        # samples' mean sum with the config's k, so that a bin's speed does not carry its pressure sum
        for c in (dn, up):
            c["f"] = c["f"] - cfg.control.friction_coulomb_per_bar_n * (c["ps"] - ps_mean)
        cen, lev, se, _ = E.binned_levels({1.0: (dn["v"], dn["f"], dn["q"], dn["b"]),
                                           -1.0: (up["v"], up["f"], up["q"], up["b"])}, window, RIPPLE_CELL_MM * 1e-3)
        if cen.size >= 3:
            fc, visc, vs, rms, fc_sig, visc_sig = E.stribeck_fit(cen, lev, float(f_s_n[i]), se,
                                                                 STRIBECK_SPEED_MAX_MM_S * 1e-3)
        else:  # no sliding sample to fit: not identified (its sigma says so, the trust gate keeps the nominal)
            fc, visc, vs, rms = float(cfg.control.friction_coulomb_n), float(cfg.control.friction_viscous_n_s_per_m), \
                float(cfg.control.friction_stribeck_speed_mm_s) * 1e-3, 0.0
            fc_sig, visc_sig = abs(fc), max(abs(visc), 1.0)
        out["coulomb_n"].append(round(fc, 3))
        out["coulomb_sigma_n"].append(round(fc_sig, 3))
        out["viscous_n_s_per_m"].append(round(visc, 2))
        out["viscous_sigma_n_s_per_m"].append(round(visc_sig, 2))
        out["stribeck_speed_mm_s"].append(round(vs * 1e3, 2))
        out["friction_fit_rms_n"].append(round(rms, 3))
        out["pressure_sum_bar"].append(round(ps_mean, 3))
        out["steady_speeds_mm_s"].append([round(float(x) * 1e3, 1) for x in cen])
        out["levels_n"].append([round(float(x), 3) for x in lev])
        out["speeds_mm_s"].append([round(float(x) * 1e3, 1) for x in cen])
        raw["v"].append(cen * 1e3)
        raw["f"].append(lev)
        raw["se"].append(se)
    return out, raw


def friction(rig, known):
    """Friction per axis: constant-speed passes of all three pistons down and up over the same 80 mm at
    four speeds; per tick the friction is the pressure force less the manipulator model's M q'' + C q' + G
    (q', q'' from the encoder), kept where the piston slides, binned by its speed, down and up combined
    (gravity's error and the sensors' offsets cancel) and fitted with the steady Stribeck curve, the
    breakaway from known (estimators.stribeck_fit)."""
    cfg = rig.cfg
    brk = known.get("breakaway", {}).get("breakaway_n")
    f_s = np.asarray(brk, dtype=float) if brk else \
        np.full(3, cfg.control.friction_coulomb_n * cfg.control.friction_breakaway_ratio)
    sigma_p_bar = pressure_noise_bound_bar(cfg, known)
    passes = friction_passes(rig)
    return friction_estimate(cfg, rig.kin, passes, f_s, sigma_p_bar)


# ---------------------------------------------------------------------------------------------- breakaway
def breakaway(rig, known):
    """Breakaway per axis and direction: from a closed-loop hold at mid-stroke, the valve held just past
    its identified edge, so the pressure difference ramps slowly; the largest pressure force before the
    piston has moved BREAKAWAY_TRAVEL_MM (past the presliding) is G + F_S going down and G - F_S going up: F_S = A (max_down - min_up) / 2."""
    cfg = rig.cfg
    cx = Context(cfg)
    null, band, _ = _valve_values(cfg, known)
    hold = goto(rig, MID_MM)
    n = int(round(BREAKAWAY_S / cx.period_s))
    peaks = np.zeros((2, 3))
    psum = np.zeros((2, 3))
    raw = {}
    for d, sign in enumerate((1.0, -1.0)):
        for i in range(3):
            hold = goto(rig, MID_MM)
            cmd = null[i] + sign * (band[i] + np.linspace(BREAKAWAY_EXTRA[0], BREAKAWAY_EXTRA[1], n))
            cmd[:50] = 0.0  # centred first: the valve closes, the pressures settle from the hold
            prg = P.open_loop_axis(cfg, f"breakaway {'ABC'[i]} {'down' if sign > 0 else 'up'}", hold, i, cmd,
                                   needs_supply=True, stop_travel_mm=BREAKAWAY_TRAVEL_MM,
                                   max_speed_mm_s=cfg.limits.max_joint_speed_mm_s)
            rec = rig.run(prg).arrays()
            f = (rec["p_bar"][:, i, 0] - rec["p_bar"][:, i, 1]) * 1e5 * cx.area_m2
            peaks[d, i] = f.max() if sign > 0 else f.min()
            k = int(np.argmax(f) if sign > 0 else np.argmin(f))
            psum[d, i] = rec["p_bar"][k, i, 0] + rec["p_bar"][k, i, 1]
            raw[(d, i)] = {"t_s": rec["t_s"], "f_n": f, "q_mm": rec["q_mm"][:, i]}
    fs = 0.5 * (peaks[0] - peaks[1])
    out = {"breakaway_n": fs.round(3).tolist(), "gravity_n": (0.5 * (peaks[0] + peaks[1])).round(3).tolist(),
           "pressure_sum_bar": psum.mean(axis=0).round(3).tolist()}
    goto(rig, MID_MM)
    return out, raw


def verify(rig, known):
    """Verification: the rig follows a path (print-speed figure-eight, stop, slow line, vertical move) with the
    nominal values, then adding each trusted group; a group that makes any part track worse is not applied
    (pneu.identify.verify)."""
    from pneu.identify.verify import verify as run_verification
    return run_verification(rig, known)


STEPS = {"sensors": (sensors, 3.0, True), "valves": (valves, 16.0, True), "chambers": (chambers, 59.5, True),
         "breakaway": (breakaway, 16.0, True), "friction": (friction, 27.0, True), "verify": (verify, 56.0, True)}
"""name -> (function, estimated rig seconds, needs the supply confirmed on). Run order as listed: the
breakaway before the friction fit (it is the fit's F_S), the valve edges before everything that opens a valve,
the verification last (it decides on what the others measured)."""
SECTION = {"verify": "verification"}
"""step -> its section of identified.yaml where the names differ."""
ALIASES: dict = {}  # --only names for several steps
