"""Checkpoints: round trip in a fresh process, self-description, clear errors on bad files."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import torch

from binpose.checkpoint import (
    FORMAT_VERSION,
    load_checkpoint,
    save_checkpoint,
    weights_fingerprint,
)
from binpose.errors import CheckpointError
from binpose.model import build_model
from binpose.symmetry import BIN_SYMMETRY


def _trained_model(config, spec, steps=2):
    torch.manual_seed(0)
    model = build_model(config, spec.num_channels, t_mean=[10, -20, 1200], t_std=[50, 40, 200])
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = torch.randn(4, *spec.shape)
    for _ in range(steps):
        out = model(x)
        loss = out["rotation"].square().mean() + out["translation"].abs().mean() * 1e-3
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval(), opt


def _save(path, model, config, spec, **kw):
    return save_checkpoint(
        path,
        model,
        config=config,
        input_spec=spec,
        symmetry=BIN_SYMMETRY,
        metrics={"best_epoch": 1, "val": {"mean": 12.5}},
        meta={"args": {"epochs": 2}, "data_fingerprint": "abc"},
        **kw,
    )


def test_round_trip_describes_itself(tmp_path, gs6d_config, tiny_spec):
    model, opt = _trained_model(gs6d_config, tiny_spec)
    rng = {"torch": torch.get_rng_state(), "python": [1, 2, 3]}
    path = _save(
        tmp_path / "best.pt", model, gs6d_config, tiny_spec, optimizer=opt, epoch=2, rng_state=rng
    )
    assert not [p for p in tmp_path.iterdir() if p.name != "best.pt"]  # no temp files left

    ckpt = load_checkpoint(path)
    assert ckpt.config.id == 18 and ckpt.config.name == gs6d_config.name
    assert ckpt.input_spec == tiny_spec
    assert ckpt.symmetry.name == BIN_SYMMETRY.name
    assert np.array_equal(ckpt.symmetry.elements, BIN_SYMMETRY.elements)
    assert ckpt.model_kwargs == {
        "in_channels": 4,
        "trunk": "layer3",
        "head": "linear",
        "translation": True,
    }
    assert ckpt.metrics["val"]["mean"] == 12.5
    assert ckpt.meta["data_fingerprint"] == "abc"
    assert ckpt.meta["code_version"]["binpose"]
    assert "created" in ckpt.meta
    assert ckpt.fingerprint == weights_fingerprint(model.state_dict())
    assert ckpt.epoch == 2
    assert torch.equal(ckpt.rng_state["torch"], rng["torch"])
    assert ckpt.optimizer_state["param_groups"][0]["lr"] == 1e-3
    # the descriptive parts are plain JSON
    json.dumps(
        {
            k: ckpt.data[k]
            for k in ("config", "model_kwargs", "input_spec", "symmetry", "metrics", "meta")
        }
    )

    x = torch.randn(3, *tiny_spec.shape)
    with torch.no_grad():
        before = model(x)
        del model
        rebuilt = ckpt.build_model()
        assert not rebuilt.training
        after = rebuilt(x)
    assert torch.equal(before["rotation"], after["rotation"])
    assert torch.equal(before["translation"], after["translation"])


def test_loads_alone_in_a_fresh_process(tmp_path, gs6d_config, tiny_spec):
    model, _ = _trained_model(gs6d_config, tiny_spec)
    path = _save(tmp_path / "last.pt", model, gs6d_config, tiny_spec)
    x = torch.randn(2, *tiny_spec.shape)
    torch.save(x, tmp_path / "x.pt")
    with torch.no_grad():
        expected = model(x)
    code = (
        "import sys, torch\n"
        "from binpose.checkpoint import load_checkpoint\n"
        "ck = load_checkpoint(sys.argv[1])\n"
        "m = ck.build_model()\n"
        "x = torch.load(sys.argv[2], weights_only=True)\n"
        "with torch.no_grad():\n"
        "    out = m(x)\n"
        "torch.save({k: v for k, v in out.items()}, sys.argv[3])\n"
    )
    subprocess.run(
        [sys.executable, "-c", code, str(path), str(tmp_path / "x.pt"), str(tmp_path / "out.pt")],
        check=True,
        timeout=120,
    )
    got = torch.load(tmp_path / "out.pt", weights_only=True)
    assert torch.equal(got["rotation"], expected["rotation"])
    assert torch.equal(got["translation"], expected["translation"])


def _good_file(tmp_path, config, spec):
    model, _ = _trained_model(config, spec, steps=0)
    return _save(tmp_path / "good.pt", model, config, spec)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(CheckpointError, match="not a file"):
        load_checkpoint(tmp_path)


def test_truncated_file(tmp_path, gs6d_config, tiny_spec):
    good = _good_file(tmp_path, gs6d_config, tiny_spec)
    data = good.read_bytes()
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"truncated\.pt: cannot read"):
        load_checkpoint(bad)


def test_garbage_and_empty_files(tmp_path):
    (tmp_path / "garbage.pt").write_bytes(b"this is not a checkpoint at all" * 10)
    (tmp_path / "empty.pt").write_bytes(b"")
    for name in ("garbage.pt", "empty.pt"):
        with pytest.raises(CheckpointError, match=name):
            load_checkpoint(tmp_path / name)


def test_foreign_torch_file(tmp_path):
    torch.save({"conv.weight": torch.zeros(2, 2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a binpose checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")


class _Evil:
    def __reduce__(self):
        return (print, ("pickled code ran",))


def test_pickled_code_is_not_run(tmp_path, capsys):
    torch.save({"format": "binpose-checkpoint", "x": _Evil()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match=r"evil\.pt: cannot read"):
        load_checkpoint(tmp_path / "evil.pt")
    assert "pickled code ran" not in capsys.readouterr().out


def test_flipped_weight_is_detected(tmp_path, gs6d_config, tiny_spec):
    good = _good_file(tmp_path, gs6d_config, tiny_spec)
    data = torch.load(good, weights_only=True)
    name = next(iter(data["weights"]))
    data["weights"][name] = data["weights"][name] + 1.0
    torch.save(data, tmp_path / "tampered.pt")
    with pytest.raises(CheckpointError, match="fingerprint"):
        load_checkpoint(tmp_path / "tampered.pt")


def test_corrupted_zip_member(tmp_path, gs6d_config, tiny_spec):
    good = _good_file(tmp_path, gs6d_config, tiny_spec)
    bad = tmp_path / "bitrot.pt"
    raw = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as zf:  # flip bytes inside the largest tensor record
        info = max(zf.infolist(), key=lambda i: i.file_size)
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 64
    for i in range(start, start + 16):
        raw[i] ^= 0xFF
    bad.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"bitrot\.pt"):
        load_checkpoint(bad)


def test_newer_format_and_missing_fields(tmp_path, gs6d_config, tiny_spec):
    good = _good_file(tmp_path, gs6d_config, tiny_spec)
    data = torch.load(good, weights_only=True)
    torch.save({**data, "format_version": FORMAT_VERSION + 1}, tmp_path / "newer.pt")
    with pytest.raises(CheckpointError, match="newer"):
        load_checkpoint(tmp_path / "newer.pt")
    del data["input_spec"]
    torch.save(data, tmp_path / "partial.pt")
    with pytest.raises(CheckpointError, match="lacks input_spec"):
        load_checkpoint(tmp_path / "partial.pt")


def test_failed_save_keeps_the_old_file(tmp_path, gs6d_config, tiny_spec):
    good = _good_file(tmp_path, gs6d_config, tiny_spec)
    before = good.read_bytes()
    model, _ = _trained_model(gs6d_config, tiny_spec, steps=1)
    with pytest.raises(ValueError, match="JSON"):
        save_checkpoint(
            good,
            model,
            config=gs6d_config,
            input_spec=tiny_spec,
            symmetry=BIN_SYMMETRY,
            metrics={"bad": object()},
            meta={},
        )
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.pt"]
