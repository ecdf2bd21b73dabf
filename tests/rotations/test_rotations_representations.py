"""The representation registry: names, decode always in SO(3), round trips, binned heads."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from rotation_samples import TOL, assert_so3, random_rotations
from scipy.spatial.transform import Rotation

from binpose.metrics import rotation_error_deg
from binpose.rotations import REPRESENTATIONS, Representation, get_representation

EXPECTED = {  # name: (label, dim)
    "euler": ("Euler", 3),
    "euler_bin": ("Euler bin", 1080),
    "quat": ("Quaternion", 4),
    "aa3d": ("A-A 3D", 3),
    "aa4d": ("A-A 4D", 4),
    "aa_bin": ("A-A bin", 183),
    "stereo5d": ("Stereo 5D", 5),
    "gs6d": ("GS 6D", 6),
    "svd9d": ("SVD 9D", 9),
    "sym10d": ("Sym 10D", 10),
    "binsym9d": ("Bin-sym 9D", 9),
}
# binsym9d encodes a pose class: its round trip is tested up to the symmetry in
# tests/rotations/test_rotations_binsym.py
REGRESSION = [
    n for n in EXPECTED if not REPRESENTATIONS[n].binned and REPRESENTATIONS[n].symmetric is None
]
BINNED = ["euler_bin", "aa_bin"]


def test_registry_names_labels_dims():
    assert list(REPRESENTATIONS) == list(EXPECTED)
    for name, (label, dim) in EXPECTED.items():
        rep = get_representation(name)
        assert isinstance(rep, Representation)
        assert (rep.name, rep.label, rep.dim) == (name, label, dim)
    assert {n for n, r in REPRESENTATIONS.items() if r.binned} == set(BINNED)
    assert {n for n, r in REPRESENTATIONS.items() if r.continuous} == {
        "stereo5d",
        "gs6d",
        "svd9d",
        "sym10d",
        "binsym9d",
    }


def test_unknown_representation_lists_valid_names():
    with pytest.raises(ValueError, match="gs6d") as exc:
        get_representation("rot6")
    assert "'rot6'" in str(exc.value)
    assert get_representation(" GS6D ") is REPRESENTATIONS["gs6d"]


def _raw_cases(dim: int, dtype: torch.dtype) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(dim)
    r = torch.randn(64, dim, generator=g, dtype=torch.float64)
    big = 1e30 if dtype == torch.float32 else 1e150
    cases = {
        "random": r,
        "zeros": torch.zeros(4, dim, dtype=torch.float64),
        "huge": r[:16] * big,
        "tiny": r[:16] * 1e-30,
        "subnormal": r[:16] * (1e-40 if dtype == torch.float32 else 1e-310),
        "mixed": torch.where(r[:16] > 0, r[:16] * big, r[:16] * 1e-30),
        "one-hot": torch.eye(dim, dtype=torch.float64)[: min(dim, 16)],
        "constant": torch.full((2, dim), 0.7, dtype=torch.float64),
    }
    return {k: v.to(dtype) for k, v in cases.items()}


@pytest.mark.parametrize("name", list(EXPECTED))
def test_decode_is_always_a_proper_rotation(name, dtype):
    rep = REPRESENTATIONS[name]
    for case, raw in _raw_cases(rep.dim, dtype).items():
        R = rep.decode(raw)
        assert R.shape == (*raw.shape[:-1], 3, 3) and R.dtype == dtype, case
        try:
            assert_so3(R, 10 * TOL[dtype])
        except AssertionError as exc:
            raise AssertionError(f"{name} {case}: {exc}") from None


@pytest.mark.parametrize("name", list(EXPECTED))
def test_nan_output_stays_nan(name):
    """A diverged network must be visible: NaN is not silently decoded to a fallback."""
    rep = REPRESENTATIONS[name]
    raw = torch.zeros(2, rep.dim)
    raw[0, 0] = float("nan")
    R = rep.decode(raw)
    assert torch.isnan(R[0]).any(), name
    assert not torch.isnan(R[1]).any(), name


@pytest.mark.parametrize("name", list(EXPECTED))
def test_decode_gradients_are_finite_at_degenerate_outputs(name, dtype):
    rep = REPRESENTATIONS[name]
    for case, raw in _raw_cases(rep.dim, dtype).items():
        raw = raw.clone().requires_grad_(True)
        (rep.decode(raw) * torch.arange(9.0, dtype=dtype).reshape(3, 3)).sum().backward()
        assert torch.isfinite(raw.grad).all(), f"{name} {case}"


@pytest.mark.parametrize("name", REGRESSION)
def test_decode_encode_round_trip(name, rotations):
    rep = REPRESENTATIONS[name]
    target = rep.encode(rotations)
    assert target.shape == (len(rotations), rep.dim)
    back = rep.decode(target)
    tol = 100 * TOL[rotations.dtype]
    torch.testing.assert_close(back, rotations, rtol=0, atol=tol)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_batch_shapes_are_preserved(name):
    rep = REPRESENTATIONS[name]
    raw = torch.randn(2, 3, rep.dim)
    assert rep.decode(raw).shape == (2, 3, 3, 3)
    R = torch.as_tensor(random_rotations(6, seed=2), dtype=torch.float32).reshape(2, 3, 3, 3)
    assert rep.encode(R).shape == (2, 3, rep.dim)
    assert rep.decode(torch.randn(rep.dim)).shape == (3, 3)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_wrong_shapes_raise(name):
    rep = REPRESENTATIONS[name]
    with pytest.raises(ValueError, match=rf"\(\.\.\., {rep.dim}\).*\(2, {rep.dim + 1}\)"):
        rep.decode(torch.zeros(2, rep.dim + 1))
    with pytest.raises(ValueError, match="3, 3"):
        rep.encode(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="floating"):
        rep.decode(torch.zeros(rep.dim, dtype=torch.int32))


def test_numpy_raw_is_accepted():
    R = REPRESENTATIONS["gs6d"].decode(np.array([1.0, 0, 0, 0, 1, 0]))
    assert torch.equal(R, torch.eye(3, dtype=torch.float64))


def test_quaternion_sign_invariance(rotations):
    rep = REPRESENTATIONS["quat"]
    q = rep.encode(rotations)
    assert (q[:, 3] >= 0).all()
    torch.testing.assert_close(rep.decode(-q), rep.decode(q), rtol=0, atol=0)
    g = torch.Generator().manual_seed(9)
    raw = torch.randn(100, 4, generator=g, dtype=rotations.dtype)
    torch.testing.assert_close(rep.decode(-raw), rep.decode(raw), rtol=0, atol=0)


def test_euler_encode_matches_scipy_zyx(dtype):
    R64 = random_rotations(100, seed=10)
    ang = REPRESENTATIONS["euler"].encode(torch.as_tensor(R64, dtype=dtype))
    ref = Rotation.from_matrix(R64).as_euler("ZYX")
    torch.testing.assert_close(
        ang,
        torch.as_tensor(ref, dtype=dtype),
        rtol=0,
        atol=1e-4 if dtype == torch.float32 else 1e-10,
    )


def test_gs6d_and_svd9d_targets_are_matrix_entries(rotations):
    R = rotations
    six = REPRESENTATIONS["gs6d"].encode(R)
    torch.testing.assert_close(six, torch.cat((R[:, :, 0], R[:, :, 1]), dim=-1))
    nine = REPRESENTATIONS["svd9d"].encode(R)
    torch.testing.assert_close(nine.reshape(-1, 3, 3), R)


def test_aa4d_target_is_unit_axis_and_angle(rotations):
    t = REPRESENTATIONS["aa4d"].encode(rotations)
    torch.testing.assert_close(t[:, :3].norm(dim=-1), torch.ones(len(t), dtype=t.dtype))
    assert ((t[:, 3] >= 0) & (t[:, 3] <= math.pi + 1e-6)).all()
    # the angle output is unbounded: angles beyond pi still decode (2 pi periodic)
    rep = REPRESENTATIONS["aa4d"]
    raw = torch.tensor([0.0, 0.0, 1.0, 4.0], dtype=t.dtype)
    torch.testing.assert_close(
        rep.decode(raw), rep.decode(torch.tensor([0.0, 0.0, 1.0, 4.0 - 2 * math.pi], dtype=t.dtype))
    )


# --- binned representations ---------------------------------------------------------


def _logits(rep, R, margin=50.0):
    t = rep.encode(R)
    if rep.name == "aa_bin":
        return torch.cat((t[..., :3], margin * t[..., 3:]), dim=-1)
    return margin * t


@pytest.mark.parametrize("name, bound_deg", [("euler_bin", 1.5), ("aa_bin", 0.5)])
def test_binned_decode_of_confident_logits_is_within_the_bin(name, bound_deg, rotations):
    rep = REPRESENTATIONS[name]
    err = rotation_error_deg(rep.decode(_logits(rep, rotations)), rotations)
    assert err.max() <= bound_deg + 1e-3, f"{name}: max error {err.max():.3f} deg"
    assert err.mean() > 0.05  # really quantised: bin centres, not the exact angles


def test_euler_bin_classes_and_layout():
    rep = REPRESENTATIONS["euler_bin"]
    deg = [[179.9, 0.0, -180.0], [-179.2, 89.99, 0.5], [10.2, -45.0, 180.0 - 1e-9]]
    R = torch.as_tensor(Rotation.from_euler("ZYX", deg, degrees=True).as_matrix())
    k = rep.classes(R)
    # class = floor(angle + 180) mod 360
    assert k.tolist() == [[359, 180, 0], [0, 269, 180], [190, 135, 359]]
    t = rep.encode(R)
    assert t.shape == (3, 1080) and torch.equal(t.sum(-1), torch.full((3,), 3.0, dtype=t.dtype))
    blocks = t.reshape(3, 3, 360).argmax(-1)  # the first 360 belong to alpha, and so on
    assert torch.equal(blocks, k)


def test_euler_bin_circular_mean_wraps():
    rep = REPRESENTATIONS["euler_bin"]
    logits = torch.full((3, 360), -30.0, dtype=torch.float64)
    logits[0, 0] = logits[0, 359] = 0.0  # alpha split between -179.5 and 179.5 deg
    logits[1, 180] = 0.0  # beta 0.5
    logits[2, 190] = logits[2, 192] = 0.0  # gamma between 10.5 and 12.5 -> 11.5
    ang = torch.rad2deg(rep.angles(logits.reshape(1080)))
    assert abs(abs(ang[0].item()) - 180.0) < 1e-9  # not 0, the other side of the circle
    assert ang[1].item() == pytest.approx(0.5, abs=1e-9)
    assert ang[2].item() == pytest.approx(11.5, abs=1e-9)


def test_aa_bin_classes_and_decode():
    rep = REPRESENTATIONS["aa_bin"]
    deg = torch.tensor([0.0, 0.4, 1.3, 90.7, 179.9, 180.0], dtype=torch.float64)
    axis = torch.nn.functional.normalize(torch.tensor([0.3, -0.4, 0.5], dtype=torch.float64), dim=0)
    R = torch.as_tensor(
        Rotation.from_rotvec(axis.numpy() * np.radians(deg.numpy())[:, None]).as_matrix()
    )
    assert rep.classes(R).tolist() == [0, 0, 1, 90, 179, 179]
    t = rep.encode(R)
    assert t.shape == (6, 183)
    torch.testing.assert_close(t[2:5, :3], axis.expand(3, 3))
    # a split between two bins decodes to the mean angle about the raw axis
    raw = torch.full((183,), -40.0, dtype=torch.float64)
    raw[:3] = torch.tensor([0.0, 0.0, 2.0])
    raw[3 + 30] = raw[3 + 32] = 0.0  # 30.5 and 32.5 deg
    expected = torch.as_tensor(Rotation.from_euler("z", 31.5, degrees=True).as_matrix())
    torch.testing.assert_close(rep.decode(raw), expected, rtol=0, atol=1e-12)


def test_binned_uniform_logits_decode_finitely():
    for name in BINNED:
        rep = REPRESENTATIONS[name]
        raw = torch.zeros(2, rep.dim, requires_grad=True)
        R = rep.decode(raw)
        assert_so3(R.detach(), 1e-5)
        R.sum().backward()
        assert torch.isfinite(raw.grad).all()


# --- confidence ----------------------------------------------------------------------


def test_confidence_only_for_sym10d(rotations):
    for name, rep in REPRESENTATIONS.items():
        if name != "sym10d":
            assert rep.confidence(torch.zeros(3, rep.dim)) is None
    rep = REPRESENTATIONS["sym10d"]
    x = rep.encode(rotations)
    conf = rep.confidence(x)
    assert conf.shape == (len(x),)
    torch.testing.assert_close(conf, torch.ones_like(conf), rtol=0, atol=1e-4)
    torch.testing.assert_close(rep.confidence(3 * x), 3 * conf)  # the gap scales with A
    assert rep.confidence(torch.zeros(10)).item() == 0  # no preferred quaternion at all


def test_import_does_not_load_torch():
    code = (
        "import sys; from binpose.rotations import CONFIGS, REPRESENTATIONS, get_config; "
        "assert len(CONFIGS) == 24 and get_config(18).representation.dim == 6; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
