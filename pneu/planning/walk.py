"""A second construction for the default optimizer: a Warnsdorff walk over the layer's cells.

Straight runs (runs.py) suit solid regions; on thin strips, arrows and lettering a row or column cut
crosses the strip in many 1-3 cell pieces and the links dominate. The walk follows the strip instead:
from the current cell step to the unvisited 4-neighbour with the fewest unvisited 4-neighbours of its
own (Warnsdorff's rule: visit the cells that would otherwise be stranded first; ties in the thesis'
direction priority, Right, Back, Left, Front first as Fig. 3.8), and when no neighbour is left jump to the
nearest unvisited cell (ring search on the layer's index image). runs.plan_layer polishes both
constructions and keeps the shorter.
"""

from __future__ import annotations

import itertools

import numpy as np
from numba import njit

# Right(+x), Back(-y), Left(-x), Front(+y): the thesis' priority order (Fig. 3.10) first, then the others
STEPS = np.array([(1, 0), (0, -1), (-1, 0), (0, 1)], dtype=np.int64)
PRIORITIES = [np.ascontiguousarray(STEPS[list(p)]) for p in itertools.permutations(range(4))]


@njit(cache=True, nogil=True)
def _walk(image, local, start, steps):
    n = local.shape[0]
    w, h = image.shape
    visited = np.zeros(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.int64)
    cur = start
    visited[cur] = True
    order[0] = cur
    for t in range(1, n):
        ci, cj = local[cur, 0], local[cur, 1]
        best, best_deg = -1, 99
        for s in range(4):
            q = image[ci + steps[s, 0], cj + steps[s, 1]]
            if q < 0 or visited[q]:
                continue
            deg = 0
            qi, qj = local[q, 0], local[q, 1]
            for u in range(4):
                r = image[qi + steps[u, 0], qj + steps[u, 1]]
                if r >= 0 and not visited[r]:
                    deg += 1
            if deg < best_deg:
                best, best_deg = q, deg
        if best < 0:  # stuck: nearest unvisited cell by growing square rings
            best_d2 = 1 << 62
            radius = 2
            while True:
                for di in range(-radius, radius + 1):
                    for dj in range(-radius, radius + 1):
                        if max(abs(di), abs(dj)) != radius and radius > 2:
                            continue
                        ii, jj = ci + di, cj + dj
                        if ii < 0 or jj < 0 or ii >= w or jj >= h:
                            continue
                        q = image[ii, jj]
                        if q >= 0 and not visited[q]:
                            d2 = di * di + dj * dj
                            if d2 < best_d2:
                                best_d2, best = d2, q
                # a cell in a later ring is at least `radius` away
                if best >= 0 and best_d2 <= radius * radius:
                    break
                if radius > w + h:
                    break
                radius += 1
        visited[best] = True
        order[t] = best
        cur = best
    return order


class Walker:
    """The layer's index image, built once for all the walks tried on it."""

    def __init__(self, ij: np.ndarray):
        ij = np.asarray(ij, dtype=np.int64)
        n = len(ij)
        lo = ij.min(axis=0) - 1
        span = ij.max(axis=0) + 2 - lo
        self.ok = bool(span[0] * span[1] <= 16 * n + 4096)  # too sparse for an image: no walks
        if self.ok:
            self.image = np.full((int(span[0]), int(span[1])), -1, dtype=np.int64)
            self.local = np.ascontiguousarray(ij - lo)
            self.image[self.local[:, 0], self.local[:, 1]] = np.arange(n)

    def walk(self, start: int, priority: np.ndarray = STEPS) -> np.ndarray | None:
        if not self.ok:
            return None
        return _walk(self.image, self.local, int(start), np.ascontiguousarray(priority, dtype=np.int64))


def walk(ij: np.ndarray, start: int, priority: np.ndarray = STEPS) -> np.ndarray | None:
    """Visiting order from ``start``, or None when the layer is too sparse for an index image.
    ``priority``: the four unit steps in tie-break order (one of PRIORITIES)."""
    return Walker(ij).walk(start, priority)
