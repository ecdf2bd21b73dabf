"""``--bin-decode``: the binned heads decoding soft (binpose) or argmax (the paper's code)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from binpose.rotations import BIN_DECODES, get_config, get_representation
from binpose.rotations.binning import AA_BINS, EULER_BINS
from tests.testkit import rot, save_tiny_checkpoint


def _two_peaks(n: int, a: int, b: int) -> torch.Tensor:
    """(n,) logits with two equal peaks at classes a and b (the rest far below)."""
    logits = torch.full((n,), -30.0, dtype=torch.float64)
    logits[[a, b]] = 10.0
    return logits


def test_argmax_takes_the_most_likely_class_centre():
    logits = torch.zeros(2, 360, dtype=torch.float64)
    logits[0, 200], logits[1, 3] = 5.0, 7.0  # centres -179.5 + k deg
    got = torch.rad2deg(EULER_BINS.argmax_angle(logits))
    assert got.tolist() == pytest.approx([20.5, -176.5])
    aa = torch.zeros(180, dtype=torch.float64)
    aa[179] = 1.0
    assert math.degrees(float(AA_BINS.argmax_angle(aa))) == pytest.approx(179.5)


def test_linear_mean_has_the_references_seam_at_zero_the_circular_mean_has_none():
    # a distribution split between -0.5 deg (class 179) and +0.5 deg (class 180)
    near_zero = _two_peaks(360, 179, 180)
    assert math.degrees(float(EULER_BINS.soft_angle(near_zero))) == pytest.approx(0.0, abs=1e-6)
    # the reference's bins run over [0, 360): -0.5 is 359.5 there, and the mean is 180
    assert math.degrees(float(EULER_BINS.linear_angle(near_zero))) == pytest.approx(180.0)
    # split at +-180 deg: the circular mean wraps, the linear one (in [0, 360)) is fine there
    near_180 = _two_peaks(360, 0, 359)
    assert abs(math.degrees(float(EULER_BINS.soft_angle(near_180)))) == pytest.approx(180.0)
    assert math.degrees(float(EULER_BINS.linear_angle(near_180))) == pytest.approx(180.0)
    # linear bins (the A-A angle): linear_angle is the soft mean
    aa = torch.randn(4, 180, dtype=torch.float64)
    assert torch.allclose(AA_BINS.linear_angle(aa), AA_BINS.soft_angle(aa))


def test_modes_and_their_registry():
    assert BIN_DECODES == ("soft", "argmax")
    rep = get_representation("euler_bin")
    assert rep.bin_decode == "soft" and rep.with_bin_decode("soft") is rep
    arg = rep.with_bin_decode("argmax")
    assert arg.bin_decode == "argmax" and arg is rep.with_bin_decode("argmax")
    assert arg.with_bin_decode("soft") is rep
    gs = get_representation("gs6d")
    assert gs.with_bin_decode("argmax") is gs  # no class logits: unchanged
    with pytest.raises(ValueError, match="soft, argmax"):
        rep.with_bin_decode("mode")
    cfg = get_config(3).with_bin_decode("argmax")
    assert cfg.bin_decode == "argmax" and cfg.representation is arg and cfg.id == 3
    assert get_config(18).with_bin_decode("argmax") is get_config(18)
    assert "argmax decode" in repr(cfg) and "decode" not in repr(get_config(18))
    with pytest.raises(ValueError, match="bin decode"):
        get_config(13).with_bin_decode("hard")


@pytest.mark.parametrize("name", ["euler_bin", "aa_bin"])
def test_argmax_decode_recovers_a_peaked_target_and_differs_from_soft_on_two_peaks(name):
    R = torch.as_tensor(rot("z", 37.2) @ rot("y", -21.4) @ rot("x", 63.9))
    soft = get_representation(name)
    arg = soft.with_bin_decode("argmax")
    raw = 50.0 * soft.encode(R)  # one peaked class per angle (A-A bin: the axis too)
    for rep in (soft, arg):
        err = torch.rad2deg(torch.arccos(((rep.decode(raw) @ R.T).trace() - 1) / 2 * (1 - 1e-12)))
        assert float(err) < 1.0  # within a bin
    # two equal peaks 40 classes apart: soft averages between them, argmax takes one
    raw2 = raw.clone()
    cls = soft.classes(R).reshape(-1)
    if name == "euler_bin":
        raw2[int(cls[0]) + 40] = raw2[int(cls[0])]
    else:
        raw2[3 + int(cls) + 40] = raw2[3 + int(cls)]
    gap = torch.rad2deg(torch.arccos(((soft.decode(raw2) @ arg.decode(raw2).T).trace() - 1) / 2))
    assert float(gap) > 15.0


def test_config_3_argmax_trains_through_the_linear_mean_and_has_gradients():
    soft, arg = get_config(3), get_config(3).with_bin_decode("argmax")
    R = torch.as_tensor(np.stack([rot("z", 0.4), rot("z", 120.0)]))  # alpha near 0: the seam
    raw = torch.zeros(2, 1080, dtype=torch.float64)
    raw[:, :1080] = -30.0
    # alpha split between -0.5 and +0.5 deg; beta, gamma peaked at 0 (classes 179/180)
    raw[0, [179, 180]] = 10.0
    raw[1, 300] = 10.0  # alpha 120.5 deg: far from the seam
    raw[:, 360 + 180] = 10.0
    raw[:, 720 + 180] = 10.0
    raw.requires_grad_(True)
    loss_soft = soft.loss_per_sample(raw, R)
    loss_arg = arg.loss_per_sample(raw, R)
    deg_soft, deg_arg = (
        np.degrees(loss_soft.detach().numpy()),
        np.degrees(loss_arg.detach().numpy()),
    )
    # the circular mean decodes alpha = 0 (0.4 deg off for sample 0); the reference's linear
    # mean decodes it near 180 deg: its loss is ~180 deg for sample 0
    assert deg_soft[0] < 1.0 and deg_arg[0] > 170.0
    assert deg_soft[1] == pytest.approx(deg_arg[1], abs=0.01)  # alpha 120: no seam there
    loss_arg.sum().backward()
    assert raw.grad is not None and torch.isfinite(raw.grad).all() and raw.grad.abs().sum() > 0
    # the CE configs' losses do not decode: the same in both modes
    for cid in (4, 13, 14):
        c = get_config(cid)
        x = torch.randn(2, c.representation.dim, dtype=torch.float64)
        assert torch.equal(
            c.loss_per_sample(x, R), c.with_bin_decode("argmax").loss_per_sample(x, R)
        )


def test_the_checkpoint_keeps_the_decoding_and_the_predictor_can_override_it(tmp_path):
    from binpose.checkpoint import load_checkpoint
    from binpose.predictor import Predictor

    path = save_tiny_checkpoint(tmp_path / "a.pt", get_config(4).with_bin_decode("argmax"))
    ckpt = load_checkpoint(path)
    assert ckpt.config_dict["bin_decode"] == "argmax" and ckpt.config.bin_decode == "argmax"
    p = Predictor.from_checkpoint(path, warmup=False, calibration=False)
    assert p.representation.bin_decode == "argmax"
    p = Predictor.from_checkpoint(path, warmup=False, calibration=False, bin_decode="soft")
    assert p.representation.bin_decode == "soft" and p.config.id == 4
    soft = load_checkpoint(save_tiny_checkpoint(tmp_path / "b.pt", 4))
    assert soft.config.bin_decode == "soft"


def test_checkpoints_from_before_bin_decode_decode_soft(tmp_path):
    from binpose.checkpoint import CheckpointError, load_checkpoint

    path = save_tiny_checkpoint(tmp_path / "old.pt", 3)
    payload = torch.load(path, weights_only=False)
    del payload["config"]["bin_decode"]  # as written before the flag existed
    torch.save(payload, path)
    assert load_checkpoint(path).config.bin_decode == "soft"
    payload["config"]["bin_decode"] = "median"
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="median"):
        load_checkpoint(path).config  # noqa: B018


def test_aa_bin_trains_soft_in_both_modes():
    arg = get_representation("aa_bin").with_bin_decode("argmax")
    raw = torch.randn(3, 183, dtype=torch.float64, requires_grad=True)
    soft = get_representation("aa_bin").decode(raw)
    assert torch.allclose(arg.decode_for_loss(raw), soft)
    arg.decode_for_loss(raw).sum().backward()
    assert raw.grad is not None and raw.grad[:, 3:].abs().sum() > 0  # the angle logits learn


def test_a_decode_override_is_not_the_model_a_calibration_was_fitted_for(tmp_path):
    from binpose.checkpoint import load_checkpoint
    from binpose.predictor import Predictor
    from binpose.refine.confidence import FEATURE_NAMES, Calibration

    path = save_tiny_checkpoint(tmp_path / "c.pt", 4)
    n = len(FEATURE_NAMES)
    calib = Calibration(
        FEATURE_NAMES, (0.0,) * n, (1.0,) * n, (1.0,) * n, 0.0, 0.5,
        info={"checkpoint_fingerprint": load_checkpoint(path).fingerprint},
    )  # fmt: skip
    same = Predictor.from_checkpoint(path, warmup=False, calibration=calib)
    other = Predictor.from_checkpoint(path, warmup=False, calibration=calib, bin_decode="argmax")
    assert same.calibration_info["fitted_for_this_model"]
    assert not other.calibration_info["fitted_for_this_model"]
