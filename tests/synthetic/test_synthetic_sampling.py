"""Rotation arithmetic of the generator against scipy (the oracle) and the reference formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synthetic.sampling import (
    euler_xyz_to_rotmat,
    fibonacci_sphere,
    geodesic_deg,
    nearest_rotation_deg,
    rotmat_to_unitquat,
    rotvec_to_rotmat,
    sample_euler_xyz,
    sample_haar,
    shortest_arc_rotmat,
)


@pytest.fixture
def rots():
    return Rotation.random(300, random_state=1)


def test_euler_is_blender_xyz_mode():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 2 * np.pi, size=(200, 3))
    R = euler_xyz_to_rotmat(a)
    # Blender XYZ = extrinsic x, then y, then z: R = Rz(γ)·Ry(β)·Rx(α).
    np.testing.assert_allclose(R, Rotation.from_euler("xyz", a).as_matrix(), atol=1e-14)
    x, y, z = (Rotation.from_rotvec(np.eye(3)[i] * a[0, i]).as_matrix() for i in range(3))
    np.testing.assert_allclose(R[0], z @ y @ x, atol=1e-14)


def test_rotvec_and_quaternion_match_scipy(rots):
    v = rots.as_rotvec()
    v[0] = 0.0
    v[1] = [1e-9, 0, 0]
    np.testing.assert_allclose(rotvec_to_rotmat(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-13)
    q = rotmat_to_unitquat(rots.as_matrix())
    q_ref = rots.as_quat()  # (x, y, z, w)
    q_ref *= np.sign(q_ref[:, 3:4])
    np.testing.assert_allclose(q, q_ref, atol=1e-12)
    # The four Shepperd branches: 180° about x, y, z and the identity.
    special = np.stack([np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    q = rotmat_to_unitquat(np.concatenate([special, np.eye(3)[None]]))
    np.testing.assert_allclose(np.abs(q), np.eye(4), atol=1e-15)


def test_geodesic_matches_scipy_including_small_and_half_turn_angles(rots):
    a, b = rots[:150], rots[150:]
    expected = np.degrees((a.inv() * b).magnitude())
    np.testing.assert_allclose(geodesic_deg(a.as_matrix(), b.as_matrix()), expected, atol=1e-10)
    R = rots.as_matrix()[:3]
    tiny = R @ Rotation.from_rotvec([1e-9, 0, 0]).as_matrix()
    np.testing.assert_allclose(geodesic_deg(R, tiny), np.degrees(1e-9), rtol=1e-5)
    half = R @ Rotation.from_rotvec([0, np.pi - 1e-7, 0]).as_matrix()
    np.testing.assert_allclose(geodesic_deg(R, half), np.degrees(np.pi - 1e-7), rtol=1e-9)


def test_nearest_rotation_equals_brute_force(rots):
    q, ref = rots[:40], Rotation.random(500, random_state=2)
    dist, idx = nearest_rotation_deg(q.as_matrix(), ref.as_matrix(), chunk=7)
    all_pairs = np.degrees(np.stack([(ref.inv() * r).magnitude() for r in q]))  # (40, 500)
    np.testing.assert_array_equal(idx, all_pairs.argmin(1))
    np.testing.assert_allclose(dist, all_pairs.min(1), atol=1e-9)
    with pytest.raises(ValueError, match="empty"):
        nearest_rotation_deg(q.as_matrix(), np.zeros((0, 3, 3)))


def test_shortest_arc():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    R = shortest_arc_rotmat(a, b)
    an, bn = (
        a / np.linalg.norm(a, axis=1, keepdims=True),
        b / np.linalg.norm(b, axis=1, keepdims=True),
    )
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, an), bn, atol=1e-12)
    angle = np.degrees(np.arccos(np.clip((an * bn).sum(1), -1, 1)))
    np.testing.assert_allclose(geodesic_deg(R, np.eye(3)), angle, atol=1e-9)  # the smallest
    # The big-hole centre: (1,0,0) -> (0,-1,0) is -90° about z.
    R0 = shortest_arc_rotmat(np.array([1.0, 0, 0]), np.array([0.0, -1, 0]))
    np.testing.assert_allclose(
        R0, Rotation.from_euler("z", -90, degrees=True).as_matrix(), atol=1e-15
    )
    # Identical and opposite directions.
    np.testing.assert_allclose(shortest_arc_rotmat(an[0], an[0]), np.eye(3), atol=1e-12)
    Rop = shortest_arc_rotmat(an[0], -an[0])
    np.testing.assert_allclose(Rop @ an[0], -an[0], atol=1e-12)
    assert geodesic_deg(Rop, np.eye(3)) == pytest.approx(180.0)


def test_fibonacci_points_are_the_reference_formula():
    n = 20
    expected = []
    for i in range(n):  # written out as in the reference, with math, not numpy
        y = i * (2 / n) - 1 + 1 / n
        r = math.sqrt(1 - y * y)
        phi = i * math.pi * (3 - math.sqrt(5))
        expected.append((math.cos(phi) * r, y, math.sin(phi) * r))
    np.testing.assert_allclose(fibonacci_sphere(n), expected, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(fibonacci_sphere(77), axis=1), 1.0, atol=1e-15)
    with pytest.raises(ValueError):
        fibonacci_sphere(0)


def test_samplers_are_rotations_and_deterministic():
    for sample in (sample_euler_xyz, sample_haar):
        R = sample(np.random.default_rng(5), 1000)
        np.testing.assert_allclose(
            R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
        )
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
        np.testing.assert_array_equal(R, sample(np.random.default_rng(5), 1000))
    # Haar is uniform: the rotation angle has density (1 - cos θ)/π, mean π/2 + 2/π.
    theta = np.radians(geodesic_deg(sample_haar(np.random.default_rng(6), 20000), np.eye(3)))
    assert theta.mean() == pytest.approx(np.pi / 2 + 2 / np.pi, abs=0.02)
    # The Euler sampler is not: its first column piles up at the poles z = ±1.
    z = np.abs(sample_euler_xyz(np.random.default_rng(6), 20000)[:, 2, 0])
    assert (z > 0.9).mean() > 0.2  # uniform on the sphere would give 0.1
