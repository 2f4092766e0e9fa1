"""The planner's own check of a job against the object it was planned from.

:func:`pneu.job.from_dict` checks a job's structure; this checks the promises the planner makes on top
(issue 3, docs/job-format.md "Planner jobs"):

- layers are the object's layers, bottom-up, at the object's z;
- coverage: every object point is printed exactly once and nothing else is printed. A print segment
  that directly follows a print segment continues it, so its first point (the shared junction) is not a
  second visit;
- chaining: each segment starts where the previous one ended, across layer changes too;
- print steps go between 4-adjacent cells of the job's grid and print points lie at the layer's z;
- travel moves stay between the previous layer's z and this layer's z (never dive into the print).
"""

from __future__ import annotations

import numpy as np

from pneu.errors import JobError
from pneu.job import Job

TOL_MM = 1e-6


class PlanInvalid(JobError):
    """A planned job breaks a planner rule. The message names the layer, segment and point."""


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def _quantise(p: np.ndarray) -> np.ndarray:
    """One int64 per x-y position at TOL_MM resolution (|x|, |y| < 2000 mm fit in 32 bits each)."""
    q = np.round(np.asarray(p, float)[:, :2] / TOL_MM).astype(np.int64)
    return (q[:, 0] << 32) + q[:, 1]


def _unquantise(key) -> tuple[float, float]:
    key = int(key)
    qy = ((key + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)
    return (key - qy) // (1 << 32) * TOL_MM, qy * TOL_MM


def check_plan(job: Job, layers_points: list[np.ndarray]) -> None:
    """Raise :class:`PlanInvalid` unless ``job`` prints exactly ``layers_points`` (one (n, 3) array per layer)."""
    if job.cell_mm is None:
        raise PlanInvalid("job has no grid.cell_mm: not a planner job")
    cell = job.cell_mm
    if len(job.layers) != len(layers_points):
        raise PlanInvalid(f"job has {len(job.layers)} layers, the object {len(layers_points)}")
    last = None
    prev_z = None
    for li, (layer, obj_pts) in enumerate(zip(job.layers, layers_points)):
        where = f"layer {li + 1}"
        obj_pts = np.asarray(obj_pts, float)
        if len(obj_pts) and np.abs(obj_pts[:, 2] - layer.z).max() > TOL_MM:
            raise PlanInvalid(f"{where}: z {layer.z:g} is not the object's layer z {obj_pts[0, 2]:g}")
        if prev_z is not None and layer.z <= prev_z:
            raise PlanInvalid(f"{where}: layers must go bottom-up (z {layer.z:g} after {prev_z:g})")
        visits = []
        prev_kind = None
        for si, seg in enumerate(layer.segments):
            pts = seg.points
            if last is not None and np.abs(pts[0] - last).max() > TOL_MM:
                raise PlanInvalid(f"{where} segment {si + 1}: starts at {_fmt(pts[0])}, not where the path "
                                  f"is ({_fmt(last)})")
            if seg.kind == "print":
                off = np.abs(pts[:, 2] - layer.z) > TOL_MM
                if off.any():
                    pi = int(np.argmax(off))
                    raise PlanInvalid(f"{where} segment {si + 1} point {pi + 1}: print z {pts[pi, 2]:g} is not "
                                      f"the layer's z {layer.z:g}")
                if len(pts) > 1:
                    d = np.abs(np.diff(pts[:, :2], axis=0))
                    ok = (np.abs(d.sum(axis=1) - cell) < TOL_MM) & (np.minimum(d[:, 0], d[:, 1]) < TOL_MM)
                    if not ok.all():
                        pi = int(np.argmin(ok)) + 1
                        raise PlanInvalid(f"{where} segment {si + 1} point {pi + 1}: print step to "
                                          f"{_fmt(pts[pi])} is not between 4-adjacent {cell:g} mm cells")
                visits.append(pts[1:] if prev_kind == "print" else pts)
            else:
                lo = layer.z if prev_z is None else min(prev_z, layer.z)
                bad = (pts[:, 2] < lo - TOL_MM) | (pts[:, 2] > layer.z + TOL_MM)
                if bad.any():
                    pi = int(np.argmax(bad))
                    raise PlanInvalid(f"{where} segment {si + 1} point {pi + 1}: travel z {pts[pi, 2]:g} "
                                      f"outside [{lo:g}, {layer.z:g}]")
            prev_kind = seg.kind
            last = pts[-1]
        printed = np.concatenate(visits) if visits else np.zeros((0, 3))
        _check_coverage(where, printed, obj_pts, layer.z)
        prev_z = layer.z


def _check_coverage(where: str, printed: np.ndarray, obj_pts: np.ndarray, z: float) -> None:
    q_print = np.sort(_quantise(printed))
    q_obj = np.unique(_quantise(obj_pts))
    if len(q_print) > 1:
        twice = np.flatnonzero(q_print[1:] == q_print[:-1])
        if len(twice):
            key = q_print[twice[0]]
            n = int((q_print == key).sum())
            raise PlanInvalid(f"{where}: point {_fmt([*_unquantise(key), z])} printed {n} times")
    extra = ~np.isin(q_print, q_obj, assume_unique=True)
    if extra.any():
        raise PlanInvalid(f"{where}: point {_fmt([*_unquantise(q_print[int(np.argmax(extra))]), z])} is printed "
                          f"but not part of the object")
    missing = ~np.isin(q_obj, q_print, assume_unique=True)
    if missing.any():
        raise PlanInvalid(f"{where}: object point {_fmt([*_unquantise(q_obj[int(np.argmax(missing))]), z])} is "
                          f"never printed")
