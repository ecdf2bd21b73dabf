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
    "SYMMETRY_LOSSES",
    "SymmetryGroup",
    "canonicalize_bin_rotation",
    "cyclic_z",
    "det_fix",
]

SYMMETRY_LOSSES = ("canonical", "min")
"""How a symmetric object's rotation loss is taken (``binpose train --symmetry-loss``):
against the canonical label, or the smallest over the label's symmetric equivalents
(:func:`binpose.rotations.losses.symmetric_loss_per_sample`)."""


@dataclass(frozen=True, eq=False)
class SymmetryGroup:
    """A finite group of proper rotations acting on the right of ``R_cam_obj``.

    Validated on construction: (K, 3, 3) proper rotations, the identity first, closed
    under products (a group, so that "the minimum error over the group" is well defined).
    Two groups are equal when their names and elements agree (to 1e-9); groups are
    hashable (by name), so they can be dataclass defaults and dictionary keys.

    Attributes:
        name: a short identifier stored in checkpoints (e.g. ``"c2z"``).
        elements: (K, 3, 3) float64 rotations, read-only; the identity first.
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
        for a in els:
            for b in els:
                if not np.abs(els - a @ b).reshape(len(els), -1).max(axis=1).min() < 1e-6:
                    raise ValueError(
                        f"symmetry elements of {self.name!r} are not a group: a product of two "
                        "elements is not in the set"
                    )
        els = els.copy()
        els.setflags(write=False)
        object.__setattr__(self, "elements", els)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SymmetryGroup):
            return NotImplemented
        return (
            self.name == other.name
            and self.elements.shape == other.elements.shape
            and bool(np.allclose(self.elements, other.elements, atol=1e-9))
        )

    def __hash__(self) -> int:
        return hash((self.name, len(self)))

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
        if R.ndim < 2 or R.shape[-2:] != (3, 3):
            raise ValueError(f"expected (..., 3, 3) rotations, got {R.shape}")
        dtype = np.result_type(R.dtype, np.float32)
        return np.einsum(
            "...ij,kjl->...kil", R.astype(dtype, copy=False), self.elements.astype(dtype)
        )

    def to_dict(self) -> dict[str, object]:
        """A JSON/checkpoint-friendly form; inverse of :meth:`from_dict`."""
        return {"name": self.name, "elements": self.elements.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> SymmetryGroup:
        """Rebuild a group from :meth:`to_dict` output.

        Raises:
            ValueError: when a key is missing or the elements are not a group of rotations.
        """
        if not isinstance(d, dict) or "name" not in d or "elements" not in d:
            got = sorted(d) if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"a symmetry group needs 'name' and 'elements', got {got}")
        try:
            elements = np.asarray(d["elements"], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"symmetry elements are not numeric: {exc}") from exc
        return cls(name=str(d["name"]), elements=elements)


def cyclic_z(n: int) -> SymmetryGroup:
    """The cyclic group of ``n`` turns about the object's own z axis (``2*pi*k/n``).

    ``cyclic_z(2)`` is a rectangular bin, ``cyclic_z(4)`` a square one, ``cyclic_z(1)``
    no symmetry. Entries within 1e-12 of -1, 0 or 1 are snapped to them, so the quarter
    turns are exact.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"cyclic_z needs an integer n >= 1, got {n!r}")
    els = []
    for k in range(n):
        a = 2.0 * np.pi * k / n
        c, s = np.cos(a), np.sin(a)
        c, s = (float(np.round(v)) if abs(v - np.round(v)) < 1e-12 else v for v in (c, s))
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
    axis), negate columns 0 and 1. Apply after :func:`det_fix`. Where the rule cannot
    decide (``R[0, 1] == 0`` exactly, e.g. axis-aligned synthetic poses) the signs of
    ``R[0, 0]``, then ``R[1, 1]``, then ``R[1, 0]`` decide the same way, so that ``R`` and
    ``R @ diag(-1, -1, 1)`` always map to one representative.

    Args:
        R: (..., 3, 3) proper rotations ``R_cam_bin``.

    Returns:
        (..., 3, 3) the canonical rotations (a new array; same dtype).
    """
    R = np.array(R, copy=True)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"expected (..., 3, 3) rotations, got {R.shape}")
    flip = np.zeros(R.shape[:-2], dtype=bool)
    undecided = np.ones(R.shape[:-2], dtype=bool)
    for i, j in ((0, 1), (0, 0), (1, 1), (1, 0)):
        flip |= undecided & (R[..., i, j] < 0)
        undecided &= R[..., i, j] == 0
    R[flip, :, 0] *= -1
    R[flip, :, 1] *= -1
    return R
