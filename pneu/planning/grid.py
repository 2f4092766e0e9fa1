"""Layers of grid points: the planner's model of an object (thesis 3.1).

An object is sliced into equal layers and each layer meshed into equal square cells; one point stands
for each filled cell, at the cell's x-y centre and the layer's bottom z (Fig. 3.4). Points are kept as
integer grid indices ``(i, j)``: column ``i`` along +x ("Right"), row ``j`` along +y ("Front"), so that
4-adjacency (Fig. 3.9) is exact integer arithmetic. ``point_mm = origin_mm + (i, j) * cell_mm``.

All layers share the pitch; a layer may have its own origin (``GridLayer.origin_mm``), as in a points
CSV whose layers are staggered by a fraction of a cell for better bonding between layers. Grid indices
are then meaningful within a layer only; between layers the planner works in mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class GridLayer:
    z_mm: float
    ij: np.ndarray  # (n, 2) int64 grid indices, unique
    origin_mm: tuple[float, float] | None = None  # x-y of this layer's index (0, 0); None: the object's

    def __len__(self) -> int:
        return len(self.ij)


@dataclass
class GridObject:
    """An object as layers of points on square grids of one pitch (by default also one origin)."""

    name: str
    cell_mm: float
    origin_mm: tuple[float, float]  # x-y of grid index (0, 0) of every layer without its own origin
    layers: list[GridLayer] = field(default_factory=list)

    @property
    def point_count(self) -> int:
        return sum(len(layer) for layer in self.layers)

    def layer_origin_mm(self, k: int) -> np.ndarray:
        own = self.layers[k].origin_mm
        return np.asarray(self.origin_mm if own is None else own, float)

    def xy_mm(self, ij: np.ndarray, k: int | None = None) -> np.ndarray:
        """x-y of grid indices of layer ``k`` (None: on the object's grid)."""
        origin = np.asarray(self.origin_mm, float) if k is None else self.layer_origin_mm(k)
        return origin + np.asarray(ij, float) * self.cell_mm

    def layer_points_mm(self, k: int) -> np.ndarray:
        layer = self.layers[k]
        xy = self.xy_mm(layer.ij, k)
        return np.column_stack([xy, np.full(len(xy), layer.z_mm)])

    def all_points_mm(self) -> np.ndarray:
        if not self.layers:
            return np.zeros((0, 3))
        return np.concatenate([self.layer_points_mm(k) for k in range(len(self.layers))])


def keys(ij: np.ndarray) -> np.ndarray:
    """One int64 per grid index, order-preserving in (i, j); indices are assumed within +-2**30."""
    ij = np.asarray(ij, dtype=np.int64)
    return (ij[:, 0] << 32) + ij[:, 1]


def lookup(sorted_keys: np.ndarray, order: np.ndarray, query_keys: np.ndarray) -> np.ndarray:
    """Index of each query key in the layer, or -1 where the cell is empty (vectorised hash-free lookup)."""
    pos = np.searchsorted(sorted_keys, query_keys)
    pos_c = np.minimum(pos, len(sorted_keys) - 1)
    hit = (pos < len(sorted_keys)) & (sorted_keys[pos_c] == query_keys)
    return np.where(hit, order[pos_c], -1)


def default_start(ij: np.ndarray) -> int:
    """The thesis' examples start at the top-left point (Figs. 3.10, 3.11, 3.13: v(1,4), v(1,8)):
    the leftmost point (smallest i) of the row with the largest j."""
    ij = np.asarray(ij)
    return int(np.lexsort((ij[:, 0], -ij[:, 1]))[0])


def nearest(ij: np.ndarray, candidates: np.ndarray, target_ij) -> int:
    """The candidate nearest (Euclidean) to ``target_ij``; ties go to the top-left one, as default_start."""
    c = np.asarray(candidates)
    d2 = ((ij[c] - np.asarray(target_ij, float)) ** 2).sum(axis=1)
    tied = np.flatnonzero(d2 == d2.min())  # the order of a sort by (d2, -j, i), without sorting all
    pick = tied[np.lexsort((ij[c[tied], 0], -ij[c[tied], 1]))[0]]
    return int(c[pick])


def is_step(ij_a: np.ndarray, ij_b: np.ndarray) -> np.ndarray:
    """True where a -> b is a step between 4-adjacent cells (Fig. 3.9: no diagonals)."""
    d = np.abs(np.asarray(ij_b) - np.asarray(ij_a))
    return d.sum(axis=-1) == 1
