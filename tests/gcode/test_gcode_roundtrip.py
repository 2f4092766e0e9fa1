"""Jobs exported as rig-frame G-code (`pneuctl export`) and read back are the same job; the CLI refuses
bad G-code with exit code 2 and one line naming the G-code line."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pneu import job as jobmod
from pneu.cli.main import main
from pneu.gcode import reader, writer
from pneu.job import Job, Layer, Segment
from pneu.planning import samples

DATA = Path(__file__).parent / "data"


def assert_same_job(a: Job, b: Job, tol_mm: float = 1e-6) -> None:
    assert b.name == a.name
    assert b.cell_mm == a.cell_mm
    assert len(b.layers) == len(a.layers)
    for la, lb in zip(a.layers, b.layers):
        assert abs(la.z - lb.z) <= tol_mm
        assert [(s.kind, s.feed_mm_s, len(s.points)) for s in lb.segments] == \
               [(s.kind, s.feed_mm_s, len(s.points)) for s in la.segments]
        for sa, sb in zip(la.segments, lb.segments):
            assert np.abs(sa.points - sb.points).max() <= tol_mm


def mixed_job() -> Job:
    """Feeds and no feeds, a single-point segment, a zero-length print step, three layers."""
    z0 = -300.0
    return Job("mixed job", [
        Layer(z0, [Segment("travel", np.array([[0, 0, z0 + 20], [0, 0, z0]]), 80.0),
                   Segment("print", np.array([[0, 0, z0], [10.123456789, 0, z0], [10.123456789, 0, z0]]), 25.5),
                   Segment("print", np.array([[10.123456789, 0, z0]])),
                   Segment("print", np.array([[10.123456789, 0, z0], [10.123456789, -7.5, z0]]))]),
        Layer(z0 + 0.25, [Segment("travel", np.array([[10.123456789, -7.5, z0], [0, 0, z0 + 0.25]]), 120.0),
                          Segment("print", np.array([[0, 0, z0 + 0.25], [-3.3, 4.4, z0 + 0.25]]), 30.0)]),
        Layer(z0 + 0.5, [Segment("travel", np.array([[-3.3, 4.4, z0 + 0.25], [-3.3, 4.4, z0 + 0.5]])),
                         Segment("print", np.array([[-3.3, 4.4, z0 + 0.5], [5, 5, z0 + 0.5]]))]),
    ])


@pytest.mark.parametrize("name", samples.NAMES)
def test_samples_round_trip(name, cfg):
    job = samples.load(name, cfg)
    back = reader.parse_text(writer.to_text(job), cfg, f"{name}.gcode")
    assert_same_job(job, back)
    assert back.stats["gcode"]["frame"] == "rig"
    assert back.stats["gcode"]["offset_mm"] == [0.0, 0.0, 0.0]


def test_cli_export_then_read_back(tmp_path, cfg, capsys):
    job = mixed_job()
    jobmod.save(job, tmp_path / "job.json")
    assert main(["export", str(tmp_path / "job.json"), "-o", str(tmp_path / "out.gcode")]) == 0
    out = capsys.readouterr().out
    assert "3 layers, 5 print segments" in out
    back = reader.read(tmp_path / "out.gcode", cfg)
    assert_same_job(jobmod.load(tmp_path / "job.json"), back)
    # ordinary G-code too: F from the segment feed or the configured default, E only on print moves
    lines = (tmp_path / "out.gcode").read_text().splitlines()
    assert lines[1] == ";pneu-frame: rig"
    g1 = [ln for ln in lines if ln.startswith("G1 ")]
    g0 = [ln for ln in lines if ln.startswith("G0 ")]
    assert all(" E" in ln for ln in g1) and not any(" E" in ln for ln in g0)
    assert g1[0] == "G1 X10.123456789 Y0 Z-300 E0.506172839 F1530"  # 25.5 mm/s, E 0.05 per mm
    assert f"F{cfg.limits.print_speed_mm_s * 60:g}" in g1[2]  # the feed-less print segment
    assert ";pneu-segment: kind=print feed_mm_s=none" in lines


def test_slicer_file_exported_keeps_its_placement(tmp_path, cfg):
    direct = reader.read(DATA / "lbracket_cura.gcode", cfg)
    assert main(["export", str(DATA / "lbracket_cura.gcode"), "-o", str(tmp_path / "rig.gcode")]) == 0
    back = reader.read(tmp_path / "rig.gcode", cfg)
    assert back.stats["gcode"]["frame"] == "rig"
    assert_same_job(direct, back, tol_mm=1e-9)


def _run_cli(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


BAD = "G28\nG1 X0 Y0 Z0.3 F1200\nG1 X10 E1\nG1 X20 E2\nG20\n"


def test_cli_export_refuses_bad_gcode_with_its_line(tmp_path, capsys):
    src = tmp_path / "bad.gcode"
    src.write_text(BAD)
    rc, err = _run_cli(["export", str(src), "-o", str(tmp_path / "x.gcode")], capsys)
    assert rc == 2
    assert err.count("\n") == 1
    assert err.startswith(f"pneuctl: error: {src}:5: G20 (inch units) is not supported")
    assert not (tmp_path / "x.gcode").exists()


@pytest.mark.skipif(importlib.util.find_spec("pneu.cli.cmd_plan") is None, reason="pneuctl plan not present")
def test_cli_plan_reads_gcode_and_refuses_bad_gcode(tmp_path, capsys, cfg):
    src = tmp_path / "bad.gcode"
    src.write_text(BAD)
    rc, err = _run_cli(["plan", str(src), "-o", str(tmp_path / "job.json")], capsys)
    assert rc == 2 and err.count("\n") == 1
    assert f"{src}:5: G20" in err
    # and a real slicer file plans into the job the reader gives
    rc, _ = _run_cli(["plan", str(DATA / "plate_prusa.gcode"), "-o", str(tmp_path / "plate.json")], capsys)
    assert rc == 0
    assert_same_job(reader.read(DATA / "plate_prusa.gcode", cfg), jobmod.load(tmp_path / "plate.json"), 1e-9)


def test_cli_refuses_out_of_reach_job(tmp_path, capsys):
    far = tmp_path / "far.gcode"
    far.write_text("G1 X0 Y0 Z0.3 F600\nG1 X10 E1\nG1 X610 Y10\nG1 X10 Y10\nG1 X0 Y10 E2\n")
    rc, err = _run_cli(["export", str(far), "-o", str(tmp_path / "x.gcode")], capsys)
    assert rc == 2 and err.count("\n") == 1
    assert f"{far}:3: the move to X610.000" in err


def test_pneu_markers_are_checked(cfg):
    text = writer.to_text(mixed_job())
    # a travel segment that extrudes
    broken = text.replace("G0 X0 Y0 Z-300 F4800", "G1 X0 Y0 Z-300 E1 F4800", 1)
    assert broken != text
    with pytest.raises(Exception, match=r"x.gcode:\d+: extruding move inside a travel segment"):
        reader.parse_text(broken, cfg, "x.gcode")
    # layers out of order
    broken = text.replace(";pneu-layer: z=-299.5", ";pneu-layer: z=-301", 1)
    with pytest.raises(Exception, match=r"x.gcode:\d+: layers must go bottom-up"):
        reader.parse_text(broken, cfg, "x.gcode")
    # a grid job whose print step is not between 4-adjacent cells
    grid = writer.to_text(samples.load("cuboid", cfg)).replace("G1 X-30 Y30 Z-300", "G1 X-29 Y30 Z-300", 1)
    with pytest.raises(Exception, match="not between 4-adjacent cells"):
        reader.parse_text(grid, cfg, "grid.gcode")
