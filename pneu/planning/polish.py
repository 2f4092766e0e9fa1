"""Local search on a layer's visiting order: 2-opt and Or-opt moves on neighbour lists (numba).

The run ordering (runs.py) leaves the typical serpentine defects at ragged borders and around holes: a
long jump back, a row end that would be cheaper visited from the row above. This pass removes them the
way TSP local search does, on the open path with its first point fixed (the layer's start, 3.3):

- 2-opt: drop two links and reconnect by reversing the stretch between them (including reversing the
  whole tail, which an open path allows);
- Or-opt: move a stretch of 1-3 points, either way round, between two other consecutive points or to
  the end of the path.

Candidate moves come from each point's grid neighbours out to a knight's move (20 cells, nearest first,
found by binary search on the sorted cell keys), and a link is only worked on while it is longer than
one cell: a one-cell link is already as short as a link can be. Every move strictly shortens the path,
so it terminates; lengths are Euclidean mm, as in the job statistics.

Most exams of a long link find nothing, and pass after pass the same links are examined again. An exam
reads only a window of the path around its link and the predecessors, successors and relative positions
of the window's grid neighbours; every move stamps the points whose predecessor, successor, direction
or position relative to the rest it changed (a reversed block and its two ends; a moved stretch, its old
neighbours and the link it goes into). A link whose last exam found nothing is skipped while no point
of its window or of those neighbour lists carries a newer stamp: it would find nothing again, so the
moves made, and the result, are those of examining every link (tested on random and real layers);
about 40% less time. The cost of every link of the path is kept in an array that each move brings up
to date over the positions it changed: a pass steps over the one-cell links by reading it, and an exam
reads the costs of the path's own links (the one it works on, the links it would break) from it, the
same values it would compute. An Or-opt exam evaluates each insertion position once (the ends of a
stretch share many neighbours' positions); a repeat could not beat the strict maximum the exam takes.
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


@njit(cache=True, inline="always")
def _touch(order, stamp, lo, hi, ver):
    """Stamp the points at positions lo..hi (clipped to the path) with move number ``ver``."""
    for k in range(max(lo, 0), min(hi, order.shape[0] - 1) + 1):
        stamp[order[k]] = ver


@njit(cache=True, inline="always")
def _link_costs(xy, order, link, lo, hi, cell, penalty):
    """link[k] = the cost of the link order[k] -> order[k+1], for k = lo..hi (clipped to the path). Kept
    current after every move, it spares a pass the square root of each one-cell link it steps over (most
    of a path) and the exams the costs of the path's own links they read; the same values, computed once."""
    for k in range(max(lo, 0), min(hi, order.shape[0] - 2) + 1):
        link[k] = _d(xy, order[k], order[k + 1], cell, penalty)


@njit(cache=True, inline="always")
def _unchanged(order, stamp, neigh, i, since):
    """True when nothing an exam of the link at position i reads has moved since move ``since``: the
    window order[i-3 .. i+4] (the link, the stretches of 1-3 points on either side of it and their outer
    neighbours) and the grid neighbours of the stretch points order[i-2 .. i+3] (candidates c, whose
    position relative to the window, predecessor and successor the moves read). A moved point is
    stamped, so is every point whose predecessor, successor or direction changed (docstring above)."""
    for k in range(i - 3, i + 5):
        if stamp[order[k]] > since:
            return False
    for k in range(i - 2, i + 4):
        u = order[k]
        for t in range(neigh.shape[1]):
            c = neigh[u, t]
            if c >= 0 and stamp[c] > since:
                return False
    return True


