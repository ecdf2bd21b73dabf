"""The bin's continuous pose-class representation (binsym9d, config 24)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from binpose.metrics import rotation_error_deg
from binpose.rotations import REPRESENTATIONS, get_config
from binpose.symmetry import BIN_SYMMETRY, canonicalize_bin_rotation

REP = REPRESENTATIONS["binsym9d"]
FLIP = torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=torch.float64))


def _rotations(n: int, seed: int) -> torch.Tensor:
    return torch.as_tensor(Rotation.random(n, random_state=seed).as_matrix())


def test_encoding_is_the_same_for_both_twins():
    R = _rotations(200, 1)
    torch.testing.assert_close(REP.encode(R), REP.encode(R @ FLIP), rtol=0, atol=1e-12)


def test_round_trip_returns_the_pose_or_its_twin():
    R = _rotations(500, 2)
    back = REP.decode(REP.encode(R))
    err_same = (back - R).abs().amax(dim=(-2, -1))
    err_twin = (back - R @ FLIP).abs().amax(dim=(-2, -1))
    assert float(torch.minimum(err_same, err_twin).max()) < 1e-9


def test_encoding_is_continuous_where_canonical_labels_jump():
    """Across the canonical rule's boundary (R[0, 1] changes sign) the canonical 6D target
    jumps by a column flip; the pose-class target moves by as little as the rotation."""
    base = Rotation.from_euler("x", 180.0, degrees=True).as_matrix()  # R[0, 1] = 0
    d = Rotation.from_euler("z", 0.5, degrees=True).as_matrix()
    pair = [canonicalize_bin_rotation(base @ d), canonicalize_bin_rotation(base @ d.T)]
    R = torch.as_tensor(np.stack(pair))
    gap = float(rotation_error_deg(R[:1], R[1:], BIN_SYMMETRY)[0])
    assert gap == pytest.approx(1.0, abs=1e-6)  # one degree apart as poses
    canon_jump = float((R[0, :, :2] - R[1, :, :2]).norm())
    enc = REP.encode(R)
    assert canon_jump > 1.0  # the canonical columns flip
    assert float((enc[0] - enc[1]).norm()) < 0.05  # the pose-class target barely moves


def test_perturbed_targets_decode_near_the_pose():
    R = _rotations(100, 3)
    noisy = REP.encode(R) + 0.01 * torch.randn(
        100, 9, generator=torch.Generator().manual_seed(0), dtype=torch.float64
    )
    err = rotation_error_deg(REP.decode(noisy), R, BIN_SYMMETRY)
    assert float(np.max(err)) < 3.0


def test_config_24_loss_is_zero_at_either_twin_and_positive_elsewhere():
    cfg = get_config(24)
    R = _rotations(8, 4).float()
    target = REP.encode(R)
    assert float(cfg.loss(target, R)) < 1e-10
    assert float(cfg.loss(target, R @ FLIP.float())) < 1e-10
    other = _rotations(8, 5).float()
    assert float(cfg.loss(target, other)) > 0.1
