"""The benchmark object: five axis-aligned boxes glued together, as one closed surface.

Coordinates are the reference's (``cube-benchmark.md``), in object units; the rotation
centre is the origin, the centre of the first box. Boxes that touch share whole faces
(box 1|2, 2|3, 3|4 and 3|5 meet face to face with identical extents), so the outer
surface is the 30 box faces minus the 8 shared ones: 22 rectangles, 44 triangles, every
triangle wound counter-clockwise seen from outside (outward normals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BOXES", "ObjectMesh", "box_volumes", "object_mesh", "signed_volume"]

#: The five boxes, one row per box: (x_min, x_max, y_min, y_max, z_min, z_max).
BOXES: np.ndarray = np.array(
    [
        [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0],
        [-1.0, 1.0, 1.0, 2.930255, -1.0, 1.0],
        [1.0, 3.499861, 1.0, 2.930255, -1.0, 1.0],
        [3.499861, 5.184705, 1.0, 2.930255, -1.0, 1.0],
        [1.0, 3.499861, 1.0, 2.930255, 1.0, 2.785908],
    ],
    dtype=np.float64,
)
BOXES.setflags(write=False)


@dataclass(frozen=True)
class ObjectMesh:
    """The object's outer surface as a triangle mesh (object frame, object units).

    Attributes:
        vertices: (V, 3) float64 corner points.
        triangles: (T, 3) int32 vertex indices, counter-clockwise seen from outside.
        normals: (T, 3) float64 outward unit normals, one per triangle.
        face_ids: (T,) int32 index of the rectangle (0..21) each triangle belongs to.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    face_ids: np.ndarray

    @property
    def triangle_corners(self) -> np.ndarray:
        """(T, 3, 3) float64: the three corner points of every triangle."""
        return self.vertices[self.triangles]

    @property
    def triangle_areas(self) -> np.ndarray:
        """(T,) float64 triangle areas in object units²."""
        c = self.triangle_corners
        return 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)


def _box_faces(box: np.ndarray) -> list[tuple[int, float, np.ndarray]]:
    """The six faces of one box as (axis, signed side, (4, 3) corners, CCW from outside)."""
    x0, x1, y0, y1, z0, z1 = box
    faces = []
    # For each face: the normal axis, the side (-1 or +1) and the corners in an order
    # whose right-hand rule gives the outward normal.
    faces.append((0, -1.0, np.array([[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]])))
    faces.append((0, +1.0, np.array([[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]])))
    faces.append((1, -1.0, np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]])))
    faces.append((1, +1.0, np.array([[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]])))
    faces.append((2, -1.0, np.array([[x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]])))
    faces.append((2, +1.0, np.array([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])))
    return faces


def _face_key(corners: np.ndarray) -> tuple[float, ...]:
    """An orientation-free key for a rectangle: its sorted corners, rounded."""
    return tuple(np.round(np.sort(corners, axis=0), 9).ravel().tolist())


def object_mesh(boxes: np.ndarray = BOXES) -> ObjectMesh:
    """Build the outer surface of the union of ``boxes``.

    Args:
        boxes: (B, 6) float rows (x_min, x_max, y_min, y_max, z_min, z_max). Boxes may
            touch only along whole, identical faces (true for :data:`BOXES`); such shared
            faces are interior and dropped.

    Returns:
        The :class:`ObjectMesh` (vertices de-duplicated).
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 6:
        raise ValueError(f"boxes must have shape (B, 6), got {boxes.shape}")
    all_faces = [face for box in boxes for face in _box_faces(box)]
    keys = [_face_key(c) for _, _, c in all_faces]
    counts: dict[tuple[float, ...], int] = {}
    for k in keys:
        counts[k] = counts.get(k, 0) + 1
    outer = [f for f, k in zip(all_faces, keys, strict=True) if counts[k] == 1]

    corners = np.stack([c for _, _, c in outer])  # (F, 4, 3)
    vertices, inverse = np.unique(np.round(corners.reshape(-1, 3), 9), axis=0, return_inverse=True)
    quad = inverse.reshape(-1, 4)
    triangles = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]], axis=0).astype(np.int32)
    face_ids = np.concatenate([np.arange(len(outer)), np.arange(len(outer))]).astype(np.int32)
    order = np.argsort(face_ids, kind="stable")
    triangles, face_ids = triangles[order], face_ids[order]

    normals = np.zeros((len(triangles), 3))
    for t, f in enumerate(face_ids):
        axis, side, _ = outer[f]
        normals[t, axis] = side
    return ObjectMesh(vertices=vertices, triangles=triangles, normals=normals, face_ids=face_ids)


def box_volumes(boxes: np.ndarray = BOXES) -> np.ndarray:
    """(B,) float64 volumes of the boxes (object units³)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    return (boxes[:, 1] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 2]) * (boxes[:, 5] - boxes[:, 4])


def signed_volume(mesh: ObjectMesh) -> float:
    """Volume enclosed by a closed, outward-wound triangle mesh (divergence theorem).

    Args:
        mesh: the mesh; triangles counter-clockwise seen from outside.

    Returns:
        The volume in object units³ (negative if the winding is inward).
    """
    c = mesh.triangle_corners
    return float(np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum() / 6.0)
