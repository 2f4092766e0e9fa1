"""Planner end to end: samples, STL, CSV -> jobs that pass job.from_dict and validate.check_plan."""

import json

import numpy as np
import pytest
import trimesh

from pneu import config
from pneu import job as jobmod
from pneu.planning import inputs, planner, samples, slicer, validate
from pneu.planning.grid import GridLayer, GridObject

CFG = config.default()


def _plan_checked(obj, optimizer, **kw):
    job = planner.plan(obj, optimizer, **kw)
    validate.check_plan(job, [obj.layer_points_mm(k) for k in range(len(obj.layers))])
    jobmod.from_dict(json.loads(json.dumps(job.to_dict())))  # the structural rules too
    return job


def test_cuboid_reproduces_2_1_2_subpaths():
    obj = samples.load_object("cuboid", CFG)
    assert obj.point_count == 75 and [l.z_mm for l in obj.layers] == [-300.0, -270.0, -240.0]
    for seed in range(10):
        job = _plan_checked(obj, "thesis", seed=seed, start_ij=samples.start_ij("cuboid"))
        assert job.stats["subpaths_per_layer"] == [2, 1, 2]
        assert job.stats["pre_path_per_layer"] == [False, False, False]


def test_polyhedron_reproduces_4_4_3_subpaths_and_the_pre_path():
    obj = samples.load_object("polyhedron", CFG)
    assert obj.point_count == 160 and len(obj.layers) == 3
    job = _plan_checked(obj, "thesis")
    assert job.stats["subpaths_per_layer"] == [4, 4, 3]
    assert job.stats["pre_path_per_layer"][1] is True  # 6.1.4: the 2nd layer's start does not exist
    layer2 = job.layers[1].segments
    assert [s.kind for s in layer2[:3]] == ["travel", "travel", "print"]
    assert layer2[1].points[1, 2] == -270.0 and layer2[0].points[0, 2] == -300.0


@pytest.mark.parametrize("name", samples.OBJECT_SAMPLES)
@pytest.mark.parametrize("optimizer", planner.OPTIMIZERS)
def test_every_sample_covers_and_chains(name, optimizer):
    obj = samples.load_object(name, CFG)
    job = _plan_checked(obj, optimizer, start_ij=samples.start_ij(name))
    assert job.stats["points"] == obj.point_count
    assert job.stats["points_per_layer"] == [len(l) for l in obj.layers]
    # cascade: each later layer starts above (or next to) the previous layer's end
    for k in range(1, len(job.layers)):
        end = job.layers[k - 1].segments[-1].points[-1]
        first = job.layers[k].segments[0]
        assert first.kind == "travel" and np.allclose(first.points[0], end)
        assert np.allclose(first.points[1, :2], end[:2]) and first.points[1, 2] == job.layers[k].z


def test_best_is_shorter_than_thesis_on_the_complex_sample():
    obj = samples.load_object("complex", CFG)
    best = sum(planner.plan(obj, "best").stats["in_layer_length_mm"])
    thesis = sum(planner.plan(obj, "thesis").stats["in_layer_length_mm"])
    lower_bound = (obj.point_count - len(obj.layers)) * obj.cell_mm  # every step at least one cell
    # measured (both optimizers deterministic): best 16,207 mm = 1.044 x the bound, thesis 17,041 = 1.097 x;
    # a default that lost its polish or its run ordering would land near or above the thesis's
    assert best <= 1.06 * lower_bound
    assert best <= 0.97 * thesis


def test_full_rectangle_is_one_serpentine_print_run():
    i, j = np.meshgrid(np.arange(12), np.arange(7))
    obj = GridObject("rect", 2.0, (0.0, 0.0), [GridLayer(-300.0, np.column_stack([i.ravel(), j.ravel()]))])
    job = _plan_checked(obj, "best")
    assert [s.kind for s in job.layers[0].segments] == ["print"]
    assert job.stats["in_layer_length_mm"] == [pytest.approx((84 - 1) * 2.0)]  # the optimum


def _box_stl(tmp_path, name="box.stl", extents=(20.0, 10.0, 6.0), ascii=False, second=False):
    mesh = trimesh.creation.box(extents=extents)
    if second:  # a union of two disjoint bodies: still watertight
        other = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
        other.apply_translation((20.0, 0.0, -1.0))
        mesh = trimesh.util.concatenate([mesh, other])
    path = tmp_path / name
    data = trimesh.exchange.stl.export_stl_ascii(mesh) if ascii else trimesh.exchange.stl.export_stl(mesh)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


