"""Small triangle meshes as numpy arrays, and the rigid transforms that place them.

The simulator composes its scenes from boxes and prisms. Building them as plain
``(V, 3)`` / ``(T, 3)`` arrays keeps the composition cheap and exact (no per-part open3d
objects); open3d only enters where its C++ is worth it: ray casting
(:mod:`data_tools.simulator.scanner`) and STL output (:meth:`TriMesh.to_open3d`).

Conventions: matrices act on column vectors; ``T_a_b`` maps frame-``b`` coordinates to
frame ``a``; lengths in millimetres; triangles are wound counter-clockwise seen from
outside, so their right-hand normals point out of the solid.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from binpose.bins.mesh import TriMesh, box_mesh
from binpose.transforms import rt_to_transform

__all__ = [
    "TriMesh",
    "box_mesh",
    "look_at",
    "make_transform",
    "prism_mesh",
    "rot_x",
    "rot_y",
    "rot_z",
]


def prism_mesh(radius: float, height: float, sides: int = 16) -> TriMesh:
    """A closed regular prism (a cylinder for many ``sides``) on z = 0 .. ``height``, mm."""
    if radius <= 0 or height <= 0 or sides < 3:
        raise ValueError(f"prism needs radius, height > 0 and sides >= 3, got {radius, height}")
    a = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    bottom = np.column_stack([ring, np.zeros(sides)])
    top = np.column_stack([ring, np.full(sides, float(height))])
    verts = np.concatenate([bottom, top, [[0.0, 0.0, 0.0], [0.0, 0.0, float(height)]]])
    i = np.arange(sides)
    j = (i + 1) % sides
    cb, ct = 2 * sides, 2 * sides + 1
    sides_tris = np.concatenate(
        [np.stack([i, j, j + sides], 1), np.stack([i, j + sides, i + sides], 1)]
    )
    caps = np.concatenate(
        [
            np.stack([np.full(sides, cb), j, i], 1),
            np.stack([np.full(sides, ct), i + sides, j + sides], 1),
        ]
    )
    return TriMesh(verts, np.concatenate([sides_tris, caps]))


def rot_x(angle_rad: float) -> np.ndarray:
    """(3, 3) rotation about x by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """(3, 3) rotation about y by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """(3, 3) rotation about z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_transform(R: np.ndarray | None = None, t: Iterable[float] | None = None) -> np.ndarray:
    """(4, 4) float64 rigid transform from a (3, 3) rotation and a (3,) translation (mm)
    (:func:`binpose.transforms.rt_to_transform`; either part may be left out)."""

    return rt_to_transform(
        np.eye(3) if R is None else R,
        np.zeros(3) if t is None else np.asarray(list(t), dtype=np.float64),
    )


def look_at(eye: np.ndarray, target: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """The camera pose ``T_world_cam`` of a camera at ``eye`` looking at ``target``.

    Camera convention (OpenCV, as the scanner's XYZ images): x right, y down, z along the
    view. ``roll_rad`` turns the camera about its own z axis.

    Args:
        eye: (3,) camera centre in the world frame, mm.
        target: (3,) point the optical axis passes through, world frame, mm.
        roll_rad: roll about the optical axis, radians.

    Returns:
        (4, 4) float64 ``T_world_cam`` (camera -> world).
    """
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    z = target - eye
    norm = np.linalg.norm(z)
    if norm < 1e-9:
        raise ValueError("look_at needs eye != target")
    z = z / norm
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ rot_z(roll_rad)
    return make_transform(R, eye)
