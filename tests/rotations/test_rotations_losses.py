"""Loss primitives: exact values, scipy oracle, invariances, finite gradients at 0 and pi."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from rotation_samples import random_rotations
from scipy.spatial.transform import Rotation

from binpose.rotations.conversions import rotvec_to_rotmat
from binpose.rotations.losses import chordal_sq, cross_entropy, geodesic_angle, l2, vector_angle

F64 = torch.float64


def _rot(axis, deg, dtype=F64):
    a = torch.tensor(axis, dtype=F64)
    return rotvec_to_rotmat(a / a.norm() * math.radians(deg)).to(dtype)


def test_geodesic_matches_scipy(dtype):
    A, B = random_rotations(500, seed=11), random_rotations(500, seed=12)
    ref = (Rotation.from_matrix(A).inv() * Rotation.from_matrix(B)).magnitude()
    got = geodesic_angle(torch.as_tensor(B, dtype=dtype), torch.as_tensor(A, dtype=dtype))
    tol = 2e-6 if dtype == torch.float32 else 1e-13
    torch.testing.assert_close(got, torch.as_tensor(ref, dtype=dtype), rtol=0, atol=tol)


@pytest.mark.parametrize("deg", [0.0, 1e-6, 1e-3, 1.0, 90.0, 179.0, 179.9, 179.9999, 180.0])
def test_geodesic_exact_values_near_0_and_180(deg):
    R = _rot([0.3, -0.2, 0.9], deg)
    theta = geodesic_angle(R, torch.eye(3, dtype=F64)).item()
    assert theta == pytest.approx(math.radians(deg), abs=1e-14)


def test_geodesic_is_bi_invariant(dtype):
    R1, R2, A, B = (
        torch.as_tensor(random_rotations(200, seed=s), dtype=dtype) for s in (13, 14, 15, 16)
    )
    d = geodesic_angle(R1, R2)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(geodesic_angle(A @ R1 @ B, A @ R2 @ B), d, rtol=0, atol=tol)
    torch.testing.assert_close(geodesic_angle(R2, R1), d, rtol=0, atol=tol)  # symmetric


@pytest.mark.parametrize("deg", [0.0, 1e-4, 90.0, 179.9, 180.0])
def test_geodesic_gradient_is_finite_and_unit_near_0_and_pi(deg, dtype):
    R_gt = _rot([1.0, 2.0, 3.0], 40.0, dtype)
    axis = torch.tensor([0.0, 0.6, 0.8], dtype=dtype)
    t = torch.tensor(math.radians(deg), dtype=dtype, requires_grad=True)
    R_pred = R_gt @ rotvec_to_rotmat(axis * t)
    theta = geodesic_angle(R_pred, R_gt)
    theta.backward()
    assert torch.isfinite(t.grad)
    if 0 < deg < 180 and not (dtype == torch.float32 and deg < 0.01):
        assert t.grad.item() == pytest.approx(1.0, abs=1e-3)  # d theta / d t = 1


def test_geodesic_of_zero_error_has_finite_gradient_wrt_matrices(dtype):
    R = torch.as_tensor(random_rotations(8, seed=17), dtype=dtype).requires_grad_(True)
    geodesic_angle(R, R.detach()).sum().backward()
    assert torch.isfinite(R.grad).all()


def test_acos_form_would_fail_where_atan2_does_not():
    """The paper's acos formula has NaN/inf gradients at 0 error; ours is finite."""
    R = torch.eye(3, dtype=F64, requires_grad=True)
    naive = torch.acos(((R.diagonal().sum() - 1) / 2).clamp(-1, 1))
    naive.backward()
    assert not torch.isfinite(R.grad).all() or R.grad.abs().sum() == 0
    R2 = torch.eye(3, dtype=F64, requires_grad=True)
    geodesic_angle(R2, torch.eye(3, dtype=F64)).backward()
    assert torch.isfinite(R2.grad).all()


def test_vector_angle_values_and_scale_invariance(dtype):
    u = torch.tensor([[1.0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0], [2, 0, 0]], dtype=dtype)
    v = torch.tensor([[1.0, 0, 0], [0, 3, 0], [-1, 0, 0], [1, 0, 0], [1, 1e-4, 0]], dtype=dtype)
    expected = torch.tensor([0.0, math.pi / 2, math.pi, math.pi / 4, 1e-4], dtype=dtype)
    torch.testing.assert_close(vector_angle(u, v), expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(vector_angle(7 * u, 0.1 * v), vector_angle(u, v))
    # no overflow or underflow: huge and tiny vectors give the same angles
    for scale in (1e30, 1e-30):
        torch.testing.assert_close(vector_angle(scale * u, v), vector_angle(u, v))


def test_vector_angle_zero_vector_counts_as_90_degrees_with_zero_gradient():
    u = torch.zeros(2, 3, requires_grad=True)
    v = torch.tensor([[1.0, 0, 0], [0, 0, 0]])
    a = vector_angle(u, v)
    torch.testing.assert_close(a, torch.full((2,), math.pi / 2))
    a.sum().backward()
    assert torch.equal(u.grad, torch.zeros(2, 3))


@pytest.mark.parametrize("deg", [0.0, 179.9, 180.0])
def test_vector_angle_gradient_finite_when_parallel_or_opposite(deg, dtype):
    v = torch.tensor([0.2, 0.3, -0.9], dtype=dtype)
    u = (_rot([1.0, 0, 0.2], deg, dtype) @ v).detach().requires_grad_(True)
    vector_angle(u, v).backward()
    assert torch.isfinite(u.grad).all()


def test_l2_and_chordal():
    y = torch.tensor([[1.0, 2.0, 3.0]])
    assert l2(y, torch.zeros(1, 3)).item() == 14.0
    for deg in (0.0, 30.0, 180.0):
        R = _rot([0.0, 1.0, 1.0], deg)
        val = chordal_sq(R, torch.eye(3, dtype=F64)).item()
        assert val == pytest.approx(8 * math.sin(math.radians(deg) / 2) ** 2, abs=1e-12)
    with pytest.raises(ValueError, match="equal last sizes"):
        l2(torch.zeros(2, 3), torch.zeros(2, 4))


def test_cross_entropy_index_and_probability_targets_agree():
    g = torch.Generator().manual_seed(18)
    logits = torch.randn(4, 5, 7, generator=g)
    k = torch.randint(0, 7, (4, 5), generator=g)
    by_index = cross_entropy(logits, k)
    by_prob = cross_entropy(logits, torch.nn.functional.one_hot(k, 7).float())
    torch.testing.assert_close(by_index, by_prob)
    manual = -torch.log_softmax(logits, -1).gather(-1, k[..., None])[..., 0]
    torch.testing.assert_close(by_index, manual)
    assert cross_entropy(torch.zeros(3, 360), torch.zeros(3, dtype=torch.long))[0].item() == (
        pytest.approx(np.log(360))
    )
    with pytest.raises(ValueError, match="class targets"):
        cross_entropy(logits, k[:, :2])
