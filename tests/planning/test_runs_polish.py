"""The default optimizer on random layers: a permutation from the start, never longer than its input."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pneu.planning import grid, polish, runs, walk


def _length(xy, order):
    return float(np.hypot(*np.diff(xy[order], axis=0).T).sum())


@st.composite
def layers(draw):
    w = draw(st.integers(2, 25))
    h = draw(st.integers(2, 25))
    seed = draw(st.integers(0, 2 ** 31 - 1))
    density = draw(st.floats(0.3, 1.0))
    rng = np.random.default_rng(seed)
    mask = rng.random((w, h)) < density
    if not mask.any():
        mask[0, 0] = True
    i, j = np.nonzero(mask)
    ij = np.column_stack([i, j]).astype(np.int64)
    return ij, int(rng.integers(len(ij)))


@settings(max_examples=60, deadline=None)
@given(layers())
def test_plan_layer_visits_every_point_once_from_the_start(layer):
    ij, start = layer
    xy = ij * 2.0
    res = runs.plan_layer(ij, xy, start, 2.0)
    assert res.order[0] == start
    assert sorted(res.order.tolist()) == list(range(len(ij)))
    assert sum(n for _, _, n in res.pieces) == len(ij)
    # the pieces are the maximal print runs: every step inside a piece is one grid step, every step from
    # one piece to the next is not (a jump, travelled without extruding)
    steps = grid.is_step(ij[res.order[:-1]], ij[res.order[1:]])
    last_of_piece = np.cumsum([n for _, _, n in res.pieces])[:-1] - 1
    expected = np.ones(len(ij) - 1, dtype=bool)
    expected[last_of_piece] = False
    assert np.array_equal(steps, expected)


@settings(max_examples=60, deadline=None)
@given(layers(), st.integers(0, 2 ** 31 - 1))
def test_polish_only_shortens_and_keeps_the_start(layer, seed):
    ij, start = layer
    xy = ij * 1.0
    rng = np.random.default_rng(seed)
    rest = rng.permutation(np.delete(np.arange(len(ij)), start))
    order = np.concatenate([[start], rest]).astype(np.int64)
    out = polish.polish(xy, ij, order, 1.0, travel_penalty_cells=0.0)
    assert out[0] == start and sorted(out.tolist()) == list(range(len(ij)))
    assert _length(xy, out) <= _length(xy, order) + 1e-9


def test_walk_follows_a_one_cell_wide_spiral():
    # a square spiral one cell wide: the walk must trace it without a single jump
    cells = set()
    x = y = 0
    d = [(1, 0), (0, -1), (-1, 0), (0, 1)]
    k = 0
    for n in (10, 10, 8, 8, 6, 6, 4, 4):
        for _ in range(n):
            cells.add((x, y))
            x, y = x + d[k][0], y + d[k][1]
        k = (k + 1) % 4
    ij = np.array(sorted(cells))
    start = int(np.flatnonzero((ij == (0, 0)).all(axis=1))[0])
    order = walk.walk(ij, start)
    assert order[0] == start and len(set(order.tolist())) == len(ij)
    assert grid.is_step(ij[order[:-1]], ij[order[1:]]).all()


@settings(max_examples=80, deadline=None)
@given(layers(), st.integers(0, 2 ** 31 - 1), st.sampled_from([None, 0.0, 2.0]))
def test_polish_remembering_failed_exams_gives_the_same_order(layer, seed, penalty):
    """Skipping the exams that found nothing while nothing they read has moved is exact: the same order
    as examining every long link on every pass, from random orders and from the constructions."""
    ij, start = layer
    xy = ij * 1.5 + 0.25
    rng = np.random.default_rng(seed)
    rest = rng.permutation(np.delete(np.arange(len(ij)), start))
    w = walk.Walker(ij)
    for order in (np.concatenate([[start], rest]), runs._plan_axis(ij, xy, start, 0)[0], w.walk(start)):
        if order is None:
            continue
        kw = {} if penalty is None else {"travel_penalty_cells": penalty}
        fast = polish.polish(xy, ij, order, 1.5, remember=True, **kw)
        full = polish.polish(xy, ij, order, 1.5, remember=False, **kw)
        assert np.array_equal(fast, full)


def test_polish_remembering_on_real_layers():
    """The same on the bunny's and a recycling symbol's layers (solid, ragged, thin), where most exams
    are skipped."""
    from pathlib import Path

    from pneu import config
    from pneu.planning import inputs
    shapes = Path("/usr/share/PrusaSlicer/shapes")
    refs = [("sample:complex", None), ("sample:polyhedron", None)]
    if shapes.is_dir():
        refs += [(str(shapes / "bunny.stl"), 2.0), (str(shapes / "PLA_recycling_symbol.stl"), 0.35)]
    cfg = config.default()
    compared = 0
    for ref, cell in refs:
        obj = inputs.load(ref, cfg, cell, cell)
        for k in range(0, len(obj.layers), 3):
            ij = np.asarray(obj.layers[k].ij, np.int64)
            xy = obj.xy_mm(ij, k)
            start = grid.default_start(ij)
            neigh = polish.neighbour_table(ij)
            for order in (runs._plan_axis(ij, xy, start, 1)[0], walk.Walker(ij).walk(start, walk.PRIORITIES[5])):
                if order is None:
                    continue
                fast = polish.polish(xy, ij, order, obj.cell_mm, neigh=neigh)
                assert np.array_equal(fast, polish.polish(xy, ij, order, obj.cell_mm, neigh=neigh, remember=False))
                compared += 1
    assert compared > 20


def test_polish_from_random_orders_is_pinned():
    """Polish from random orders (many 2-opt and Or-opt moves on ragged layers, with and without the
    travel penalty) gives pinned orders: the kept link costs and the skipped repeat positions of an
    Or-opt exam are exact, so any change to what the search finds shows here."""
    import hashlib

    h = hashlib.sha256()
    rng = np.random.default_rng(20261220)
    for _ in range(40):
        w, hgt = rng.integers(3, 30, size=2)
        mask = rng.random((w, hgt)) < rng.uniform(0.3, 1.0)
        mask[0, 0] = True
        i, j = np.nonzero(mask)
        ij = np.column_stack([i, j]).astype(np.int64)
        xy = ij * 0.7 + 0.05
        order = np.concatenate([[0], 1 + rng.permutation(len(ij) - 1)]).astype(np.int64)
        for penalty in (None, 0.0, 2.0):
            kw = {} if penalty is None else {"travel_penalty_cells": penalty}
            out = polish.polish(xy, ij, order, 0.7, **kw)
            assert out[0] == 0 and _length(xy, out) <= _length(xy, order) + 1e-9
            h.update(out.tobytes())
    assert h.hexdigest() == "9d30cc4b37166d64e2070b72cd33aaf629e73cdc73d0cf936985c70368645d58"
