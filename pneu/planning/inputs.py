"""Planner inputs by name: ``sample:NAME``, ``*.csv`` points, ``*.stl`` meshes, and G-code
(``*.gcode``/``*.gco``/``*.g``, read by pneu.gcode.reader into a ready job)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneu.errors import InputError
from pneu.planning.grid import GridObject

GCODE_SUFFIXES = (".gcode", ".gco", ".g")
OTHER_MESH_SUFFIXES = (".obj", ".ply", ".off", ".3mf", ".amf", ".glb", ".gltf", ".step", ".stp", ".igs", ".iges",
                       ".fbx", ".dae", ".x3d", ".wrl")


def load(ref: str, cfg, layer_mm: float | None = None, cell_mm: float | None = None):
    """A :class:`GridObject` to plan, or a finished :class:`pneu.job.Job` (line samples, G-code)."""
    from pneu.planning import samples
    if ref.startswith("sample:"):
        name = ref[len("sample:"):]
        if name in samples.LINE_SAMPLES:
            return samples.load(name, cfg)
        return samples.load_object(name, cfg)
    suffix = Path(ref).suffix.lower()
    if suffix in GCODE_SUFFIXES:
        from pneu.gcode import reader  # another module's concern; imported only when needed
        return reader.read(ref, cfg)
    if suffix == ".csv":
        from pneu.planning import points_csv
        return points_csv.load(ref, cell_mm)
    if suffix == ".stl":
        from pneu.planning import slicer
        mesh = slicer.load_mesh(ref)
        check_mesh_size(ref, mesh, cfg)
        return slicer.slice_mesh(mesh, layer_mm if layer_mm is not None else cfg_default_layer(cell_mm),
                                 cell_mm if cell_mm is not None else 1.0, cfg.bed.z_mm,
                                 (cfg.bed.centre_x_mm, cfg.bed.centre_y_mm), Path(ref).stem)
    if not Path(ref).exists():
        raise InputError(f"{ref}: no such file")
    if suffix in OTHER_MESH_SUFFIXES:
        raise InputError(f"{ref}: a {suffix} model: pneu reads meshes as STL; export it as STL (binary or ASCII)")
    raise InputError(f"{ref}: unknown input type {suffix or '(none)'!r}: use .stl, .csv, .gcode or sample:NAME")


def check_mesh_size(ref: str, mesh, cfg) -> None:
    """Refuse, before slicing, a mesh larger than anything the rig can reach (often a model in other
    units): slicing it would cost time and memory in proportion to its volume in cells. Every reachable
    point has its platform joints within a rod length of their carriages, and the carriages lie on a
    circle of the base radius and on the stroke: so the reach spans at most 2 (base radius + rod length)
    across and stroke + rod length in height."""
    from pneu.kinematics import DeltaKinematics
    kin = DeltaKinematics.from_config(cfg)
    across = 2.0 * (kin.base_radius_mm + kin.rod_length_mm)
    height = kin.stroke_mm + kin.rod_length_mm
    size = np.ptp(np.asarray(mesh.vertices, float), axis=0)
    if size[0] > across or size[1] > across or size[2] > height:
        raise InputError(f"{ref}: the mesh is {size[0]:.4g} x {size[1]:.4g} x {size[2]:.4g} mm, larger than the "
                         f"rig can reach ({across:.4g} x {across:.4g} x {height:.4g} mm at most): wrong units?")


def cfg_default_layer(cell_mm: float | None) -> float:
    """Without --layer, layers as thick as the cells are wide (cubic component meshes, Fig. 3.3)."""
    return cell_mm if cell_mm is not None else 1.0


def check_reach(obj: GridObject, kin) -> None:
    """Refuse an object the rig cannot reach, naming the first layer and point outside the workspace."""
    for k in range(len(obj.layers)):
        pts = obj.layer_points_mm(k)
        with np.errstate(over="ignore", invalid="ignore"):  # a CSV point at 1e300 mm overflows Eq. 4.5: unreachable
            ok = kin.reachable(pts)
        if not ok.all():
            p = pts[int(np.argmin(ok))]
            raise InputError(f"layer {k + 1} (z {obj.layers[k].z_mm:g} mm): point ({p[0]:g}, {p[1]:g}, {p[2]:g}) mm "
                             f"is outside the reachable workspace")


def check_travel_reach(job, kin) -> None:
    """The planner adds travel points (layer changes, pre-paths) above object points: check them too."""
    chunks, where = [], []
    for li, layer in enumerate(job.layers):
        for si, seg in enumerate(layer.segments):
            if seg.kind == "travel":
                chunks.append(seg.points)
                where.extend([(li, si)] * len(seg.points))
    if not chunks:
        return
    pts = np.concatenate(chunks)
    ok = kin.reachable(pts)
    if not ok.all():
        k = int(np.argmin(ok))
        li, si = where[k]
        p = pts[k]
        raise InputError(f"layer {li + 1} segment {si + 1}: travel point ({p[0]:g}, {p[1]:g}, {p[2]:g}) mm is "
                         f"outside the reachable workspace")


def plan_input(ref: str, cfg, kin, layer_mm: float | None = None, cell_mm: float | None = None,
               optimizer: str = "best", seed: int = 0, progress: bool = False):
    """Any planner input -> a checked job: plan a grid object (samples, CSV, STL) or take a ready path
    (line samples, G-code). Returns (job, object point count)."""
    from pneu import job as jobmod
    from pneu.planning import planner, samples, validate

    obj = load(ref, cfg, layer_mm, cell_mm)
    if isinstance(obj, GridObject):
        check_reach(obj, kin)
        start = samples.start_ij(ref[len("sample:"):]) if ref.startswith("sample:") else None
        bar = None
        if callable(progress):  # a caller's own reporter (pneu-web's progress bar), same signature as Progress
            bar = progress
        elif progress:
            from pneu.planning.progress import Progress
            bar = Progress(obj.point_count)
        job = planner.plan(obj, optimizer, seed, start_ij=start, progress=bar)
        validate.check_plan(job, [obj.layer_points_mm(k) for k in range(len(obj.layers))])
        check_travel_reach(job, kin)
        return job, obj.point_count
    jobmod.check_against_rig(obj, kin, cfg.limits)  # a line sample or G-code: already a path
    return obj, obj.point_count


def load_job(ref: str, cfg, kin=None, **plan_options):
    """What `pneuctl print/sim/verify-kinematics` accept: a job.json, or anything `pneuctl plan` takes
    (planned on the fly with the default optimizer). The job is checked against the rig."""
    from pneu import job as jobmod
    from pneu.kinematics import DeltaKinematics

    kin = kin or DeltaKinematics.from_config(cfg)
    if not ref.startswith("sample:") and Path(ref).suffix.lower() == ".json":
        job = jobmod.load(ref, max_points=cfg.limits.max_job_points)
        jobmod.check_against_rig(job, kin, cfg.limits)
        return job
    return plan_input(ref, cfg, kin, **plan_options)[0]
