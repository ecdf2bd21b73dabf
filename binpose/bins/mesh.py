"""Small triangle meshes as numpy arrays (mm): the shape of a bin and of a scene's parts.

Building meshes as plain ``(V, 3)`` / ``(T, 3)`` arrays keeps composing them cheap and
exact (no per-part open3d objects); open3d only enters where its C++ is worth it: ray
casting and STL output (:meth:`TriMesh.to_open3d`).

Conventions: lengths in millimetres; triangles are wound counter-clockwise seen from
outside, so their right-hand normals point out of the solid.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from binpose._deps import import_open3d

__all__ = ["TriMesh", "box_mesh"]

# Vertex k of a box has x = bit 0, z = bit 1, y = bit 2 (open3d's create_box order); these
# 12 triangles (open3d's, outward-facing) index them.
_BOX_TRIANGLES = np.array(
    [
        [4, 7, 5],
        [4, 6, 7],
        [0, 2, 4],
        [2, 6, 4],
        [0, 1, 2],
        [1, 3, 2],
        [1, 5, 7],
        [1, 7, 3],
        [2, 3, 7],
        [2, 7, 6],
        [0, 4, 1],
        [1, 4, 5],
    ],
    dtype=np.int64,
)


@dataclass(frozen=True)
class TriMesh:
    """A triangle mesh in millimetres.

    Attributes:
        vertices: (V, 3) float64 vertex positions, mm.
        triangles: (T, 3) int64 vertex indices, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        t = np.asarray(self.triangles, dtype=np.int64).reshape(-1, 3)
        if t.size and (t.min() < 0 or t.max() >= len(v)):
            raise ValueError(f"triangle indices out of range for {len(v)} vertices")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(min, max)``, each (3,) mm: the axis-aligned bounding box."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def transformed(self, T: np.ndarray) -> TriMesh:
        """The mesh moved by the (4, 4) rigid transform ``T`` (new frame <- mesh frame)."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"expected a (4, 4) transform, got {T.shape}")
        return TriMesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.triangles)

    @staticmethod
    def merge(meshes: Iterable[TriMesh]) -> TriMesh:
        """One mesh holding all triangles of ``meshes`` (vertices are not welded)."""
        verts, tris, offset = [], [], 0
        for m in meshes:
            verts.append(m.vertices)
            tris.append(m.triangles + offset)
            offset += len(m.vertices)
        if not verts:
            return TriMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
        return TriMesh(np.concatenate(verts), np.concatenate(tris))

    def face_normals(self) -> np.ndarray:
        """(T, 3) float64 unit outward normals (right-hand rule on the winding)."""
        a, b, c = (self.vertices[self.triangles[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)

    def to_open3d(self) -> Any:
        """An ``open3d.geometry.TriangleMesh`` with triangle and vertex normals computed."""

        o3d = import_open3d()
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(self.vertices),
            o3d.utility.Vector3iVector(self.triangles.astype(np.int32)),
        )
        mesh.compute_triangle_normals()
        mesh.compute_vertex_normals()
        return mesh


def box_mesh(lo: Iterable[float], hi: Iterable[float]) -> TriMesh:
    """An axis-aligned box from corner ``lo`` (3,) to corner ``hi`` (3,), mm."""
    lo_a, hi_a = np.asarray(list(lo), dtype=np.float64), np.asarray(list(hi), dtype=np.float64)
    if lo_a.shape != (3,) or hi_a.shape != (3,) or np.any(hi_a <= lo_a):
        raise ValueError(f"a box needs lo < hi in every axis, got lo={lo_a}, hi={hi_a}")
    k = np.arange(8)
    bits = np.stack([k & 1, (k >> 2) & 1, (k >> 1) & 1], axis=1).astype(np.float64)  # x, y, z
    return TriMesh(lo_a + bits * (hi_a - lo_a), _BOX_TRIANGLES)
