"""The pose network: shapes per trunk/head/channels, mm de-normalisation, ImageNet weights."""

from __future__ import annotations

import pytest
import torch

from binpose.errors import BinposeError
from binpose.model import build_model
from binpose.model.resnet import adapt_first_conv
from binpose.rotations import CONFIGS, get_config

# one config per representation (the head's width depends on nothing else)
_ONE_PER_REP = sorted({c.representation_name: c.id for c in CONFIGS.values()}.values())


@pytest.mark.parametrize("cfg_id", _ONE_PER_REP)
def test_rotation_head_width_is_the_representation_dim(cfg_id):
    cfg = CONFIGS[cfg_id]
    model = build_model(cfg, 3, translation=False).eval()
    with torch.no_grad():
        out = model(torch.randn(2, 3, 24, 32))
    assert out["rotation"].shape == (2, cfg.representation.dim)
    assert "translation" not in out
    R = cfg.representation.decode(out["rotation"])
    assert R.shape == (2, 3, 3) and torch.isfinite(R).all()


@pytest.mark.parametrize(
    ("trunk", "head", "channels", "features"),
    [("layer3", "linear", 3, 256), ("layer3", "mlp", 4, 256), ("full", "linear", 4, 512)],
)
def test_shapes_per_trunk_head_and_channels(trunk, head, channels, features):
    cfg = get_config(18)
    model = build_model(cfg, channels, trunk=trunk, head=head).eval()
    assert model.trunk.out_features == features
    assert model.model_kwargs == {
        "in_channels": channels,
        "trunk": trunk,
        "head": head,
        "translation": True,
    }
    with torch.no_grad():
        out = model(torch.randn(3, channels, 48, 64))
    assert out["rotation"].shape == (3, 6)
    assert out["translation"].shape == (3, 3)
    assert out["rotation"].dtype == out["translation"].dtype == torch.float32
    n_lin = sum(isinstance(m, torch.nn.Linear) for m in model.rotation_head.modules())
    assert n_lin == (1 if head == "linear" else 2)
    assert (model.trunk.layer4 is not None) == (trunk == "full")


def test_translation_is_denormalised_to_mm():
    model = build_model(get_config(18), 3, t_mean=[10.0, -20.0, 1200.0], t_std=[50.0, 40.0, 300.0])
    lin = model.translation_head
    with torch.no_grad():
        lin.weight.zero_()
        lin.bias.copy_(torch.tensor([1.0, -2.0, 0.5]))
        out = model.eval()(torch.randn(2, 3, 24, 32))
    expected = torch.tensor([10.0 + 50.0, -20.0 - 80.0, 1200.0 + 150.0])
    assert torch.allclose(out["translation"], expected.expand(2, 3))
    t = torch.tensor([[60.0, -100.0, 1350.0]])
    assert torch.allclose(model.translation_mm_to_normalized(t), torch.tensor([[1.0, -2.0, 0.5]]))
    assert {"t_mean", "t_std"} <= set(model.state_dict())


def test_bad_arguments_are_refused():
    cfg = get_config(18)
    with pytest.raises(ValueError, match="trunk"):
        build_model(cfg, 3, trunk="layer2")
    with pytest.raises(ValueError, match="head"):
        build_model(cfg, 3, head="transformer")
    with pytest.raises(ValueError, match="t_std"):
        build_model(cfg, 3, t_std=[1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="RotationConfig"):
        build_model("gs6d", 3)
    model = build_model(cfg, 4).eval()
    with pytest.raises(ValueError, match=r"\(N, 4, H, W\)"):
        model(torch.randn(1, 3, 24, 32))


def test_bf16_autocast_gives_float32_outputs():
    model = build_model(get_config(15), 4).eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(torch.randn(2, 4, 24, 32))
    assert out["rotation"].dtype == torch.float32
    assert out["translation"].dtype == torch.float32


def test_imagenet_weights_adapt_the_first_conv(tmp_path):
    from torchvision.models import resnet18

    torch.manual_seed(3)
    ref = resnet18(weights=None)
    path = tmp_path / "resnet18_imagenet.pth"
    torch.save(ref.state_dict(), path)

    model = build_model(get_config(18), 4, weights_path=path)
    w = model.trunk.conv1.weight.detach()
    w_ref = ref.conv1.weight.detach()
    assert w.shape == (64, 4, 7, 7)
    assert torch.equal(w[:, :3], w_ref)
    assert torch.allclose(w[:, 3], w_ref.mean(dim=1))
    assert torch.equal(model.trunk.layer3[1].conv2.weight, ref.layer3[1].conv2.weight)
    assert torch.equal(model.trunk.bn1.running_var, ref.bn1.running_var)

    model3 = build_model(get_config(18), 3, weights_path=path, trunk="full")
    assert torch.equal(model3.trunk.conv1.weight, w_ref)
    assert torch.equal(model3.trunk.layer4[0].conv1.weight, ref.layer4[0].conv1.weight)


def test_bad_weight_files_are_clear_errors(tmp_path):
    cfg = get_config(18)
    with pytest.raises(BinposeError, match="no such weights file"):
        build_model(cfg, 3, weights_path=tmp_path / "missing.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a zip")
    with pytest.raises(BinposeError, match=r"junk\.pth: cannot read"):
        build_model(cfg, 3, weights_path=tmp_path / "junk.pth")
    torch.save({"conv1.weight": torch.zeros(64, 3, 3, 3)}, tmp_path / "other.pth")
    with pytest.raises(BinposeError, match="expects"):
        build_model(cfg, 3, weights_path=tmp_path / "other.pth")
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, tmp_path / "partial.pth")
    with pytest.raises(BinposeError, match="not a complete"):
        build_model(cfg, 3, weights_path=tmp_path / "partial.pth")


def test_adapt_first_conv_channel_counts():
    w = torch.randn(64, 3, 7, 7)
    assert adapt_first_conv(w, 3) is w
    assert torch.equal(adapt_first_conv(w, 1), w[:, :1])
    w5 = adapt_first_conv(w, 5)
    assert torch.allclose(w5[:, 3], w5[:, 4]) and torch.allclose(w5[:, 4], w.mean(1))


def test_init_is_seeded_and_random():
    cfg = get_config(18)
    torch.manual_seed(0)
    a = build_model(cfg, 3)
    torch.manual_seed(0)
    b = build_model(cfg, 3)
    torch.manual_seed(1)
    c = build_model(cfg, 3)
    assert torch.equal(a.trunk.conv1.weight, b.trunk.conv1.weight)
    assert not torch.equal(a.trunk.conv1.weight, c.trunk.conv1.weight)
