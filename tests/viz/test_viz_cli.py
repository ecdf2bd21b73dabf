"""`binpose view` on the command line: runs without a display, clear errors on bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from vizdata import ReviewData, Rrd

from binpose.cli import main


def test_view_predictions_headless(review_data: ReviewData, tmp_path: Path):
    """A real process with no display: writes the recording and the report beside it."""
    out = tmp_path / "out" / "test_review.rrd"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [sys.executable, "-m", "binpose", "view", str(review_data.root), "--predictions",
         "--out", str(out), "--split", "all", "--show-symmetric"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "3 look wrong" in proc.stdout
    assert out.is_file() and (out.parent / "test_review.md").is_file()
    assert (out.parent / "test_review.csv").is_file()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp left
    rrd = Rrd(out)
    assert len(rrd.steps("/info", "TextDocument:text")) == len(review_data.paths)
    assert "/world/predictions/prediction_file" in rrd.entities


def test_view_split_and_default_out(review_data: ReviewData, tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["view", str(review_data.root), "--split", "val", "--no-progress"]) == 0
    rrd = Rrd(tmp_path / "review.rrd")  # the default --out, report beside it
    n_val = len(review_data.paths[::5])  # entry i is val when i % 5 == 0
    assert len(rrd.steps("/info", "TextDocument:text")) == n_val
    assert (tmp_path / "review.md").is_file()
    assert not any(e.startswith("/errors/rotation_deg/") for e in rrd.entities)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--every", "0"], "--every must be >= 1"),
        (["--worst", "0"], "--worst must be >= 1"),
        (["--max-points", "0"], "--max-points must be >= 1"),
        (["--out", "x.txt"], "--out must name a .rrd file"),
        (["--refine", "icp"], "--refine needs --checkpoint"),
        (["--connect", "not an address"], "--connect"),
        (["--max-rotation-error", "-1"], "--max-rotation-error must be >= 0"),
    ],
)
def test_bad_arguments_are_clear_errors(review_data, tmp_path, capsys, args, message):
    code = main(["view", str(review_data.root), "--out", str(tmp_path / "a.rrd"), *args])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "a.rrd").exists()


def test_missing_root_and_missing_checkpoint(tmp_path, review_data, capsys):
    assert main(["view", str(tmp_path / "nope"), "--out", str(tmp_path / "a.rrd")]) == 2
    assert "nope" in capsys.readouterr().err
    code = main(["view", str(review_data.root), "--checkpoint", str(tmp_path / "no.pt"),
                 "--out", str(tmp_path / "a.rrd")])  # fmt: skip
    assert code == 2
    assert "no.pt" in capsys.readouterr().err
    assert not (tmp_path / "a.rrd").exists()
