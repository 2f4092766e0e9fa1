"""The verification step: the rig itself decides which identified groups the controller takes.

An identified value can be right and still make tracking worse (the controller's gains were chosen with
the nominal values in its model, docs/control.md), and a value can be wrong within its stated
uncertainty. So after the measuring steps the rig follows one verification path in closed loop, first
with the nominal values, then adding each trusted group (pneu.identified.GROUPS, trusted by
pneu.identified.trust) in turn. A warm-up lap comes first (not compared: the lap after a pose move
starts from another state of the seals and the loop); then the nominal lap is played twice: the
difference of the two is the path's repeatability (the same values, other noise). A group is kept only if, with it, the
RMS piston following error over every sample is lower by more than that repeatability and the maximum
is no higher: an improvement smaller than the measurement repeats is not one. Greedy, in the order
valves, conductance, chambers, friction (the valve values change the command every other group acts
through).

The path is not a print of the benchmark's: a figure-eight (Lissajous 1:2) 20 mm above the bed, 90 mm
by 45 mm, two laps at the print speed (~6 s) as a print runs, with smooth ramps at both ends; its
curvature changes sign, so every axis reverses at many points. Bounds as every closed-loop program: references inside the soft limits, joint
speeds within the limits, the following-error watch on (pneu.rt.program).
"""

from __future__ import annotations

import math

import numpy as np

from pneu import identified
from pneu.identify import programs as P
from pneu.rt.program import Program

PATH_NAME = "figure-eight 90 x 45 mm, 20 mm above the bed, two laps at the print speed"
LAPS = 2
HALF_X_MM, HALF_Y_MM, LIFT_MM = 45.0, 22.5, 20.0
RAMP_S = 0.4  # smooth speed ramps at both ends (peak acceleration 1.875 x print speed / RAMP_S = 470 mm/s^2)


def path_program(cfg, kin) -> tuple[Program, np.ndarray]:
    """The verification path as a closed-loop program; returns it and its start pistons (mm). Like a
    print it runs at constant path speed (the print speed), reached and left with smooth ramps: the path
    is re-parametrised by its arc length (a Lissajous's phase rate is not its speed)."""
    dt = cfg.control.period_s
    centre = np.array([cfg.bed.centre_x_mm, cfg.bed.centre_y_mm, cfg.bed.z_mm + LIFT_MM])

    def platform(phase):
        return centre + np.stack([HALF_X_MM * np.sin(phase), HALF_Y_MM * np.sin(2.0 * phase),
                                  np.zeros_like(phase)], axis=-1)

    ph = np.linspace(0.0, 2.0 * math.pi * LAPS, 8001 * LAPS)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(platform(ph), axis=0), axis=1))])
    speed = min(cfg.limits.print_speed_mm_s, cfg.limits.max_speed_mm_s)
    n_ramp = int(round(RAMP_S / dt))
    ramp = P.smooth_profile(n_ramp)
    ramp_len = float(np.sum(ramp) * dt * speed)
    n_cruise = max(0, int((arc[-1] - 2.0 * ramp_len) / (speed * dt)))
    v = np.concatenate([ramp, np.ones(n_cruise), ramp[::-1]]) * speed
    s_t = np.concatenate([[0.0], np.cumsum(v[:-1]) * dt])
    s_t *= arc[-1] / s_t[-1]  # end exactly where the path closes
    q = np.array([kin.inverse_pistons(p) for p in platform(np.interp(s_t, arc, ph))], dtype=float)
    q = np.vstack([q, np.repeat(q[-1:], int(0.2 / dt), axis=0)])
    return P._program(cfg, "verification path", q), q[0]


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


def tracking(rig, prg: Program, q_start, ident) -> dict:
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
    return {"rms_mm": round(float(np.sqrt(np.mean(err ** 2))), 5), "max_mm": round(float(np.abs(err).max()), 5)}


def verify(rig, known):
    """Nominal, then each trusted group added greedily; keeps the groups that do not make the verification
    path track worse. Returns the ``verification`` section (trials, the kept groups)."""
    cfg = rig.cfg
    measured = {k: v for k, v in known.items() if k in identified.SCHEMA and k != "verification"}
    measured.setdefault("meta", {})
    trusted = identified.trust(measured, cfg)
    prg, q0 = path_program(cfg, rig.kin)
    trials = []
    kept: list[str] = []
    try:
        # a warm-up lap first, not compared: the first lap after the pose move tracked 2.6x worse in RMS than
        # the laps after it (mismatched seed 2), so every compared lap now follows a lap of the same path
        # the nominal laps with what every trial has too and no group decides (the line delay the chambers
        # step measured, the fault checks' rig quantities): each group is then judged on its own effect
        base = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": []}}
        warm = tracking(rig, prg, q0, base)
        first = tracking(rig, prg, q0, base)
        again = tracking(rig, prg, q0, base)
        trials += [{"groups": [], "warm_up": True, **warm}, {"groups": [], **first}, {"groups": [], **again}]
        repeat_rms = abs(first["rms_mm"] - again["rms_mm"])
        best = {"rms_mm": max(first["rms_mm"], again["rms_mm"]), "max_mm": max(first["max_mm"], again["max_mm"])}
        for g in identified.GROUPS:
            if not trusted[g][0]:
                continue
            trial = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": kept + [g]}}
            res = tracking(rig, prg, q0, trial)
            trials.append({"groups": kept + [g], **res})
            if res["rms_mm"] < best["rms_mm"] - repeat_rms and res["max_mm"] <= best["max_mm"]:
                kept.append(g)
                best = res
        final = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": kept}}
        rig.use_values(final)
    except BaseException:
        rig.use_values(None)
        raise
    return {"path": PATH_NAME, "trials": trials, "applied": kept}, {"trials": trials}
