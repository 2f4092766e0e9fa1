"""Local search on a layer's visiting order: 2-opt and Or-opt moves on neighbour lists (numba).

The run ordering (runs.py) leaves the typical serpentine defects at ragged borders and around holes: a
long jump back, a row end that would be cheaper visited from the row above. This pass removes them the
way TSP local search does, on the open path with its first point fixed (the layer's start, 3.3):

- 2-opt: drop two links and reconnect by reversing the stretch between them (including reversing the
  whole tail, which an open path allows);
- Or-opt: move a stretch of 1-3 points, either way round, between two other consecutive points or to
  the end of the path.

Candidate moves come from each point's grid neighbours out to a knight's move (20 cells, nearest first,
found by binary search on the sorted cell keys), and a link is only worked on while it is longer than one cell: a one-cell link is already as short as a link can be. Every move
strictly shortens the path, so it terminates; lengths are Euclidean mm, as in the job statistics.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pneu.planning import grid

# grid offsets nearest first: 4 axial (1 cell), 4 diagonal (1.41), 4 at 2 cells, 8 knight's moves (2.24)
OFFSETS = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1), (2, 0), (-2, 0), (0, 2),
                    (0, -2), (2, 1), (2, -1), (-2, 1), (-2, -1), (1, 2), (1, -2), (-1, 2), (-1, -2)], dtype=np.int64)
# Each travel move (extruder stop) costs extra, in cells: a first pass with a large penalty removes
# travel moves, a second with a small one wins back length while keeping most of them removed. Measured
# on bunny.stl at 1 mm (273,541 points): 3,301 -> 2,785 in-layer travel moves and 0.06% less length than
# a single 0.3 pass; the complex sample 315 -> 287 (bench/bench_planner.py for the lengths vs LKH-3).
TRAVEL_PENALTY_CELLS = (2.0, 0.3)


@njit(cache=True, inline="always")
def _d(xy, a, b, cell, penalty):
    """Link cost: its length, plus ``penalty`` when it is not a one-cell print step (a travel move)."""
    dx = xy[a, 0] - xy[b, 0]
    dy = xy[a, 1] - xy[b, 1]
    d = np.sqrt(dx * dx + dy * dy)
    return d if d <= cell * (1 + 1e-9) else d + penalty


@njit(cache=True)
def _reverse(order, pos, i, j):
    while i < j:
        a, b = order[i], order[j]
        order[i], order[j] = b, a
        pos[b], pos[a] = i, j
        i += 1
        j -= 1


@njit(cache=True)
def _move(order, pos, s, length, p, flip):
    """Move order[s:s+length] to just after position p (p outside the stretch), reversed if flip."""
    seg = order[s:s + length].copy()
    if flip:
        seg = seg[::-1].copy()
    if p > s:
        # shift order[s+length .. p] left by length, then place the stretch ending at p
        for k in range(s + length, p + 1):
            order[k - length] = order[k]
            pos[order[k - length]] = k - length
        for k in range(length):
            order[p - length + 1 + k] = seg[k]
            pos[seg[k]] = p - length + 1 + k
    else:
        # shift order[p+1 .. s-1] right by length, place the stretch at p+1
        for k in range(s - 1, p, -1):
            order[k + length] = order[k]
            pos[order[k + length]] = k + length
        for k in range(length):
            order[p + 1 + k] = seg[k]
            pos[seg[k]] = p + 1 + k


@njit(cache=True)
def _polish(xy, order, neigh, cell, penalty, max_passes):
    n = order.shape[0]
    pos = np.empty(n, dtype=np.int64)
    for k in range(n):
        pos[order[k]] = k
    eps = 1e-9 * cell
    for _ in range(max_passes):
        improved = False
        for i in range(n - 1):
            a = order[i]
            b = order[i + 1]
            dab = _d(xy, a, b, cell, penalty)
            if dab <= cell + eps:
                continue
            done = False
            # ---- 2-opt, new link (a, c)
            for t in range(neigh.shape[1]):
                c = neigh[a, t]
                if c < 0:
                    continue
                dac = _d(xy, a, c, cell, penalty)
                if dac >= dab - eps:
                    break
                j = pos[c]
                if j > i + 1:
                    if j == n - 1:
                        gain = dab - dac
                    else:
                        e = order[j + 1]
                        gain = dab + _d(xy, c, e, cell, penalty) - dac - _d(xy, b, e, cell, penalty)
                    if gain > eps:
                        _reverse(order, pos, i + 1, j)
                        done = True
                        break
                elif j < i:
                    e = order[j + 1]
                    gain = _d(xy, c, e, cell, penalty) + dab - dac - _d(xy, e, b, cell, penalty)
                    if gain > eps:
                        _reverse(order, pos, j + 1, i)
                        done = True
                        break
            if done:
                improved = True
                continue
            # ---- 2-opt, new link (b, c)
            for t in range(neigh.shape[1]):
                c = neigh[b, t]
                if c < 0:
                    continue
                dbc = _d(xy, b, c, cell, penalty)
                if dbc >= dab - eps:
                    break
                j = pos[c]
                if j > i + 1:
                    e = order[j - 1]
                    gain = dab + _d(xy, e, c, cell, penalty) - _d(xy, a, e, cell, penalty) - dbc
                    if gain > eps:
                        _reverse(order, pos, i + 1, j - 1)
                        done = True
                        break
                elif 1 <= j < i:
                    e = order[j - 1]
                    gain = _d(xy, e, c, cell, penalty) + dab - _d(xy, e, a, cell, penalty) - dbc
                    if gain > eps:
                        _reverse(order, pos, j, i)
                        done = True
                        break
            if done:
                improved = True
                continue
            # ---- Or-opt: move a stretch that starts or ends at this long link
            for length in range(1, 4):
                for side in range(2):
                    # side 0: stretch order[i+1 .. i+length] (starts at b); side 1: order[i-length+1 .. i] (ends at a)
                    s = i + 1 if side == 0 else i - length + 1
                    if s < 1 or s + length - 1 > n - 1:
                        continue
                    f, l = order[s], order[s + length - 1]
                    prev = order[s - 1]
                    has_next = s + length <= n - 1
                    removed = _d(xy, prev, f, cell, penalty)
                    if has_next:
                        nxt = order[s + length]
                        removed += _d(xy, l, nxt, cell, penalty) - _d(xy, prev, nxt, cell, penalty)
                    best_gain = eps
                    best_p = -1
                    best_flip = False
                    for end in range(2):
                        u = f if end == 0 else l
                        for t in range(neigh.shape[1]):
                            c = neigh[u, t]
                            if c < 0:
                                continue
                            pc = pos[c]
                            if s <= pc <= s + length - 1:
                                continue
                            # insert between c and its successor, or c's predecessor and c
                            for mode in range(2):
                                p = pc if mode == 0 else pc - 1
                                if p < 0 or (s - 1 <= p <= s + length - 1):
                                    continue
                                x = order[p]
                                if p + 1 <= n - 1:
                                    y = order[p + 1]
                                    if s <= p + 1 <= s + length - 1:
                                        continue
                                    base = _d(xy, x, y, cell, penalty)
                                    g0 = removed + base - _d(xy, x, f, cell, penalty) - _d(xy, l, y, cell, penalty)
                                    g1 = removed + base - _d(xy, x, l, cell, penalty) - _d(xy, f, y, cell, penalty)
                                else:
                                    g0 = removed - _d(xy, x, f, cell, penalty)
                                    g1 = removed - _d(xy, x, l, cell, penalty)
                                if g0 > best_gain:
                                    best_gain, best_p, best_flip = g0, p, False
                                if g1 > best_gain:
                                    best_gain, best_p, best_flip = g1, p, True
                    if best_p >= 0:
                        _move(order, pos, s, length, best_p, best_flip)
                        done = True
                        break
                if done:
                    break
            if done:
                improved = True
        if not improved:
            break
    return order


def neighbour_table(ij: np.ndarray) -> np.ndarray:
    """(n, 20) indices of each cell's grid neighbours in OFFSETS order, -1 where the cell is empty."""
    ij = np.asarray(ij, dtype=np.int64)
    n = len(ij)
    lo = ij.min(axis=0) - 2
    span = ij.max(axis=0) + 3 - lo
    if span[0] * span[1] <= 16 * n + 4096:  # a dense index image of the layer's bounding box
        image = np.full((int(span[0]), int(span[1])), -1, dtype=np.int64)
        local = ij - lo
        image[local[:, 0], local[:, 1]] = np.arange(n)
        return np.stack([image[local[:, 0] + di, local[:, 1] + dj] for di, dj in OFFSETS], axis=1)
    k = grid.keys(ij)  # sparse layer: binary search on the sorted keys
    order = np.argsort(k)
    sk = k[order]
    return np.stack([grid.lookup(sk, order, grid.keys(ij + off)) for off in OFFSETS], axis=1)


def polish(xy_mm: np.ndarray, ij: np.ndarray, order: np.ndarray, cell_mm: float,
           travel_penalty_cells=None, max_passes: int = 50, neigh: np.ndarray | None = None) -> np.ndarray:
    """A shorter visiting order with the same first point and the same set of points.
    ``travel_penalty_cells``: one penalty or a sequence of passes (default TRAVEL_PENALTY_CELLS);
    ``neigh``: the layer's neighbour_table(ij), when the caller polishes several orders of one layer."""
    if len(order) < 4:
        return np.asarray(order, dtype=np.int64)
    if travel_penalty_cells is None:
        travel_penalty_cells = TRAVEL_PENALTY_CELLS
    passes = np.atleast_1d(np.asarray(travel_penalty_cells, dtype=float))
    xy = np.ascontiguousarray(xy_mm, dtype=np.float64)
    if neigh is None:
        neigh = neighbour_table(ij)
    out = np.array(order, dtype=np.int64)
    for penalty in passes:
        out = _polish(xy, out, neigh, float(cell_mm), float(penalty * cell_mm), int(max_passes))
    return out
