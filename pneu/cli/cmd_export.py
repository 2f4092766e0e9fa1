"""`pneuctl export JOB -o out.gcode`: a job as G-code in the rig frame (issue 9).

JOB is a job.json, ``sample:NAME``, or a slicer's .gcode (then the output is that file placed in the
rig frame and checked against the rig: what the rig would print). Reading the output back with
``pneuctl plan out.gcode`` gives the same job.
"""

from __future__ import annotations

from pathlib import Path

from pneu.cli.cmd_warm import planner_kernels
from pneu.cli.common import load_config
from pneu.errors import InputError


def KERNELS(args):  # noqa: N802  (pneu.cli.main reads it)
    return planner_kernels(args.job)


def register(sub) -> None:
    p = sub.add_parser("export", help="write a job (job.json, sample:NAME or slicer .gcode) as rig-frame G-code")
    p.add_argument("job", help="job.json, sample:NAME, or a .gcode file")
    p.add_argument("-o", "--output", required=True, help="G-code file to write")
    p.set_defaults(func=run)


def load_any(ref: str, cfg):
    """A job from a job file, a built-in sample or G-code, checked against the rig."""
    from pneu import job as jobmod
    from pneu.kinematics import DeltaKinematics
    if ref.startswith("sample:"):
        from pneu.planning import samples
        job = samples.load(ref[len("sample:"):], cfg)
    elif Path(ref).suffix.lower() in (".gcode", ".gco", ".g", ".nc"):
        from pneu.gcode import reader
        return reader.read(ref, cfg)  # already placed and checked, errors name the G-code line
    else:
        job = jobmod.load(ref, max_points=cfg.limits.max_job_points)
    jobmod.check_against_rig(job, DeltaKinematics.from_config(cfg), cfg.limits)
    return job


def run(args) -> int:
    from pneu.gcode import writer
    cfg = load_config(args)
    job = load_any(args.job, cfg)
    out = Path(args.output)
    if out.is_dir():
        raise InputError(f"{out}: is a directory; give a file name for the G-code")
    writer.export(job, out, print_feed_mm_s=cfg.limits.print_speed_mm_s,
                  travel_feed_mm_s=cfg.limits.travel_speed_mm_s)
    stats = job.compute_stats()
    print(f"{out}: {stats['layers']} layers, {stats['print_segments']} print segments "
          f"({stats['print_length_mm']:.1f} mm), {stats['travel_moves']} travel moves "
          f"({stats['travel_length_mm']:.1f} mm), {job.point_count} points")
    return 0
