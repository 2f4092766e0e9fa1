"""Built-in samples (`sample:NAME`). The planner adds the objects (cuboid, polyhedron, complex)."""

from __future__ import annotations

from pneu.errors import InputError
from pneu.planning import lines


def _bed(cfg):
    return cfg.bed.z_mm, (cfg.bed.centre_x_mm, cfg.bed.centre_y_mm)


def load(name: str, cfg):
    z, c = _bed(cfg)
    if name == "circle":
        return lines.circle(z, centre_xy=c)
    if name == "sphere":
        return lines.sphere(z, centre_xy=c)
    raise InputError(f"unknown sample {name!r}: use one of {', '.join(NAMES)}")


NAMES = ("circle", "sphere")
