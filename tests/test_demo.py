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
    results = json.loads((out / "evaluation" / "results.json").read_text())
    names = [r["checkpoint"] for r in results]
    assert len(names) == 2 and names[0].endswith("pretrained.pt")  # shipped, then fine-tuned
    assert all(r["n"] >= 1 for r in results)
    assert (out / "review.rrd").stat().st_size > 0
    assert (out / "runs" / "summary.csv").is_file()
