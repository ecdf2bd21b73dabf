"""binpose.rotations.conversions: pinned test vectors, scipy/roma/kornia oracles, guards."""

from __future__ import annotations

import math

import numpy as np
import pytest
import roma
import torch
from rotation_samples import TOL, assert_so3, random_rotations
from scipy.spatial.transform import Rotation

from binpose.rotations import conversions as C

F64 = torch.float64

# The test vectors of docs rotations.md (float64, printed to 8 decimals).
RZ90 = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
VECTORS = {
    "identity": (np.eye(3), [1, 0, 0, 0, 1, 0], [1, 0, 0, 0.41421356, 0]),
    "Rz90": (np.array(RZ90), [0, 1, 0, -1, 0, 0], [0, 1, -0.41421356, 0, 0]),
    "rotvec": (
        Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix(),
        [0.9357548, 0.30293271, -0.18054008, -0.28316496, 0.95058062, 0.12733457],
        [0.9357548, 0.30293271, -0.09801129, 0.32902245, 0.0752391],
    ),
    "xyz30-45-60": (
        Rotation.from_euler("xyz", [30, 45, 60], degrees=True).as_matrix(),
        [0.35355339, 0.61237244, -0.70710678, -0.5732233, 0.73919892, 0.35355339],
        [0.35355339, 0.61237244, -0.12290637, 0.15849365, 0.12940952],
    ),
}
PRINTED = 6e-9  # half a unit of the 8th decimal, plus rounding


@pytest.mark.parametrize("key", list(VECTORS))
def test_pinned_6d_and_5d_vectors(key):
    R, v6, v5 = VECTORS[key]
    R = torch.as_tensor(R, dtype=F64)
    torch.testing.assert_close(
        C.rotmat_to_gs6d(R), torch.tensor(v6, dtype=F64), rtol=0, atol=PRINTED
    )
    torch.testing.assert_close(
        C.rotmat_to_stereo5d(R), torch.tensor(v5, dtype=F64), rtol=0, atol=PRINTED
    )
    # and back: both decodings give the rotation itself
    torch.testing.assert_close(C.gs6d_to_rotmat(torch.tensor(v6, dtype=F64)), R, rtol=0, atol=3e-8)
    torch.testing.assert_close(
        C.stereo5d_to_rotmat(torch.tensor(v5, dtype=F64)), R, rtol=0, atol=3e-8
    )


def test_pinned_quaternion_of_rotvec():
    q = C.rotmat_to_quat(C.rotvec_to_rotmat(torch.tensor([0.1, 0.2, 0.3], dtype=F64)))
    expected = torch.tensor([0.04970884, 0.09941769, 0.14912653, 0.98255098], dtype=F64)
    torch.testing.assert_close(q, expected, rtol=0, atol=PRINTED)


def test_stereo_scale_is_the_official_constant():
    assert C.STEREO_SCALE == pytest.approx((1 + math.sqrt(2), 1 + math.sqrt(2), math.sqrt(2)))


def test_conversions_match_scipy(dtype):
    R64 = random_rotations(200, seed=1)
    R = torch.as_tensor(R64, dtype=dtype)
    tol = dict(rtol=0, atol=50 * TOL[dtype])
    sc = Rotation.from_matrix(R64)
    q_sc = sc.as_quat()  # xyzw
    q_sc = np.where(q_sc[:, 3:] < 0, -q_sc, q_sc)
    torch.testing.assert_close(C.rotmat_to_quat(R), torch.as_tensor(q_sc, dtype=dtype), **tol)
    torch.testing.assert_close(C.quat_to_rotmat(torch.as_tensor(q_sc, dtype=dtype)), R, **tol)
    rv = torch.as_tensor(sc.as_rotvec(), dtype=dtype)
    torch.testing.assert_close(C.rotmat_to_rotvec(R), rv, **tol)
    torch.testing.assert_close(C.rotvec_to_rotmat(rv), R, **tol)
    eul = torch.as_tensor(sc.as_euler("ZYX"), dtype=dtype)
    torch.testing.assert_close(C.rotmat_to_euler_zyx(R), eul, **tol)
    torch.testing.assert_close(C.euler_zyx_to_rotmat(eul), R, **tol)


