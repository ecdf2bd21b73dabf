"""``binpose train --protocol paper``: the preset, explicit flags over it, a real tiny run
(raw XYZ input, no translation, best epoch by validation loss, resume), and the pieces it
needs (the validation loss, the unstandardised input spec)."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
import torch

from binpose.checkpoint import load_checkpoint
from binpose.cli import build_parser, main
from binpose.cli.train import options_from_args
from binpose.errors import BinposeError
from binpose.training.metrics_log import CSV_COLUMNS, read_metrics_csv
from binpose.training.runs import TrainOptions

PAPER = {
    "batch_size": 32,
    "width": 258,
    "height": 193,
    "channels": "xyz",
    "standardize": False,
    "translation": False,
    "augment": False,
    "trunk": "layer3",
    "head_type": "linear",
    "lr": 1e-3,
    "schedule": "constant",
    "warmup_epochs": 0.0,
    "epochs": 200,
    "symmetry_loss": "canonical",
    "select_by": "loss",
    "bin_decode": "argmax",
}
"""The rotation paper's bin experiment (kiwaikiki/3Drot, siet_for_bins), written out here
independently of binpose.training.protocols."""

TODAY = {
    "out": "runs/train",
    "heads": None,
    "real_only": False,
    "epochs": 200,
    "width": None,
    "height": None,
    "channels": None,
    "batch_size": 16,
    "lr": 1e-3,
    "seed": 0,
    "seeds": 1,
    "resume": False,
    "overwrite": False,
    "weights": None,
    "trunk": "layer3",
    "head_type": "linear",
    "translation": True,
    "translation_weight": 1.0,
    "augment": True,
    "workers": 0,
    "precision": "auto",
    "device": "auto",
    "progress": True,
    "schedule": "cosine",
    "warmup_epochs": 1.0,
    "symmetry_loss": "canonical",
    "init": None,
}
"""binpose train's options before --protocol existed."""

TINY = ["--width", "32", "--height", "24", "--no-progress"]


def _options(*argv: str) -> TrainOptions:
    return options_from_args(build_parser().parse_args(["train", "ROOT", *argv]))


# --- the preset, resolved --------------------------------------------------------------


def test_paper_preset_resolves_to_the_reference_values():
    opts = _options("--protocol", "paper")
    assert {k: getattr(opts, k) for k in PAPER} == PAPER
    assert opts.protocol == "paper" and opts.protocol_overrides == []
    # the rest stays binpose's default
    rest = {k: v for k, v in TODAY.items() if k not in PAPER}
    assert {k: getattr(opts, k) for k in rest} == rest
    assert opts == TrainOptions.for_protocol("paper", train_roots=["ROOT"])


@pytest.mark.parametrize(
    ("argv", "key", "value"),
    [
        (["--batch-size", "8"], "batch_size", 8),
        (["--translation"], "translation", True),
        (["--standardize"], "standardize", True),
        (["--augment"], "augment", True),
        (["--select-by", "error"], "select_by", "error"),
        (["--bin-decode", "soft"], "bin_decode", "soft"),
        (["--schedule", "cosine", "--warmup-epochs", "2"], "warmup_epochs", 2.0),
    ],
)
def test_an_explicit_flag_wins_over_the_preset(argv, key, value):
    opts = _options("--protocol", "paper", *argv)
    assert getattr(opts, key) == value
    assert key in opts.protocol_overrides
    untouched = {k: v for k, v in PAPER.items() if k not in opts.protocol_overrides}
    assert {k: getattr(opts, k) for k in untouched} == untouched


def test_a_flag_given_with_the_presets_value_is_no_override():
    opts = _options("--protocol", "paper", "--batch-size", "32", "--no-translation")
    assert opts.batch_size == 32 and opts.translation is False
    assert opts.protocol_overrides == []


def test_the_default_protocol_is_todays_behaviour():
    for opts in (_options(), _options("--protocol", "default")):
        assert {k: getattr(opts, k) for k in TODAY} == TODAY
        assert opts.standardize is True and opts.select_by == "error"
        assert opts.bin_decode == "soft"
        assert opts.protocol == "default" and opts.protocol_overrides == []
        assert opts == TrainOptions(train_roots=["ROOT"])
    # a flag given with its default value is taken as given, and changes nothing
    assert _options("--batch-size", "16", "--translation") == TrainOptions(train_roots=["ROOT"])
    # the old spellings still parse
    opts = _options("--no-translation", "--no-augment", "--no-progress")
    assert (opts.translation, opts.augment, opts.progress) == (False, False, False)


def test_options_contradicting_their_protocol_are_refused(tiny_root):
    from binpose.training.runs import train_runs

    with pytest.raises(BinposeError, match=r"batch_size 16 \(the preset's is 32\)"):
        train_runs(TrainOptions(train_roots=[str(tiny_root)], protocol="paper"))
    with pytest.raises(BinposeError, match="unknown protocol 'nope'; choose one of default"):
        TrainOptions.for_protocol("nope", train_roots=["ROOT"])


