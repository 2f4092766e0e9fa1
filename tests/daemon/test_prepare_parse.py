"""The preparation process parses a big job file in a child process (pneu.daemon.prepare.load_isolated): the
job it gets back is the one pneu.job.load reads, a refusal keeps its message, a child that dies is an
internal error and not a hang, and the preparation process itself never loads compiled code for it."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pneu import job as jobmod
from pneu.daemon import prepare
from pneu.errors import UserError

REPO = Path(__file__).resolve().parents[2]


def _big_job(tmp_path, broken: str | None = None) -> Path:
    layers = []
    for k in range(40):
        z = -300.0 + 0.3 * k
        pts = [[round(float(x), 3), round(float(x) / 3, 3), round(z, 3)] for x in np.linspace(-30, 30, 80)]
        layers.append({"z": round(z, 3), "segments": [{"kind": "print", "points": pts}]})
    text = json.dumps({"format": "pneu-job", "version": 1, "units": "mm", "name": "big", "layers": layers})
    if broken is not None:
        text = text.replace('"print"', broken, 1)
    assert len(text) > jobmod.FAST_MIN_BYTES  # the compiled parser's size
    path = tmp_path / "big.json"
    path.write_text(text)
    return path


def test_a_big_job_parsed_in_the_child_is_the_job_load_reads(tmp_path):
    path = _big_job(tmp_path)
    got = prepare.load_isolated(path, 2_000_000, "t1")
    ref = jobmod.load(path, 2_000_000)
    assert got.point_count == ref.point_count == 3200
    assert [s.kind for layer in got.layers for s in layer.segments] == ["print"] * 40
    for a, b in zip((s for layer in got.layers for s in layer.segments),
                    (s for layer in ref.layers for s in layer.segments)):
        assert a.points.tobytes() == b.points.tobytes()  # the same doubles, bit for bit
    assert not list(prepare.shm_dir().glob(f"pneu-parse-{os.getpid()}-t1.pkl"))  # hand-over file removed


def test_a_refused_big_job_keeps_its_message(tmp_path):
    path = _big_job(tmp_path, broken='"printing"')
    with pytest.raises(UserError) as child:
        prepare.load_isolated(path, 2_000_000, "t2")
    with pytest.raises(UserError) as here:
        jobmod.load(path, 2_000_000)
    assert str(child.value) == str(here.value)
    assert "layer 1" in str(child.value) and "printing" in str(child.value)


def test_a_child_that_dies_is_an_internal_error(tmp_path, monkeypatch):
    path = _big_job(tmp_path)

    def killed(*args, **kwargs):
        os.kill(os.getpid(), 9)  # runs in the child only: the parent's load is never called

    monkeypatch.setattr(jobmod, "load", killed)
    with pytest.raises(RuntimeError, match="parser process ended by signal 9"):
        prepare.load_isolated(path, 2_000_000, "t3")


def test_the_preparation_process_loads_no_compiled_code_for_a_big_job(tmp_path):
    path = _big_job(tmp_path)
    code = ("import sys\nfrom pneu.daemon import prepare\n"
            f"job = prepare.load_isolated({str(path)!r}, 2_000_000, 't4')\n"
            "print(job.point_count, 'numba' in sys.modules, 'pneu.jobparse' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.split() == ["3200", "False", "False"]
    assert "3200 points parsed in a child process" in out.stderr
