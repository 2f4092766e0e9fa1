"""pneuctl plan / plot: good inputs plan, bad inputs give one error line and exit code 2."""

import json

import numpy as np
import pytest
import trimesh

from pneu import job as jobmod
from pneu.cli.main import main


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _assert_one_error(rc, err, *words):
    assert rc == 2
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("pneuctl: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_plan_sample_writes_a_valid_job_and_plot(tmp_path, capsys):
    out = tmp_path / "job.json"
    rc, so, _ = _run(["plan", "sample:cuboid", "--optimizer", "thesis", "-o", str(out)], capsys)
    assert rc == 0 and "sub-paths per layer 2/1/2" in so
    job = jobmod.load(out)
    assert job.stats["subpaths_per_layer"] == [2, 1, 2] and job.stats["optimizer"] == "thesis"
    assert job.cell_mm == 30.0 and len(job.layers) == 3
    rc, so, _ = _run(["plot", str(out), "-o", str(tmp_path / "png")], capsys)
    assert rc == 0
    pngs = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert pngs == ["layer_001.png", "layer_002.png", "layer_003.png", "path_3d.png"]
    assert all((tmp_path / "png" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_plan_line_sample_passes_through(tmp_path, capsys):
    out = tmp_path / "c.json"
    rc, _, _ = _run(["plan", "sample:circle", "-o", str(out)], capsys)
    assert rc == 0 and len(jobmod.load(out).layers[0].segments) == 4


def test_missing_file(tmp_path, capsys):
    rc, _, err = _run(["plan", str(tmp_path / "nope.stl"), "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "nope.stl", "no such file")


def test_empty_mesh(tmp_path, capsys):
    p = tmp_path / "empty.stl"
    p.write_text("solid empty\nendsolid empty\n")
    rc, _, err = _run(["plan", str(p), "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "empty.stl", "empty")


def test_non_watertight_mesh(tmp_path, capsys):
    mesh = trimesh.creation.box(extents=(10, 10, 10))
    mesh.update_faces(np.arange(len(mesh.faces)) != 0)  # knock one triangle out
    p = tmp_path / "open.stl"
    p.write_bytes(trimesh.exchange.stl.export_stl(mesh))
    rc, _, err = _run(["plan", str(p), "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "open.stl", "not watertight")


def test_nan_in_csv_names_the_line(tmp_path, capsys):
    p = tmp_path / "pts.csv"
    p.write_text("x,y,z\n0,0,-300\n1,0,-300\nnan,1,-300\n")
    rc, _, err = _run(["plan", str(p), "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "line 4", "finite")


def test_off_grid_point_names_the_line(tmp_path, capsys):
    p = tmp_path / "pts.csv"
    p.write_text("x,y,z\n0,0,-300\n5,0,-300\n10,0,-300\n12.5,5,-300\n")
    rc, _, err = _run(["plan", str(p), "--cell", "5", "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "line 5", "off the 5 mm grid")


def test_object_out_of_reach_names_layer_and_point(tmp_path, capsys):
    mesh = trimesh.creation.box(extents=(600, 600, 10))
    p = tmp_path / "huge.stl"
    p.write_bytes(trimesh.exchange.stl.export_stl(mesh))
    rc, _, err = _run(["plan", str(p), "--cell", "20", "--layer", "5", "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "layer 1", "outside the reachable workspace")


def test_bad_options(tmp_path, capsys):
    rc, _, err = _run(["plan", "sample:cuboid", "--cell", "-1", "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "--cell")
    rc, _, err = _run(["plan", "sample:nothing", "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "unknown sample 'nothing'")


def test_stl_plan_end_to_end(tmp_path, capsys):
    mesh = trimesh.creation.cylinder(radius=15.0, height=6.0, sections=64)
    p = tmp_path / "cyl.stl"
    p.write_bytes(trimesh.exchange.stl.export_stl(mesh))
    out = tmp_path / "cyl.json"
    rc, _, _ = _run(["plan", str(p), "--cell", "1", "--layer", "1", "-o", str(out)], capsys)
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "pneu-job" and doc["grid"] == {"cell_mm": 1.0}
    assert len(doc["layers"]) == 6 and doc["layers"][0]["z"] == -300.0
    n = doc["stats"]["points_per_layer"][0]
    assert n == pytest.approx(np.pi * 15.0 ** 2, rel=0.03)
    # a disc is a serpentine: every layer within 3% of the bound (n - 1) * cell (each step >= one cell)
    for n_k, length in zip(doc["stats"]["points_per_layer"], doc["stats"]["in_layer_length_mm"]):
        assert (n_k - 1) * 1.0 <= length <= 1.03 * (n_k - 1) * 1.0


def test_gcode_input_is_dispatched_to_the_gcode_reader(tmp_path, capsys):
    from pathlib import Path
    src = Path(__file__).resolve().parents[1] / "gcode" / "data" / "plate_prusa.gcode"
    if not src.is_file():
        pytest.skip("G-code test data not present")
    out = tmp_path / "g.json"
    rc, so, _ = _run(["plan", str(src), "-o", str(out)], capsys)
    assert rc == 0
    job = jobmod.load(out)
    assert job.cell_mm is None and job.point_count > 0 and "gcode" in job.stats


def test_progress_bar_only_on_big_inputs():
    import io
    from pneu.planning.progress import MIN_POINTS, Progress
    small, big = io.StringIO(), io.StringIO()
    Progress(10, stream=small)(10, 10, 1, 1)
    p = Progress(MIN_POINTS, stream=big, min_interval_s=0.0)
    p(MIN_POINTS // 2, MIN_POINTS, 1, 2)
    p(MIN_POINTS, MIN_POINTS, 2, 2)
    assert small.getvalue() == ""
    text = big.getvalue()
    assert " 50.0%  layer 1/2" in text and "100.0%  layer 2/2" in text and text.endswith("\n")


def test_unreadable_stl_and_unwritable_output(tmp_path, capsys):
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"garbage\x00\x01")
    rc, _, err = _run(["plan", str(bad), "-o", str(tmp_path / "j.json")], capsys)
    _assert_one_error(rc, err, "bad.stl")
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    rc, _, err = _run(["plan", "sample:cuboid", "-o", str(blocker / "j.json")], capsys)
    _assert_one_error(rc, err, "cannot write the job")
