"""The verification step: the rig itself decides which identified groups the controller takes.

An identified value can be right and still make tracking worse (the controller's gains were chosen with
the nominal values in its model, docs/control.md), and a value can be wrong within its stated
uncertainty. So after the measuring steps the rig follows one verification path in closed loop, first
with the nominal values, then adding each trusted group (pneu.identified.GROUPS, trusted by
pneu.identified.trust) in turn. A warm-up lap comes first (not compared: the lap after a pose move
starts from another state of the seals and the loop); then the nominal lap is played twice: the
difference of the two is the path's repeatability (the same values, other noise). Greedy, in the order
valves, conductance, chambers, friction (the valve values change the command every other group acts
through); a group is kept only if (:func:`keeps`), with it, the RMS piston following error over the
whole path is lower by more than that repeatability, the maximum is no higher, and no part of the path
(print-speed lap, exact stop, slow line, vertical move) tracks worse in its RMS or its maximum than the
worse of the two nominal laps: an improvement smaller than the measurement repeats is not one, and one
bought on the print-speed lap with a worse stop or slow segment is not one either (jobs have all four).

The path is not a print of the benchmark's: a figure-eight (Lissajous 1:2) 20 mm above the bed, 90 mm
by 45 mm, one lap at the print speed as a print runs, with smooth ramps at both ends (its curvature
changes sign, so every axis reverses at many points); the exact stop after it, held; an 8 mm line out
and back at 15 mm/s (the Stribeck region, a slow reversal); a 15 mm vertical move down and up at the
internal-move speed (every piston the same way, as a travel or a z-step), held. ~7.1 s per lap. Bounds
as every closed-loop program: references inside the soft limits, joint speeds within the limits, the
following-error watch on (pneu.rt.program).
"""

from __future__ import annotations

import math

import numpy as np

from pneu import identified
from pneu.identify import programs as P
from pneu.rt.program import Program

PATH_NAME = ("figure-eight 90 x 45 mm 20 mm above the bed at the print speed, an exact stop, a slow 8 mm line out "
             "and back at 15 mm/s, a 15 mm vertical move down and up")
HALF_X_MM, HALF_Y_MM, LIFT_MM = 45.0, 22.5, 20.0
RAMP_S = 0.4  # smooth speed ramps at both ends (peak acceleration 1.875 x print speed / RAMP_S = 470 mm/s^2)
STOP_HOLD_S = 0.4   # an exact stop held, as a print's exact stops and its end (the seals stick there)
SLOW_MM, SLOW_MM_S = 8.0, 15.0  # the Stribeck region: config control.friction_stribeck_speed_mm_s's order
VERTICAL_MM = 15.0  # a z-step / travel's direction (all pistons together), at the internal-move speed
HOLD_S = 0.3


def _constant_speed(points_fn, total_phase, speed_mm_s, dt, n_fine=8001):
    """Platform points along ``points_fn(phase)``, phase 0..total_phase, at a constant path speed reached
    and left with RAMP_S smooth ramps (a parametrised curve's phase rate is not its speed); a short path
    keeps the ramps at a lower peak."""
    ph = np.linspace(0.0, total_phase, n_fine)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points_fn(ph), axis=0), axis=1))])
    ramp = P.smooth_profile(int(round(RAMP_S / dt)))
    speed = min(float(speed_mm_s), arc[-1] / (2.0 * float(np.sum(ramp) * dt)))
    ramp_len = float(np.sum(ramp) * dt * speed)
    n_cruise = max(0, int((arc[-1] - 2.0 * ramp_len) / (speed * dt)))
    v = np.concatenate([ramp, np.ones(n_cruise), ramp[::-1]]) * speed
    s_t = np.concatenate([[0.0], np.cumsum(v[:-1]) * dt])
    s_t *= arc[-1] / s_t[-1]  # end exactly where the path ends
    return points_fn(np.interp(s_t, arc, ph))


