"""Built-in samples (`sample:NAME`): the thesis' line trajectories (6.1.1-6.1.2) as ready jobs and its
solid objects (6.1.3-6.1.5) as layers of grid points for the planner (pneu/planning/objects.py)."""

from __future__ import annotations

from pneu.errors import InputError
from pneu.planning import lines, objects

LINE_SAMPLES = ("circle", "sphere")
OBJECT_SAMPLES = ("cuboid", "polyhedron", "complex")
NAMES = LINE_SAMPLES + OBJECT_SAMPLES


def _bed(cfg):
    return cfg.bed.z_mm, (cfg.bed.centre_x_mm, cfg.bed.centre_y_mm)


def load_object(name: str, cfg):
    """A solid sample as a :class:`pneu.planning.grid.GridObject`."""
    z, c = _bed(cfg)
    if name == "cuboid":
        return objects.cuboid(z, c)
    if name == "polyhedron":
        return objects.polyhedron(z, c)
    if name == "complex":
        return objects.complex_solid(z, c)
    raise InputError(f"unknown sample {name!r}: use one of {', '.join(NAMES)}")


def start_ij(name: str):
    """The first layer's start cell a sample is planned from (None: the default top-left)."""
    return objects.CUBOID_START_IJ if name == "cuboid" else None


def load(name: str, cfg):
    """A sample as a job: line samples directly, solid samples planned with the default optimizer."""
    z, c = _bed(cfg)
    if name == "circle":
        return lines.circle(z, centre_xy=c)
    if name == "sphere":
        return lines.sphere(z, centre_xy=c)
    if name in OBJECT_SAMPLES:
        from pneu.planning import planner
        return planner.plan(load_object(name, cfg), start_ij=start_ij(name))
    raise InputError(f"unknown sample {name!r}: use one of {', '.join(NAMES)}")