def test_euler_is_the_papers_equation():
    """eq. euler2matrix written out element by element, independent of scipy/roma."""
    g = torch.Generator().manual_seed(3)
    ang = (torch.rand(100, 3, generator=g, dtype=F64) - 0.5) * 4 * math.pi
    a, b, c = ang.unbind(-1)
    ca, sa, cb, sb, cg, sg = a.cos(), a.sin(), b.cos(), b.sin(), c.cos(), c.sin()
    R = C.euler_zyx_to_rotmat(ang)
    paper = {
        (0, 0): ca * cb,
        (0, 1): ca * sb * sg - cg * sa,
        (0, 2): sa * sg + ca * cg * sb,
        (1, 0): cb * sa,
        (1, 1): ca * cg + sa * sb * sg,
        (1, 2): cg * sa * sb - ca * sg,
        (2, 0): -sb,
        (2, 1): cb * sg,
        (2, 2): cb * cg,
    }
    for (i, j), v in paper.items():
        torch.testing.assert_close(R[:, i, j], v, rtol=0, atol=1e-15)
    # and it is Rz(alpha) Ry(beta) Rx(gamma) in scipy's intrinsic "ZYX"
    torch.testing.assert_close(
        R, torch.as_tensor(Rotation.from_euler("ZYX", ang.numpy()).as_matrix()), rtol=0, atol=1e-14
    )


def test_euler_round_trip_at_gimbal_lock(dtype):
    for beta in (90.0, -90.0):
        R = torch.as_tensor(
            Rotation.from_euler(
                "ZYX", [[25.0, beta, 70.0], [-120, beta, 10]], degrees=True
            ).as_matrix(),
            dtype=dtype,
        )
        ang = C.rotmat_to_euler_zyx(R)
        assert torch.isfinite(ang).all()
        torch.testing.assert_close(
            C.euler_zyx_to_rotmat(ang), R, rtol=0, atol=1e-3 if dtype == torch.float32 else 1e-7
        )


def test_gs6d_matches_roma_special_gramschmidt(dtype):
    g = torch.Generator().manual_seed(4)
    x = torch.randn(500, 6, generator=g, dtype=dtype)
    ref = roma.special_gramschmidt(torch.stack((x[:, :3], x[:, 3:]), dim=-1))
    torch.testing.assert_close(C.gs6d_to_rotmat(x), ref, rtol=0, atol=20 * TOL[dtype])


@pytest.mark.parametrize(
    "a1, a2",
    [
        ([0, 0, 0], [0, 0, 0]),
        ([0, 0, 0], [0, 1, 0]),
        ([2, 0, 0], [0, 0, 0]),
        ([1, 2, 3], [2, 4, 6]),  # parallel
        ([1, 2, 3], [-1, -2, -3]),  # antiparallel
        ([1, 2, 3], [1, 2, 3.0000001]),  # parallel within float32 noise
        ([1e-40, 0, 0], [0, 1e-40, 0]),  # subnormal in float32
        ([3e37, 1e37, 0], [0, 2e37, 1e37]),  # squares overflow float32
    ],
)
def test_gs6d_degenerate_inputs_decode_to_rotations(a1, a2, dtype):
    x = torch.tensor(a1 + a2, dtype=dtype)
    R = C.gs6d_to_rotmat(x)
    assert_so3(R, TOL[dtype])
    if any(a1):  # first column is the direction of a1 whenever a1 != 0
        a = torch.tensor(a1, dtype=torch.float64)
        torch.testing.assert_close(R[:, 0].double(), a / a.norm(), rtol=0, atol=TOL[dtype])


def test_gs6d_zero_input_is_identity():
    assert torch.equal(C.gs6d_to_rotmat(torch.zeros(6)), torch.eye(3))
    assert torch.equal(C.gs6d_to_rotmat(torch.tensor([1.0, 0, 0, 0, 0, 0])), torch.eye(3))


def _official_5d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """A line-by-line port of the official compute_rotation_matrix_from_ortho5d."""
    s = torch.tensor(C.STEREO_SCALE, dtype=x.dtype)
    a = x[:, 2:5] * s
    s2 = (a**2).sum(1)
    unproj = 2 * a / (s2 + 1)[:, None]
    u = torch.cat((((s2 - 1) / (s2 + 1))[:, None], unproj), dim=1)
    u = u / u[:, 1:].norm(dim=1, keepdim=True)
    b = torch.cat((x[:, :2], u), dim=1)
    return roma.special_gramschmidt(torch.stack((b[:, :3], b[:, 3:]), dim=-1))


