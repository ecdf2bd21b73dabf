"""CONFIGS: the paper's table exactly, lookups, and every loss: zero at the target,
finite gradients at 0, 179.9 and 180 degrees and at degenerate outputs, trainable."""

from __future__ import annotations

import math
import re

import pytest
import torch
from rotation_samples import random_rotations

from binpose.rotations import (
    BEST_FIVE,
    BEYOND,
    CONFIGS,
    PAPER,
    SYMMETRIC,
    RotationConfig,
    get_config,
)
from binpose.rotations.conversions import rotvec_to_rotmat

# tab:implement of the paper: id -> (representation label, loss label); then beyond.
TABLE = {
    1: ("Euler", "e_RE"),
    2: ("Euler", "L2"),
    3: ("Euler bin", "e_RE"),
    4: ("Euler bin", "CE"),
    5: ("Quaternion", "e_RE"),
    6: ("Quaternion", "L2"),
    7: ("A-A 3D", "e_RE"),
    8: ("A-A 3D", "L2"),
    9: ("A-A 3D", "e_TE+L2"),
    10: ("A-A 4D", "e_RE"),
    11: ("A-A 4D", "L2"),
    12: ("A-A 4D", "e_TE+L2"),
    13: ("A-A bin", "CE+L2"),
    14: ("A-A bin", "CE+e_TE"),
    15: ("Stereo 5D", "e_RE"),
    16: ("Stereo 5D", "L2+L2"),
    17: ("Stereo 5D", "e_TE+e_TE"),
    18: ("GS 6D", "e_RE"),
    19: ("GS 6D", "L2+L2"),
    20: ("GS 6D", "e_TE+e_TE"),
    21: ("SVD 9D", "e_RE"),
    22: ("SVD 9D", "chordal L2"),
    23: ("Sym 10D", "e_RE"),
    24: ("Bin-sym 9D", "L2"),
}
ALL = list(CONFIGS)


def test_table_is_the_papers():
    assert list(CONFIGS) == list(TABLE)
    for cid, (rep_label, loss_label) in TABLE.items():
        cfg = CONFIGS[cid]
        assert isinstance(cfg, RotationConfig) and cfg.id == cid
        assert (cfg.representation.label, cfg.loss_label) == (rep_label, loss_label), cid
    assert PAPER == tuple(range(1, 21))
    assert BEST_FIVE == (11, 15, 18, 19, 20)
    assert BEYOND == (21, 22, 23)
    assert SYMMETRIC == (24,) and CONFIGS[24].name == "binsym9d-l2"
    assert CONFIGS[18].name == "gs6d-ere" and CONFIGS[19].name == "gs6d-l2l2"
    assert CONFIGS[15].name == "stereo5d-ere" and CONFIGS[11].name == "aa4d-l2"
    assert CONFIGS[1].name == "euler-ere"


def test_names_are_unique_and_filesystem_safe():
    names = [c.name for c in CONFIGS.values()]
    assert len(set(names)) == len(names)
    for n in names:
        assert re.fullmatch(r"[a-z0-9_]+-[a-z0-9]+", n), n
        assert n.startswith(CONFIGS[names.index(n) + 1].representation.name + "-")


@pytest.mark.parametrize("key", [18, "18", " 18 ", "gs6d-ere", "GS6D-ERE"])
def test_get_config_accepts_id_digits_and_name(key):
    assert get_config(key) is CONFIGS[18]
    assert get_config(CONFIGS[18]) is CONFIGS[18]


@pytest.mark.parametrize("key", [0, 25, "25", "gs6d", True, 18.0, None])
def test_get_config_unknown_lists_valid(key):
    with pytest.raises(ValueError) as exc:
        get_config(key)
    msg = str(exc.value)
    assert repr(key) in msg and "18 (gs6d-ere)" in msg and "23 (sym10d-ere)" in msg


