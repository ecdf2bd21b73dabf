"""The training loop on real (tiny) data: learning, best-epoch selection, exact resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from binpose.checkpoint import load_checkpoint
from binpose.data import AugmentConfig
from binpose.errors import BinposeError
from binpose.model import build_model
from binpose.rotations import get_config
from binpose.symmetry import BIN_SYMMETRY
from binpose.training.loop import FitSettings, fit, validate
from binpose.training.metrics_log import CSV_COLUMNS, read_metrics_csv
from binpose.training.rng import seed_everything


def _fit(
    data,
    out,
    *,
    epochs,
    cfg_id=18,
    seed=0,
    augment=None,
    resume=False,
    train_ds=None,
    lr=1e-3,
    batch_size=4,
    init_seed=None,
):
    cfg = get_config(cfg_id)
    seed_everything(seed if init_seed is None else init_seed)
    model = build_model(cfg, data.spec.num_channels, t_mean=data.t_mean, t_std=data.t_std)
    tr, va = data.datasets(augment, seed)
    settings = FitSettings(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=False)
    meta = {"data_fingerprint": data.fingerprint}
    return fit(
        model,
        cfg,
        train_ds if train_ds is not None else tr,
        va,
        out,
        settings,
        input_spec=data.spec,
        symmetry=BIN_SYMMETRY,
        meta=meta,
        resume=resume,
        log=lambda _m: None,
        name=cfg.name,
    )


def test_overfitting_a_few_samples_lowers_the_loss(tmp_path, tiny_data):
    from torch.utils.data import Subset

    tr, _ = tiny_data.datasets(None, 0)
    few = Subset(tr, [0, 1, 2, 3])
    res = _fit(tiny_data, tmp_path, epochs=12, train_ds=few, lr=3e-3)
    losses = [r["train_loss"] for r in res.history]
    errs = [r["train_rot_mean_deg"] for r in res.history]
    assert losses[-1] < 0.35 * losses[0], losses
    assert min(errs[-3:]) < 0.5 * errs[0], errs


def test_best_checkpoint_is_the_best_validation_epoch(tmp_path, tiny_data):
    res = _fit(tiny_data, tmp_path, epochs=3, cfg_id=15, augment=AugmentConfig())
    rows = read_metrics_csv(tmp_path / "metrics.csv")
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    assert set(CSV_COLUMNS) <= set(rows[0])
    val = [r["val_rot_mean_deg"] for r in rows]
    best_epoch = int(np.argmin(val)) + 1
    assert res.best_epoch == best_epoch
    assert [r["best"] for r in rows] == [int(v <= min(val[: i + 1])) for i, v in enumerate(val)]
    assert (tmp_path / "curves.png").stat().st_size > 1000

    best = load_checkpoint(tmp_path / "best.pt")
    last = load_checkpoint(tmp_path / "last.pt")
    assert best.epoch == best_epoch and last.epoch == 3
    assert best.metrics["best_epoch"] == best_epoch
    assert best.metrics["val"]["mean"] == pytest.approx(val[best_epoch - 1], rel=1e-5)
    assert best.optimizer_state is None and last.optimizer_state is not None
    assert best.meta["data_fingerprint"] == tiny_data.fingerprint

    # the saved best weights really give the recorded validation error
    from torch.utils.data import DataLoader

    _, va = tiny_data.datasets(None, 0)
    settings = FitSettings(epochs=1, batch_size=4, progress=False)
    again = validate(
        best.build_model(), DataLoader(va, batch_size=4), best.config, best.symmetry, settings
    )
    assert again["mean"] == pytest.approx(val[best_epoch - 1], rel=1e-4)
    assert again["n"] == len(va) == 3


def test_resume_equals_an_uninterrupted_run(tmp_path, tiny_data):
    aug = AugmentConfig()
    full = _fit(tiny_data, tmp_path / "full", epochs=2, augment=aug, seed=5)
    _fit(tiny_data, tmp_path / "split", epochs=1, augment=aug, seed=5)
    # a different global RNG state before resuming: resume must restore the saved one
    resumed = _fit(
        tiny_data, tmp_path / "split", epochs=2, augment=aug, seed=5, resume=True, init_seed=77
    )
    assert resumed.resumed_from == 1 and resumed.epochs_run == 1

    a = load_checkpoint(tmp_path / "full" / "last.pt")
    b = load_checkpoint(tmp_path / "split" / "last.pt")
    assert a.fingerprint == b.fingerprint
    for k in a.state_dict:
        assert torch.equal(a.state_dict[k], b.state_dict[k]), k
    assert torch.equal(a.rng_state["torch"], b.rng_state["torch"])
    drop = ("seconds", "train_images_per_s")
    ha = [{k: v for k, v in r.items() if k not in drop} for r in full.history]
    hb = [{k: v for k, v in r.items() if k not in drop} for r in resumed.history]
    assert ha == hb
    assert len(read_metrics_csv(tmp_path / "split" / "metrics.csv")) == 2


def test_resume_refuses_a_different_run(tmp_path, tiny_data):
    _fit(tiny_data, tmp_path, epochs=1, cfg_id=18)
    with pytest.raises(BinposeError, match="cannot resume"):
        _fit(tiny_data, tmp_path, epochs=2, cfg_id=19, resume=True)
    (tmp_path / "last.pt").write_bytes(b"garbage")
    with pytest.raises(BinposeError, match=r"cannot resume.*last\.pt"):
        _fit(tiny_data, tmp_path, epochs=2, cfg_id=18, resume=True)
