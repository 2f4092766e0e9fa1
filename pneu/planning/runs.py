"""The default optimizer (``--optimizer best``): straight print runs, ordered like a travelling salesman.

The thesis' modified-DFS produces winding sub-paths whose ends fall anywhere, so the links between them
are long (6.1.4: four sub-paths on the polyhedron's first layer). Here a layer is covered instead by its
maximal straight runs of 4-adjacent cells along x (rows) or along y (columns), whichever gives the
shorter layer path, and the runs are ordered and oriented to minimise the links:

1. runs: sort the cells by (row, column) and cut where the row changes or a cell is missing; the run that
   holds the layer's fixed start point (3.3) is cut there so that the layer begins at it;
2. order: nearest-neighbour on run end points from the start, choosing for each run its nearer end;
3. improve: 2-opt on the open sequence with orientation (reversing a block of runs also reverses each
   run in it, which includes flipping a single run), compiled with numba, until no gain;
4. polish: point-level 2-opt and Or-opt on neighbour lists (polish.py) for the defects runs cannot
   fix (ragged borders, the way round a hole);
5. while the result is over 1% above the bound (n - 1) * cell: the same polish on Warnsdorff walks
   (walk.py, which follow thin strips) under each of the 24 direction priorities; the shortest is kept.
   The polished walks are independent of each other: worker threads (workers.py) compute the next ones
   while the current one is judged, in priority order, so the kept order is the single-threaded one.

Links that happen to join 4-adjacent cells (the serpentine turn at a row end) become print steps, so a
rectangle is one print run with no travel at all. Lengths are Euclidean in mm, the same measure as
the job statistics; bench/bench_planner.py compares the result with an LKH-3 reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from pneu.planning import grid, polish, walk
from pneu.planning.workers import Workers

GOOD_ENOUGH = 1.01  # stop trying constructions within 1% of the (n - 1) * cell bound


@dataclass
class RunsResult:
    order: np.ndarray                      # point indices in visiting order, starting at the start point
    pieces: list[tuple[int, bool, int]]    # (print run, False, length) in visiting order
    axis: str                              # "x" (rows), "y" (columns) or "walk K" (walk.py, K-th priority)
    link_length_mm: float


def _runs_along(ij: np.ndarray, axis: int, start: int):
    """Sorted order and (first, length) of each maximal run along ``axis``; the start's run is cut at it."""
    minor, major = ij[:, axis], ij[:, 1 - axis]
    order = np.lexsort((minor, major))
    mi, ma = minor[order], major[order]
    brk = np.ones(len(order), dtype=bool)
    brk[1:] = (ma[1:] != ma[:-1]) | (mi[1:] - mi[:-1] != 1)
    firsts = np.flatnonzero(brk)
    lengths = np.diff(np.append(firsts, len(order)))
    # locate the start point and make it the entry of run 0
    p = int(np.flatnonzero(order == start)[0])
    k = int(np.searchsorted(firsts, p, side="right") - 1)
    f, ln = int(firsts[k]), int(lengths[k])
    firsts = np.delete(firsts, k)
    lengths = np.delete(lengths, k)
    if p == f or p == f + ln - 1:
        first_run = (f, ln, p != f)
        rest = []
    elif (f + ln - p) >= (p - f + 1):  # go towards the longer side, the other side becomes a run of its own
        first_run = (p, f + ln - p, False)
        rest = [(f, p - f)]
    else:
        first_run = (f, p - f + 1, True)
        rest = [(p + 1, f + ln - p - 1)]
    if rest:
        firsts = np.append(firsts, rest[0][0])
        lengths = np.append(lengths, rest[0][1])
    return order, first_run, firsts.astype(np.int64), lengths.astype(np.int64)


