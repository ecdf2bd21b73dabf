"""Discrete object symmetries and the bin dataset's label canonicalisation.

A symmetry group is a finite set of proper rotations ``S`` acting on the **right** of the
object-to-camera rotation: the poses ``R_cam_bin`` and ``R_cam_bin @ S`` look the same.
For a rectangular bin the group is ``{I, Rz(180 deg)}``; a square bin is ``cyclic_z(4)``.

Conventions: matrices act on column vectors, ``R_cam_bin`` maps bin-model coordinates to
camera coordinates, translations are in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BIN_SYMMETRY",
    "NO_SYMMETRY",
    "SymmetryGroup",
    "canonicalize_bin_rotation",
    "cyclic_z",
    "det_fix",
]


@dataclass(frozen=True)
class SymmetryGroup:
    """A finite group of proper rotations acting on the right of ``R_cam_obj``.

    Attributes:
        name: a short identifier stored in checkpoints (e.g. ``"c2z"``).
        elements: (K, 3, 3) float64 rotations; the identity first.
    """

    name: str
    elements: np.ndarray

    def __post_init__(self) -> None:
        els = np.asarray(self.elements, dtype=np.float64)
        if els.ndim != 3 or els.shape[1:] != (3, 3) or els.shape[0] < 1:
            raise ValueError(f"symmetry elements must be (K, 3, 3), got {els.shape}")
        if not np.allclose(els[0], np.eye(3)):
            raise ValueError("the first symmetry element must be the identity")
        for s in els:
            if not (np.allclose(s @ s.T, np.eye(3), atol=1e-9) and np.linalg.det(s) > 0):
                raise ValueError("every symmetry element must be a proper rotation")
        els.setflags(write=False)
        object.__setattr__(self, "elements", els)

    def __len__(self) -> int:
        return int(self.elements.shape[0])

    def equivalents(self, R: np.ndarray) -> np.ndarray:
        """All rotations equivalent to ``R``.

        Args:
            R: (..., 3, 3) rotations ``R_cam_obj``.

        Returns:
            (..., K, 3, 3): ``R @ S_k`` for every group element, the identity first.
        """
        R = np.asarray(R)
        return np.einsum("...ij,kjl->...kil", R, self.elements.astype(R.dtype, copy=False))

    def to_dict(self) -> dict[str, object]:
        """A JSON/checkpoint-friendly form; inverse of :meth:`from_dict`."""
        return {"name": self.name, "elements": self.elements.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> SymmetryGroup:
        return cls(name=str(d["name"]), elements=np.asarray(d["elements"], dtype=np.float64))


def cyclic_z(n: int) -> SymmetryGroup:
    """The cyclic group of ``n`` turns about the object's own z axis (``2*pi*k/n``)."""
    if n < 1:
        raise ValueError(f"cyclic_z needs n >= 1, got {n}")
    els = []
    for k in range(n):
        a = 2.0 * np.pi * k / n
        c, s = np.cos(a), np.sin(a)
        if n % 4 == 0 or n == 2:  # exact values for the common cases
            c, s = round(c), round(s)
        els.append(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    return SymmetryGroup(name=f"c{n}z" if n > 1 else "none", elements=np.stack(els))


NO_SYMMETRY = cyclic_z(1)
"""The trivial group {I}."""

BIN_SYMMETRY = cyclic_z(2)
"""A rectangular bin: ``R ~ R @ diag(-1, -1, 1)`` (180 deg about the bin's z axis)."""


def det_fix(T: np.ndarray) -> tuple[np.ndarray, bool]:
    """Make a left-handed annotation right-handed, as all work on the bin dataset does.

    Args:
        T: (4, 4) transform bin -> camera (mm) whose rotation may have det = -1.

    Returns:
        ``(T_fixed, fixed)``: a copy with the second rotation column (the bin's y axis)
        negated when ``det(R) < 0``, and whether that was done.
    """
    T = np.array(T, dtype=np.float64, copy=True)
    if T.shape != (4, 4):
        raise ValueError(f"det_fix expects a (4, 4) transform, got {T.shape}")
    if np.linalg.det(T[:3, :3]) < 0:
        T[:3, 1] *= -1.0
        return T, True
    return T, False


def canonicalize_bin_rotation(R: np.ndarray) -> np.ndarray:
    """The bin dataset's canonical representative of ``{R, R @ diag(-1, -1, 1)}``.

    The rule of the bin paper: if ``R[0, 1] < 0`` (the camera-x component of the bin's y
    axis), negate columns 0 and 1. Apply after :func:`det_fix`.

    Args:
        R: (..., 3, 3) proper rotations ``R_cam_bin``.

    Returns:
        (..., 3, 3) the canonical rotations (a new array; same dtype).
    """
    R = np.array(R, copy=True)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"expected (..., 3, 3) rotations, got {R.shape}")
    flip = R[..., 0, 1] < 0
    R[flip, :, 0] *= -1
    R[flip, :, 1] *= -1
    return R