def _target_raw(cfg: RotationConfig, R: torch.Tensor) -> torch.Tensor:
    """What a perfect network outputs for R: the target, class blocks as sharp logits."""
    rep = cfg.representation
    t = rep.encode(R)
    if rep.name == "aa_bin":
        return torch.cat((t[..., :3], 40.0 * t[..., 3:]), dim=-1)
    if rep.name == "euler_bin":
        return 40.0 * t
    return t


def _near(R_gt: torch.Tensor, deg: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    axis = torch.nn.functional.normalize(
        torch.randn(len(R_gt), 3, generator=g, dtype=R_gt.dtype), dim=-1
    )
    return R_gt @ rotvec_to_rotmat(axis * math.radians(deg))


@pytest.mark.parametrize("cid", ALL)
def test_loss_is_zero_at_the_target(cid, dtype):
    cfg = CONFIGS[cid]
    R = torch.as_tensor(random_rotations(64, seed=20), dtype=dtype)
    val = cfg.loss(_target_raw(cfg, R), R)
    assert val.shape == () and val.dtype == dtype
    # binned: the CE of a one-hot at margin 40 is ~0; e_RE of bin centres <= 1.5 deg
    bound = math.radians(1.5) if cid == 3 else 1e-3 if dtype == torch.float32 else 1e-9
    assert 0 <= val.item() <= bound, (cfg.name, val.item())


@pytest.mark.parametrize("cid", ALL)
@pytest.mark.parametrize("deg", [0.0, 179.9, 180.0])
def test_gradients_finite_at_zero_error_and_near_180(cid, deg, dtype):
    cfg = CONFIGS[cid]
    R_gt = torch.as_tensor(random_rotations(16, seed=21), dtype=dtype)
    raw = _target_raw(cfg, _near(R_gt, deg, seed=cid)).detach().requires_grad_(True)
    loss = cfg.loss(raw, R_gt)
    loss.backward()
    assert torch.isfinite(loss), cfg.name
    assert torch.isfinite(raw.grad).all(), f"{cfg.name} at {deg} deg"
    if deg == 179.9 and cfg.loss_label == "e_RE":
        assert loss.item() == pytest.approx(math.radians(179.9), abs=math.radians(1.5))


@pytest.mark.parametrize("cid", ALL)
def test_gradients_finite_at_degenerate_outputs(cid, dtype):
    cfg = CONFIGS[cid]
    dim = cfg.representation.dim
    R_gt = torch.as_tensor(random_rotations(8, seed=22), dtype=dtype)
    g = torch.Generator().manual_seed(cid)
    r = torch.randn(8, dim, generator=g, dtype=dtype)
    cases = {"zeros": torch.zeros(8, dim, dtype=dtype), "tiny": 1e-30 * r}
    if dtype == torch.float64 or "L2" not in cfg.loss_label:
        cases["huge"] = 1e25 * r  # in float32 an L2 of 1e25 overflows: the loss is > 3e38
    for case, raw in cases.items():
        raw = raw.clone().requires_grad_(True)
        loss = cfg.loss(raw, R_gt)
        loss.backward()
        assert torch.isfinite(loss) and torch.isfinite(raw.grad).all(), f"{cfg.name} {case}"


@pytest.mark.parametrize("cid", ALL)
def test_every_config_trains_towards_its_target(cid):
    """Adam on the raw outputs themselves: the decoded rotations approach the targets."""
    torch.manual_seed(cid)
    cfg = CONFIGS[cid]
    R_gt = torch.as_tensor(random_rotations(16, seed=23), dtype=torch.float32)
    raw = torch.nn.Parameter(0.5 * torch.randn(16, cfg.representation.dim))
    opt = torch.optim.Adam([raw], lr=0.05)
    first = None
    for _ in range(80):
        opt.zero_grad()
        loss = cfg.loss(raw, R_gt)
        first = loss.item() if first is None else first
        loss.backward()
        opt.step()
    from binpose.metrics import rotation_error_deg
    from binpose.symmetry import BIN_SYMMETRY

    # a pose-class head (24) is right up to the bin's symmetry, by construction
    sym = BIN_SYMMETRY if cfg.representation.symmetric == "c2z" else None
    err = rotation_error_deg(cfg.representation.decode(raw.detach()), R_gt, sym)
    assert loss.item() < first, cfg.name
    assert float(err.mean()) < 60.0, f"{cfg.name}: mean error {err.mean():.1f} deg after training"


def test_loss_is_the_batch_mean_of_per_sample():
    cfg = CONFIGS[19]
    R = torch.as_tensor(random_rotations(5, seed=24), dtype=torch.float32)
    raw = torch.randn(5, 6)
    per = cfg.loss_per_sample(raw, R)
    assert per.shape == (5,)
    torch.testing.assert_close(cfg.loss(raw, R), per.mean())
    # L2+L2 is exactly the squared distance to the two columns
    manual = ((raw[:, :3] - R[:, :, 0]) ** 2).sum(-1) + ((raw[:, 3:] - R[:, :, 1]) ** 2).sum(-1)
    torch.testing.assert_close(per, manual)


def test_loss_accepts_float64_numpy_targets_for_float32_raw():
    cfg = CONFIGS[18]
    R = random_rotations(3, seed=25)
    raw = torch.tensor(R[:, :, :2].transpose(0, 2, 1).reshape(3, 6), dtype=torch.float32)
    assert cfg.loss(raw, R).item() < 1e-3


def test_loss_shape_errors_name_the_shapes():
    cfg = CONFIGS[18]
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\).*\(4, 5\)"):
        cfg.loss(torch.zeros(4, 5), torch.zeros(4, 3, 3))
    with pytest.raises(ValueError, match=r"R_gt must have shape \(4, 3, 3\).*\(3, 3, 3\)"):
        cfg.loss(torch.zeros(4, 6), torch.zeros(3, 3, 3))
    with pytest.raises(ValueError, match="floating-point"):
        cfg.loss(torch.zeros(4, 6, dtype=torch.long), torch.zeros(4, 3, 3))


