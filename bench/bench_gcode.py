#!/usr/bin/env python3
"""Our planner vs real slicers' G-code on the same meshes (issue 9), and the G-code reader's speed.

For each committed mesh (tests/gcode/data, sliced there at 0.3 mm layers, ~0.45 mm extrusion width) the
planner slices the same STL at 0.3 mm layers and 0.45 mm cells (comparable resolution) and plans it with
its default optimizer. Columns: layers, print length, travel length, travel moves (maximal runs of
travel segments, i.e. the moves between two prints, counted the same way for both), points, and the
print time on the simulated rig as the duration of the reference trajectory pneu.control.trajectory
builds for the job (the controller follows that reference; the closed-loop sim adds at most the final
settling). Reader: median wall time of 5 parses per file (machine shared: medians).

    .venv/bin/python bench/bench_gcode.py [--json] [--no-sim]

With the simulator present, the disc is also printed closed-loop on the simulated rig (SimHal + the
project's controller), reporting the platform's tracking error while printing.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "gcode" / "data"

MODELS = [  # (model name, STL, [(slicer label, G-code)])
    ("plate 20x20x2", "plate_20x20x2.stl", [("PrusaSlicer 2.5", "plate_prusa.gcode")]),
    ("L-bracket 30x20x1.5", "lbracket_30x20x1p5.stl",
     [("PrusaSlicer 2.5", "lbracket_prusa.gcode"), ("CuraEngine 4.13", "lbracket_cura.gcode")]),
    ("disc r8x1.5", "disc_r8x1p5.stl", [("Slic3r 1.3", "disc_slic3r.gcode")]),
]
LAYER_MM = 0.3
CELL_MM = 0.45


def travel_runs(job) -> int:
    runs, prev = 0, None
    for layer in job.layers:
        for seg in layer.segments:
            if seg.kind == "travel" and prev != "travel":
                runs += 1
            prev = seg.kind
    return runs


def row(label, job, cfg, kin):
    st = job.compute_stats()
    out = {"source": label, "layers": st["layers"], "print_mm": st["print_length_mm"],
           "travel_mm": st["travel_length_mm"], "travel_moves": travel_runs(job), "points": job.point_count,
           "time_s": None}
    try:
        from pneu.control import trajectory
    except ImportError:
        return out  # harness ready; the time column fills in when the trajectory generator is present
    out["time_s"] = trajectory.build(job, cfg, kin).duration_s
    return out


def planner_job(stl: Path, cfg):
    try:
        from pneu.planning import planner, slicer
    except ImportError:
        return None
    mesh = slicer.load_mesh(stl)
    obj = slicer.slice_mesh(mesh, LAYER_MM, CELL_MM, cfg.bed.z_mm, (cfg.bed.centre_x_mm, cfg.bed.centre_y_mm),
                            stl.stem)
    return planner.plan(obj)


def closed_loop(job, cfg, kin):
    """Print ``job`` on the simulated rig (pneu.sim SimHal, virtual clock, nominal plant) under the
    project's controller, following the trajectory from the home pose: wall time and platform error."""
    import numpy as np
    from pneu.control import trajectory
    from pneu.control.controller import Controller
    from pneu.sim.backend import SimHal

    hal = SimHal(cfg, start="home")
    hal.open()
    hal.configure()
    hal.set_zero(hal.known_zero_counts())
    hal.activate()
    try:
        fb = hal.read()
        ctl = Controller(cfg, kin)
        ctl.reset(fb)
        traj = trajectory.build(job, cfg, kin, start_q_mm=fb.pistons_mm.copy())
        err = np.zeros(traj.n)
        dt = cfg.control.period_s
        t0 = time.perf_counter()
        for k in range(traj.n):
            fb = hal.read()
            u = ctl.step(fb, traj.q_mm[k], traj.qd_mm_s[k], traj.qdd_mm_s2[k], dt)
            hal.write(u, bool(traj.extrude[k]))  # virtual clock: the write runs one control period
            err[k] = np.linalg.norm(hal.platform_mm() - traj.p_mm[k])
        wall = time.perf_counter() - t0
    finally:
        hal.safe()
        hal.deactivate()
        hal.close()
    on = traj.extrude
    return {"sim_s": traj.duration_s, "wall_s": wall, "max_print_error_mm": float(err[on].max()),
            "rms_print_error_mm": float(np.sqrt((err[on] ** 2).mean()))}


