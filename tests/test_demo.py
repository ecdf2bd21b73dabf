"""``binpose demo`` end to end at a tiny size: the README's first command must keep working."""

from __future__ import annotations

import json

from binpose.cli import main


def test_demo_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--scenes", "1", "--test-scenes", "2"]
    assert main([*argv, "--scans-per-scene", "3", "--epochs", "1", "--no-refine"]) == 0
    text = capsys.readouterr().out
    assert "Demo finished" in text and "pretrained" in text
    evaluation = out / "evaluation"
    shipped = json.loads((evaluation / "pretrained" / "results.json").read_text())
    tuned = json.loads((evaluation / "fine-tuned" / "results.json").read_text())
    assert shipped[0]["checkpoint"].endswith("pretrained.pt")
    assert tuned[0]["checkpoint"].endswith("best.pt") and tuned[0]["id"] == shipped[0]["id"]
    assert shipped[0]["n"] >= 1 and tuned[0]["n"] == shipped[0]["n"]
    assert (out / "review.rrd").stat().st_size > 0
    assert (out / "runs" / "summary.csv").is_file()