def path_program(cfg, kin) -> tuple[Program, np.ndarray, dict]:
    """The verification path as a closed-loop program; returns it, its start pistons (mm) and its parts
    (name -> tick mask). The parts are what jobs do where the identified values act differently:

    - ``figure-eight``: one lap at the print speed as a print runs (every axis reverses at many points);
    - ``stop``: the exact stop after it, held (where a print's exact stops and its end are; the seals stick
      there and the dead band decides how the pressures settle);
    - ``slow``: an 8 mm line out and back at 15 mm/s, near the nominal Stribeck speed, with a reversal:
      the friction feed-forward's low-speed shape and the dead band act here;
    - ``vertical``: 15 mm down and back up at the internal-move speed (all pistons the same way, as a
      job's travel and z-steps), then held.
    """
    dt = cfg.control.period_s
    centre = np.array([cfg.bed.centre_x_mm, cfg.bed.centre_y_mm, cfg.bed.z_mm + LIFT_MM])
    speed = min(cfg.limits.print_speed_mm_s, cfg.limits.max_speed_mm_s)

    def eight(phase):
        return centre + np.stack([HALF_X_MM * np.sin(phase), HALF_Y_MM * np.sin(2.0 * phase),
                                  np.zeros_like(phase)], axis=-1)

    def line(a, b):
        return lambda s: a + np.clip(s, 0.0, 1.0)[:, None] * (b - a)

    slow_end = centre + np.array([SLOW_MM, 0.0, 0.0])
    down = centre - np.array([0.0, 0.0, VERTICAL_MM])
    hold = lambda p, s: np.repeat(p[-1:], int(round(s / dt)), axis=0)  # noqa: E731
    pieces = [("figure-eight", _constant_speed(eight, 2.0 * math.pi, speed, dt))]
    pieces.append(("stop", hold(pieces[-1][1], STOP_HOLD_S)))
    out = _constant_speed(line(centre, slow_end), 1.0, SLOW_MM_S, dt, 2001)
    back = _constant_speed(line(slow_end, centre), 1.0, SLOW_MM_S, dt, 2001)
    pieces.append(("slow", np.vstack([out, hold(out, 0.1), back, hold(back, HOLD_S)])))
    # quintic, peak platform speed at the internal moves' piston speed (a vertical move's pistons move as
    # far as the platform)
    n_v = int(np.ceil(1.875 * VERTICAL_MM / cfg.motion.move_speed_mm_s / dt)) + 1
    sv = P.smooth_profile(n_v)[:, None]
    dn = centre + sv * (down - centre)
    up = down + sv * (centre - down)
    pieces.append(("vertical", np.vstack([dn, hold(dn, 0.1), up, hold(up, HOLD_S)])))
    p = np.vstack([x for _, x in pieces])
    q = np.array([kin.inverse_pistons(x) for x in p], dtype=float)
    parts, k = {}, 0
    for name, x in pieces:
        m = np.zeros(q.shape[0], dtype=bool)
        m[k:k + x.shape[0]] = True
        parts[name] = m
        k += x.shape[0]
    return P._program(cfg, "verification path", q), q[0], parts


def use_in_controller(controller, cfg, kin, ident: dict | None) -> None:
    """Put the values of ``ident`` (None: the config's nominal ones) into the running controller in place
    (its kernel reads the parameter arrays; the loop keeps the same object)."""
    from pneu.control.controller import Controller
    applied = identified.apply(cfg, ident)
    fresh = Controller(applied, kin, controller.scheme, features=controller.features)
    controller.params[:] = fresh.params
    controller.model.pneumatics[:] = fresh.model.pneumatics
    controller.null_offset_v[:] = identified.null_offset_v(ident, cfg)
    controller.dead_band[:] = identified.dead_band(ident, cfg)
    controller.reset_adaptation()


def tracking(rig, prg: Program, q_start, ident, parts=None) -> dict:
    """Play the path once from ``q_start`` with the values of ``ident`` (None: nominal), the friction
    adaptation started afresh at the path's start (every trial from the same state: the adaptation learns
    over a path, and a trial after another would inherit what it learnt); piston following error over
    every sample (mm)."""
    from pneu.identify.steps import goto
    goto(rig, q_start, "verification start")
    rig.use_values(ident)
    rec = rig.run(prg).arrays()
    n = rec["q_mm"].shape[0]
    err = rec["q_mm"] - prg.q_ref_mm[:n]
    out = _stats(err)
    if parts:
        out["parts"] = {name: _stats(err[m[:n]]) for name, m in parts.items() if m[:n].any()}
    return out


def _stats(err) -> dict:
    """RMS and maximum of a piston following error (mm), as the trials record them."""
    return {"rms_mm": round(float(np.sqrt(np.mean(err ** 2))), 5), "max_mm": round(float(np.abs(err).max()), 5)}


