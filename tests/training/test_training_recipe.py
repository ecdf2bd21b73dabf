"""The recipe's training options: the learning-rate schedule and the symmetric loss."""

from __future__ import annotations

import math

import pytest
import torch

from binpose.rotations import get_config
from binpose.symmetry import BIN_SYMMETRY
from binpose.training.loop import FitSettings, rotation_loss


def test_constant_schedule_is_the_paper():
    s = FitSettings(epochs=5, lr=1e-3)
    assert {s.lr_at(k, 10) for k in range(50)} == {1e-3}


def test_cosine_schedule_warms_up_then_decays_to_the_floor():
    s = FitSettings(epochs=10, lr=1e-3, schedule="cosine", warmup_epochs=1, min_lr_ratio=0.01)
    steps = 20
    lrs = [s.lr_at(k, steps) for k in range(10 * steps)]
    assert lrs[0] == pytest.approx(1e-3 / steps)
    assert lrs[steps - 1] == pytest.approx(1e-3)  # the end of the warm-up reaches lr
    assert all(b <= a + 1e-15 for a, b in zip(lrs[steps:], lrs[steps + 1 :], strict=False))
    assert lrs[-1] == pytest.approx(1e-5, rel=0.05)
    mid = steps + (10 * steps - steps) // 2
    assert lrs[mid] == pytest.approx(1e-5 + (1e-3 - 1e-5) * 0.5, rel=0.02)


@pytest.mark.parametrize(
    ("field", "value"),
    [("schedule", "step"), ("warmup_epochs", -1.0), ("min_lr_ratio", 1.5), ("symmetry_loss", "x")],
)
def test_bad_recipe_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        FitSettings(**{field: value})


def test_min_loss_forgives_the_symmetric_twin():
    """A prediction of the label's twin costs a full loss against the canonical label, and
    nothing when the loss is minimised over the symmetry group."""
    cfg = get_config(19)  # GS 6D L2+L2
    R = torch.as_tensor(
        [[[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]] * 4, dtype=torch.float32
    )
    twin = R @ torch.diag(torch.tensor([-1.0, -1.0, 1.0]))
    raw = cfg.representation.encode(twin)
    canonical = rotation_loss(cfg, raw, R, BIN_SYMMETRY, FitSettings())
    sym = rotation_loss(cfg, raw, R, BIN_SYMMETRY, FitSettings(symmetry_loss="min"))
    assert float(canonical) == pytest.approx(8.0)  # two columns, each |2 e|^2 = 4
    assert float(sym) == pytest.approx(0.0, abs=1e-10)
    # and where the prediction is the label itself, both agree
    raw_same = cfg.representation.encode(R)
    assert (
        float(rotation_loss(cfg, raw_same, R, BIN_SYMMETRY, FitSettings(symmetry_loss="min"))) == 0
    )


def test_min_loss_has_gradients_through_the_chosen_target():
    cfg = get_config(18)
    raw = torch.randn(6, 6, requires_grad=True)
    R = torch.linalg.qr(torch.randn(6, 3, 3)).Q
    R = R * torch.sign(torch.linalg.det(R))[:, None, None]
    loss = rotation_loss(cfg, raw, R, BIN_SYMMETRY, FitSettings(symmetry_loss="min"))
    loss.backward()
    assert (
        math.isfinite(loss.item()) and torch.isfinite(raw.grad).all() and raw.grad.abs().sum() > 0
    )


def test_resume_refuses_another_schedule_and_notes_another_length(tmp_path, tiny_root, capsys):
    from binpose.cli import main

    argv = ["train", str(tiny_root), "--out", str(tmp_path / "r"), "--head", "18"]
    argv += ["--width", "32", "--height", "24", "--batch-size", "4", "--no-progress"]
    assert main([*argv, "--epochs", "1"]) == 0
    capsys.readouterr()
    assert main([*argv, "--epochs", "2", "--resume", "--lr", "5e-4"]) == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and "lr was 0.001, now 0.0005" in err
    assert main([*argv, "--epochs", "2", "--resume", "--schedule", "constant"]) == 2
    assert "schedule was 'cosine', now 'constant'" in capsys.readouterr().err
    assert main([*argv, "--epochs", "2", "--resume"]) == 0
    assert "the cosine schedule is recomputed for the new length" in capsys.readouterr().out


def test_the_symmetric_loss_lives_with_the_rotations_and_names_its_modes():
    from binpose.rotations.losses import symmetric_loss_per_sample

    cfg = get_config(19)
    R = torch.eye(3).expand(2, 3, 3).contiguous()
    raw = cfg.representation.encode(R)
    per = symmetric_loss_per_sample(cfg, raw, R, BIN_SYMMETRY, "min")
    assert per.shape == (2,) and float(per.abs().max()) == pytest.approx(0.0, abs=1e-10)
    with pytest.raises(ValueError, match="mode must be one of"):
        symmetric_loss_per_sample(cfg, raw, R, BIN_SYMMETRY, "mean")
