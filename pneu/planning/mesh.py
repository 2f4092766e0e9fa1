"""A triangle mesh as the slicer needs it: merged vertices, faces, and the watertight check.

STL stores every triangle with its own three vertices; a closed surface needs them shared. Vertices
are merged when their coordinates agree after rounding to 1e-8 mm (x 1e8, rounded half to even, as
int64): the same rule, the same first-occurrence vertex order and the same face indices as trimesh's
``Trimesh(process=True)`` (tests/planning/test_mesh.py compares them), done here in a few numpy
calls so that planning an STL does not import a mesh library and scipy (~1 s and ~70 MB at start-up).

Watertight: every edge (an unordered pair of merged vertex indices) belongs to exactly two faces.
Degenerate triangles are kept as they are: one with two merged corners has an edge from a vertex to
itself, which no other face shares, so such a mesh is reported as not watertight rather than silently
repaired.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MERGE_DIGITS = 8  # vertices within 1e-8 mm are one vertex


@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3) float64 mm
    faces: np.ndarray     # (F, 3) int64 indices into vertices

    @classmethod
    def from_triangles(cls, tri: np.ndarray) -> "Mesh":
        """(F, 3, 3) triangle corners -> a mesh with the corners merged (first occurrence kept)."""
        flat = np.ascontiguousarray(np.asarray(tri, dtype=np.float64).reshape(-1, 3))
        q = np.ascontiguousarray((flat * 10 ** MERGE_DIGITS).round().astype(np.int64))
        # one lexicographic sort of the quantised rows gives the groups of equal corners
        order = np.lexsort((q[:, 2], q[:, 1], q[:, 0]))
        qs = q[order]
        new_group = np.ones(len(qs), dtype=bool)
        new_group[1:] = (qs[1:] != qs[:-1]).any(axis=1)
        group_sorted = np.cumsum(new_group) - 1
        group = np.empty(len(q), dtype=np.int64)
        group[order] = group_sorted
        # each group's first corner in file order (lexsort is stable, so a group's first sorted member is it)
        first = order[new_group]
        # number the groups by first occurrence in the file
        by_first = np.argsort(first, kind="stable")
        rank = np.empty(len(first), dtype=np.int64)
        rank[by_first] = np.arange(len(first))
        return cls(flat[first[by_first]], rank[group].reshape(-1, 3))

    def edge_counts(self) -> np.ndarray:
        """How many faces share each distinct edge."""
        e = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        lo, hi = e.min(axis=1), e.max(axis=1)
        _, counts = np.unique(lo * np.int64(len(self.vertices)) + hi, return_counts=True)
        return counts

    @property
    def is_watertight(self) -> bool:
        return len(self.faces) > 0 and bool((self.edge_counts() == 2).all())

    def open_edge_count(self) -> int:
        """Edges not shared by exactly two faces (open or non-manifold)."""
        return int((self.edge_counts() != 2).sum())
