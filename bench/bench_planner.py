#!/usr/bin/env python3
"""Planner benchmark (issue 3): path quality against LKH-3, and end-to-end throughput on real STL models.

Quality. On layers of up to ~1,500 points, the in-layer path length (print + travel from the layer's
fixed start point) of the thesis optimizer (modified-DFS + modified-GA) and of the default optimizer is
compared with a near-optimal reference: LKH-3 (elkai) on the exact problem, an open Hamiltonian path
over the layer's points from the same start with Euclidean distances (a dummy city joined at cost 0 to
the start and at a large equal cost to every other point turns the tour into that path). The reference
lives here only, never in the product. Target: default within 3% of the reference.

Throughput. `pneuctl plan` runs as a subprocess on real STL models at fine cells (>= 1,000,000 points
in total): load, slice, reach check, plan, validate, write job.json. Wall time (median of the repeats)
and the child's peak RSS (os.wait4); RSS at three cell sizes of one model shows memory is linear.
Target >= 100,000 points/s end to end with the default optimizer.

End to end against a baseline (issue 18 item 4). `pneuctl plan bunny.stl --cell 1 --layer 1 -o job.json`
(273,541 points) as a subprocess, wall time from process start to exit, the child's VmHWM, interleaved
run by run with the same command from a baseline source tree (a git ref exported to a temporary
directory, or a directory) so both see the same machine load; then both at three cell sizes for peak RSS
against points (slope per million points and intercept). Both trees' kernels are warmed first, and the
two job files are compared (same content or not). Target >= 150,000 points/s end to end and half the
baseline's MB per million points.

Usage: bench_planner.py [--quick] [--throughput-only | --quality-only]
       bench_planner.py --e2e [--baseline REF|DIR] [--repeats N] [--no-rss]
(quick: fewer quality instances, one throughput repeat).
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pneu import config
from pneu.planning import dfs, ga, grid, runs, samples, slicer
from pneu.planning.objects import complex_solid

SHAPES = Path("/usr/share/PrusaSlicer/shapes")  # PrusaSlicer's bundled models, if installed
CFG = config.default()


# ------------------------------------------------------------------ quality
def lkh_open_path_mm(xy: np.ndarray, start: int, runs_: int = 1, scale: float = 1000.0) -> float:
    from elkai import _elkai
    n = len(xy)
    if n < 3:
        return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if n == 2 else 0.0
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    big = 4 * d.max() + 10
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = d
    m[n, :n] = m[:n, n] = big
    m[n, start] = m[start, n] = 0.0
    ints = np.rint(m * scale).astype(np.int64)
    body = "\n".join(" ".join(map(str, row)) for row in ints.tolist())
    problem = (f"TYPE : TSP\nDIMENSION : {n + 1}\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : FULL_MATRIX\n"
               f"EDGE_WEIGHT_SECTION\n{body}\nEOF\n")
    tour = [t - 1 for t in _elkai.solve_problem(f"RUNS = {runs_}\nPROBLEM_FILE = :stdin:\n", problem)]
    k = tour.index(n)
    tour = tour[k + 1:] + tour[:k]
    if tour[0] != start:
        tour = tour[::-1]
    assert tour[0] == start and sorted(tour) == list(range(n))
    return float(np.hypot(*np.diff(xy[tour], axis=0).T).sum())


def _length(xy, order):
    return float(np.hypot(*np.diff(xy[order], axis=0).T).sum())


def quality_instances(quick: bool):
    """(name, ij, cell_mm) layers of up to ~1,500 points."""
    out = []
    i, j = np.meshgrid(np.arange(-22, 23), np.arange(-22, 23))
    r2 = i ** 2 + j ** 2
    out.append(("disc r20 (synthetic)", np.column_stack([i[r2 <= 400], j[r2 <= 400]]), 1.0))
    ring = (r2 <= 484) & (r2 >= 100)
    out.append(("ring 22/10 (synthetic)", np.column_stack([i[ring], j[ring]]), 1.0))
    c = (r2 <= 484) & ~((i > -5) & (np.abs(j) < 8))
    out.append(("C shape (synthetic)", np.column_stack([i[c], j[c]]), 1.0))
    cub = samples.load_object("cuboid", CFG)
    out.append(("sample:cuboid layer 1", cub.layers[0].ij, cub.cell_mm))
    poly = samples.load_object("polyhedron", CFG)
    for k in range(3):
        out.append((f"sample:polyhedron layer {k + 1}", poly.layers[k].ij, poly.cell_mm))
    cx = complex_solid(cell_mm=1.0)
    out.append(("complex (1 mm) layer 1: plate+hole", cx.layers[0].ij, 1.0))
    out.append(("complex (1 mm) layer 11: slot+posts", cx.layers[10].ij, 1.0))
    if SHAPES.is_dir() and not quick:
        for name, cell, k in (("bunny", 2.0, 34), ("torus", 0.8, 2), ("PLA_recycling_symbol", 0.35, 0),
                              ("M3_hex_nut", 0.15, 0)):
            obj = slicer.slice_mesh(slicer.load_mesh(SHAPES / f"{name}.stl"), 1.0, cell, CFG.bed.z_mm)
            out.append((f"{name}.stl ({cell:g} mm) layer {k + 1}", obj.layers[k].ij, cell))
    return out


def quality(quick: bool) -> list[dict]:
    rows = []
    for name, ij, cell in quality_instances(quick):
        ij = np.asarray(ij, dtype=np.int64)
        xy = ij * cell
        s = grid.default_start(ij)
        found = dfs.modified_dfs(ij, s)
        thesis = _length(xy, ga.ModifiedGA(found.subpaths, xy, cell, seed=0).run().order)
        t0 = time.perf_counter()
        best_res = runs.plan_layer(ij, xy, s, cell)
        t_best = time.perf_counter() - t0
        best = _length(xy, best_res.order)
        t0 = time.perf_counter()
        ref = lkh_open_path_mm(xy, s)
        t_ref = time.perf_counter() - t0
        row = dict(instance=name, points=len(ij), cell_mm=cell, bound_mm=(len(ij) - 1) * cell, lkh_mm=ref,
                   thesis_mm=thesis, best_mm=best, thesis_gap=100 * (thesis / ref - 1), best_gap=100 * (best / ref - 1),
                   dfs_subpaths=len(found.subpaths), best_runs=len(best_res.pieces), best_s=t_best, lkh_s=t_ref)
        rows.append(row)
        print(f"  {name:38s} n={len(ij):5d}  LKH {ref:9.1f}  thesis {thesis:9.1f} ({row['thesis_gap']:+5.2f}%)  "
              f"default {best:9.1f} ({row['best_gap']:+5.2f}%)  [{t_best * 1e3:.0f} ms vs LKH {t_ref:.1f} s]", flush=True)
    return rows


# ------------------------------------------------------------------ throughput
def _stl_models(tmp: Path):
    if SHAPES.is_dir():
        return [(SHAPES / "bunny.stl", 0.7), (SHAPES / "torus.stl", 0.15), (SHAPES / "sphere.stl", 0.3)]
    import trimesh  # no PrusaSlicer shapes: real meshes made here instead
    out = []
    for name, mesh, cell in (("torus", trimesh.creation.torus(20, 7), 0.15), ("sphere", trimesh.creation.icosphere(5, 18), 0.25),
                             ("capsule", trimesh.creation.capsule(40, 15), 0.3)):
        p = tmp / f"{name}.stl"
        p.write_bytes(trimesh.exchange.stl.export_stl(mesh))
        out.append((p, cell))
    return out


# The child reports its own VmHWM: ru_maxrss of a forked child keeps the parent's high-water mark across
# exec on Linux, so it would read the benchmark's own size, not the planner's.
_CHILD = ("import sys\nfrom pneu.cli.main import main\nrc = main(sys.argv[1:])\n"
          "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]\n"
          "print('VmHWM_kB', hwm)\nsys.exit(rc)\n")


def _run_plan(stl: Path, cell: float, out: Path):
    cmd = [sys.executable, "-c", _CHILD, "plan", str(stl), "--cell", str(cell), "--layer", str(cell), "-o", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd}: exit {proc.returncode}: {proc.stderr[-500:]}")
    hwm_kb = float(proc.stdout.split("VmHWM_kB")[1].split()[0])
    points = json.loads(out.read_text())["stats"]["points"]
    return wall, points, hwm_kb / 1024.0


def throughput(repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        rows = []
        for stl, cell in _stl_models(tmp):
            walls, rss = [], []
            for _ in range(repeats):
                wall, points, peak = _run_plan(stl, cell, tmp / "job.json")
                walls.append(wall)
                rss.append(peak)
            w = statistics.median(walls)
            rows.append(dict(model=stl.name, cell_mm=cell, points=points, wall_s=w, points_per_s=points / w,
                             peak_rss_mb=max(rss)))
            print(f"  {stl.name:14s} cell {cell:5.2f} mm  {points:9d} points  {w:6.2f} s  "
                  f"{points / w:9,.0f} points/s  peak RSS {max(rss):6.0f} MB", flush=True)
        total_p = sum(r["points"] for r in rows)
        total_w = sum(r["wall_s"] for r in rows)
        print(f"  total {total_p} points in {total_w:.2f} s: {total_p / total_w:,.0f} points/s end to end "
              f"(target >= 100,000)")
        # memory vs size: one model at three cell sizes
        stl, cell = _stl_models(tmp)[0]
        lin = []
        for f in (2.0, 1.4, 1.0):
            _, points, peak = _run_plan(stl, cell * f, tmp / "job.json")
            lin.append((points, peak))
        p = np.array(lin, float)
        slope = np.polyfit(p[:, 0], p[:, 1], 1)
        fit = np.polyval(slope, p[:, 0])
        print(f"  memory: {', '.join(f'{int(a)} pts -> {b:.0f} MB' for a, b in lin)}; linear fit "
              f"{slope[0] * 1e6:.0f} MB per million points + {slope[1]:.0f} MB, max residual "
              f"{np.abs(fit - p[:, 1]).max():.0f} MB")
        return dict(models=rows, total_points=total_p, total_wall_s=total_w, points_per_s=total_p / total_w,
                    memory=lin, mb_per_million=slope[0] * 1e6)


# ------------------------------------------------------------------ end to end vs a baseline tree
HERE_TREE = Path(__file__).resolve().parent.parent


def baseline_tree(ref: str) -> Path:
    """A directory holding the baseline's sources: ``ref`` itself when it is one, else the git ref exported
    (git archive) into a temporary directory named by its commit, reused by later runs."""
    if Path(ref).is_dir():
        return Path(ref).resolve()
    sha = subprocess.run(["git", "-C", str(HERE_TREE), "rev-parse", ref], capture_output=True, text=True,
                         check=True).stdout.strip()
    out = Path(tempfile.gettempdir()) / f"pneu-bench-baseline-{sha[:12]}"
    if not (out / "pneu").is_dir():
        out.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(HERE_TREE), "archive", sha], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(out)], input=archive.stdout, check=True)
    return out


def _tree_env(tree: Path) -> dict:
    # PYTHONPATH goes before site-packages, so the tree's pneu wins over the installed (editable) one
    return dict(os.environ, PYTHONPATH=str(tree))


def _warm_tree(tree: Path) -> None:
    """Both trees start as an installed pneu does: kernels compiled and the modules' bytecode written (a
    shell with PYTHONDONTWRITEBYTECODE=1 would otherwise make every run compile pneu's sources again)."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "pneu")], check=True)
    subprocess.run([sys.executable, "-m", "pneu.cli.main", "warm", "--group", "planner", "--quiet"],
                   env=_tree_env(tree), cwd=str(tree), check=True)


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _run_tree(tree: Path, stl: Path, cell: float, out: Path):
    """(wall s including process start, points, child VmHWM MB, child CPU s) of one `pneuctl plan` from
    ``tree``. The CPU seconds (user + system) move less with the machine's load than the wall time."""
    cmd = [sys.executable, "-c", _CHILD, "plan", str(stl), "--cell", str(cell), "--layer", str(cell), "-o", str(out)]
    c0 = _children_cpu_s()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_tree_env(tree), cwd=str(tree))
    wall = time.perf_counter() - t0
    cpu = _children_cpu_s() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"{tree}: {cmd}: exit {proc.returncode}: {proc.stderr[-500:]}")
    hwm_kb = float(proc.stdout.split("VmHWM_kB")[1].split()[0])
    with open(out) as fh:
        points = json.load(fh)["stats"]["points"]
    return wall, points, hwm_kb / 1024.0, cpu


