"""The pretrained model shipped with binpose: present, small, described, and loadable by name."""

from __future__ import annotations

import hashlib
import re

import pytest
from testkit import simulate_root

from binpose.checkpoint import load_checkpoint
from binpose.errors import CheckpointError
from binpose.pretrained import PRETRAINED, pretrained_card, pretrained_path, resolve_checkpoint

MAX_BYTES = 12 * 1024 * 1024


def test_shipped_model_is_small_and_loads_by_name():
    path = pretrained_path()
    assert path.is_file() and path.stat().st_size <= MAX_BYTES
    ckpt = load_checkpoint(PRETRAINED)
    assert ckpt.path == path and resolve_checkpoint(PRETRAINED) == path
    assert ckpt.config.name == "binsym9d-l2" and ckpt.input_spec.channels == "xyzin"
    assert ckpt.symmetry.name == "c2z"
    ckpt.build_model()  # the weights fit the stored network


def test_model_card_states_the_files_sha256_and_fingerprint():
    card = pretrained_card().read_text(encoding="utf-8")
    digest = hashlib.sha256(pretrained_path().read_bytes()).hexdigest()
    assert re.search(rf"\b{digest}\b", card), "the card's SHA-256 is not the shipped file's"
    assert load_checkpoint(PRETRAINED).fingerprint in card
    for section in ("## Data", "## Recipe", "## Reproduce", "## Figures", "## Limits"):
        assert section in card, section


def test_a_corrupt_shipped_model_is_named(tmp_path, monkeypatch):
    import binpose.pretrained as pretrained

    models = tmp_path / "models"
    models.mkdir()
    (models / "pretrained.pt").write_bytes(b"\x00" * 64)
    monkeypatch.setattr(pretrained, "_MODELS", models)
    with pytest.raises(CheckpointError, match=str(models / "pretrained.pt")):
        load_checkpoint(PRETRAINED)


def test_the_positions_only_companion_is_shipped_described_and_used(tmp_path, capsys):
    """pretrained-xyzn: small, its card states its file, and a scan of XYZ only (an .npy
    as depth cameras write) is answered by it where the shipped model needs intensity."""
    import json

    import numpy as np

    from binpose.cli import main
    from binpose.predictor import Predictor
    from binpose.pretrained import PRETRAINED_XYZN, companion_path

    path = companion_path()
    assert path.is_file() and path.stat().st_size <= MAX_BYTES
    ckpt = load_checkpoint(PRETRAINED_XYZN)
    assert ckpt.input_spec.channels == "xyzn" and ckpt.config.name == "binsym9d-l2"
    card = path.with_suffix(".md").read_text(encoding="utf-8")
    assert hashlib.sha256(path.read_bytes()).hexdigest() in card and ckpt.fingerprint in card
    p = Predictor.from_checkpoint(PRETRAINED)
    assert p.companion is not None and p.companion.checkpoint.fingerprint == ckpt.fingerprint
    assert p.companion.calibration_info["fitted_for_this_model"]
    # an XYZ-only scan of a simulated bin: answered (not refused), by the companion
    from binpose.scans import read_scan

    simulate_root(tmp_path / "sim", 1, 1, (258, 193), seed=4243)
    scan = read_scan(next((tmp_path / "sim").glob("*/scan_000.txt")))
    npy = tmp_path / "frame.npy"
    np.save(npy, scan.xyz)
    assert main(["predict", "pretrained", str(npy), "--json", "--no-write"]) == 0
    (res,) = json.loads(capsys.readouterr().out)
    assert res["config"] == "binsym9d-l2" and res["calibration"]["fitted_for_this_model"]
    assert res["calibration"]["source"].endswith("pretrained-xyzn.calibration.json")