def test_help_explains_the_protocol(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for needle in (
        "--protocol {default,paper}",
        "--no-standardize",
        "--select-by {error,loss}",
        "--bin-decode {soft,argmax}",
        "any flag you give wins",
        "--batch-size 32 --width 258 --height 193 --channels xyz --no-standardize",
        "without --weights FILE this run starts from random initialisation",
        "bilinearly",
    ):
        assert needle in text, needle


# --- the pieces: the unstandardised spec and the validation loss ------------------------


def test_unstandardized_spec_feeds_the_raw_channels(tiny_spec):
    from binpose.data import InputSpec

    raw = tiny_spec.unstandardized()
    assert tiny_spec.standardized and not raw.standardized
    assert raw.mean == (0.0,) * 4 and raw.std == (1.0,) * 4
    assert (raw.width, raw.height, raw.channels) == (32, 24, "xyzi")
    assert raw.resize_rule == tiny_spec.resize_rule
    assert InputSpec.from_dict(raw.to_dict()) == raw


def test_validation_loss_is_the_training_loss_on_the_validation_set(tiny_data):
    from torch.utils.data import DataLoader

    from binpose.model import build_model
    from binpose.rotations import get_config
    from binpose.symmetry import BIN_SYMMETRY
    from binpose.training.loop import FitSettings, validate

    cfg = get_config(18)
    torch.manual_seed(0)
    model = build_model(cfg, 4, t_mean=tiny_data.t_mean, t_std=tiny_data.t_std).eval()
    _, va = tiny_data.datasets(None, 0)
    settings = FitSettings(epochs=1, batch_size=2, translation_weight=0.5, progress=False)
    val = validate(model, DataLoader(va, batch_size=2), cfg, BIN_SYMMETRY, settings)
    # by hand, one batch of the whole set: the rotation loss + 0.5 x the translation L1
    whole = next(iter(DataLoader(va, batch_size=len(va))))
    with torch.no_grad():
        out = model(whole["input"])
        rot = cfg.loss(out["rotation"], whole["R"])
        t = torch.nn.functional.l1_loss(
            model.translation_mm_to_normalized(out["translation"]),
            model.translation_mm_to_normalized(whole["t"].float()),
        )
    assert val["n"] == len(va) == 3
    assert val["loss"] == pytest.approx(float(rot + 0.5 * t), rel=1e-5)


# --- a real tiny run ------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory, tiny_root):
    """``--protocol paper`` on heads 18 and 3 at 32 x 24 px for 3 epochs: (out, stdout)."""
    out = tmp_path_factory.mktemp("paper") / "runs"
    argv = ["train", str(tiny_root), "--out", str(out), "--protocol", "paper"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([*argv, "--head", "18", "3", "--epochs", "3", *TINY]) == 0
    return out, buf.getvalue()


def test_paper_run_says_what_it_set(paper_run):
    _, text = paper_run
    assert "protocol paper: the rotation paper's bin experiment" in text
    assert "width          32  (yours; the preset's is 258)" in text
    assert "batch_size     32\n" in text
    assert "without --weights FILE this run starts from random initialisation" in text
    assert "input 32x24 xyz (raw, not standardised)" in text
    assert "translation head off" in text and "best epoch by validation loss" in text


def test_paper_run_checkpoint_records_the_protocol(paper_run):
    out, _ = paper_run
    best = load_checkpoint(out / "gs6d-ere" / "best.pt")
    record = best.meta["protocol"]
    assert record["name"] == "paper"
    assert record["overridden"] == ["width", "height", "epochs"]
    assert record["settings"] == {**PAPER, "width": 32, "height": 24, "epochs": 3}
    spec = best.input_spec
    assert spec.channels == "xyz" and spec.mean == (0.0,) * 3 and spec.std == (1.0,) * 3
    assert best.model_kwargs["translation"] is False
    assert not any(k.startswith("translation_head") for k in best.state_dict)
    assert best.meta["augment"] is None and best.meta["init"] == "random"
    assert best.config.bin_decode == "soft"  # not a binned head: unchanged
    binned = load_checkpoint(out / "euler_bin-ere" / "best.pt")
    assert binned.config.id == 3 and binned.config.bin_decode == "argmax"


def test_paper_run_keeps_the_epoch_of_lowest_validation_loss(paper_run):
    out, _ = paper_run
    run = out / "gs6d-ere"
    rows = read_metrics_csv(run / "metrics.csv")
    assert "val_loss" in CSV_COLUMNS and [r["epoch"] for r in rows] == [1, 2, 3]
    loss = [r["val_loss"] for r in rows]
    assert all(v is not None and np.isfinite(v) for v in loss)
    best_epoch = int(np.argmin(loss)) + 1
    assert [r["best"] for r in rows] == [int(v <= min(loss[: i + 1])) for i, v in enumerate(loss)]
    best = load_checkpoint(run / "best.pt")
    assert best.epoch == best_epoch and best.metrics["best_epoch"] == best_epoch
    assert best.metrics["select_by"] == "loss"
    assert best.metrics["val"]["loss"] == pytest.approx(loss[best_epoch - 1], rel=1e-5)
    assert [r["lr"] for r in rows] == [1e-3] * 3  # constant, no warm-up


def test_paper_checkpoint_predicts_through_the_predictor(paper_run, tiny_root):
    from binpose.data import prepare_input, scan_to_points
    from binpose.predictor import Predictor
    from binpose.scans import read_scan
    from binpose.transforms import orthonormalize

    out, _ = paper_run
    path = out / "gs6d-ere" / "best.pt"
    scan = read_scan(sorted(tiny_root.glob("scene0/scan_000.txt"))[0])
    predictor = Predictor.from_checkpoint(path, calibration=False)
    spec = predictor.input_spec
    # the input is the resized XYZ in mm, untouched; invalid pixels 0
    x = prepare_input(scan, spec)
    pts = scan_to_points(scan, spec)
    assert np.array_equal(x[:, pts.valid], np.moveaxis(pts.xyz, -1, 0)[:, pts.valid])
    assert not x[:, ~pts.valid].any()
    assert 800 < float(np.median(x[2, pts.valid])) < 2000  # mm
    pose = predictor.predict(scan)
    with torch.no_grad():
        raw = load_checkpoint(path).build_model()(torch.from_numpy(x)[None])["rotation"]
    R = orthonormalize(predictor.config.representation.decode(raw.float()).double().numpy())
    network = pose.network or pose  # refine "none": the pose is the network's own
    assert network.source == "network"
    np.testing.assert_allclose(network.R_cam_bin, R[0], atol=1e-5)


def test_select_by_loss_resumes_as_an_uninterrupted_run(tmp_path, tiny_root, capsys):
    base = ["train", str(tiny_root), "--protocol", "paper", "--head", "18", *TINY]
    split = [*base, "--out", str(tmp_path / "split")]
    assert main([*split, "--epochs", "1"]) == 0
    assert main([*split, "--epochs", "2", "--resume"]) == 0
    assert "resuming" in capsys.readouterr().out
    assert main([*base, "--out", str(tmp_path / "straight"), "--epochs", "2"]) == 0
    for name in ("last.pt", "best.pt"):
        a = load_checkpoint(tmp_path / "split" / "gs6d-ere" / name)
        b = load_checkpoint(tmp_path / "straight" / "gs6d-ere" / name)
        assert a.fingerprint == b.fingerprint and a.epoch == b.epoch, name
    drop = ("seconds", "train_images_per_s")
    ha, hb = (
        [{k: v for k, v in r.items() if k not in drop} for r in read_metrics_csv(p)]
        for p in (tmp_path / d / "gs6d-ere" / "metrics.csv" for d in ("split", "straight"))
    )
    assert ha == hb and len(ha) == 2
    loss = [r["val_loss"] for r in ha]
    assert a.metrics["best_epoch"] == int(np.argmin(loss)) + 1
    # the criterion is part of the run: another one is refused
    capsys.readouterr()
    assert main([*split, "--epochs", "3", "--resume", "--select-by", "error"]) == 2
    assert "select_by was 'loss', now 'error'" in capsys.readouterr().err


def test_no_standardize_refuses_a_standardised_init(tmp_path, tiny_root, capsys):
    out = tmp_path / "first"
    argv = ["train", str(tiny_root), "--head", "18", "--channels", "xyz", "--epochs", "1"]
    argv += ["--width", "16", "--height", "12", "--batch-size", "4", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    init = out / "gs6d-ere" / "best.pt"
    assert load_checkpoint(init).input_spec.standardized
    again = ["train", str(tiny_root), "--init", str(init), "--out", str(tmp_path / "x")]
    assert main([*again, "--no-standardize", "--epochs", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "standardises its input" in err and "--no-standardize" in err
    assert not (tmp_path / "x").exists()


def test_a_binned_run_resumes_only_with_its_decoding(tmp_path, tiny_root, capsys):
    argv = ["train", str(tiny_root), "--head", "4", *TINY, "--out", str(tmp_path / "r")]
    assert main([*argv, "--epochs", "1", "--bin-decode", "argmax"]) == 0
    assert load_checkpoint(tmp_path / "r" / "euler_bin-ce" / "last.pt").config.bin_decode == (
        "argmax"
    )
    capsys.readouterr()
    assert main([*argv, "--epochs", "2", "--resume"]) == 2  # the default decoding: soft
    assert "bin_decode was 'argmax', now 'soft'" in capsys.readouterr().err
    assert main([*argv, "--epochs", "2", "--resume", "--bin-decode", "argmax"]) == 0
