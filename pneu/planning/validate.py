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
        obj_pts = np.asarray(obj_pts, float)
        # each layer's rules at once over all its points; only a layer that breaks one is walked segment by
        # segment (_check_segments), which names the first broken rule as a user reads the job
        if layer.segments and _layer_ok(layer, obj_pts, cell, last, prev_z):
            printed = _printed(layer)
            last = layer.segments[-1].points[-1]
        else:
            printed, last = _check_segments(li, layer, obj_pts, cell, last, prev_z)
        _check_coverage(f"layer {li + 1}", printed, obj_pts, layer.z)
        prev_z = layer.z


def _layer_ok(layer, obj_pts: np.ndarray, cell: float, last, prev_z) -> bool:
    """True when the layer breaks none of the rules _check_segments checks (the same comparisons)."""
    segs = layer.segments
    pts = np.concatenate([s.points for s in segs])
    n = np.array([len(s.points) for s in segs])
    if (n == 0).any():
        return False
    if len(obj_pts) and np.abs(obj_pts[:, 2] - layer.z).max() > TOL_MM:
        return False
    if prev_z is not None and layer.z <= prev_z:
        return False
    ends = np.cumsum(n)
    starts = ends - n
    if last is not None and np.abs(pts[0] - last).max() > TOL_MM:
        return False
    if len(segs) > 1 and (np.abs(pts[starts[1:]] - pts[ends[:-1] - 1]).max(axis=1) > TOL_MM).any():
        return False
    is_print = np.array([s.kind == "print" for s in segs])
    on_print = np.repeat(is_print, n)
    if (np.abs(pts[on_print, 2] - layer.z) > TOL_MM).any():
        return False
    lo = layer.z if prev_z is None else min(prev_z, layer.z)
    z_travel = pts[~on_print, 2]
    if ((z_travel < lo - TOL_MM) | (z_travel > layer.z + TOL_MM)).any():
        return False
    # print steps: consecutive points within one print segment
    step_in_print = on_print[1:].copy()
    step_in_print[ends[:-1] - 1] = False  # the step from a segment's last point to the next segment's first
    d = np.abs(np.diff(pts[:, :2], axis=0))[step_in_print]
    ok = (np.abs(d.sum(axis=1) - cell) < TOL_MM) & (np.minimum(d[:, 0], d[:, 1]) < TOL_MM)
    return bool(ok.all())


def _printed(layer) -> np.ndarray:
    """The points the layer's print segments visit; a print segment right after a print segment starts at
    the shared junction, which is not a second visit."""
    visits = []
    prev_kind = None
    for seg in layer.segments:
        if seg.kind == "print":
            visits.append(seg.points[1:] if prev_kind == "print" else seg.points)
        prev_kind = seg.kind
    return np.concatenate(visits) if visits else np.zeros((0, 3))


def _check_segments(li: int, layer, obj_pts: np.ndarray, cell: float, last, prev_z):
    """Walk the layer segment by segment and raise on the first broken rule; (printed points, path end)."""
    where = f"layer {li + 1}"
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
    return (np.concatenate(visits) if visits else np.zeros((0, 3))), last


def _check_coverage(where: str, printed: np.ndarray, obj_pts: np.ndarray, z: float) -> None:
    q_print = np.sort(_quantise(printed))
    q_obj = np.sort(_quantise(obj_pts))
    if len(q_obj) > 1:
        q_obj = q_obj[np.concatenate([[True], q_obj[1:] != q_obj[:-1]])]  # np.unique's result, by one sort
    if len(q_print) == len(q_obj) and np.array_equal(q_print, q_obj):
        return  # every object point printed once, nothing else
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
