"""``binpose train`` end to end through binpose.cli.main, and its user errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from binpose.checkpoint import load_checkpoint
from binpose.cli import main
from binpose.training.metrics_log import read_metrics_csv

TINY = ["--width", "32", "--height", "24", "--batch-size", "4", "--no-progress"]


def test_two_heads_two_seeds_end_to_end(tmp_path, tiny_root, capsys):
    out = tmp_path / "runs"
    rc = main(
        [
            "train",
            str(tiny_root),
            "--out",
            str(out),
            "--head",
            "18",
            "aa4d-l2",
            "--epochs",
            "1",
            "--seeds",
            "2",
            "--seed",
            "3",
            *TINY,
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "random initialisation" in text
    for name in ("gs6d-ere", "aa4d-l2"):
        for seed in (3, 4):
            run = out / name / f"seed{seed}"
            for f in ("best.pt", "last.pt", "metrics.csv", "curves.png"):
                assert (run / f).is_file(), run / f
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted((r["config"], r["seed"]) for r in rows) == [
        ("aa4d-l2", "3"),
        ("aa4d-l2", "4"),
        ("gs6d-ere", "3"),
        ("gs6d-ere", "4"),
    ]
    # the table reports mean ± std over the two seeds, and its mean is the seeds' mean
    line = next(ln for ln in text.splitlines() if ln.startswith("18 "))
    assert "±" in line
    means = [float(r["mean"]) for r in rows if r["config"] == "gs6d-ere"]
    assert f"{np.mean(means):.2f} ± {np.std(means, ddof=1):.2f}" in line
    # the two seeds really differ
    a = load_checkpoint(out / "gs6d-ere" / "seed3" / "best.pt")
    b = load_checkpoint(out / "gs6d-ere" / "seed4" / "best.pt")
    assert a.fingerprint != b.fingerprint
    assert a.meta["args"]["heads"] == ["18", "aa4d-l2"] and a.meta["seed"] == 3


def test_checkpoint_from_the_cli_predicts_like_the_training_input(tmp_path, tiny_root):
    from binpose.data import prepare_input
    from binpose.scans import read_scan

    out = tmp_path / "runs"
    assert (
        main(
            [
                "train",
                str(tiny_root),
                "--out",
                str(out),
                "--head",
                "15",
                "--epochs",
                "1",
                "--no-augment",
                "--trunk",
                "full",
                "--head-type",
                "mlp",
                *TINY,
            ]
        )
        == 0
    )
    ckpt = load_checkpoint(out / "stereo5d-ere" / "best.pt")
    assert ckpt.input_spec.channels == "xyzin"  # auto: every scan has a texture
    assert ckpt.model_kwargs == {
        "in_channels": 7,
        "trunk": "full",
        "head": "mlp",
        "translation": True,
    }
    assert ckpt.meta["init"] == "random" and ckpt.meta["augment"] is None
    assert ckpt.meta["code_version"]["binpose"]
    model = ckpt.build_model()
    scan_path = sorted(tiny_root.glob("scene0/scan_000.txt"))[0]
    x = torch.from_numpy(prepare_input(read_scan(scan_path), ckpt.input_spec))[None]
    with torch.no_grad():
        out1 = model(x)
        out2 = load_checkpoint(out / "stereo5d-ere" / "best.pt").build_model()(x)
    assert torch.equal(out1["rotation"], out2["rotation"])
    assert out1["translation"].shape == (1, 3)
    # translation is in mm, near the bins' ~1.2 m
    assert 500 < float(out1["translation"][0, 2]) < 2500


def test_existing_run_needs_resume_or_overwrite(tmp_path, tiny_root, capsys):
    out = tmp_path / "runs"
    base = ["train", str(tiny_root), "--out", str(out), "--head", "gs6d-ere", *TINY]
    assert main([*base, "--epochs", "1", "--no-translation"]) == 0
    capsys.readouterr()
    assert main([*base, "--epochs", "1", "--no-translation"]) == 2
    assert "already holds a training run" in capsys.readouterr().err
    assert main([*base, "--epochs", "2", "--no-translation", "--resume"]) == 0
    assert "resuming" in capsys.readouterr().out
    rows = read_metrics_csv(out / "gs6d-ere" / "metrics.csv")
    assert [r["epoch"] for r in rows] == [1, 2]
    assert rows[0]["val_t_mean_mm"] is None  # no translation head
    # through the CLI too (default precision: bf16 where native), 1 + resume 1 == 2
    straight = tmp_path / "straight"
    argv = ["train", str(tiny_root), "--out", str(straight), "--head", "gs6d-ere", *TINY]
    assert main([*argv, "--epochs", "2", "--no-translation"]) == 0
    a = load_checkpoint(out / "gs6d-ere" / "last.pt")
    b = load_checkpoint(straight / "gs6d-ere" / "last.pt")
    assert a.fingerprint == b.fingerprint
    assert a.meta["precision"] == b.meta["precision"]
    assert main([*base, "--epochs", "1", "--overwrite"]) == 0
    rows = read_metrics_csv(out / "gs6d-ere" / "metrics.csv")
    assert [r["epoch"] for r in rows] == [1] and rows[0]["val_t_mean_mm"] is not None


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{missing}"], "dataset root not found"),
        (["{empty}"], "no annotated scans found"),
        (["{root}", "--head", "99"], "unknown head '99'"),
        (["{root}", "--head", "quaternion-magic"], "unknown head"),
        (["{root}", "--weights", "{missing}"], "no such weights file"),
        (["{root}", "--seeds", "0"], "--seeds must be >= 1"),
    ],
)
def test_user_errors_are_one_clear_line(tmp_path, tiny_root, capsys, args, message):
    (tmp_path / "empty" / "scene").mkdir(parents=True)
    subs = {"missing": tmp_path / "nope", "empty": tmp_path / "empty", "root": tiny_root}
    argv = [a.format(**subs) for a in args]
    rc = main(["train", *argv, "--out", str(tmp_path / "o"), "--epochs", "1", *TINY])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and err.startswith("error: ") and "Traceback" not in err


def test_real_only_drops_synthetic_scenes(tmp_path, tiny_root, capsys):
    out = tmp_path / "runs"
    assert (
        main(
            [
                "train",
                str(tiny_root),
                "--out",
                str(out),
                "--head",
                "18",
                "--epochs",
                "1",
                "--real-only",
                *TINY,
            ]
        )
        == 0
    )
    assert "real only, 0 synthetic in training" in capsys.readouterr().out
    ckpt = load_checkpoint(out / "gs6d-ere" / "best.pt")
    assert ckpt.meta["data"]["real_only"] is True
    assert ckpt.meta["data"]["n_train"] + ckpt.meta["data"]["n_val"] == 6
