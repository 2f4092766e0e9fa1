"""`pneuctl sim JOB --report report.json [--plots DIR] [--profile P] [--seed N] [--scheme S] [--hal module:Class]`.

Runs a job (a file or sample:NAME) through the daemon's own loop (pneu.rt.headless: RtLoop stepped
in-process), in virtual time, on the simulated rig (start at home with a known encoder zero, so no homing)
or on a third-party virtual-clock HAL backend (``--hal module:Class``, docs/hal.md "Third-party plants"),
and writes the tracking report.
"""

from __future__ import annotations

import json
from pathlib import Path

from pneu.cli.cmd_warm import planner_kernels
from pneu.cli.common import load_config
from pneu.errors import UserError
from pneu.fsutil import atomic_write


def KERNELS(args):  # noqa: N802  (pneu.cli.main reads it)
    if args.hal != "sim":  # a bad --hal is one line and exit 2 before any kernel is compiled for it
        from pneu.hal import backend_class
        backend_class(args.hal)
    return planner_kernels(args.job) + ("loop",)


def register(sub) -> None:
    p = sub.add_parser("sim", help="run a job on the simulated rig in virtual time and report the tracking")
    p.add_argument("job", help="job.json, or anything `pneuctl plan` takes (sample:NAME, STL, CSV, G-code)")
    p.add_argument("--report", required=True, help="write the JSON report here")
    p.add_argument("--plots", help="draw thesis-style figures (PNG) into this directory")
    p.add_argument("--profile", default="nominal",
                   choices=("nominal", "mismatched", "hard", "stiction", "stiction-mismatched"),
                   help="simulated rig profile (hard: friction +50 %%, 3 ms line delay; stiction*: the second "
                        "plant family, stick-slip friction and orifice valves); passed to a --hal backend as is")
    p.add_argument("--hal", default="sim", metavar="module:Class",
                   help="HAL backend to run on: sim (the simulated rig) or any virtual-clock backend as "
                        "module:Class, constructed as Class(cfg, profile=P, seed=N, clock='virtual', start='home')")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig's random draws")
    p.add_argument("--scheme", default="best", choices=("best", "thesis"), help="control scheme")
    p.add_argument("--speed", type=float, default=1.0, help="feed scale (still capped by the limits)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pneu.rt.headless import run_virtual
    from pneu.control.report import build_report
    from pneu.kinematics import DeltaKinematics
    from pneu.rt.headless import virtual_hal

    cfg = load_config(args)
    if not args.speed > 0:
        raise UserError(f"--speed must be positive, got {args.speed:g}")
    report_path = Path(args.report)
    if report_path.is_dir():
        raise UserError(f"--report {report_path}: is a directory, expected a file name")
    kin = DeltaKinematics.from_config(cfg)
    from pneu.planning.inputs import load_job
    job = load_job(args.job, cfg, kin)
    hal = virtual_hal(cfg, args.hal, profile=args.profile, seed=args.seed)
    import time
    t0 = time.perf_counter()
    try:  # the job's path is built group by group as the loop plays it, as in pneud (pneu.rt.headless)
        result = run_virtual(job, hal, cfg, kin, scheme=args.scheme, speed_scale=args.speed)
    finally:
        hal.close()
    wall_s = time.perf_counter() - t0
    report = build_report(result, cfg, kin, job_name=args.job, profile=args.profile, seed=args.seed)
    report["wall_s"] = round(wall_s, 3)  # path build + loop + plant, in virtual time
    report["real_time_factor"] = round(report["duration_s"] / wall_s, 2) if wall_s > 0 else None
    if args.plots:
        from pneu.control.plots import draw
        report["plots"] = draw(result, kin, args.plots, title=f"{args.job} ({args.scheme}, {args.profile})")
    try:
        atomic_write(report_path, json.dumps(report, indent=2))
    except OSError as exc:
        raise UserError(f"{report_path}: cannot write the report: {exc.strerror or exc}") from None
    ee = report["end_effector_error"]
    print(f"{args.job}: {report['duration_s']:.2f} s, {report['path_length_mm']:.1f} mm at "
          f"{report['average_path_speed_mm_s']:.1f} mm/s; end-effector error max {ee['max_mm']:.3f} mm, "
          f"RMS {ee['rms_mm']:.3f} mm ({args.scheme}, {args.profile}, seed {args.seed}"
          f", {wall_s:.1f} s wall, {report['real_time_factor']}x real time"
          + (f", {args.hal}" if args.hal != "sim" else "") + ")"
          + (f"; FAULT: {report['faults'][0]['message']}" if report["faults"] else ""))
    return 1 if report["faults"] else 0
