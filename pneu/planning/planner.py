"""Layer-to-layer planning (thesis 3.3) and the job it produces.

Each layer is planned from a fixed start point (3.2): the first layer from the top-left point (the
thesis' examples, Figs. 3.10-3.13) or a given one; every later layer from the point above the previous
layer's end (Fig. 3.23). When that point is not in the layer, the nearest one becomes the start and the
two are joined by the pre-path (Figs. 3.24-3.25), a travel move: printing at a point that is not in the
object would put material outside it. A layer on its own grid origin (staggered layers) is handled the
same way: "nearest" is measured in mm, and the point above is then usually between its grid points.

A layer's segments: a travel move straight up from the previous layer's end (the layer change), the
pre-path if any, then the visiting order of the layer's points cut into print runs wherever two
consecutive points are not 4-adjacent cells; the cut is a travel move. So every object point is printed
exactly once, print steps are grid steps, and the whole job is chained.
"""

from __future__ import annotations

import numpy as np

from pneu.job import Job, Layer, Segment
from pneu.planning import dfs, ga, grid, runs
from pneu.planning.grid import GridObject
from pneu.planning.workers import Workers

OPTIMIZERS = ("best", "thesis")
DETAIL_MAX_POINTS = 20000  # above this the per-sub-path detail is left out of the job's stats


def layer_segments(xyz: np.ndarray, ij: np.ndarray, order: np.ndarray) -> list[Segment]:
    """Print runs of 4-adjacent steps, joined by travel moves where a step is not one."""
    steps_ok = grid.is_step(ij[order[:-1]], ij[order[1:]])
    cuts = np.flatnonzero(~steps_ok).tolist()
    path = xyz[order]
    segs: list[Segment] = []
    s = 0
    for e in cuts:  # a print run ends at each cut, and a travel move joins it to the next
        segs.append(Segment("print", path[s:e + 1].copy()))
        segs.append(Segment("travel", path[e:e + 2].copy()))
        s = e + 1
    segs.append(Segment("print", path[s:].copy()))
    return segs


def plan_single_layer(ij: np.ndarray, xy_mm: np.ndarray, start: int, cell_mm: float, optimizer: str,
                      seed, dfs_order=dfs.THESIS_ORDER, workers: Workers | None = None):
    """Visiting order of one layer from ``start``, its pieces (sub-paths or runs) and their count.
    ``workers``: threads for the default optimizer's independent constructions (same result without)."""
    if optimizer == "thesis":
        found = dfs.modified_dfs(ij, start, dfs_order)
        result = ga.ModifiedGA(found.subpaths, xy_mm, cell_mm, seed=seed).run()
        return result.order, result.pieces, len(found.subpaths)
    if optimizer == "best":
        result = runs.plan_layer(ij, xy_mm, start, cell_mm, workers)
        return result.order, result.pieces, len(result.pieces)
    raise ValueError(f"unknown optimizer {optimizer!r}")


def plan(obj: GridObject, optimizer: str = "best", seed: int = 0, start_ij=None,
         dfs_order=dfs.THESIS_ORDER, progress=None, threads: int | None = None) -> Job:
    """Plan every layer bottom-up and cascade them (3.3) into one chained job. ``threads``: worker
    threads (workers.py; default one per usable core, at most MAX_WORKERS; 1: none); the job is the same."""
    with Workers(threads if optimizer == "best" else 1) as workers:
        return _plan(obj, optimizer, seed, start_ij, dfs_order, progress, workers)


def _plan(obj: GridObject, optimizer: str, seed: int, start_ij, dfs_order, progress, workers: Workers) -> Job:
    layers: list[Layer] = []
    subpaths_per_layer, points_per_layer, in_layer, pre_paths, details = [], [], [], [], []
    prev_end = None
    done = 0
    keep_details = obj.point_count <= DETAIL_MAX_POINTS
    for k, layer in enumerate(obj.layers):
        ij = np.asarray(layer.ij, dtype=np.int64)
        xy = obj.xy_mm(ij, k)
        xyz = np.column_stack([xy, np.full(len(xy), layer.z_mm)])
        segs: list[Segment] = []
        if prev_end is None:
            start = grid.default_start(ij) if start_ij is None else _index_of(ij, start_ij)
        else:
            above = np.array([prev_end[0], prev_end[1], layer.z_mm])
            segs.append(Segment("travel", np.stack([prev_end, above])))  # the layer change
            target_ij = (above[:2] - obj.layer_origin_mm(k)) / obj.cell_mm  # same pitch: nearest in mm
            start = grid.nearest(ij, np.arange(len(ij)), target_ij)
            if np.abs(xy[start] - above[:2]).max() > 1e-9:
                segs.append(Segment("travel", np.stack([above, xyz[start]])))  # pre-path (Fig. 3.25)
        pre_paths.append(len(segs) == 2)
        order, pieces, count = plan_single_layer(ij, xy, start, obj.cell_mm, optimizer,
                                                 np.random.default_rng([seed, k]), dfs_order, workers)
        body = layer_segments(xyz, ij, order)
        path = xyz[order]
        pre_mm = segs[1].length_mm if len(segs) == 2 else 0.0
        in_layer.append(round(_layer_path_mm(path) + pre_mm, 6))
        segs.extend(body)
        layers.append(Layer(layer.z_mm, segs))
        subpaths_per_layer.append(count)
        points_per_layer.append(len(ij))
        if keep_details:
            details.append([[int(g), bool(r), int(n)] for g, r, n in pieces])
        prev_end = xyz[order[-1]]
        done += len(ij)
        if progress is not None:
            progress(done, obj.point_count, k + 1, len(obj.layers))
    stats = {
        "optimizer": optimizer, "seed": int(seed), "cell_mm": obj.cell_mm, "points": obj.point_count,
        "points_per_layer": points_per_layer, "subpaths_per_layer": subpaths_per_layer,
        "pre_path_per_layer": pre_paths, "in_layer_length_mm": in_layer,
    }
    if keep_details:
        # pieces in visiting order: [sub-path (thesis: 0 = starter, 1 = rest of Sub-path 1) or run, reversed, points]
        stats["pieces_per_layer"] = details
    return Job(obj.name, layers, obj.cell_mm, stats)


def _layer_path_mm(path: np.ndarray) -> float:
    """Length of a layer's path, (n, 3) points at one z. Summing dx*dx + dy*dy + dz*dz per step gives
    the row sums of the squared steps bit for bit here (dz is 0), without numpy's slow reduction over a
    length-3 axis."""
    d = path[1:] - path[:-1]
    return float(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]).sum())


def _index_of(ij: np.ndarray, target) -> int:
    hit = np.flatnonzero((ij == np.asarray(target)).all(axis=1))
    if not len(hit):
        raise ValueError(f"start cell {tuple(target)} is not in the first layer")
    return int(hit[0])
