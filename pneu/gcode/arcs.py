"""G2/G3 arcs in the XY plane (G17), linearized into chords within a sagitta tolerance.

A chord of angle dtheta on radius r leaves the arc by at most its sagitta s = r (1 - cos(dtheta / 2)),
so every chord angle is kept at or below dtheta_max = 2 acos(1 - tol / r). Z (helical arcs) and the
extrusion advance are distributed over the chords in proportion to the swept angle, as firmware does.
"""

from __future__ import annotations

import math

import numpy as np

# An arc whose end is this far (mm) or this fraction of r off its circle is malformed, not rounding.
RADIUS_MISMATCH_MM = 0.05
RADIUS_MISMATCH_REL = 1e-3
# Start == end within this (mm) means a full circle with I/J (firmware convention).
FULL_CIRCLE_MM = 1e-9


class ArcError(ValueError):
    """The arc words do not describe an arc; the reader adds the line number."""


def centre_from_radius(start_xy, end_xy, radius_mm: float, ccw: bool) -> tuple[float, float]:
    """The centre of the arc of signed radius R from start to end (R < 0: the arc longer than 180 deg)."""
    x0, y0 = start_xy
    x1, y1 = end_xy
    dx, dy = x1 - x0, y1 - y0
    chord = math.hypot(dx, dy)
    if chord <= FULL_CIRCLE_MM:
        raise ArcError("an R arc needs an end point different from its start")
    half = chord / 2.0
    r = abs(radius_mm)
    if r < half - 1e-9:
        raise ArcError(f"radius R{radius_mm:g} is shorter than half the chord ({half:g} mm)")
    h = math.sqrt(max(r * r - half * half, 0.0))
    # Left normal of the chord; a counter-clockwise minor arc has its centre on the left.
    nx, ny = -dy / chord, dx / chord
    side = 1.0 if ccw != (radius_mm < 0) else -1.0
    return (x0 + dx / 2.0 + side * h * nx, y0 + dy / 2.0 + side * h * ny)


def linearize(start, end, centre_xy, ccw: bool, tolerance_mm: float) -> np.ndarray:
    """Chord end points (n, 3) from ``start`` (excluded) to ``end`` (included, exactly).

    ``start`` and ``end`` are (x, y, z); the centre is in XY. Every chord stays within
    ``tolerance_mm`` of the true arc.
    """
    x0, y0, z0 = start
    x1, y1, z1 = end
    cx, cy = centre_xy
    r0 = math.hypot(x0 - cx, y0 - cy)
    r1 = math.hypot(x1 - cx, y1 - cy)
    if r0 <= 1e-9:
        raise ArcError("the arc centre is at its start point (I/J both zero?)")
    if abs(r1 - r0) > max(RADIUS_MISMATCH_MM, RADIUS_MISMATCH_REL * r0):
        raise ArcError(f"the end point is {abs(r1 - r0):.4g} mm off the arc's circle (radius {r0:.4g} mm)")
    a0 = math.atan2(y0 - cy, x0 - cx)
    a1 = math.atan2(y1 - cy, x1 - cx)
    if math.hypot(x1 - x0, y1 - y0) <= FULL_CIRCLE_MM:
        sweep = 2.0 * math.pi
    else:
        sweep = (a1 - a0) % (2.0 * math.pi)
        if sweep == 0.0:
            sweep = 2.0 * math.pi
    if not ccw:
        sweep = sweep - 2.0 * math.pi  # clockwise: the same end angle reached the other way round
        if sweep == 0.0:
            sweep = -2.0 * math.pi
    r_max = max(r0, r1)
    if tolerance_mm >= r_max:
        step = math.pi / 2.0
    else:
        step = 2.0 * math.acos(1.0 - tolerance_mm / r_max)
    n = max(1, math.ceil(abs(sweep) / step - 1e-12))
    k = np.arange(1, n + 1) / n
    ang = a0 + sweep * k
    rad = r0 + (r1 - r0) * k  # absorbs the slicer's rounding of the end point
    pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang), z0 + (z1 - z0) * k], axis=1)
    pts[-1] = (x1, y1, z1)
    return pts
