"""A points file: CSV with header ``x,y,z`` in mm, one point per row; the rows of one layer share z and
lie on a square grid of pitch ``cell`` (thesis 3.1). The pitch is shared by all layers; each layer has
its own grid origin (its smallest x and y), so layers may be staggered by any fraction of a cell, an
ordinary way to improve bonding between layers.

The pitch is inferred when not given: the smallest non-zero spacing between the distinct x or y values
of any layer. Errors name the file and the line (the header is line 1).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pneu.errors import InputError
from pneu.planning.grid import GridLayer, GridObject

GRID_TOL = 1e-6  # of a cell: how far off the grid a coordinate may be
MAX_INDEX = 2 ** 30  # grid indices are packed two to an int64 (pneu.planning.grid.keys)


def read_points(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3) mm, their line numbers)."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: a directory, not a CSV file")
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not data.strip():
        raise InputError(f"{p}: empty file: expected the header 'x,y,z' and one point per line")
    try:
        lines = data.decode("utf-8-sig").splitlines()  # a spreadsheet's byte-order mark is harmless
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{p} line {line}: not a text CSV file (byte {exc.start}, 0x{data[exc.start]:02x}, is "
                         f"not UTF-8)") from None
    if not lines or [h.strip().lower() for h in lines[0].split(",")] != ["x", "y", "z"]:
        raise InputError(f"{p} line 1: expected the header 'x,y,z'")
    rows, line_no = [], []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != 3:
            raise InputError(f"{p} line {n}: expected 3 values x,y,z, got {len(parts)}")
        try:
            vals = [float(s) for s in parts]
        except ValueError:
            raise InputError(f"{p} line {n}: not a number in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{p} line {n}: coordinates must be finite, got {line.strip()!r}")
        rows.append(vals)
        line_no.append(n)
    if not rows:
        raise InputError(f"{p}: no points")
    pts = np.asarray(rows, float)
    return pts, np.asarray(line_no)


def infer_cell(pts: np.ndarray) -> float | None:
    best = math.inf
    for z in np.unique(pts[:, 2]):
        layer = pts[pts[:, 2] == z]
        for c in (0, 1):
            with np.errstate(over="ignore", invalid="ignore"):
                d = np.diff(np.unique(layer[:, c]))
            d = d[d > 1e-9]
            if len(d):
                best = min(best, float(d.min()))
    return None if best == math.inf else best


def load(path: str | Path, cell_mm: float | None = None, name: str | None = None) -> GridObject:
    pts, line_no = read_points(path)
    if cell_mm is None:
        cell_mm = infer_cell(pts)
        if cell_mm is None:
            raise InputError(f"{path}: cannot infer the grid pitch from single points; pass --cell")
    if not cell_mm > 0:
        raise InputError(f"--cell must be positive, got {cell_mm:g}")
    layers = []
    for z in np.unique(pts[:, 2]):
        sel = np.flatnonzero(pts[:, 2] == z)
        origin = pts[sel, :2].min(axis=0)
        with np.errstate(over="ignore", invalid="ignore"):
            f = (pts[sel, :2] - origin) / cell_mm
        far = ~(np.abs(f) <= MAX_INDEX).all(axis=1)
        if far.any():
            k = sel[int(np.argmax(far))]
            raise InputError(f"{path} line {line_no[k]}: point ({pts[k, 0]:g}, {pts[k, 1]:g}, {pts[k, 2]:g}) is "
                             f"more than 2^30 cells of {cell_mm:g} mm from its layer's other points")
        lij = np.round(f).astype(np.int64)
        off = np.abs(f - lij).max(axis=1) > GRID_TOL * max(1.0, float(np.abs(f).max()) * 1e-3)
        if off.any():
            k = sel[int(np.argmax(off))]
            raise InputError(f"{path} line {line_no[k]}: point ({pts[k, 0]:g}, {pts[k, 1]:g}, {pts[k, 2]:g}) is off "
                             f"the {cell_mm:g} mm grid of layer z {z:g} through ({origin[0]:g}, {origin[1]:g})")
        _, first, counts = np.unique(lij, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            dup = np.sort(sel[np.flatnonzero(~np.isin(np.arange(len(sel)), first))])[0]
            raise InputError(f"{path} line {line_no[dup]}: duplicate point ({pts[dup, 0]:g}, {pts[dup, 1]:g}, "
                             f"{pts[dup, 2]:g})")
        layers.append(GridLayer(float(z), lij, (float(origin[0]), float(origin[1]))))
    return GridObject(name or Path(path).stem, float(cell_mm), layers[0].origin_mm, layers)
