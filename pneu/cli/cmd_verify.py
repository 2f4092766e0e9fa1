"""`pneuctl verify-kinematics`: thesis 6.1 reproduced (IK -> FK on a trajectory, max error per axis)."""

from __future__ import annotations

import numpy as np

from pneu.cli.common import load_config
from pneu.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("verify-kinematics", help="IK -> FK round trip on trajectories (thesis 6.1)")
    p.add_argument("jobs", nargs="*", default=["sample:circle", "sample:sphere"],
                   help="job files, planner inputs (STL, CSV, G-code) or sample:NAME "
                        "(default: sample:circle sample:sphere)")
    p.set_defaults(func=run)


def verify(points_mm: np.ndarray, kin) -> np.ndarray:
    """Max |p - FK(IK(p))| per axis (mm)."""
    d = kin.inverse(points_mm)
    back = kin.forward(d)
    return np.abs(back - points_mm).max(axis=0)


def run(args) -> int:
    from pneu.kinematics import DeltaKinematics
    from pneu.planning.inputs import load_job
    cfg = load_config(args)
    kin = DeltaKinematics.from_config(cfg)
    worst = 0.0
    for ref in args.jobs:
        job = load_job(ref, cfg, kin)
        pts = job.all_points()
        if len(pts) == 0:
            raise UserError(f"{ref}: job has no points")
        err = verify(pts, kin)
        d = kin.inverse(pts)
        y = kin.piston_from_d(d)
        worst = max(worst, float(err.max()))
        print(f"{ref:>20}: {len(pts):7d} points  max |error| x {err[0]:.3e}  y {err[1]:.3e}  z {err[2]:.3e} mm"
              f"  pistons A {y[:, 0].min():6.1f}..{y[:, 0].max():6.1f}  B {y[:, 1].min():6.1f}..{y[:, 1].max():6.1f}"
              f"  C {y[:, 2].min():6.1f}..{y[:, 2].max():6.1f} mm")
    print(f"worst round-trip error {worst:.3e} mm (thesis 6.1: 2e-5 mm; required <= 1e-9 mm)")
    return 0 if worst <= 1e-9 else 1
