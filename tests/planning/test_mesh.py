"""pneu.planning.mesh against trimesh (process=True), the library it replaces at run time: the same merged
vertices in the same order, the same faces, the same watertight verdict and open-edge count."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pneu.planning import slicer, stl
from pneu.planning.mesh import Mesh

SHAPES = Path("/usr/share/PrusaSlicer/shapes")


def _trimesh_of(tri):
    return trimesh.Trimesh(vertices=tri.reshape(-1, 3), faces=np.arange(3 * len(tri)).reshape(-1, 3), process=True)


def _open_edges_trimesh(tm) -> int:
    _, counts = np.unique(tm.edges_sorted, axis=0, return_counts=True)
    return int((counts != 2).sum())


def _cases():
    rng = np.random.default_rng(5)
    out = {}
    for name, m in (("box", trimesh.creation.box((10, 20, 30))),
                    ("icosphere", trimesh.creation.icosphere(3, 12.5)),
                    ("cylinder", trimesh.creation.cylinder(7.0, 4.0, sections=40)),
                    ("torus", trimesh.creation.torus(20, 7))):
        tri = np.asarray(m.triangles, float) + rng.uniform(-100, 100, 3)
        out[name] = tri
        out[name + " shuffled"] = tri[rng.permutation(len(tri))]
    box = out["box"]
    out["box, one face missing"] = box[1:]
    out["box, one face twice"] = np.concatenate([box, box[:1]])
    out["box, a degenerate face"] = np.concatenate([box, np.repeat(box[:1, :1], 3, axis=1)])
    near = box.copy()
    near[0, 0] += 3e-9   # rounds to the same 1e-8 mm: merged
    near[1, 1] += 4e-8   # does not: a crack
    out["box, corners 3e-9 and 4e-8 mm off"] = near
    out["two boxes"] = np.concatenate([box, box + 50.0])
    return out


@pytest.mark.parametrize("name", list(_cases()))
def test_same_mesh_as_trimesh(name):
    tri = _cases()[name]
    ours, ref = Mesh.from_triangles(tri), _trimesh_of(tri)
    assert np.array_equal(ours.vertices, np.asarray(ref.vertices))
    assert np.array_equal(ours.faces, np.asarray(ref.faces))
    assert ours.is_watertight == ref.is_watertight
    assert ours.open_edge_count() == _open_edges_trimesh(ref)


def test_verdicts_are_the_expected_ones():
    c = _cases()
    assert Mesh.from_triangles(c["torus shuffled"]).is_watertight
    assert Mesh.from_triangles(c["two boxes"]).is_watertight
    assert Mesh.from_triangles(c["box, one face missing"]).open_edge_count() == 3
    assert not Mesh.from_triangles(c["box, one face twice"]).is_watertight
    assert not Mesh.from_triangles(c["box, a degenerate face"]).is_watertight
    assert not Mesh.from_triangles(c["box, corners 3e-9 and 4e-8 mm off"]).is_watertight
    # 8 corners of a box, 12 faces
    m = Mesh.from_triangles(c["box"])
    assert m.vertices.shape == (8, 3) and m.faces.shape == (12, 3)


@pytest.mark.skipif(not SHAPES.is_dir(), reason="PrusaSlicer shapes not installed")
@pytest.mark.parametrize("model,cell", [("bunny", 1.0), ("torus", 0.5), ("M3_hex_nut", 0.15),
                                        ("PLA_recycling_symbol", 0.35)])
def test_real_models_slice_as_with_trimesh(model, cell):
    tri = stl.read_triangles(SHAPES / f"{model}.stl")
    ours, ref = slicer.load_mesh(SHAPES / f"{model}.stl"), _trimesh_of(tri)
    assert np.array_equal(ours.vertices, np.asarray(ref.vertices))
    assert np.array_equal(ours.faces, np.asarray(ref.faces))
    a = slicer.slice_mesh(ours, cell, cell, -300.0)
    b = slicer.slice_mesh(ref, cell, cell, -300.0)
    assert a.point_count == b.point_count > 1000
    assert all(np.array_equal(x.ij, y.ij) and x.z_mm == y.z_mm for x, y in zip(a.layers, b.layers))
