"""The verification step: the rig itself decides which identified groups the controller takes.

An identified value can be right and still make tracking worse (the controller's gains were chosen with
the nominal values in its model, docs/control.md), and a value can be wrong within its stated
uncertainty. So after the measuring steps the rig follows one verification path in closed loop, first
with the nominal values, then adding each trusted group (pneu.identified.GROUPS, trusted by
pneu.identified.trust) in turn. The nominal run is played twice: the difference of the two is the
path's repeatability (the same values, other noise and starting state; measured on the mismatched
profile, RMS repeats within ~1 %, the maximum only within ~30 %). A group is kept only if, with it, the
RMS piston following error over every sample is lower by more than that repeatability and the maximum
is no higher: an improvement smaller than the measurement repeats is not one. Greedy, in the order
valves, conductance, chambers, friction (the valve values change the command every other group acts
through).

The path is not a print of the benchmark's: a figure-eight (Lissajous 1:2) 20 mm above the bed, 90 mm
by 45 mm, one lap (~7.5 s) with a quintic phase, so its speed sweeps 0 -> the print speed -> 0 and the friction
reverses at many speeds. Bounds as every closed-loop program: references inside the soft limits, joint
speeds within the limits, the following-error watch on (pneu.rt.program).
"""

from __future__ import annotations

import math

import numpy as np

from pneu import identified
from pneu.identify import programs as P
from pneu.rt.program import Program

PATH_NAME = "figure-eight 90 x 45 mm, 20 mm above the bed, one lap, peak at the print speed"
LAPS = 1
HALF_X_MM, HALF_Y_MM, LIFT_MM = 45.0, 22.5, 20.0


def path_program(cfg, kin) -> tuple[Program, np.ndarray]:
    """The verification path as a closed-loop program; returns it and its start pistons (mm)."""
    dt = cfg.control.period_s
    centre = np.array([cfg.bed.centre_x_mm, cfg.bed.centre_y_mm, cfg.bed.z_mm + LIFT_MM])

    def platform(phase):
        return centre + np.stack([HALF_X_MM * np.sin(phase), HALF_Y_MM * np.sin(2.0 * phase),
                                  np.zeros_like(phase)], axis=-1)

    # duration so that the peak task speed (at the middle of the quintic phase, 1.875 x its mean rate)
    # is the print speed
    ph = np.linspace(0.0, 2.0 * math.pi, 2001)
    pts = platform(ph)
    rate_max = float(np.max(np.linalg.norm(np.gradient(pts, ph, axis=0), axis=1)))  # mm per radian
    speed = min(cfg.limits.print_speed_mm_s, cfg.limits.max_speed_mm_s)
    duration = 1.875 * 2.0 * math.pi * LAPS * rate_max / speed
    n = int(math.ceil(duration / dt)) + 1
    phase = 2.0 * math.pi * LAPS * P.smooth_profile(n)
    q = np.array([kin.inverse_pistons(p) for p in platform(phase)], dtype=float)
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


def tracking(rig, prg: Program, q_start) -> dict:
    """Play the path once from ``q_start``; piston following error over every sample (mm)."""
    from pneu.identify.steps import goto
    goto(rig, q_start, "verification start")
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
        rig.use_values(None)
        first = tracking(rig, prg, q0)
        again = tracking(rig, prg, q0)
        trials += [{"groups": [], **first}, {"groups": [], **again}]
        repeat_rms = abs(first["rms_mm"] - again["rms_mm"])
        best = {"rms_mm": max(first["rms_mm"], again["rms_mm"]), "max_mm": max(first["max_mm"], again["max_mm"])}
        for g in identified.GROUPS:
            if not trusted[g][0]:
                continue
            trial = {**measured, "verification": {"path": PATH_NAME, "trials": [], "applied": kept + [g]}}
            rig.use_values(trial)
            res = tracking(rig, prg, q0)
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
