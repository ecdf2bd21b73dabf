"""``binpose serve``: options over BINPOSE_* variables, clear errors, the environment handed
to uvicorn's factory (and to each worker process)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from binpose.cli import build_parser, main
from binpose.cli.serve import _export, log_config, resolve_settings


def _args(argv: list[str]) -> argparse.Namespace:
    return build_parser().parse_args(["serve", *argv])


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch):
    """No BINPOSE_* variable before the test, and none left after it (``_export`` sets
    them: monkeypatch restores each to absent)."""
    from service.settings import Settings

    for name in Settings.model_fields:
        monkeypatch.delenv(f"BINPOSE_{name.upper()}", raising=False)


def test_help_lists_options_and_env(capsys):
    with pytest.raises(SystemExit) as info:
        main(["serve", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for text in ("--checkpoint", "--host", "--port", "--workers", "--refine", "FILE.rrd|ADDR",
                 "$BINPOSE_CHECKPOINT", "127.0.0.1", "8000", "/predict", "/readyz"):  # fmt: skip
        assert text in out, text


def test_no_checkpoint_means_the_shipped_model(monkeypatch, tmp_path: Path, capsys):
    import binpose.pretrained as pretrained

    settings = resolve_settings(_args([]))
    assert settings.checkpoint == pretrained.pretrained_path().resolve()
    assert resolve_settings(_args(["--checkpoint", "pretrained"])).checkpoint == settings.checkpoint
    monkeypatch.setattr(pretrained, "_MODELS", tmp_path / "models")  # an install without it
    assert main(["serve"]) == 2
    err = capsys.readouterr().err
    assert "shipped pretrained model is missing" in err and str(tmp_path / "models") in err


def test_errors_are_one_line(capsys, tmp_path: Path, checkpoint: Path):
    assert main(["serve", "--checkpoint", str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt: no such checkpoint file" in capsys.readouterr().err
    assert main(["serve", "--checkpoint", str(checkpoint), "--port", "70000"]) == 2
    assert "bad setting port" in capsys.readouterr().err
    argv = ["serve", "--checkpoint", str(checkpoint), "--rerun", "x.rrd", "--workers", "2"]
    assert main(argv) == 2
    assert "needs --workers 1" in capsys.readouterr().err


def test_options_override_env_and_reach_the_factory(monkeypatch, checkpoint: Path, tmp_path):
    from service.settings import Settings

    monkeypatch.setenv("BINPOSE_PORT", "9000")
    monkeypatch.setenv("BINPOSE_MAX_QUEUE", "5")
    monkeypatch.setenv("BINPOSE_CHECKPOINT", str(checkpoint))
    rrd = str(tmp_path / "served.rrd")
    settings = resolve_settings(_args(["--port", "9100", "--refine", "icp", "--rerun", rrd]))
    assert settings.port == 9100 and settings.max_queue == 5 and settings.refine == "icp"
    assert settings.checkpoint == checkpoint.resolve() and settings.rerun == rrd
    for name in settings.model_dump():  # let monkeypatch undo every variable _export sets,
        monkeypatch.setenv(f"BINPOSE_{name.upper()}", "")  # or later servers inherit them
    _export(settings)
    assert Settings() == settings  # what uvicorn's factory (each worker) rebuilds


def test_log_config_adds_the_service_logger():
    cfg = log_config("warning")
    assert cfg["loggers"]["service"]["level"] == "WARNING"
    assert "uvicorn.access" in cfg["loggers"]
