"""`pneuctl plan` of an STL in a fresh process: what it imports (start-up is most of a small plan's time)
and that its job is the one planned in a process where numba has its BLAS functions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import trimesh

from pneu import config
from pneu import job as jobmod
from pneu.kinematics import DeltaKinematics
from pneu.planning import inputs

ROOT = Path(__file__).resolve().parents[2]
CHILD = ("import sys, json\nfrom pneu.cli.main import main\nrc = main(sys.argv[1:])\n"
         "mods = [m for m in ('trimesh', 'scipy.linalg', 'scipy.spatial', 'matplotlib') if m in sys.modules]\n"
         "print('IMPORTED', json.dumps(mods)); sys.exit(rc)\n")


def test_plan_stl_imports_no_mesh_library_nor_scipy_linalg(tmp_path):
    stl = tmp_path / "ring.stl"
    stl.write_bytes(trimesh.exchange.stl.export_stl(trimesh.creation.annulus(14.0, 20.0, 6.0, sections=48)))
    out = tmp_path / "job.json"
    proc = subprocess.run([sys.executable, "-c", CHILD, "plan", str(stl), "--cell", "1", "-o", str(out)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    imported = json.loads(proc.stdout.split("IMPORTED", 1)[1])
    assert imported == [], imported
    # the same job as planned here, where scipy.linalg is importable (the kernels use no linear algebra)
    cfg = config.default()
    job, n = inputs.plan_input(str(stl), cfg, DeltaKinematics.from_config(cfg), None, 1.0)
    assert n > 1500
    assert out.read_text() == jobmod.dumps(job)
