"""The five-box object: dimensions, a clean outward surface, and no rotational symmetry."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from synthetic.geometry import BOXES, box_volumes, object_mesh, signed_volume


@pytest.fixture(scope="module")
def mesh():
    return object_mesh()


def _inside(points: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N,) bool: inside the union of the boxes (open boxes)."""
    p = points[:, None, :]
    lo, hi = BOXES[None, :, 0::2], BOXES[None, :, 1::2]
    return ((p > lo) & (p < hi)).all(-1).any(-1)


def test_boxes_are_the_reference_table():
    assert BOXES.shape == (5, 6)
    np.testing.assert_array_equal(BOXES[0], [-1, 1, -1, 1, -1, 1])
    assert BOXES[3, 1] == 5.184705 and BOXES[4, 5] == 2.785908 and BOXES[1, 3] == 2.930255


def test_volume_is_sum_of_box_volumes(mesh):
    expected = 8 + 2 * 1.930255 * 2 + 2.499861 * 1.930255 * 2
    expected += 1.684844 * 1.930255 * 2 + 2.499861 * 1.930255 * 1.785908
    assert box_volumes().sum() == pytest.approx(expected, rel=1e-12)
    # The surface mesh (shared faces removed) encloses exactly the union's volume.
    assert signed_volume(mesh) == pytest.approx(expected, rel=1e-12)


def test_boxes_do_not_overlap():
    for a, b in itertools.combinations(BOXES, 2):
        overlap = [min(a[2 * k + 1], b[2 * k + 1]) - max(a[2 * k], b[2 * k]) for k in range(3)]
        assert min(overlap) <= 0  # touching at most


def test_bounding_box(mesh):
    np.testing.assert_allclose(mesh.vertices.min(0), [-1, -1, -1])
    np.testing.assert_allclose(mesh.vertices.max(0), [5.184705, 2.930255, 2.785908])


def test_surface_is_22_outer_rectangles_with_outward_normals(mesh):
    assert len(mesh.triangles) == 44 and mesh.face_ids.max() == 21
    c = mesh.triangle_corners
    cross = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    # Winding agrees with the stored normal (counter-clockwise seen from outside).
    np.testing.assert_allclose(cross / np.linalg.norm(cross, axis=1, keepdims=True), mesh.normals)
    centroid = c.mean(1)
    assert not _inside(centroid + 1e-6 * mesh.normals).any()  # outside just beyond
    assert _inside(centroid - 1e-6 * mesh.normals).all()  # inside just behind
    # Surface area: every box face minus the 8 shared ones (4 pairs).
    d = BOXES[:, 1::2] - BOXES[:, 0::2]
    total = 2 * (d[:, 0] * d[:, 1] + d[:, 1] * d[:, 2] + d[:, 0] * d[:, 2]).sum()
    shared = 2 * (4.0 + 1.930255 * 2 + 1.930255 * 2 + 2.499861 * 1.930255)
    assert mesh.triangle_areas.sum() == pytest.approx(total - shared, rel=1e-12)


def _solid_centroid() -> np.ndarray:
    v = box_volumes()
    centres = (BOXES[:, 0::2] + BOXES[:, 1::2]) / 2
    return (v[:, None] * centres).sum(0) / v.sum()


def _vertex_set_invariant(vertices: np.ndarray, R: np.ndarray, centre: np.ndarray) -> bool:
    moved = (vertices - centre) @ R.T + centre
    d = np.linalg.norm(moved[:, None] - vertices[None], axis=-1)
    return bool((d.min(1) < 1e-6).all())


def test_no_axis_aligned_rotation_maps_the_vertices_onto_themselves(mesh):
    centre = _solid_centroid()  # a symmetry of the solid fixes its centroid
    rotations = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            R[range(3), perm] = signs
            if np.linalg.det(R) > 0:
                rotations.append(R)
    assert len(rotations) == 24
    invariant = [R for R in rotations if _vertex_set_invariant(mesh.vertices, R, centre)]
    assert len(invariant) == 1 and np.allclose(invariant[0], np.eye(3))
    # The check can succeed: a single box is invariant under all 24.
    box = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    assert all(_vertex_set_invariant(box, R, np.zeros(3)) for R in rotations)


def test_no_rotation_at_all_maps_the_solid_onto_itself():
    """A proof, not a sample: a rotational symmetry fixes the centroid and commutes with the
    inertia tensor; with three distinct principal moments it can only be a half-turn about a
    principal axis, and none of the three maps the solid onto itself."""
    rng = np.random.default_rng(0)
    lo, hi = BOXES[:, 0::2].min(0), BOXES[:, 1::2].max(0)
    pts = rng.uniform(lo, hi, size=(400_000, 3))
    pts = pts[_inside(pts)]
    centre = _solid_centroid()
    np.testing.assert_allclose(pts.mean(0), centre, atol=0.02)
    # Exact second-moment matrix S = ∫ r rᵀ dV about the centroid (boxes + parallel axes);
    # the inertia tensor tr(S)·I - S has the same eigenvectors.
    dims, vol = BOXES[:, 1::2] - BOXES[:, 0::2], box_volumes()
    d = (BOXES[:, 0::2] + BOXES[:, 1::2]) / 2 - centre
    S = sum(
        v / 12 * np.diag(a**2) + v * np.outer(x, x) for a, v, x in zip(dims, vol, d, strict=True)
    )
    q = pts - centre
    np.testing.assert_allclose(q.T @ q / len(q) * vol.sum(), S, atol=0.05 * np.abs(S).max())
    moments, axes = np.linalg.eigh(S)
    assert np.diff(moments).min() > 0.05 * moments.max()  # clearly distinct
    for k in range(3):
        half_turn = 2 * np.outer(axes[:, k], axes[:, k]) - np.eye(3)
        moved = q[:2000] @ half_turn.T + centre
        assert _inside(moved).mean() < 0.9  # many points leave the solid
