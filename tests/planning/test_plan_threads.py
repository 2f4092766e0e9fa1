"""The planner's worker threads (pneu.planning.workers) change nothing but the time: the walks computed
ahead in threads give the order the single-threaded loop gives, errors surface as in the plain loop, and
a process limited to one core starts no thread at all."""

from __future__ import annotations

import hashlib
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneu import config
from pneu import job as jobmod
from pneu.planning import grid, inputs, planner, runs, workers
from pneu.planning.workers import Workers

SHAPES = Path("/usr/share/PrusaSlicer/shapes")


@st.composite
def ragged_layers(draw):
    """Thin, holey layers: the kind where the walks run (a solid layer stops before them)."""
    w = draw(st.integers(4, 40))
    h = draw(st.integers(4, 40))
    seed = draw(st.integers(0, 2 ** 31 - 1))
    rng = np.random.default_rng(seed)
    mask = rng.random((w, h)) < draw(st.floats(0.35, 0.8))
    mask[0, 0] = True
    i, j = np.nonzero(mask)
    ij = np.column_stack([i, j]).astype(np.int64)
    return ij, int(rng.integers(len(ij)))


@settings(max_examples=60, deadline=None)
@given(ragged_layers(), st.integers(2, 4))
def test_plan_layer_with_workers_is_the_single_threaded_order(layer, n):
    ij, start = layer
    xy = ij * 0.8 + 0.1
    alone = runs.plan_layer(ij, xy, start, 0.8)
    with Workers(n) as pool:
        ahead = runs.plan_layer(ij, xy, start, 0.8, pool)
    assert np.array_equal(ahead.order, alone.order)
    assert ahead.axis == alone.axis and ahead.pieces == alone.pieces
    assert ahead.link_length_mm == alone.link_length_mm


def _layers_with_walks():
    """Real layers on which plan_layer tries walks, several of which end on a walk."""
    cfg = config.default()
    refs = [("sample:complex", None)]
    if SHAPES.is_dir():
        refs += [(str(SHAPES / "bunny.stl"), 2.0), (str(SHAPES / "PLA_recycling_symbol.stl"), 0.5)]
    for ref, cell in refs:
        obj = inputs.load(ref, cfg, cell, cell)
        for k, layer in enumerate(obj.layers):
            ij = np.asarray(layer.ij, np.int64)
            yield ij, obj.xy_mm(ij, k), grid.default_start(ij), obj.cell_mm


def test_plan_layer_with_workers_on_real_layers():
    walked = 0
    with Workers(2) as pool:
        for ij, xy, start, cell in _layers_with_walks():
            alone = runs.plan_layer(ij, xy, start, cell)
            ahead = runs.plan_layer(ij, xy, start, cell, pool)
            assert np.array_equal(ahead.order, alone.order) and ahead.axis == alone.axis
            walked += alone.axis.startswith("walk")
    assert walked >= 3  # the look-ahead was exercised where it decides the result


# objects planned with and without the walk threads: the job texts must be the same bytes. Their content is
# not pinned to digests recorded here: slicing and the samples' geometry go through numpy's and BLAS's
# CPU-dispatched kernels (FMA, AVX-512), so the last bits of a coordinate may differ on another CPU; that the
# planner's output did not change against a baseline is bench/bench_planner.py --e2e's same_bytes, which
# plans both in the same run on one machine
OBJECTS = [("sample:complex", None), ("sample:polyhedron", None), ("bunny.stl", 2.0),
           ("PLA_recycling_symbol.stl", 0.5)]


@pytest.mark.parametrize("ref,cell", OBJECTS)
def test_planned_job_is_the_same_with_and_without_threads(ref, cell):
    if ref.endswith(".stl"):
        if not SHAPES.is_dir():
            pytest.skip("PrusaSlicer's shapes are not installed")
        path = str(SHAPES / ref)
    else:
        path = ref
    obj = inputs.load(path, config.default(), cell, cell)
    alone = jobmod.dumps(planner.plan(obj, threads=1))
    ahead = jobmod.dumps(planner.plan(obj, threads=2))
    assert hashlib.sha256(ahead.encode()).digest() == hashlib.sha256(alone.encode()).digest()
    assert len(alone) > 1_000 and alone.count("[") > 100  # a real job, not an empty one


def test_ordered_yields_in_order_and_raises_at_the_failing_item():
    def slow_square(x):
        if x == 5:
            raise ValueError("item 5 is bad")
        return x * x

    with Workers(3) as pool:
        got = []
        with pytest.raises(ValueError, match="item 5 is bad"):
            for r in pool.ordered(slow_square, range(10)):
                got.append(r)
        assert got == [0, 1, 4, 9, 16]
        # the pool is still usable after a consumer's error
        assert list(pool.ordered(slow_square, [1, 2, 3])) == [1, 4, 9]


def test_a_consumer_that_stops_early_leaves_the_rest_unstarted():
    started = []
    lock = threading.Lock()

    def task(x):
        with lock:
            started.append(x)
        return x

    with Workers(2) as pool:
        gen = pool.ordered(task, range(100))
        assert next(gen) == 0
        gen.close()
    assert len(started) <= 3  # the one consumed and at most n computed ahead


def test_one_usable_core_means_no_threads(monkeypatch):
    monkeypatch.setattr(workers.os, "sched_getaffinity", lambda pid: {0})
    before = threading.active_count()
    pool = Workers()
    assert pool.n == 1
    seen = []
    assert list(pool.ordered(lambda x: seen.append(threading.get_ident()) or x, range(4))) == [0, 1, 2, 3]
    assert set(seen) == {threading.get_ident()} and threading.active_count() == before
    pool.close()
    monkeypatch.setattr(workers.os, "sched_getaffinity", lambda pid: set(range(16)))
    with Workers() as many:
        assert many.n == workers.MAX_WORKERS


def test_plan_error_in_a_worker_is_raised_once_and_the_pool_stops(monkeypatch):
    """A failure inside a walk (here injected into the polish the workers call) reaches the caller as
    the same exception, and plan() returns with no worker thread left behind."""
    from pneu.planning import polish

    real = polish.polish
    calls = []

    def failing(xy, ij, order, cell, **kw):
        calls.append(1)
        if len(calls) > 1:  # the first polish is the run order's, in the caller's thread; then walks
            raise RuntimeError("polish failed")
        return real(xy, ij, order, cell, **kw)

    monkeypatch.setattr(polish, "polish", failing)
    i, j = np.nonzero(np.random.default_rng(3).random((30, 30)) < 0.5)
    obj = grid.GridObject("ragged", 1.0, (0.0, 0.0), [grid.GridLayer(0.2, np.column_stack([i, j]))])
    before = threading.active_count()
    with pytest.raises(RuntimeError, match="polish failed"):
        planner.plan(obj, threads=2)
    assert threading.active_count() == before


def test_refused_input_is_one_error_and_no_thread_left(tmp_path):
    from pneu.errors import InputError
    from pneu.kinematics import DeltaKinematics

    cfg = config.default()
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nendloop\nendfacet\nendsolid x\n")
    before = threading.active_count()
    for ref in (str(tmp_path / "missing.stl"), str(bad)):
        with pytest.raises(InputError) as err:
            inputs.plan_input(ref, cfg, DeltaKinematics.from_config(cfg))
        assert str(tmp_path) in str(err.value) and "\n" not in str(err.value)
        assert threading.active_count() == before