def _bunny() -> tuple[Path, bool]:
    if (SHAPES / "bunny.stl").is_file():
        return SHAPES / "bunny.stl", True
    import trimesh  # fallback: a trimesh mesh of similar size, said so in the output
    p = Path(tempfile.gettempdir()) / "pneu-bench-capsule.stl"
    p.write_bytes(trimesh.exchange.stl.export_stl(trimesh.creation.capsule(60, 25)))
    return p, False


def end_to_end(baseline_ref: str, repeats: int, cell_mm: float = 1.0, rss_cells=(1.4, 1.0, 0.7),
               rss: bool = True) -> dict:
    stl, real = _bunny()
    trees = {"baseline": baseline_tree(baseline_ref), "current": HERE_TREE}
    print(f"end to end: pneuctl plan {stl.name}{'' if real else ' (bunny.stl not installed: trimesh capsule)'} "
          f"--cell {cell_mm:g}; baseline {baseline_ref} ({trees['baseline']}), current {HERE_TREE}", flush=True)
    for tree in trees.values():
        _warm_tree(tree)
    res = {name: {"wall_s": [], "rss_mb": [], "cpu_s": []} for name in trees}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        points = None
        for r in range(repeats):
            for name, tree in trees.items():  # interleaved: both see the same load
                wall, points, peak, cpu = _run_tree(tree, stl, cell_mm, tmp / f"{name}.json")
                res[name]["wall_s"].append(wall)
                res[name]["rss_mb"].append(peak)
                res[name]["cpu_s"].append(cpu)
                print(f"  run {r + 1} {name:8s} {points} points  {wall:6.2f} s  {points / wall:9,.0f} points/s  "
                      f"CPU {cpu:5.2f} s  VmHWM {peak:5.0f} MB", flush=True)
        with open(tmp / "baseline.json") as a, open(tmp / "current.json") as b:
            same = json.load(a) == json.load(b)
        with open(tmp / "baseline.json", "rb") as a, open(tmp / "current.json", "rb") as b:
            same_bytes = a.read() == b.read()
        print(f"  job content {'identical' if same else 'DIFFERENT'} (bytes {'identical' if same_bytes else 'differ'})")
        for name in trees:
            w = statistics.median(res[name]["wall_s"])
            res[name].update(points=points, median_wall_s=w, points_per_s=points / w,
                             median_cpu_s=statistics.median(res[name]["cpu_s"]))
        ratio = res["baseline"]["median_wall_s"] / res["current"]["median_wall_s"]
        cpu_ratio = res["baseline"]["median_cpu_s"] / res["current"]["median_cpu_s"]
        print(f"  median of {repeats}: baseline {res['baseline']['median_wall_s']:.2f} s "
              f"({res['baseline']['points_per_s']:,.0f} points/s, CPU {res['baseline']['median_cpu_s']:.2f} s), "
              f"current {res['current']['median_wall_s']:.2f} s ({res['current']['points_per_s']:,.0f} points/s, "
              f"CPU {res['current']['median_cpu_s']:.2f} s): {ratio:.2f}x wall, {cpu_ratio:.2f}x CPU "
              f"(target >= 150,000 points/s)")
        for name, tree in trees.items():
            if not rss:
                break
            lin = []
            for c in rss_cells:
                _, n, peak, _ = _run_tree(tree, stl, c, tmp / f"{name}-rss.json")
                lin.append((n, peak))
            p = np.array(lin, float)
            slope = np.polyfit(p[:, 0], p[:, 1], 1)
            resid = float(np.abs(np.polyval(slope, p[:, 0]) - p[:, 1]).max())
            res[name].update(memory=lin, mb_per_million=slope[0] * 1e6, intercept_mb=slope[1], residual_mb=resid)
            print(f"  memory {name:8s}: {', '.join(f'{int(a)} pts -> {b:.0f} MB' for a, b in lin)}; "
                  f"{slope[0] * 1e6:.0f} MB per million points + {slope[1]:.0f} MB, max residual {resid:.0f} MB",
                  flush=True)
        if rss:
            print(f"  MB per million points: {res['current']['mb_per_million'] / res['baseline']['mb_per_million']:.2f}"
                  f" of the baseline's (target <= 0.5)")
    return dict(model=stl.name, real_bunny=real, same_content=same, same_bytes=same_bytes, ratio=ratio,
                cpu_ratio=cpu_ratio, **res)


def _opt(argv, name, default):
    return argv[argv.index(name) + 1] if name in argv else default


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if "--e2e" in argv:
        return dict(end_to_end=end_to_end(_opt(argv, "--baseline", "main"), int(_opt(argv, "--repeats", "3")),
                                          rss="--no-rss" not in argv))
    quick = "--quick" in argv
    t = None
    if "--quality-only" not in argv:
        print("throughput: pneuctl plan on STL models (wall, median of repeats)")
        t = throughput(1 if quick else 3)
    if "--throughput-only" in argv:
        return dict(throughput=t)
    print("quality: in-layer length from the layer's start, vs LKH-3 open path (elkai)")
    q = quality(quick)
    worst = max(r["best_gap"] for r in q)
    print(f"  default optimizer: worst gap {worst:+.2f}% (target <= +3%), median "
          f"{statistics.median(r['best_gap'] for r in q):+.2f}%; thesis median "
          f"{statistics.median(r['thesis_gap'] for r in q):+.2f}%")
    return dict(quality=q, throughput=t)


if __name__ == "__main__":
    main()
