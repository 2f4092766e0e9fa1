"""modified-DFS (thesis 3.2.1): traverse every point of a layer and cut the traversal into sub-paths.

Steps A-I of 3.2.1 on the 4-neighbour grid (Fig. 3.9, no diagonals):

- from the current point take the first unvisited neighbour in the priority order (Fig. 3.8; the
  worked example of Fig. 3.10 implies Right(+x), Back(-y), Left(-x), Front(+y): at v(2,2) it takes v(2,1)
  before v(1,2)) and append it to the current sub-path (steps B-D, G);
- at a dead end go back along the traversal (step E); the first backtracked point with an unvisited
  neighbour opens a new sub-path whose start point is that neighbour (step F, Fig. 3.10(d));
- a run ends when backtracking reaches its start point with nothing left around it (steps H-I).

A counter of marked points guards against unconnected groups (Figs. 3.11-3.13): while it is below the
layer's point count, a new run starts at the unvisited point nearest to the start point of the run that
just ended (for the second run that is the first start point, as in Fig. 3.12: "because modified-DFS ends
when backing to the start"); ties go to the top-left point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneu.planning import grid

DIRECTIONS = {"right": (1, 0), "back": (0, -1), "left": (-1, 0), "front": (0, 1)}
THESIS_ORDER = ("right", "back", "left", "front")


@dataclass
class DfsResult:
    subpaths: list[np.ndarray]  # point indices into the layer, in traversal order
    run_of_subpath: list[int]   # which modified-DFS run (1, 2, ...) produced each sub-path
    counter: int                # points marked; equals the layer's point count when done


def modified_dfs(ij: np.ndarray, start: int, order=THESIS_ORDER) -> DfsResult:
    ij = np.asarray(ij, dtype=np.int64)
    n = len(ij)
    if n == 0:
        return DfsResult([], [], 0)
    if sorted(order) != sorted(DIRECTIONS):
        raise ValueError(f"order must be a permutation of {sorted(DIRECTIONS)}, got {order!r}")
    # neighbour table: nb[k, d] = index of the neighbour of point k in priority direction d, or -1
    skeys = grid.keys(ij)
    order_idx = np.argsort(skeys)
    sorted_keys = skeys[order_idx]
    nb = np.empty((n, 4), dtype=np.int64)
    for d, name in enumerate(order):
        nb[:, d] = grid.lookup(sorted_keys, order_idx, grid.keys(ij + np.asarray(DIRECTIONS[name])))
    nb_list = nb.tolist()

    visited = bytearray(n)
    counter = 0
    subpaths: list[list[int]] = []
    runs: list[int] = []
    run = 0
    s = int(start)
    while True:
        run += 1
        visited[s] = 1
        counter += 1
        current = [s]
        subpaths.append(current)
        runs.append(run)
        stack = [s]
        advancing = True
        while stack:
            nxt = -1
            for q in nb_list[stack[-1]]:
                if q >= 0 and not visited[q]:
                    nxt = q
                    break
            if nxt < 0:
                stack.pop()  # step E: go back to the former selected point
                advancing = False
                continue
            visited[nxt] = 1
            counter += 1
            if advancing:
                current.append(nxt)  # steps C, G
            else:
                current = [nxt]      # step F: a backtracked point opens a new sub-path
                subpaths.append(current)
                runs.append(run)
                advancing = True
            stack.append(nxt)
        if counter == n:  # the counter matches: every point is in a sub-path
            break
        left = np.flatnonzero(np.frombuffer(bytes(visited), dtype=np.uint8) == 0)
        s = grid.nearest(ij, left, ij[s])
    return DfsResult([np.asarray(p, dtype=np.int64) for p in subpaths], runs, counter)