def test_quaternion_l2_uses_the_sign_canonical_target():
    cfg = CONFIGS[6]
    R = torch.as_tensor(random_rotations(32, seed=26))
    q = cfg.representation.encode(R)
    assert (q[:, 3] >= 0).all()
    assert cfg.loss(q, R).item() < 1e-20
    assert cfg.loss(-q, R).item() > 1.0  # the plain L2 of the paper is not sign-invariant


def test_composite_losses_by_hand():
    R = torch.as_tensor(random_rotations(4, seed=27))
    # 9: e_TE on the axis + L2 on the norm: scale the target rotation vector by 2
    rv = CONFIGS[9].representation.encode(R)
    per = CONFIGS[9].loss_per_sample(2 * rv, R)
    torch.testing.assert_close(per, rv.norm(dim=-1) ** 2)
    # 12: e_TE on the axis + L2 on the angle scalar
    t = CONFIGS[12].representation.encode(R)
    raw = torch.cat((5 * t[:, :3], t[:, 3:] + 0.3), dim=-1)
    torch.testing.assert_close(
        CONFIGS[12].loss_per_sample(raw, R), torch.full((4,), 0.09, dtype=torch.float64)
    )
    # 20: e_TE + e_TE is blind to the scale of each column
    six = CONFIGS[20].representation.encode(R)
    raw = torch.cat((3 * six[:, :3], 0.2 * six[:, 3:]), dim=-1)
    assert CONFIGS[20].loss(raw, R).item() < 1e-7
    # 22: chordal = 8 sin^2(theta / 2)
    R_pred = _near(R, 60.0, seed=1)
    val = CONFIGS[22].loss_per_sample(R_pred.reshape(4, 9), R)
    torch.testing.assert_close(
        val, torch.full((4,), 8 * math.sin(math.radians(30)) ** 2, dtype=torch.float64)
    )