@njit(cache=True, nogil=True)
def _nearest_neighbour(a_xy, b_xy, px, py):
    """Greedy order of the free runs from (px, py); each run entered at its nearer end."""
    n = a_xy.shape[0]
    free = np.ones(n, dtype=np.bool_)
    seq = np.empty(n, dtype=np.int64)
    rev = np.empty(n, dtype=np.bool_)
    for t in range(n):
        best, best_r, best_rev = np.inf, -1, False
        for r in range(n):
            if not free[r]:
                continue
            da = (a_xy[r, 0] - px) ** 2 + (a_xy[r, 1] - py) ** 2
            db = (b_xy[r, 0] - px) ** 2 + (b_xy[r, 1] - py) ** 2
            if da < best:
                best, best_r, best_rev = da, r, False
            if db < best:
                best, best_r, best_rev = db, r, True
        seq[t], rev[t] = best_r, best_rev
        free[best_r] = False
        if best_rev:
            px, py = a_xy[best_r, 0], a_xy[best_r, 1]
        else:
            px, py = b_xy[best_r, 0], b_xy[best_r, 1]
    return seq, rev


@njit(cache=True, inline="always")
def _h(p, i, q, j):
    return np.sqrt((p[i, 0] - q[j, 0]) ** 2 + (p[i, 1] - q[j, 1]) ** 2)


@njit(cache=True, nogil=True)
def _two_opt(entry, exit_, seq, rev, max_passes):
    """2-opt with orientation on an open path whose position 0 is fixed. entry/exit_: (R, 2) per position."""
    R = seq.shape[0]
    for _ in range(max_passes):
        improved = False
        for k in range(1, R):
            best_gain, best_l = 1e-9, -1
            for l in range(k, R):
                old = _h(exit_, k - 1, entry, k)
                new = _h(exit_, k - 1, exit_, l)
                if l < R - 1:
                    old += _h(exit_, l, entry, l + 1)
                    new += _h(entry, k, entry, l + 1)
                if old - new > best_gain:
                    best_gain, best_l = old - new, l
            if best_l >= 0:
                i, j = k, best_l
                while i <= j:  # reverse the block and every run in it
                    ei0, ei1, xi0, xi1 = entry[i, 0], entry[i, 1], exit_[i, 0], exit_[i, 1]
                    ej0, ej1, xj0, xj1 = entry[j, 0], entry[j, 1], exit_[j, 0], exit_[j, 1]
                    entry[i, 0], entry[i, 1], exit_[i, 0], exit_[i, 1] = xj0, xj1, ej0, ej1
                    entry[j, 0], entry[j, 1], exit_[j, 0], exit_[j, 1] = xi0, xi1, ei0, ei1
                    si, ri, sj, rj = seq[i], rev[i], seq[j], rev[j]
                    seq[i], rev[i], seq[j], rev[j] = sj, not rj, si, not ri
                    i += 1
                    j -= 1
                improved = True
        if not improved:
            break


def _plan_axis(ij: np.ndarray, xy: np.ndarray, start: int, axis: int):
    order, (f0, l0, r0), firsts, lengths = _runs_along(ij, axis, start)
    all_f = np.concatenate([[f0], firsts])
    all_l = np.concatenate([[l0], lengths])
    a_xy = xy[order[all_f]]              # forward entry of each run
    b_xy = xy[order[all_f + all_l - 1]]  # forward exit
    pos = a_xy[0] if r0 else b_xy[0]
    if len(firsts):
        s_free, r_free = _nearest_neighbour(np.ascontiguousarray(a_xy[1:]), np.ascontiguousarray(b_xy[1:]),
                                            float(pos[0]), float(pos[1]))
        seq = np.concatenate([[0], s_free + 1])
        rev = np.concatenate([[r0], r_free])
    else:
        seq, rev = np.array([0]), np.array([r0])
    entry = np.where(rev[:, None], b_xy[seq], a_xy[seq])
    exit_ = np.where(rev[:, None], a_xy[seq], b_xy[seq])
    entry, exit_ = np.ascontiguousarray(entry, dtype=np.float64), np.ascontiguousarray(exit_, dtype=np.float64)
    seq, rev = seq.astype(np.int64), rev.astype(np.bool_)
    _two_opt(entry, exit_, seq, rev, 100)
    links = float(np.hypot(*(entry[1:] - exit_[:-1]).T).sum()) if len(seq) > 1 else 0.0
    # expand to the visiting order of points (vectorised: one arange per run via repeat)
    lens = all_l[seq]
    firsts_seq = all_f[seq]
    offs = np.arange(int(lens.sum())) - np.repeat(np.cumsum(lens) - lens, lens)
    base = np.repeat(firsts_seq, lens)
    last = np.repeat(firsts_seq + lens - 1, lens)
    pos_in_sorted = np.where(np.repeat(rev, lens), last - offs, base + offs)
    return order[pos_in_sorted], len(seq), links