@njit(cache=True, nogil=True)
def _polish(xy, order, neigh, cell, penalty, max_passes, remember):
    n = order.shape[0]
    pos = np.empty(n, dtype=np.int64)
    for k in range(n):
        pos[order[k]] = k
    eps = 1e-9 * cell
    stamp = np.zeros(n, dtype=np.int64)        # move number of each point's last change
    failed_at = np.full(n, -1, dtype=np.int64)  # move number when the link from this point last found nothing
    link = np.empty(max(n - 1, 0), dtype=np.float64)  # link[k]: cost of order[k] -> order[k+1]
    # an Or-opt exam's gain at an insertion position depends on that position alone (the stretch being
    # fixed), and the neighbours of a stretch's ends often share one (consecutive on the path, or both
    # ends alike when the stretch is one point): a position seen in this stretch's exam is not
    # evaluated again, which cannot change the strict maximum the exam takes
    seen = np.zeros(n, dtype=np.int64)
    exam = 0
    _link_costs(xy, order, link, 0, n - 2, cell, penalty)
    ver = 0
    for _ in range(max_passes):
        improved = False
        for i in range(n - 1):
            dab = link[i]
            if dab <= cell + eps:
                continue
            a = order[i]
            b = order[i + 1]
            # an exam that found nothing finds nothing again while nothing it reads has changed; near the
            # path's ends the window is clipped, so those links are always examined
            if remember and failed_at[a] >= 0 and 3 <= i <= n - 5 and _unchanged(order, stamp, neigh, i,
                                                                                  failed_at[a]):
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
                        gain = dab + link[j] - dac - _d(xy, b, e, cell, penalty)
                    if gain > eps:
                        _reverse(order, pos, i + 1, j)
                        _link_costs(xy, order, link, i, j, cell, penalty)
                        ver += 1
                        _touch(order, stamp, i, j + 1, ver)
                        done = True
                        break
                elif j < i:
                    e = order[j + 1]
                    gain = link[j] + dab - dac - _d(xy, e, b, cell, penalty)
                    if gain > eps:
                        _reverse(order, pos, j + 1, i)
                        _link_costs(xy, order, link, j, i, cell, penalty)
                        ver += 1
                        _touch(order, stamp, j, i + 1, ver)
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
                    gain = dab + link[j - 1] - _d(xy, a, e, cell, penalty) - dbc
                    if gain > eps:
                        _reverse(order, pos, i + 1, j - 1)
                        _link_costs(xy, order, link, i, j - 1, cell, penalty)
                        ver += 1
                        _touch(order, stamp, i, j, ver)
                        done = True
                        break
                elif 1 <= j < i:
                    e = order[j - 1]
                    gain = link[j - 1] + dab - _d(xy, e, a, cell, penalty) - dbc
                    if gain > eps:
                        _reverse(order, pos, j, i)
                        _link_costs(xy, order, link, j - 1, i, cell, penalty)
                        ver += 1
                        _touch(order, stamp, j - 1, i + 1, ver)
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
                    removed = link[s - 1]
                    if has_next:
                        nxt = order[s + length]
                        removed += link[s + length - 1] - _d(xy, prev, nxt, cell, penalty)
                    best_gain = eps
                    best_p = -1
                    best_flip = False
                    exam += 1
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
                                if p < 0 or (s - 1 <= p <= s + length - 1) or seen[p] == exam:
                                    continue
                                seen[p] = exam
                                x = order[p]
                                if p + 1 <= n - 1:
                                    y = order[p + 1]
                                    if s <= p + 1 <= s + length - 1:
                                        continue
                                    base = link[p]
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
                        # the stretch, its old neighbours and the link it goes into, stamped before they move
                        ver += 1
                        _touch(order, stamp, s - 1, s + length, ver)
                        _touch(order, stamp, best_p, best_p + 1, ver)
                        _move(order, pos, s, length, best_p, best_flip)
                        # the positions that changed: the stretch's old and new places and what shifted between
                        if best_p > s:
                            _link_costs(xy, order, link, s - 1, best_p, cell, penalty)
                        else:
                            _link_costs(xy, order, link, best_p, s + length - 1, cell, penalty)
                        done = True
                        break
                if done:
                    break
            if done:
                improved = True
            else:
                failed_at[a] = ver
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
        w = int(span[1])
        image = np.full(int(span[0]) * w, -1, dtype=np.int64)  # row-major, flat: one gather for all 20
        local = ij - lo
        flat = local[:, 0] * w + local[:, 1]
        image[flat] = np.arange(n)
        return image[flat[:, None] + (OFFSETS[:, 0] * w + OFFSETS[:, 1])[None, :]]
    k = grid.keys(ij)  # sparse layer: binary search on the sorted keys
    order = np.argsort(k)
    sk = k[order]
    return np.stack([grid.lookup(sk, order, grid.keys(ij + off)) for off in OFFSETS], axis=1)


def polish(xy_mm: np.ndarray, ij: np.ndarray, order: np.ndarray, cell_mm: float,
           travel_penalty_cells=None, max_passes: int = 50, neigh: np.ndarray | None = None,
           remember: bool = True) -> np.ndarray:
    """A shorter visiting order with the same first point and the same set of points.
    ``travel_penalty_cells``: one penalty or a sequence of passes (default TRAVEL_PENALTY_CELLS);
    ``neigh``: the layer's neighbour_table(ij), when the caller polishes several orders of one layer;
    ``remember``: skip the exams that cannot find a move (False examines every long link on every pass:
    the same result, tests/planning/test_runs_polish.py compares them)."""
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
        out = _polish(xy, out, neigh, float(cell_mm), float(penalty * cell_mm), int(max_passes), bool(remember))
    return out
