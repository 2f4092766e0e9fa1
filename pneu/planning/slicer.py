"""STL -> layers of grid points (thesis 3.1, Figs. 3.1-3.4).

The STL file is read and checked by pneu.planning.stl (binary or ASCII), its corners merged into a mesh
(pneu.planning.mesh); it must be watertight, and is placed with its x-y bounding-box centre on the bed
centre and its bottom on the bed height (config ``bed``).
Layer k spans [bed + k h, bed + (k + 1) h); its points sit at the layer's bottom z (Fig. 3.4).

"Filled" is decided by ray parity on the cross-section at the layer's mid-height: the triangles that
cross that plane give the section's edges; for every row of cell centres the edges crossing the row
(half-open in y, so a vertex is counted once) give x intersections, and a cell centre is filled when an
odd number of them lie to its left (even-odd rule). Everything is vectorised over all layers and rows at
once, so the cost is linear in triangles + crossings + filled cells. Overlapping shells (an unrepaired
union) are treated by parity too, so their overlap reads as empty: repair such meshes first.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pneu.errors import InputError
from pneu.planning.grid import GridLayer, GridObject
from pneu.planning.mesh import Mesh


def load_mesh(path: str | Path) -> Mesh:
    """The checked STL file as a mesh (vertices merged, pneu.planning.mesh), watertight."""
    from pneu.planning import stl
    p = Path(path)
    tri = stl.read_triangles(p)  # names a bad file as a bad file; at least one finite triangle
    mesh = Mesh.from_triangles(tri)
    if not mesh.is_watertight:
        raise InputError(f"{p}: the mesh is not watertight ({mesh.open_edge_count()} open or non-manifold edges); "
                         f"repair it first")
    return mesh


def slice_mesh(mesh, layer_mm: float, cell_mm: float, bed_z_mm: float, centre_xy=(0.0, 0.0),
               name: str = "mesh") -> GridObject:
    if not (layer_mm > 0 and cell_mm > 0):
        raise InputError(f"--layer and --cell must be positive, got {layer_mm:g} and {cell_mm:g}")
    v = np.asarray(mesh.vertices, float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    height = hi[2] - lo[2]
    if height <= 0:
        raise InputError(f"{name}: the mesh is flat (zero height)")
    # place: x-y bbox centre on the bed centre, bottom on the bed
    v = v - np.array([(lo[0] + hi[0]) / 2 - centre_xy[0], (lo[1] + hi[1]) / 2 - centre_xy[1], lo[2]])
    tri = v[np.asarray(mesh.faces)]  # (F, 3, 3)
    n_layers = max(1, math.ceil(height / layer_mm - 1e-9))
    tops = np.minimum((np.arange(n_layers) + 1) * layer_mm, height)
    mids = (np.arange(n_layers) * layer_mm + tops) / 2
    # keep planes off vertex heights, where the parity count would be ambiguous
    eps = 1e-7 * max(height, 1.0)
    for _ in range(3):
        vz = np.unique(v[:, 2])
        near = np.abs(vz[np.clip(np.searchsorted(vz, mids), 0, len(vz) - 1)] - mids) < eps
        if not near.any():
            break
        mids = mids + near * 3 * eps
    width = hi[:2] - lo[:2]
    n_cells = np.maximum(1, np.ceil(width / cell_mm - 1e-6)).astype(int)  # 1e-6: float noise in exact fits
    origin = np.asarray(centre_xy, float) - n_cells * cell_mm / 2 + cell_mm / 2  # centre of cell (0, 0)

    seg_layer, p, q = _section_segments(tri, mids)
    ij_layer = _fill(seg_layer, p, q, origin, cell_mm, n_cells)
    layers = []
    if len(ij_layer):  # already sorted by (layer, row, column): the unique keys are in that order
        cuts = np.flatnonzero(np.diff(ij_layer[:, 2])) + 1
        for chunk in np.split(ij_layer, cuts):
            k = int(chunk[0, 2])
            layers.append(GridLayer(bed_z_mm + k * layer_mm, chunk[:, :2].copy()))
    if not layers:
        raise InputError(f"{name}: no cell of {cell_mm:g} mm is filled; use a smaller --cell")
    return GridObject(name, float(cell_mm), (float(origin[0]), float(origin[1])), layers)


def _section_segments(tri: np.ndarray, mids: np.ndarray):
    """Cross-section edges: for every (triangle, plane) pair that crosses, the two x-y end points."""
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    first = np.searchsorted(mids, zmin, side="right")  # planes strictly above zmin ...
    last = np.searchsorted(mids, zmax, side="left")    # ... and strictly below zmax
    count = np.maximum(last - first, 0)
    t_idx = np.repeat(np.arange(len(tri)), count)
    k_idx = np.repeat(first, count) + (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count))
    h = mids[k_idx]
    t = tri[t_idx]
    a, b = t, np.roll(t, -1, axis=1)  # edges v0v1, v1v2, v2v0
    za, zb = a[:, :, 2] - h[:, None], b[:, :, 2] - h[:, None]
    cross = (za < 0) != (zb < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(cross, za / (za - zb), 0.0)
    pts = a[:, :, :2] + s[:, :, None] * (b[:, :, :2] - a[:, :, :2])
    # exactly two edges cross a plane that avoids the vertices; take them in edge order
    two = cross.sum(axis=1) == 2
    pts, cross, k_idx = pts[two], cross[two], k_idx[two]
    e_first = np.argmax(cross, axis=1)
    e_second = 2 - np.argmax(cross[:, ::-1], axis=1)
    rows = np.arange(len(pts))
    return k_idx, pts[rows, e_first], pts[rows, e_second]


def _fill(seg_layer, p, q, origin, cell_mm, n_cells):
    """(i, j, layer) of every cell centre inside the sections, by even-odd parity along rows."""
    if len(p) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    y0, y1 = np.minimum(p[:, 1], q[:, 1]), np.maximum(p[:, 1], q[:, 1])
    # rows j with centre y_j in [y0, y1): half-open so a shared vertex is crossed once
    j_lo = np.ceil((y0 - origin[1]) / cell_mm).astype(np.int64)
    j_hi = np.ceil((y1 - origin[1]) / cell_mm).astype(np.int64)
    j_lo, j_hi = np.maximum(j_lo, 0), np.minimum(j_hi, n_cells[1])
    cnt = np.maximum(j_hi - j_lo, 0)
    s_idx = np.repeat(np.arange(len(p)), cnt)
    j = np.repeat(j_lo, cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt))
    yc = origin[1] + j * cell_mm
    ps, qs = p[s_idx], q[s_idx]
    x = ps[:, 0] + (yc - ps[:, 1]) * (qs[:, 0] - ps[:, 0]) / (qs[:, 1] - ps[:, 1])
    lay = seg_layer[s_idx]
    order = np.lexsort((x, j, lay))
    x, j, lay = x[order], j[order], lay[order]
    group = lay * (n_cells[1] + 1) + j
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    sizes = np.diff(np.r_[starts, len(group)])
    rank = np.arange(len(group)) - np.repeat(starts, sizes)
    # an odd count (a crack the watertight check missed) drops the row's last crossing
    usable = rank < np.repeat(sizes - sizes % 2, sizes)
    x_in = x[usable & (rank % 2 == 0)]
    x_out = x[usable & (rank % 2 == 1)]
    jj = j[usable & (rank % 2 == 0)]
    ll = lay[usable & (rank % 2 == 0)]
    i_lo = np.maximum(np.ceil((x_in - origin[0]) / cell_mm), 0).astype(np.int64)
    i_hi = np.minimum(np.ceil((x_out - origin[0]) / cell_mm), n_cells[0]).astype(np.int64)
    c = np.maximum(i_hi - i_lo, 0)
    i = np.repeat(i_lo, c) + (np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c))
    jj, ll = np.repeat(jj, c), np.repeat(ll, c)
    # abutting spans of overlapping crossings could repeat a cell: keep each once (one int64 key per cell)
    key = (ll * (int(n_cells[1]) + 1) + jj) * (int(n_cells[0]) + 1) + i
    _, first = np.unique(key, return_index=True)
    return np.column_stack([i[first], jj[first], ll[first]])
