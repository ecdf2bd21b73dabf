"""binpose.metrics: rotation/translation errors (scipy oracle, symmetry-aware), accuracy
curves and mAA on hand-computed examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from binpose.metrics import (
    accuracy_curve,
    maa,
    rotation_error_deg,
    summarize_rotation_errors,
    translation_error_mm,
)
from binpose.symmetry import BIN_SYMMETRY, cyclic_z

RZ180 = np.diag([-1.0, -1.0, 1.0])


def _rot(axis, deg):
    a = np.asarray(axis, float)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * np.radians(deg)).as_matrix()


def test_rotation_error_matches_scipy_for_numpy_and_torch():
    A = Rotation.random(300, random_state=1)
    B = Rotation.random(300, random_state=2)
    ref = np.degrees((A.inv() * B).magnitude())
    got = rotation_error_deg(B.as_matrix(), A.as_matrix())
    assert got.dtype == np.float64 and got.shape == (300,)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    got_t = rotation_error_deg(torch.as_tensor(B.as_matrix()), torch.as_tensor(A.as_matrix()))
    assert isinstance(got_t, np.ndarray) and got_t.dtype == np.float64
    np.testing.assert_allclose(got_t, ref, rtol=0, atol=1e-10)
    # float32 torch input (with grad) is promoted to float64 before the arithmetic
    Bf = torch.tensor(B.as_matrix(), dtype=torch.float32, requires_grad=True)
    np.testing.assert_allclose(rotation_error_deg(Bf, A.as_matrix()), ref, atol=1e-3)


@pytest.mark.parametrize("deg", [0.0, 1e-6, 0.01, 45.0, 179.99, 180.0])
def test_rotation_error_is_exact_near_0_and_180(deg):
    R = _rot([0.2, 0.5, -0.7], deg)
    assert rotation_error_deg(R, np.eye(3)) == pytest.approx(deg, abs=1e-9)
    assert rotation_error_deg(R, np.eye(3)).shape == ()


def test_rotation_error_broadcasts():
    R = Rotation.random(6, random_state=3).as_matrix().reshape(2, 3, 3, 3)
    assert rotation_error_deg(R, np.eye(3)).shape == (2, 3)
    np.testing.assert_allclose(rotation_error_deg(R, R), 0.0, atol=1e-6)


def test_symmetry_aware_error_picks_the_nearer_equivalent():
    R_gt = Rotation.random(50, random_state=4).as_matrix()
    R_pred = R_gt @ RZ180 @ _rot([1, 2, 3], 3.0)  # 3 deg from the symmetric equivalent
    plain = rotation_error_deg(R_pred, R_gt)
    assert (plain > 170).all()
    for sym in (BIN_SYMMETRY, [RZ180], np.stack([np.eye(3), RZ180]), RZ180):
        np.testing.assert_allclose(rotation_error_deg(R_pred, R_gt, symmetries=sym), 3.0, atol=1e-9)
    # the identity is always part of the minimum
    near = R_gt @ _rot([0, 1, 0], 2.0)
    np.testing.assert_allclose(rotation_error_deg(near, R_gt, symmetries=[RZ180]), 2.0, atol=1e-9)
    # a square bin: every quarter turn about z is free
    quarter = R_gt @ _rot([0, 0, 1], 90.0) @ _rot([1, 0, 0], 1.0)
    np.testing.assert_allclose(rotation_error_deg(quarter, R_gt, cyclic_z(4)), 1.0, atol=1e-9)
    assert (rotation_error_deg(quarter, R_gt, BIN_SYMMETRY) > 80).all()


def test_symmetry_error_about_the_bin_axis_folds_at_90():
    R_gt = Rotation.random(200, random_state=5).as_matrix()
    phi = np.linspace(0, 360, 200)
    R_pred = R_gt @ Rotation.from_euler("z", phi[:, None], degrees=True).as_matrix()
    err = rotation_error_deg(R_pred, R_gt, BIN_SYMMETRY)
    expected = np.minimum(np.minimum(phi, 360 - phi), np.abs(phi - 180))
    np.testing.assert_allclose(err, expected, atol=1e-9)
    assert err.max() <= 90 + 1e-9


def test_rotation_error_bad_shapes():
    with pytest.raises(ValueError, match=r"R_pred must have shape \(\.\.\., 3, 3\), got \(3, 4\)"):
        rotation_error_deg(np.zeros((3, 4)), np.eye(3))
    with pytest.raises(ValueError, match="symmetries"):
        rotation_error_deg(np.eye(3), np.eye(3), symmetries=np.zeros((2, 4, 4)))


def test_translation_error_mm():
    assert translation_error_mm([3.0, 4.0, 0.0], [0.0, 0.0, 0.0]) == pytest.approx(5.0)
    t = torch.tensor([[1.0, 2.0, 2.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(translation_error_mm(t, np.zeros(3)), [3.0, 0.0])
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        translation_error_mm(np.zeros(2), np.zeros(2))


def test_accuracy_curve_is_strict_and_monotone():
    e = [0.5, 1.0, 1.5, 3.0]
    np.testing.assert_allclose(
        accuracy_curve(e, [0.5, 1.0, 1.01, 3.0, 3.5]), [0, 0.25, 0.5, 0.75, 1]
    )
    rng = np.random.default_rng(6)
    curve = accuracy_curve(rng.exponential(5, 1000), np.linspace(0, 40, 81))
    assert (np.diff(curve) >= 0).all() and curve[0] == 0


def test_maa_hand_computed():
    e = [0.5, 1.5, 2.5, 10.0]
    # acc@1 = 1/4, acc@2 = 2/4, acc@3 = 3/4
    assert maa(e, 3) == pytest.approx(0.5)
    # exact: mean(max(0, 1 - e/3)) = (5/6 + 1/2 + 1/6 + 0) / 4
    assert maa(e, 3, exact=True) == pytest.approx(1.5 / 4)
    assert maa([0.0, 0.0], 10) == 1.0
    assert maa([1.0], 1) == 0.0  # strictly below the threshold
    assert maa([np.inf, 0.2], 5) == 0.5  # inf is a failure
    # threshold mean over 1..alpha equals the mean of the accuracy curve
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 30, 500)
    assert maa(x, 20) == pytest.approx(accuracy_curve(x, np.arange(1, 21)).mean())


def test_maa_threshold_mean_and_exact_integral_differ_as_documented():
    """rotations.md: exponential errors of mean 4 deg: ~0.680 against ~0.636 at 10 deg."""
    e = np.random.default_rng(8).exponential(4.0, 200_000)
    thr, ex = maa(e, 10), maa(e, 10, exact=True)
    # closed forms: 1 - (1/10) sum_t exp(-t/4) and 1 - 0.4 (1 - exp(-2.5))
    assert thr == pytest.approx(1 - sum(math.exp(-t / 4) for t in range(1, 11)) / 10, abs=3e-3)
    assert ex == pytest.approx(1 - 0.4 * (1 - math.exp(-2.5)), abs=3e-3)
    assert thr - ex > 0.04


@pytest.mark.parametrize(
    "errors, alpha, match",
    [
        ([], 5, "empty"),
        ([1.0, float("nan")], 5, "NaN"),
        ([-1.0], 5, ">= 0"),
        ([1.0], 2.5, "integer"),
        ([1.0], 0, "integer"),
    ],
)
def test_maa_rejects_bad_input(errors, alpha, match):
    with pytest.raises(ValueError, match=match):
        maa(errors, alpha)


def test_summarize_rotation_errors():
    e = np.array([0.5, 1.5, 2.5, 10.0, 30.0])
    s = summarize_rotation_errors(e)
    assert set(s) == {"mean", "median", "maa5", "maa10", "maa20"}
    assert s["mean"] == pytest.approx(8.9) and s["median"] == pytest.approx(2.5)
    # acc@1..5 = 1/5, 2/5, 3/5, 3/5, 3/5
    assert s["maa5"] == pytest.approx((1 + 2 + 3 + 3 + 3) / 25)
    assert s["maa10"] == pytest.approx(maa(e, 10)) and s["maa20"] == pytest.approx(maa(e, 20))
    assert all(isinstance(v, float) for v in s.values())