def keeps(trial: dict, ref: dict, repeat: dict) -> tuple[bool, str]:
    """Whether a trial with one more group tracks better than ``ref``, the worse of the two nominal laps
    (or the last kept trial plus the repeatability): its RMS over the whole path lower by more than the
    nominal laps' repeatability, its maximum no higher, and no part (figure-eight, stop, slow, vertical)
    worse than the reference's in its RMS or its maximum. A group that helps the print-speed lap and makes
    the stop or the slow line worse is not kept: jobs have all of them. Returns (kept, why)."""
    if not trial["rms_mm"] < ref["rms_mm"] - repeat["rms_mm"]:
        return False, "RMS not lower by more than the repeatability"
    if trial["max_mm"] > ref["max_mm"]:
        return False, "maximum higher"
    for name, r in (ref.get("parts") or {}).items():
        t = (trial.get("parts") or {}).get(name)
        if t is None:
            continue
        if t["rms_mm"] > r["rms_mm"]:
            return False, f"{name}: RMS higher"
        if t["max_mm"] > r["max_mm"]:
            return False, f"{name}: maximum higher"
    return True, "better"


def _pair(first: dict, again: dict) -> tuple[dict, dict]:
    """The two nominal laps: the reference (each figure the worse lap's: within the repeatability of the
    nominal values) and the repeatability (their difference), for the whole path and per part."""
    ref = {k: max(first[k], again[k]) for k in ("rms_mm", "max_mm")}
    rep = {k: abs(first[k] - again[k]) for k in ("rms_mm", "max_mm")}
    if "parts" in first and "parts" in again:
        names = [n for n in first["parts"] if n in again["parts"]]
        ref["parts"] = {n: {k: max(first["parts"][n][k], again["parts"][n][k]) for k in ("rms_mm", "max_mm")}
                        for n in names}
        rep["parts"] = {n: {k: abs(first["parts"][n][k] - again["parts"][n][k]) for k in ("rms_mm", "max_mm")}
                        for n in names}
    return ref, rep


def _plus(trial: dict, rep: dict) -> dict:
    """A kept trial as the next reference: one lap, so its figures plus the repeatability."""
    out = {k: trial[k] + rep[k] for k in ("rms_mm", "max_mm")}
    if "parts" in trial and "parts" in rep:
        out["parts"] = {n: {k: v[k] + rep["parts"].get(n, {}).get(k, 0.0) for k in ("rms_mm", "max_mm")}
                        for n, v in trial["parts"].items()}
    return out


def verify(rig, known):
    """Nominal, then each trusted group added greedily; keeps the groups that do not make the verification
    path track worse. Returns the ``verification`` section (trials, the kept groups)."""
    cfg = rig.cfg
    measured = {k: v for k, v in known.items() if k in identified.SCHEMA and k != "verification"}
    measured.setdefault("meta", {})
    trusted = identified.trust(measured, cfg)
    prg, q0, parts = path_program(cfg, rig.kin)
    trials = []
    kept: list[str] = []
    try:
        # a warm-up lap first, not compared: the first lap after the pose move tracked 2.6x worse in RMS than
        # the laps after it (mismatched seed 2), so every compared lap now follows a lap of the same path
        # the nominal laps with what every trial has too and no group decides (the line delay the chambers
        # step measured, the fault checks' rig quantities): each group is then judged on its own effect
        base = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": []}}
        warm = tracking(rig, prg, q0, base, parts)
        first = tracking(rig, prg, q0, base, parts)
        again = tracking(rig, prg, q0, base, parts)
        trials += [{"groups": [], "warm_up": True, **warm}, {"groups": [], **first}, {"groups": [], **again}]
        best, repeat = _pair(first, again)
        for g in identified.GROUPS:
            if not trusted[g][0]:
                continue
            trial = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": kept + [g]}}
            res = tracking(rig, prg, q0, trial, parts)
            ok, why = keeps(res, best, repeat)
            trials.append({"groups": kept + [g], **res, "kept": ok, "why": why})
            if ok:
                kept.append(g)
                best = _plus(res, repeat)
        final = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": kept}}
        rig.use_values(final)
    except BaseException:
        rig.use_values(None)
        raise
    return {"path": PATH_NAME, "trials": trials, "applied": kept}, {"trials": trials}
