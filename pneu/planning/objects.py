"""The solid sample objects of thesis 6.1.3-6.1.5 as layers of grid points.

The thesis shows these objects only as figures (Figs. 6.12-6.16, 6.24-6.28, 6.36), so they are
stand-ins built to match what its text states:

- cuboid (6.1.3): 75 points, 3 layers at z = -300/-270/-240 mm: a 5 x 5 grid of 30 mm cells per
  layer (the cells are cubes, the layer pitch being 30 mm). Started at the top row's middle cell, v(3,5)
  in the thesis' 1-based (column, row) notation, modified-DFS + modified-GA give 2/1/2 sub-paths per
  layer as Figs. 6.14-6.16 for every GA seed tried (tests/planning/test_plan.py). The start cell was
  chosen for that, as the figures do not show it: on a full 5 x 5 grid the top-left start gives a single
  sub-path (like the thesis' 2nd layer), and some other starts give 2/1/2 only for some seeds.
- polyhedron (6.1.4): 160 points, 3 layers: an octagonal frustum of 10 mm cells, rectangles with their
  corners cut (8 x 11 cut 3 = 64 points, 7 x 10 cut 2 = 58, 7 x 6 cut 1 = 38). Its sub-paths are 4/4/3
  like Figs. 6.26-6.28, and the 2nd layer's start point does not exist and needs the pre-path, as there.
  The dimensions were found by searching small frusta for exactly those properties.
- complex (6.1.5): a solid with a base plate pierced by a hole, four corner posts (unconnected groups on
  their layers, Fig. 3.11), a tapering tower with a slot through it and a conical cap; 0.8 mm cells and
  layers, the finest spacing of the five samples (the line samples step 1 mm).
"""

from __future__ import annotations

import numpy as np

from pneu.planning.grid import GridLayer, GridObject

CUBOID_START_IJ = (2, 4)  # v(3,5): 0-based column 2 of the top row 4


def _centred(ij: np.ndarray, nx: int, ny: int) -> np.ndarray:
    return ij - np.array([nx // 2, ny // 2])


def _rect(nx: int, ny: int, cut: int = 0) -> np.ndarray:
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    i, j = i.ravel(), j.ravel()
    keep = np.ones(len(i), dtype=bool)
    for ci, cj in ((0, 0), (nx - 1, 0), (0, ny - 1), (nx - 1, ny - 1)):
        keep &= (np.abs(i - ci) + np.abs(j - cj)) >= cut  # a triangle of cut(cut+1)/2 cells off each corner
    return _centred(np.column_stack([i[keep], j[keep]]), nx, ny)


def cuboid(bed_z_mm: float = -300.0, centre_xy=(0.0, 0.0)) -> GridObject:
    cell = 30.0
    ij = _rect(5, 5) + 2  # 0..4, so that CUBOID_START_IJ is in thesis-like indices
    origin = (centre_xy[0] - 2 * cell, centre_xy[1] - 2 * cell)
    return GridObject("cuboid", cell, origin, [GridLayer(bed_z_mm + 30.0 * k, ij.copy()) for k in range(3)])


def polyhedron(bed_z_mm: float = -300.0, centre_xy=(0.0, 0.0)) -> GridObject:
    shapes = [(8, 11, 3), (7, 10, 2), (7, 6, 1)]
    layers = [GridLayer(bed_z_mm + 30.0 * k, _rect(*s)) for k, s in enumerate(shapes)]
    return GridObject("polyhedron", 10.0, tuple(map(float, centre_xy)), layers)


def complex_solid(bed_z_mm: float = -300.0, centre_xy=(0.0, 0.0), cell_mm: float = 0.8) -> GridObject:
    half = int(np.ceil(22.0 / cell_mm))
    i, j = np.meshgrid(np.arange(-half, half + 1), np.arange(-half, half + 1))
    i, j = i.ravel(), j.ravel()
    x, y = i * cell_mm, j * cell_mm
    layers = []
    n_layers = int(round(24.0 / cell_mm))
    for k in range(n_layers):
        z = (k + 0.5) * cell_mm  # test the layer at mid-height, as the STL slicer does
        r2 = x ** 2 + y ** 2
        if z < 6.0:  # base plate with a round hole
            m = (np.abs(x) <= 20.0) & (np.abs(y) <= 15.0) & ((x + 12.0) ** 2 + y ** 2 > 4.0 ** 2)
        else:
            m = np.zeros(len(x), dtype=bool)
            if z < 18.0:  # tapering tower with a slot through it along x
                m |= (r2 <= (10.0 - 0.25 * (z - 6.0)) ** 2) & ~((10.0 <= z) & (z < 14.0) & (np.abs(y) < 2.5))
            else:  # conical cap
                m |= r2 <= (7.0 * (24.0 - z) / 6.0) ** 2
            if z < 14.0:  # four corner posts, separate groups on their layers
                for sx in (-1, 1):
                    for sy in (-1, 1):
                        m |= (x - sx * 16.5) ** 2 + (y - sy * 11.5) ** 2 <= 2.5 ** 2
        if m.any():
            layers.append(GridLayer(bed_z_mm + k * cell_mm, np.column_stack([i[m], j[m]])))
    return GridObject("complex", cell_mm, tuple(map(float, centre_xy)), layers)
