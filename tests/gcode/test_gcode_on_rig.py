"""Slicer jobs are consumable by the rig's trajectory generator (pneu.control.trajectory): the reference
starts and ends on the job, follows its print path with the extruder on, within the corner tolerance.
(Closed-loop printing on the simulated rig is measured in bench/bench_gcode.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneu.gcode import reader

trajectory = pytest.importorskip("pneu.control.trajectory")
DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("name", ["lbracket_prusa.gcode", "disc_slic3r.gcode"])
def test_slicer_job_becomes_a_reference(name, cfg, kin):
    job = reader.read(DATA / name, cfg)
    traj = trajectory.build(job, cfg, kin)
    st = job.compute_stats()
    first = job.layers[0].segments[0].points[0]
    last = job.layers[-1].segments[-1].points[-1]
    assert np.abs(traj.p_mm[0] - first).max() < 1e-9
    assert np.abs(traj.p_mm[-1] - last).max() < 1e-9
    # blended corners cut at most corner_tolerance_mm each, so the sampled paths are a little shorter
    printed = traj.path_length_mm(print_only=True)
    assert 0.99 * st["print_length_mm"] < printed <= st["print_length_mm"] + 1e-6
    # the job's own samples (layer >= 0): the trajectory also carries inserted moves (approach, warm-up)
    job_part = traj.layer >= 0
    whole = float(np.linalg.norm(np.diff(traj.p_mm[job_part], axis=0), axis=1).sum())
    total = st["print_length_mm"] + st["travel_length_mm"]
    # each blended corner deviates <= corner_tolerance_mm from the vertex, which shortens the path by at
    # most a few tolerances per vertex (a 90 deg corner at 0.05 mm deviation cuts ~0.06 mm)
    vertices = sum(len(s.points) for layer in job.layers for s in layer.segments)
    assert total - 4 * cfg.limits.corner_tolerance_mm * vertices < whole <= total + 1e-6
    assert 0.99 * total < whole
    # no faster than the feeds allow (every feed is capped at max_speed_mm_s)
    assert traj.duration_s > total / cfg.limits.max_speed_mm_s
