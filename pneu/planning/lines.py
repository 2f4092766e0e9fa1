"""The two designed line trajectories of thesis 6.1.1 and 6.1.2, as jobs.

The thesis shows them only as figures (Figs. 6.2, 6.7): a circle-shape line trajectory of four segments
and a sphere-shape line trajectory of two segments. These are faithful stand-ins built from that text:

- circle: (1) down from the home point 50 mm above the bed to the bed centre, (2) out along +x to the
  circle, (3) once round a 50 mm radius circle, (4) back to the centre. Four segments, planar at the bed.
- sphere: (1) a spherical spiral over a 50 mm radius sphere from its top pole to its bottom pole
  (6 turns), (2) straight back up to the top pole. Two segments.
"""

from __future__ import annotations

import numpy as np

from pneu.job import Job, Layer, Segment


def _circle_points(center, radius_mm, n, start_angle=0.0):
    t = start_angle + np.linspace(0.0, 2 * np.pi, n)
    return np.stack([center[0] + radius_mm * np.cos(t), center[1] + radius_mm * np.sin(t),
                     np.full(n, center[2])], axis=1)


def _line(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - s) * np.asarray(a, float) + s * np.asarray(b, float)


def circle(bed_z_mm: float = -300.0, radius_mm: float = 50.0, centre_xy=(0.0, 0.0), step_mm: float = 1.0) -> Job:
    cx, cy = centre_xy
    home = (cx, cy, bed_z_mm + 50.0)
    centre = (cx, cy, bed_z_mm)
    start = (cx + radius_mm, cy, bed_z_mm)
    n_circ = max(8, int(np.ceil(2 * np.pi * radius_mm / step_mm)) + 1)
    segs = [
        Segment("travel", _line(home, centre, 51)),
        Segment("print", _line(centre, start, max(2, int(radius_mm / step_mm) + 1))),
        Segment("print", _circle_points(centre, radius_mm, n_circ)),
        Segment("print", _line(start, centre, max(2, int(radius_mm / step_mm) + 1))),
    ]
    return Job("circle", [Layer(bed_z_mm, segs)])


def sphere(bed_z_mm: float = -300.0, radius_mm: float = 50.0, turns: float = 6.0, centre_xy=(0.0, 0.0),
           step_mm: float = 1.0) -> Job:
    cx, cy = centre_xy
    cz = bed_z_mm + radius_mm
    # spherical spiral: polar angle 0..pi, azimuth 0..2*pi*turns; its length ~ pi*R*sqrt(1+(2*turns)^2)... sample finely
    n = int(np.ceil(np.pi * radius_mm * (2 * turns) / step_mm)) + 1
    th = np.linspace(0.0, np.pi, n)
    ph = np.linspace(0.0, 2 * np.pi * turns, n)
    spiral = np.stack([cx + radius_mm * np.sin(th) * np.cos(ph), cy + radius_mm * np.sin(th) * np.sin(ph),
                       cz + radius_mm * np.cos(th)], axis=1)
    back = _line(spiral[-1], spiral[0], int(2 * radius_mm / step_mm) + 1)
    return Job("sphere", [Layer(cz - radius_mm, [Segment("print", spiral), Segment("print", back)])])
