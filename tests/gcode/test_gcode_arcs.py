"""G2/G3 linearization on the hand-written arcs file (tests/gcode/data/arcs_handwritten.gcode): every
chord end on the circle, every chord within the tolerance of the arc, the fewest chords that achieve it,
the right direction and sweep for I/J and R arcs, and helical Z."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pneu.gcode import arcs, reader

ARCS = Path(__file__).parent / "data" / "arcs_handwritten.gcode"
R_MM = 10.0


def points_by_line(job):
    """Slicer-frame points with the G-code line that produced each (a segment's first point is the
    previous segment's last, so it is counted once)."""
    off = np.array(job.stats["gcode"]["offset_mm"])
    pts, lines = [], []
    for li, layer in enumerate(job.layers):
        for si, seg in enumerate(layer.segments):
            start = 0 if not pts else 1
            pts.extend(seg.points[start:] - off)
            lines.extend(job.gcode_lines[li][si][start:])
    return np.array(pts), np.array(lines)


def chords_needed(sweep_rad, tol_mm, r_mm=R_MM):
    return math.ceil(abs(sweep_rad) / (2 * math.acos(1 - tol_mm / r_mm)))


@pytest.fixture(scope="module", params=[0.01, 0.001])
def arc_job(request, cfg):
    return request.param, reader.read(ARCS, cfg, arc_tolerance_mm=request.param)


# line: (start angle, signed sweep) about the centre (0, 0)
SWEEPS = {6: (0.0, math.pi / 2), 7: (math.pi / 2, -math.pi), 8: (-math.pi / 2, -2 * math.pi),
          9: (-math.pi / 2, math.pi / 2), 10: (0.0, 3 * math.pi / 2), 11: (-math.pi / 2, 2 * math.pi)}


@pytest.mark.parametrize("line", sorted(SWEEPS))
def test_arc_chords(line, arc_job):
    tol, job = arc_job
    pts, lines = points_by_line(job)
    idx = np.flatnonzero(lines == line)
    chain = pts[np.r_[idx[0] - 1, idx]]  # from the previous line's end point
    a0, sweep = SWEEPS[line]
    n = chords_needed(sweep, tol)
    assert len(idx) == n
    # every chord end on the circle, at equal angles, in the commanded direction
    radius = np.hypot(chain[:, 0], chain[:, 1])
    assert np.abs(radius - R_MM).max() < 1e-9
    ang = np.unwrap(np.arctan2(chain[:, 1], chain[:, 0]))
    ang += a0 - ang[0]
    assert ang == pytest.approx(a0 + sweep * np.arange(n + 1) / n, abs=1e-9)
    # each chord's midpoint is its farthest point from the arc: within the tolerance ...
    mid = (chain[1:, :2] + chain[:-1, :2]) / 2
    sagitta = R_MM - np.hypot(mid[:, 0], mid[:, 1])
    assert sagitta.max() <= tol + 1e-12
    # ... and one chord fewer would not be
    assert R_MM * (1 - math.cos(abs(sweep) / (n - 1) / 2)) > tol


def test_helical_arc_climbs_linearly_and_stays_in_its_layer(arc_job, cfg):
    tol, job = arc_job
    pts, lines = points_by_line(job)
    idx = np.flatnonzero(lines == 11)
    chain = pts[np.r_[idx[0] - 1, idx]]
    assert chain[:, 2] == pytest.approx(0.3 + 0.6 * np.arange(len(chain)) / (len(chain) - 1), abs=1e-9)
    # the helix is one print run on the 0.3 layer; the travel up and line 14 make the 1.2 layer
    assert [round(layer.z - cfg.bed.z_mm, 9) for layer in job.layers] == [0.3, 1.2]
    assert [(s.kind, s.feed_mm_s) for s in job.layers[0].segments] == [("print", 20.0)]
    assert [s.kind for s in job.layers[1].segments] == ["travel", "print"]


def test_full_circle_and_end_points_exact(arc_job):
    _, job = arc_job
    pts, lines = points_by_line(job)
    ends = {6: (0, 10), 7: (0, -10), 8: (0, -10), 9: (10, 0), 10: (0, -10), 11: (0, -10)}
    for line, xy in ends.items():
        last = pts[np.flatnonzero(lines == line)[-1]]
        assert last[:2] == pytest.approx(xy, abs=1e-9)  # the commanded end, not a rounded chord end


def test_centre_from_radius_both_signs():
    # the 90 deg arc from (0,-10) to (10,0): R>0 is the minor arc about (0,0) when CCW, about (10,-10) when CW
    assert arcs.centre_from_radius((0, -10), (10, 0), 10, ccw=True) == pytest.approx((0, 0), abs=1e-12)
    assert arcs.centre_from_radius((0, -10), (10, 0), 10, ccw=False) == pytest.approx((10, -10), abs=1e-12)
    assert arcs.centre_from_radius((0, -10), (10, 0), -10, ccw=True) == pytest.approx((10, -10), abs=1e-12)
    # a half circle: R = half the chord, centre on the chord's midpoint
    assert arcs.centre_from_radius((-5, 0), (5, 0), 5, ccw=True) == pytest.approx((0, 0), abs=1e-12)


def test_linearize_small_radius_and_coarse_tolerance():
    # tolerance beyond the radius: quarter turns at most, still on the circle
    pts = arcs.linearize((1, 0, 0), (1, 0, 0), (0, 0), True, 5.0)
    assert len(pts) == 4
    assert np.hypot(pts[:, 0], pts[:, 1]) == pytest.approx(np.ones(4))