def reader_speed(cfg, repeats=5):
    from pneu.gcode import reader
    res = {}
    for f in sorted(DATA.glob("*.gcode")):
        text = f.read_text()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            reader.parse_text(text, cfg, f.name)
            times.append(time.perf_counter() - t0)
        n = text.count("\n")
        res[f.name] = {"lines": n, "median_ms": statistics.median(times) * 1e3,
                       "lines_per_s": n / statistics.median(times)}
    return res


def stacked_gcode(copies: int = 30) -> str:
    """A large real-shaped file: plate_prusa.gcode's layers repeated ``copies`` times, each copy 2.1 mm higher."""
    import re
    text = (DATA / "plate_prusa.gcode").read_text()
    start = text.index(";LAYER_CHANGE")
    end = text.index("; Filament-specific end gcode") if "; Filament-specific end gcode" in text else len(text)
    head, body = text[:start], text[start:end]
    shift = lambda m, dz: f"{m.group(1)}{float(m.group(2)) + dz:.3f}"  # noqa: E731
    parts = [head]
    for k in range(copies):
        dz = 2.1 * k
        parts.append(re.sub(r"(^G1 .*?Z)([-\d.]+)", lambda m: shift(m, dz), body, flags=re.M))
    return "".join(parts)


def main():
    from pneu import config
    from pneu.gcode import reader
    from pneu.kinematics import DeltaKinematics

    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    table = []
    for model, stl, slices in MODELS:
        job = planner_job(DATA / stl, cfg)
        if job is not None:
            table.append({"model": model, **row(f"pneu planner ({CELL_MM:g} mm cells)", job, cfg, kin)})
        for label, gcode in slices:
            table.append({"model": model, **row(label, reader.read(DATA / gcode, cfg), cfg, kin)})
    print("| model | source | layers | print mm | travel mm | travel moves | points | time on rig s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in table:
        t = "n/a" if r["time_s"] is None else f"{r['time_s']:.1f}"
        print(f"| {r['model']} | {r['source']} | {r['layers']} | {r['print_mm']:.1f} | {r['travel_mm']:.1f} | "
              f"{r['travel_moves']} | {r['points']} | {t} |")
    sims = []
    if "--no-sim" not in sys.argv:
        # closed loop on the smallest model only: ~100 s of printing each, the shared machine's budget
        disc = [("pneu planner", planner_job(DATA / "disc_r8x1p5.stl", cfg)),
                ("Slic3r 1.3", reader.read(DATA / "disc_slic3r.gcode", cfg))]
        for label, job in disc:
            if job is None:
                continue
            try:
                r = closed_loop(job, cfg, kin)
            except Exception as exc:  # the simulator or controller not in a runnable state: say so
                print(f"closed loop (disc, {label}): not run: {type(exc).__name__}: {str(exc).splitlines()[0]}")
                continue
            sims.append({"model": "disc r8x1.5", "source": label, **r})
            print(f"closed loop (disc, {label}): {r['sim_s']:.1f} s printed in {r['wall_s']:.1f} s wall "
                  f"({r['sim_s'] / r['wall_s']:.0f}x real time); platform error while printing max "
                  f"{r['max_print_error_mm']:.3f} mm, rms {r['rms_print_error_mm']:.3f} mm")
    speed = reader_speed(cfg)
    big = stacked_gcode()
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        job = reader.parse_text(big, cfg, "stacked.gcode")
        times.append(time.perf_counter() - t0)
    n = big.count("\n")
    speed["stacked plate x30"] = {"lines": n, "median_ms": statistics.median(times) * 1e3,
                                  "lines_per_s": n / statistics.median(times), "layers": len(job.layers),
                                  "repeats": 3}
    for name, s in speed.items():
        print(f"gcode reader: {name:24s} {s['lines']:6d} lines  {s['median_ms']:7.1f} ms  "
              f"{s['lines_per_s'] / 1e3:7.1f} k lines/s (median of {s.get('repeats', 5)})"
              + (f", {s['layers']} layers" if "layers" in s else ""))
    return {"table": table, "closed_loop": sims, "reader": speed}


if __name__ == "__main__":
    res = main()
    if "--json" in sys.argv:
        json.dump(res, sys.stdout, indent=1)
