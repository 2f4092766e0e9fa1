"""`pneuctl plan INPUT -o job.json`: an STL, a points CSV, G-code or a sample -> a validated job (issue 3)."""

from __future__ import annotations

import contextlib
import gc
import sys
import time

from pneu.cli.cmd_warm import planner_kernels
from pneu.cli.common import load_config
from pneu.errors import UserError


def KERNELS(args):  # noqa: N802  (pneu.cli.main reads it)
    return planner_kernels(args.input)


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan a print path: STL / CSV points / G-code / sample:NAME -> job.json")
    p.add_argument("input", help="model.stl, points.csv (header x,y,z), model.gcode, or sample:cuboid|polyhedron|"
                                 "complex|circle|sphere")
    p.add_argument("-o", "--output", required=True, help="job file to write")
    p.add_argument("--layer", type=float, default=None, metavar="MM", help="layer height for STL (default: --cell)")
    p.add_argument("--cell", type=float, default=None, metavar="MM",
                   help="grid pitch (STL default 1 mm; CSV default: inferred; CSV layers share the pitch, each "
                        "on its own origin)")
    p.add_argument("--optimizer", choices=("best", "thesis"), default="best",
                   help="best: straight runs + TSP ordering (default); thesis: modified-DFS + modified-GA")
    p.add_argument("--seed", type=int, default=0, help="random seed of the thesis GA (default 0)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pneu.kinematics import DeltaKinematics

    for flag in ("layer", "cell"):
        v = getattr(args, flag)
        if v is not None and not v > 0:
            raise UserError(f"--{flag} must be a positive number of mm, got {v:g}")
    cfg = load_config(args)
    kin = DeltaKinematics.from_config(cfg)
    t0 = time.monotonic()
    # millions of small arrays and lists: the cyclic GC would rescan them all again and again (a 5x
    # slowdown of writing a big job); nothing here makes reference cycles worth collecting
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        with _numba_without_blas():
            return _plan(args, cfg, kin, t0)
    finally:
        if gc_was_enabled:
            gc.enable()


@contextlib.contextmanager
def _numba_without_blas():
    """numba's CPU target, at its first compile or cache load in a process, imports scipy.linalg only to
    learn whether it can compile np.dot and np.linalg against scipy's BLAS: ~0.3 s of CPU and ~15 MB in
    a process that plans, whose kernels (runs, polish, walk) use no linear algebra. A None entry in
    sys.modules makes that one import fail at once (numba then registers no BLAS-backed functions in this
    process); the entry is removed afterwards, and an already imported scipy.linalg is left alone."""
    key = "scipy.linalg.cython_blas"
    if key in sys.modules:
        yield
        return
    sys.modules[key] = None
    try:
        yield
    finally:
        if key in sys.modules and sys.modules[key] is None:
            del sys.modules[key]


def _plan(args, cfg, kin, t0) -> int:
    from pneu import job as jobmod
    from pneu.planning import inputs

    job, n_points = inputs.plan_input(args.input, cfg, kin, args.layer, args.cell, args.optimizer, args.seed,
                                      progress=True)
    st = job.compute_stats()
    try:
        jobmod.save(job, args.output, stats=st)
    except OSError as exc:
        raise UserError(f"{args.output}: cannot write the job: {exc.strerror or exc}") from None
    dt = time.monotonic() - t0
    sub = job.stats.get("subpaths_per_layer")
    print(f"{args.output}: {n_points} points, {st['layers']} layers, {st['print_segments']} print segments "
          f"({st['print_length_mm']:.1f} mm), {st['travel_moves']} travel moves ({st['travel_length_mm']:.1f} mm)"
          + (f", {_pieces_name(job)} per layer {_short(sub)}" if sub else "") + f" in {dt:.2f} s")
    return 0


def _pieces_name(job) -> str:
    """The thesis optimizer counts modified-DFS sub-paths; the default counts its print runs."""
    return "sub-paths" if job.stats.get("optimizer") == "thesis" else "print runs"


def _short(xs, n=12) -> str:
    return "/".join(map(str, xs[:n])) + ("/..." if len(xs) > n else "")