def test_stereo5d_matches_the_official_code(dtype):
    g = torch.Generator().manual_seed(5)
    x = torch.randn(500, 5, generator=g, dtype=dtype)
    x = torch.cat((x, 0.01 * x[:50], 30 * x[:50]))  # both branches of the guarded form
    torch.testing.assert_close(
        C.stereo5d_to_rotmat(x), _official_5d_to_rotmat(x), rtol=0, atol=200 * TOL[dtype]
    )


def test_stereo5d_to_gs6d_returns_the_two_columns(rotations):
    six = C.stereo5d_to_gs6d(C.rotmat_to_stereo5d(rotations))
    torch.testing.assert_close(
        six, C.rotmat_to_gs6d(rotations), rtol=0, atol=100 * TOL[rotations.dtype]
    )


def test_stereo5d_pole_is_finite(dtype):
    for x in ([0.3, -0.2, 0, 0, 0], [0, 0, 0, 0, 0], [1, 1, 1e-30, 0, 0]):
        x = torch.tensor(x, dtype=dtype, requires_grad=True)
        R = C.stereo5d_to_rotmat(x)
        assert_so3(R.detach(), TOL[dtype])
        six = C.stereo5d_to_gs6d(x)
        (R.sum() + six.sum()).backward()
        assert torch.isfinite(six).all() and torch.isfinite(x.grad).all()


def test_matrix9d_is_the_nearest_rotation(dtype):
    g = torch.Generator().manual_seed(6)
    M = torch.randn(200, 3, 3, generator=g, dtype=torch.float64)
    U, _, Vt = np.linalg.svd(M.numpy())
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.stack([np.diag([1.0, 1.0, di]) for di in d])
    ref = torch.as_tensor(U @ D @ Vt, dtype=dtype)
    R = C.matrix9d_to_rotmat(M.to(dtype).reshape(200, 9))
    torch.testing.assert_close(R, ref, rtol=0, atol=1e-4 if dtype == torch.float32 else 1e-9)
    assert_so3(R, TOL[dtype] * 5)


def test_symmat10d_round_trip_and_gap(rotations):
    q = C.rotmat_to_quat(rotations)
    x = C.quat_to_symmat10d(q)
    q2 = C.symmat10d_to_quat(x)
    # same rotation; q and -q both allowed
    dot = (q * q2).sum(-1).abs()
    torch.testing.assert_close(dot, torch.ones_like(dot), rtol=0, atol=10 * TOL[q.dtype])
    gap = C.symmat10d_eigengap(x)
    torch.testing.assert_close(gap, torch.ones_like(gap), rtol=0, atol=20 * TOL[q.dtype])


def test_symmat10d_order_is_roma_lower_triangle():
    # A = diag(4, 3, 2, 1) except x33 smallest -> eigenvector e_w, the identity
    x = torch.tensor([4.0, 0, 0, 0, 3, 0, 0, 2, 0, 1], dtype=F64)
    q = C.symmat10d_to_quat(x)
    assert abs(abs(q[3].item()) - 1) < 1e-12
    # x30 couples x and w: A = [[1, 0, 0, -1], 0.., [-1, 0, 0, 1]] + big diag on y, z
    x = torch.tensor([1.0, 0, 0, -1, 5, 0, 0, 5, 0, 1], dtype=F64)
    q = C.symmat10d_to_quat(x)  # eigenvalue 0 eigenvector (1, 0, 0, 1)/sqrt2: 90 deg about x
    q = q * torch.sign(q[3])
    torch.testing.assert_close(q, torch.tensor([1, 0, 0, 1], dtype=F64) / math.sqrt(2))


def test_rotvec_guards(dtype):
    for v in ([0, 0, 0], [1e-30, 0, 0], [1e-40, 0, 0], [0, 0, math.pi], [3e30, -1e30, 2e30]):
        v = torch.tensor(v, dtype=dtype, requires_grad=True)
        R = C.rotvec_to_rotmat(v)
        assert_so3(R.detach(), TOL[dtype])
        R.sum().backward()
        assert torch.isfinite(v.grad).all()
    # the derivative at 0 is the generator (not the zero a norm-based guard would give)
    v = torch.zeros(3, dtype=dtype, requires_grad=True)
    C.rotvec_to_rotmat(v)[1, 0].backward()  # d R10 / d v = e_z
    torch.testing.assert_close(v.grad, torch.tensor([0.0, 0, 1], dtype=dtype))


