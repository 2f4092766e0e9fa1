"""Tracking report of a headless run (thesis 6.2-6.3 style numbers), as a JSON-ready dict.

Windows: the *evaluation window* starts where the job starts (after the approach from the start pose)
plus ``control.settle_window_s`` and runs to the end of the run, including the final hold. End-effector
position is estimated as in thesis 6.3: forward kinematics of the measured pistons, compared with the
task-space reference p. With a simulated rig the true platform position (ground truth) is compared too.
"""

from __future__ import annotations

import math

import numpy as np


def _stats(err: np.ndarray) -> dict:
    if err.size == 0:
        return {"max_mm": None, "rms_mm": None}
    return {"max_mm": float(np.abs(err).max()), "rms_mm": float(math.sqrt(float(np.mean(err ** 2))))}


def build_report(result, cfg, kin, job_name: str = "", profile: str = "", seed: int | None = None) -> dict:
    tel = result.telemetry
    traj = result.traj
    n = result.ticks
    dt = cfg.control.period_s
    q_ref, q = tel["q_ref_mm"], tel["q_mm"]
    p_ref = traj.p_mm[:n]
    job = np.flatnonzero(traj.layer[:n] >= 0)
    job_start = int(job[0]) if job.size else 0
    settle = int(round(cfg.control.settle_window_s / dt))
    window = np.zeros(n, dtype=bool)
    window[min(n, job_start + settle):] = True
    p_est = kin.forward_pistons(q, check=False)  # thesis 6.3: FK of the measured pistons
    ee = np.linalg.norm(p_est - p_ref, axis=1)
    joint = q_ref - q
    job_full = traj.layer >= 0
    job_path = np.linalg.norm(np.diff(traj.p_mm[job_full], axis=0), axis=1).sum() if job_full.sum() > 1 else 0.0
    job_duration = (int(job_full.sum()) - 1) * dt if job_full.any() else 0.0
    print_mask = traj.extrude[:n] & window
    report = {
        "job": job_name,
        "scheme": result.scheme,
        "profile": profile,
        "seed": seed,
        "completed": n == traj.n and not result.faults,
        "duration_s": round(job_duration, 6),
        "total_duration_s": round((traj.n - 1) * dt, 6),
        "approach_s": round(job_start * dt, 6),
        "path_length_mm": round(float(job_path), 6),
        "average_path_speed_mm_s": round(float(job_path / job_duration), 6) if job_duration > 0 else 0.0,
        "print_length_mm": round(traj.path_length_mm(print_only=True), 6),
        "evaluation_window": {"from_s": round(min(n, job_start + settle) * dt, 6), "to_s": round(n * dt, 6),
                              "settle_window_s": cfg.control.settle_window_s,
                              "note": "job start (after the approach) + settle window .. end of run (incl. hold)"},
        "axis_error": {name: _stats(joint[window, i]) for i, name in enumerate("ABC")},
        "end_effector_error": _stats(ee[window]),
        "end_effector_error_xyz": {name: _stats((p_est - p_ref)[window, i]) for i, name in enumerate("xyz")},
        "end_effector_error_printing": _stats(ee[print_mask]),
        "saturation": {
            "any_axis_s": round(float(tel["saturated"].any(axis=1).sum() * dt), 6),
            "per_axis_s": [round(float(v) * dt, 6) for v in tel["saturated"].sum(axis=0)],
        },
        "faults": list(result.faults),
    }
    trip = getattr(result, "trip_snapshot", None)
    if trip is not None:  # the last ~200 ms before the fault, as its check saw it (docs/security.md)
        report["trip_snapshot"] = trip
    if result.truth_platform_mm is not None:
        true_err = np.linalg.norm(result.truth_platform_mm - p_ref, axis=1)
        report["true_platform_error"] = _stats(true_err[window])
    report["worst"] = ({"t_s": float(tel["t_s"][np.flatnonzero(window)[int(np.argmax(ee[window]))]]),
                        "p_ref_mm": p_ref[np.flatnonzero(window)[int(np.argmax(ee[window]))]].round(4).tolist()}
                       if window.any() else None)
    return report
