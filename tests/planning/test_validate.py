"""validate.check_plan checks each layer at once and walks the segments only of a broken layer: the
verdict and the message must be those of the segment walk over the whole job (the reference below),
for every rule, wherever in a job the break is."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pneu import config
from pneu.planning import objects, planner, samples, validate
from pneu.planning.validate import TOL_MM, PlanInvalid, _check_coverage, _fmt

CFG = config.default()


def _reference(job, layers_points):
    """The whole job walked segment by segment, first broken rule raised."""
    cell = job.cell_mm
    last = prev_z = None
    for li, (layer, obj_pts) in enumerate(zip(job.layers, layers_points)):
        where = f"layer {li + 1}"
        if len(obj_pts) and np.abs(obj_pts[:, 2] - layer.z).max() > TOL_MM:
            raise PlanInvalid(f"{where}: z {layer.z:g} is not the object's layer z {obj_pts[0, 2]:g}")
        if prev_z is not None and layer.z <= prev_z:
            raise PlanInvalid(f"{where}: layers must go bottom-up (z {layer.z:g} after {prev_z:g})")
        visits, prev_kind = [], None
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
        _check_coverage(where, np.concatenate(visits) if visits else np.zeros((0, 3)), obj_pts, layer.z)
        prev_z = layer.z


def _message(fn, job, pts):
    try:
        fn(job, pts)
    except PlanInvalid as exc:
        return str(exc)
    return None


def _breakages(job, rng):
    """(what, broken copy) for every rule, at a random layer and segment."""
    out = []
    for _ in range(6):
        li = int(rng.integers(0, len(job.layers)))
        layer = job.layers[li]
        kinds = np.array([s.kind for s in layer.segments])
        prints = np.flatnonzero(kinds == "print")
        travels = np.flatnonzero(kinds == "travel")
        si = int(rng.choice(prints))
        n = len(layer.segments[si].points)
        pi = int(rng.integers(0, n))

        def edit(fn, what):
            j = copy.deepcopy(job)
            fn(j.layers[li], j)
            out.append((f"{what} (layer {li + 1} segment {si + 1} point {pi + 1})", j))

        edit(lambda L, j: L.segments[si].points.__setitem__((pi, 2), L.z + 0.5), "print z off")
        edit(lambda L, j: L.segments[si].points.__setitem__((pi, 0), L.segments[si].points[pi, 0] + 0.3), "x moved")
        edit(lambda L, j: L.segments[si].points.__setitem__((pi, slice(0, 2)), L.segments[si].points[pi, :2] + 1e-3),
             "diagonal 1 um")
        edit(lambda L, j: setattr(L.segments[si], "points", L.segments[si].points[::-1].copy()), "segment reversed")
        edit(lambda L, j: setattr(L.segments[si], "points", np.delete(L.segments[si].points, pi, axis=0))
             if n > 1 else None, "point removed")
        edit(lambda L, j: setattr(L.segments[si], "points", np.insert(L.segments[si].points, pi,
                                                                      L.segments[si].points[pi], axis=0)),
             "point twice")
        edit(lambda L, j: setattr(L, "z", L.z + 0.25), "layer z")
        edit(lambda L, j: L.segments.insert(si, L.segments[si]), "segment twice")
        edit(lambda L, j: L.segments.pop(si), "segment dropped")
        if len(travels):
            ti = int(rng.choice(travels))
            edit(lambda L, j: L.segments[ti].points.__setitem__((-1 if len(L.segments[ti].points) > 1 else 0, 2),
                                                              L.z + 5.0), "travel above the layer")
            edit(lambda L, j: L.segments[ti].points.__setitem__((0, 2), L.z - 50.0), "travel into the print")
        if li > 0:
            edit(lambda L, j: j.layers.insert(li, j.layers.pop(li - 1)), "layers swapped")
    return out


@pytest.mark.parametrize("name", ["complex", "polyhedron", "cuboid"])
def test_same_verdict_and_message_as_the_segment_walk(name):
    obj = objects.complex_solid(cell_mm=2.0) if name == "complex" else samples.load_object(name, CFG)
    pts = [obj.layer_points_mm(k) for k in range(len(obj.layers))]
    for optimizer in ("best", "thesis"):
        job = planner.plan(obj, optimizer, 0)
        assert _message(validate.check_plan, job, pts) is None is _message(_reference, job, pts)
        rng = np.random.default_rng(len(name))
        caught = 0
        for what, broken in _breakages(job, rng):
            want = _message(_reference, broken, pts)
            assert _message(validate.check_plan, broken, pts) == want, what
            caught += want is not None
        assert caught >= 60  # of ~70 edits nearly all break a rule: the test compares real refusals