def test_axisangle(dtype):
    R = torch.as_tensor(random_rotations(100, seed=7), dtype=dtype)
    axis, angle = C.rotmat_to_axisangle(R)
    assert ((angle >= 0) & (angle <= math.pi + 1e-6)).all()
    torch.testing.assert_close(axis.norm(dim=-1), torch.ones(100, dtype=dtype))
    torch.testing.assert_close(C.axisangle_to_rotmat(axis, angle), R, rtol=0, atol=50 * TOL[dtype])
    axis, angle = C.rotmat_to_axisangle(torch.eye(3, dtype=dtype))
    assert angle.item() == 0 and torch.equal(axis, torch.tensor([0.0, 0, 1], dtype=dtype))
    # negative angle about u == positive angle about -u; 2 pi periodic
    u = torch.tensor([0.2, -0.5, 0.8], dtype=dtype)
    a = torch.tensor(1.1, dtype=dtype)
    torch.testing.assert_close(C.axisangle_to_rotmat(u, -a), C.axisangle_to_rotmat(-u, a))
    torch.testing.assert_close(
        C.axisangle_to_rotmat(u, a + 2 * math.pi), C.axisangle_to_rotmat(u, a), atol=1e-5, rtol=0
    )


def test_quaternion_sign_and_normalisation(rotations):
    q = C.rotmat_to_quat(rotations)
    assert (q[..., 3] >= 0).all()
    torch.testing.assert_close(C.quat_to_rotmat(-q), C.quat_to_rotmat(q), rtol=0, atol=0)
    torch.testing.assert_close(C.quat_to_rotmat(7.5 * q), C.quat_to_rotmat(q), rtol=0, atol=1e-6)
    assert torch.equal(C.quat_to_rotmat(torch.zeros(4)), torch.eye(3))


# --- kornia: (w, x, y, z) -----------------------------------------------------------


def test_kornia_convention_is_wxyz():
    kc = pytest.importorskip("kornia.geometry.conversions")
    # the trap: an xyzw identity read by kornia is a 180 deg turn about z
    R = kc.quaternion_to_rotation_matrix(torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=F64))
    torch.testing.assert_close(R, torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=F64)))
    # with the explicit conversion kornia agrees with ours and with scipy
    R64 = random_rotations(50, seed=8)
    q = C.rotmat_to_quat(torch.as_tensor(R64))
    R_k = kc.quaternion_to_rotation_matrix(C.quat_xyzw_to_wxyz(q))
    torch.testing.assert_close(R_k, torch.as_tensor(R64), rtol=0, atol=1e-12)
    q_k = C.quat_wxyz_to_xyzw(kc.rotation_matrix_to_quaternion(torch.as_tensor(R64)))
    q_k = torch.where(q_k[:, 3:] < 0, -q_k, q_k)
    torch.testing.assert_close(q_k, q, rtol=0, atol=1e-7)
    rv = C.rotmat_to_rotvec(torch.as_tensor(R64))
    torch.testing.assert_close(
        kc.axis_angle_to_rotation_matrix(rv), C.rotvec_to_rotmat(rv), rtol=0, atol=1e-12
    )


def test_quat_reorder_round_trip():
    q = torch.tensor([[0.1, 0.2, 0.3, 0.9]])
    assert torch.equal(C.quat_xyzw_to_wxyz(q), torch.tensor([[0.9, 0.1, 0.2, 0.3]]))
    assert torch.equal(C.quat_wxyz_to_xyzw(C.quat_xyzw_to_wxyz(q)), q)


@pytest.mark.parametrize(
    "fn, bad",
    [
        (C.gs6d_to_rotmat, torch.zeros(2, 5)),
        (C.rotmat_to_gs6d, torch.zeros(2, 3, 2)),
        (C.quat_to_rotmat, torch.zeros(3)),
        (C.stereo5d_to_rotmat, torch.zeros(6)),
        (C.matrix9d_to_rotmat, torch.zeros(3, 3)),
        (C.rotmat_to_quat, torch.zeros(3)),
    ],
)
def test_bad_shapes_raise_value_error_naming_the_shape(fn, bad):
    with pytest.raises(
        ValueError, match=str(tuple(bad.shape)).replace("(", r"\(").replace(")", r"\)")
    ):
        fn(bad)


def test_integer_tensors_are_rejected():
    with pytest.raises(ValueError, match="floating"):
        C.gs6d_to_rotmat(torch.zeros(6, dtype=torch.int64))
