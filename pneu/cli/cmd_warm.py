"""`pneuctl warm [--group G]`: compile every numba kernel for this CPU now, so no user command waits for it.

Each group is warmed by running its real workload once, so every kernel is compiled for exactly the argument
types the commands pass (pneu.kernelcache): the planner plans sample:polyhedron with both optimizers; the
loop runs sample:circle through the daemon's own loop on the simulated rig with both control schemes. Then
the group's stamp is written. `make demo`, `make test` and the rig installation run it.
"""

from __future__ import annotations

import sys
import time

from pneu import kernelcache
from pneu.cli.common import load_config

KERNELS = ()  # this command announces for itself


def planner_kernels(ref: str) -> tuple[str, ...]:
    """A job file is read as it is; anything else (sample, STL, CSV, G-code) may be planned first."""
    return () if ref.lower().endswith(".json") and not ref.startswith("sample:") else ("planner",)


def register(sub) -> None:
    p = sub.add_parser("warm", help="compile the numerical kernels for this CPU now (first run only)")
    p.add_argument("--group", action="append", choices=tuple(kernelcache.GROUPS),
                   help="only this kernel group (repeatable; default all)")
    p.add_argument("--force", action="store_true", help="run the workloads even when the stamps are current")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def _warm_planner(cfg, kin) -> None:
    from pneu.planning.inputs import plan_input
    for optimizer in ("best", "thesis"):
        plan_input("sample:polyhedron", cfg, kin, optimizer=optimizer)


def _warm_loop(cfg, kin) -> None:
    from pneu.rt.headless import run_virtual
    from pneu.planning import samples
    from pneu.sim.backend import SimHal

    job = samples.load("circle", cfg)
    for scheme in ("best", "thesis"):
        hal = SimHal(cfg, profile="nominal", seed=0, clock="virtual", start="home")
        try:
            run_virtual(job, hal, cfg, kin, scheme=scheme)
        finally:
            hal.close()
    # the job file's fast parser (pneu.jobparse), as the preparation process meets a big job
    from pneu.job import warm_fast_path
    warm_fast_path()
    # the write kernel holds both plant families (compiled above); open() on the second (profiles stiction*)
    # runs its start-up path once
    hal = SimHal(cfg, profile="stiction", seed=0, clock="virtual", start="home")
    hal.open()
    hal.close()


WORKLOADS = {"planner": _warm_planner, "loop": _warm_loop}


_STDERR = object()  # the stream sys.stderr is when warm() runs (a default of sys.stderr is bound at import)


def warm(groups, cfg, kin=None, out=_STDERR, force: bool = False) -> dict[str, float]:
    """Run each group's workload (all of them with ``force``, else the cold ones); returns seconds per group.
    Progress lines go to ``out`` (sys.stderr as it is at the call; None: silent)."""
    from pneu.kinematics import DeltaKinematics

    if out is _STDERR:
        out = sys.stderr

    kin = kin or DeltaKinematics.from_config(cfg)
    took = {}
    for g in groups:
        stale = not kernelcache.is_warm(g)
        if not force and not stale:
            continue
        if stale:
            kernelcache.purge(g)  # numba would load a kernel whose imported constants changed
        t0 = time.perf_counter()
        WORKLOADS[g](cfg, kin)
        kernelcache.mark_warm(g)
        took[g] = time.perf_counter() - t0
        if out is not None:
            print(f"pneuctl: {g} kernels ready ({took[g]:.1f} s)", file=out, flush=True)
    return took


def ensure(groups, cfg, prog: str = "pneuctl") -> None:
    """Before a command that needs ``groups``: say so on one line and compile them when a stamp is cold."""
    line = kernelcache.announcement(groups, prog)
    if line is None:
        return
    print(line, file=sys.stderr, flush=True)
    warm(kernelcache.cold(groups), cfg)


def run(args) -> int:
    cfg = load_config(args)
    groups = args.group or list(kernelcache.GROUPS)
    if not args.force:
        line = kernelcache.announcement(groups, "pneuctl")
        if line is None:
            if not args.quiet:
                print("pneuctl: kernels already compiled for this CPU")
            return 0
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)
    warm(groups, cfg, out=None if args.quiet else sys.stderr, force=args.force)
    return 0