@pytest.mark.parametrize("ascii", [False, True])
def test_stl_box_slices_into_exact_cells(tmp_path, ascii):
    path = _box_stl(tmp_path, ascii=ascii)
    obj = inputs.load(str(path), CFG, layer_mm=2.0, cell_mm=2.0)
    # 20 x 10 x 6 mm at 2 mm: 10 x 5 cells, 3 layers from the bed up, centred on x = y = 0
    assert [len(l) for l in obj.layers] == [50, 50, 50]
    assert [l.z_mm for l in obj.layers] == [-300.0, -298.0, -296.0]
    pts = obj.layer_points_mm(0)
    assert pts[:, 0].min() == pytest.approx(-9.0) and pts[:, 0].max() == pytest.approx(9.0)
    assert pts[:, 1].min() == pytest.approx(-4.0) and pts[:, 1].max() == pytest.approx(4.0)
    for opt in planner.OPTIMIZERS:
        _plan_checked(obj, opt)


def test_stl_union_of_two_bodies(tmp_path):
    obj = inputs.load(str(_box_stl(tmp_path, second=True)), CFG, layer_mm=1.0, cell_mm=1.0)
    # big box 20x10x6 (bottom at z=-3 in mesh frame), small 4x4x4 at z -3..1: same bottom, 4 layers shared
    counts = [len(l) for l in obj.layers]
    assert counts == [200 + 16] * 4 + [200] * 2
    job = _plan_checked(obj, "best")
    assert job.stats["subpaths_per_layer"][0] >= 2  # two groups


def test_sphere_cross_sections_follow_the_circle(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    obj = slicer.slice_mesh(mesh, 2.0, 0.5, -300.0)
    for k, layer in enumerate(obj.layers):
        zc = (k + 0.5) * 2.0 - 10.0
        area_cells = len(layer) * 0.25
        assert area_cells == pytest.approx(np.pi * (100.0 - zc * zc), rel=0.06)


def test_csv_points_plan(tmp_path):
    p = tmp_path / "pts.csv"
    rows = ["x,y,z"] + [f"{x},{y},{z}" for z in (-300, -295) for x in range(0, 25, 5) for y in range(0, 15, 5)]
    p.write_text("\n".join(rows) + "\n")
    obj = inputs.load(str(p), CFG)
    assert obj.cell_mm == 5.0 and [len(l) for l in obj.layers] == [15, 15]
    _plan_checked(obj, "best")
    _plan_checked(obj, "thesis")


def test_check_plan_catches_broken_jobs():
    obj = samples.load_object("cuboid", CFG)
    pts = [obj.layer_points_mm(k) for k in range(3)]
    job = planner.plan(obj, "best")
    seg = job.layers[0].segments[0]
    dup = jobmod.Job(job.name, [jobmod.Layer(job.layers[0].z, [jobmod.Segment("print", seg.points),
                                                                jobmod.Segment("travel", seg.points[[-1, 0]]),
                                                                jobmod.Segment("print", seg.points[:1])])]
                     + job.layers[1:], job.cell_mm)
    with pytest.raises(validate.PlanInvalid, match="layer 1: point .* printed 2 times"):
        validate.check_plan(dup, pts)
    short = jobmod.Job(job.name, [jobmod.Layer(job.layers[0].z, [jobmod.Segment("print", seg.points[:-1])])]
                       + job.layers[1:], job.cell_mm)
    with pytest.raises(validate.PlanInvalid, match="layer 1: object point .* never printed"):
        validate.check_plan(short, pts)
    jump = jobmod.Job(job.name, [jobmod.Layer(job.layers[0].z, [jobmod.Segment("print", seg.points[::-1][::2])])]
                      + job.layers[1:], job.cell_mm)
    with pytest.raises(validate.PlanInvalid, match="layer 1 segment 1 point 2: print step"):
        validate.check_plan(jump, pts)


def test_stl_is_placed_on_the_configured_bed(tmp_path):
    cfg = CFG.with_overrides({"bed": {"z_mm": -320.0, "centre_x_mm": 15.0, "centre_y_mm": -5.0}})
    obj = inputs.load(str(_box_stl(tmp_path)), cfg, layer_mm=2.0, cell_mm=2.0)
    pts = obj.all_points_mm()
    assert obj.layers[0].z_mm == -320.0
    assert (pts[:, 0].min() + pts[:, 0].max()) / 2 == pytest.approx(15.0)
    assert (pts[:, 1].min() + pts[:, 1].max()) / 2 == pytest.approx(-5.0)
