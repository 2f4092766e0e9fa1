#!/usr/bin/env python3
"""The meshes the test G-code was sliced from (run from this directory; see README.md)."""

import numpy as np
import trimesh


def l_bracket(height_mm=1.5):
    # L outline 30 x 20 mm, 6 mm wide legs; fan triangulation from the convex corner (0, 0).
    outline = np.array([(0, 0), (30, 0), (30, 6), (6, 6), (6, 20), (0, 20)], float)
    caps = [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)]
    n = len(outline)
    verts = np.vstack([np.column_stack([outline, np.zeros(n)]), np.column_stack([outline, np.full(n, height_mm)])])
    faces = [(a, c, b) for a, b, c in caps] + [(a + n, b + n, c + n) for a, b, c in caps]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    mesh = trimesh.Trimesh(verts, faces, process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


plate = trimesh.creation.box(extents=(20, 20, 2))
plate.apply_translation((0, 0, 1))
plate.export("plate_20x20x2.stl")
l_bracket().export("lbracket_30x20x1p5.stl")
disc = trimesh.creation.cylinder(radius=8, height=1.5, sections=48)
disc.apply_translation((0, 0, 0.75))
disc.export("disc_r8x1p5.stl")