def _path_mm(xy: np.ndarray, order: np.ndarray) -> float:
    # dx*dx + dy*dy per step is what summing the squared differences along each row adds, bit for bit,
    # without numpy's slow reduction over a length-2 axis
    p = xy[order]
    dx = p[1:, 0] - p[:-1, 0]
    dy = p[1:, 1] - p[:-1, 1]
    return float(np.sqrt(dx * dx + dy * dy).sum())


def plan_layer(ij: np.ndarray, xy_mm: np.ndarray, start: int, cell_mm: float,
               workers: Workers | None = None) -> RunsResult:
    """Cover the layer with straight runs (rows or columns, the shorter) and order them from ``start``.
    ``workers``: threads that polish the walks ahead (workers.py); the result is the same without them."""
    ij = np.asarray(ij, dtype=np.int64)
    best = None
    for axis, name in ((0, "x"), (1, "y")):
        order, n_runs, links = _plan_axis(ij, xy_mm, start, axis)
        total = links - n_runs * cell_mm  # internal length is (n - runs) * cell
        if best is None or total < best[0] - 1e-9:
            best = (total, order, name)
    _, order, name = best
    neigh = polish.neighbour_table(ij)
    order = polish.polish(xy_mm, ij, order, cell_mm, neigh=neigh)
    length = _path_mm(xy_mm, order)
    # Thin strips and ragged layers: try Warnsdorff walks (walk.py) under each direction priority until
    # the path is within GOOD_ENOUGH of the bound (n - 1) * cell, which no path can beat; solid layers
    # usually stop before the first walk. Each polished walk depends on the priority alone, so workers
    # may compute the next ones while this loop judges the current one in priority order.
    bound = (len(ij) - 1) * cell_mm
    if length <= GOOD_ENOUGH * bound:
        return _result(ij, xy_mm, order, name)
    walker = walk.Walker(ij)
    if not walker.ok:  # too sparse for an index image: no walks
        return _result(ij, xy_mm, order, name)

    # priorities that break no tie differently give the same walk (about one in nine on the bunny's
    # layers), and the same walk polishes to the same order: each distinct walk is polished once
    polished: dict[bytes, tuple[np.ndarray, float]] = {}

    def polished_walk(priority):
        walked = walker.walk(start, priority)
        key = walked.tobytes()
        if key not in polished:
            order = polish.polish(xy_mm, ij, walked, cell_mm, neigh=neigh)
            polished[key] = (order, _path_mm(xy_mm, order))
        return polished[key]

    orders = walk.PRIORITIES if len(ij) <= 50_000 else walk.PRIORITIES[:4]
    walks = (workers or Workers(1)).ordered(polished_walk, orders)
    try:
        for k, (walked, w_len) in enumerate(walks):
            if w_len < length - 1e-9:
                order, length, name = walked, w_len, f"walk {k + 1}"
            if length <= GOOD_ENOUGH * bound:
                break
    finally:
        walks.close()  # stop the workers' look-ahead now, not when the generator is collected
    return _result(ij, xy_mm, order, name)


def _result(ij: np.ndarray, xy_mm: np.ndarray, order: np.ndarray, name: str) -> RunsResult:
    # the pieces are now the print runs of the polished order (cut where a step is not a grid step)
    ok = grid.is_step(ij[order[:-1]], ij[order[1:]])
    bounds = np.concatenate([[0], np.flatnonzero(~ok) + 1, [len(order)]])
    pieces = [(k, False, int(n)) for k, n in enumerate(np.diff(bounds))]
    links = float(np.hypot(*(xy_mm[order[bounds[1:-1]]] - xy_mm[order[bounds[1:-1] - 1]]).T).sum())
    return RunsResult(order, pieces, name, links)
