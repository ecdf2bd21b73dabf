"""``binpose train --init CK``: fine-tuning from a trained model, and its refusals."""

from __future__ import annotations

import pytest
import torch

from binpose.checkpoint import load_checkpoint
from binpose.cli import main

TINY = ["--batch-size", "4", "--no-progress", "--epochs", "1"]


@pytest.fixture(scope="module")
def first_run(tmp_path_factory, tiny_root):
    """A 1-epoch gs6d-ere run at 32 x 24 px, xyzi: the model to start from."""
    out = tmp_path_factory.mktemp("init") / "first"
    argv = ["train", str(tiny_root), "--out", str(out), "--head", "18"]
    assert main([*argv, "--width", "32", "--height", "24", "--channels", "xyzi", *TINY]) == 0
    return out / "gs6d-ere" / "best.pt"


def test_init_takes_weights_head_and_input_spec(tmp_path, tiny_root, first_run, capsys):
    out = tmp_path / "tuned"
    # no --head, --width, --height, --channels: all come from the checkpoint; a learning
    # rate of ~0 keeps the weights where --init put them
    argv = ["train", str(tiny_root), "--out", str(out), "--init", str(first_run), "--lr", "1e-12"]
    assert main([*argv, *TINY]) == 0
    assert f"the weights of {first_run}" in capsys.readouterr().out
    a, b = load_checkpoint(first_run), load_checkpoint(out / "gs6d-ere" / "best.pt")
    assert b.config.id == 18 and b.input_spec == a.input_spec  # normalisation kept
    assert b.meta["init"] == f"checkpoint:{a.fingerprint}"
    for name in ("trunk.conv1.weight", "rotation_head.weight"):
        key = next(k for k in a.state_dict if k.endswith(name))
        torch.testing.assert_close(b.state_dict[key], a.state_dict[key], rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--head", "11"], "its head is 18 gs6d-ere, this run trains 11 aa4d-l2"),
        (["--width", "64"], "its input is 32x24, this run asks for 64x24"),
        (["--channels", "xyzn"], "its channels are xyzi, this run asks for xyzn"),
        (["--no-translation"], "its translation is True, this run asks for False"),
    ],
)
def test_init_refuses_another_head_or_input(tmp_path, tiny_root, first_run, capsys, extra, message):
    argv = ["train", str(tiny_root), "--out", str(tmp_path / "x"), "--init", str(first_run)]
    assert main([*argv, *extra, *TINY]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --init ") and message in err and str(first_run) in err
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_init_on_a_subset_of_channels_keeps_their_filters_and_statistics(
    tmp_path, tiny_root, first_run, capsys
):
    # an xyz run from the xyzi model (a positions-only companion from an intensity model):
    # the first convolution keeps the X, Y, Z filters, the spec their statistics
    out = tmp_path / "xyz"
    argv = ["train", str(tiny_root), "--out", str(out), "--init", str(first_run)]
    assert main([*argv, "--channels", "xyz", "--lr", "1e-12", *TINY]) == 0
    a, b = load_checkpoint(first_run), load_checkpoint(out / "gs6d-ere" / "best.pt")
    assert b.input_spec.channels == "xyz" and b.input_spec.mean == a.input_spec.mean[:3]
    assert b.input_spec.std == a.input_spec.std[:3]
    key = next(k for k in a.state_dict if k.endswith("trunk.conv1.weight"))
    assert tuple(b.state_dict[key].shape[:2]) == (a.state_dict[key].shape[0], 3)
    torch.testing.assert_close(b.state_dict[key], a.state_dict[key][:, :3], rtol=0, atol=1e-6)


def test_init_with_a_missing_or_corrupt_file_names_it(tmp_path, tiny_root, capsys):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    for ref, text in ((tmp_path / "none.pt", "no such checkpoint file"), (bad, "cannot read")):
        argv = ["train", str(tiny_root), "--out", str(tmp_path / "x"), "--init", str(ref)]
        assert main([*argv, *TINY]) == 2
        err = capsys.readouterr().err
        assert str(ref) in err and text in err and "Traceback" not in err


def test_missing_shipped_model_names_the_file(tmp_path, tiny_root, capsys, monkeypatch):
    import binpose.pretrained as pretrained

    monkeypatch.setattr(pretrained, "_MODELS", tmp_path / "models")  # an install without it
    argv = ["train", str(tiny_root), "--out", str(tmp_path / "x"), "--init", "pretrained"]
    assert main([*argv, *TINY]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "models" / "pretrained.pt") in err and "missing" in err
