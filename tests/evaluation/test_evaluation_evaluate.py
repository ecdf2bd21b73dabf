"""``binpose evaluate``: its numbers are the metrics functions' on the Predictor's poses."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from binpose.cli import main
from binpose.errors import DataRootError
from binpose.evaluation import (
    evaluate_checkpoints,
    markdown_report,
    select_entries,
    write_reports,
)
from binpose.metrics import rotation_error_deg, summarize_rotation_errors, translation_error_mm
from binpose.predictor import Predictor
from binpose.scans import read_scan
from binpose.scans.discovery import discover

JSON_KEYS = {"config", "mean", "median", "maa5", "maa10", "maa20", "t_mean_mm", "t_median_mm"}


def test_splits_select_the_papers_entries(sim_root):
    every = discover(sim_root).entries
    assert len(every) == 6
    assert [e.txt_path for e in select_entries(sim_root, "test")] == [e.txt_path for e in every]
    assert [e.txt_path for e in select_entries(sim_root, "all")] == [e.txt_path for e in every]
    val = select_entries(sim_root, "val")
    assert [e.order for e in val] == [0, 5]
    real = select_entries(sim_root, "test", real_only=True)
    assert real and all(not e.synthetic for e in real) and len(real) == 3


def test_missing_or_empty_roots_are_clear_errors(tmp_path):
    with pytest.raises(DataRootError, match="not found"):
        select_entries(tmp_path / "nope", "test")
    (tmp_path / "empty" / "scene").mkdir(parents=True)
    with pytest.raises(DataRootError, match="no annotated scans"):
        select_entries(tmp_path / "empty", "val")


def test_evaluate_numbers_equal_the_metrics_on_the_same_errors(sim_root, tiny_ckpts):
    entries = select_entries(sim_root, "test")
    # batch_size=1: the same forward shapes as predict() one by one, so bit-equal poses
    (ev,) = evaluate_checkpoints(tiny_ckpts[:1], entries, batch_size=1, progress=False)

    # independently: the predictor pose by pose, the metrics functions on its errors
    p = Predictor.from_checkpoint(tiny_ckpts[0])
    rot, tr = [], []
    for e in entries:
        scan = read_scan(e.txt_path)
        pose = p.predict(scan)
        rot.append(
            rotation_error_deg(pose.R_cam_bin, scan.T_cam_bin[:3, :3], symmetries=p.symmetry)
        )
        tr.append(translation_error_mm(pose.t_cam_bin_mm, scan.T_cam_bin[:3, 3]))
    rot, tr = np.array(rot, dtype=float), np.array(tr, dtype=float)
    np.testing.assert_array_equal(ev.rot_errors(), rot)
    np.testing.assert_array_equal(ev.t_errors(), tr)

    d = ev.to_dict()
    expected = summarize_rotation_errors(ev.rot_errors())
    for k in ("mean", "median", "maa5", "maa10", "maa20"):
        assert d[k] == expected[k]
    assert d["t_mean_mm"] == float(np.mean(ev.t_errors()))
    assert d["t_median_mm"] == float(np.median(ev.t_errors()))
    assert d["config"] == "gs6d-ere" and d["id"] == 18 and d["n"] == 6
    assert d["icp"] is None


def test_cli_json_table_and_files(sim_root, tiny_ckpts, tmp_path, capsys):
    out = tmp_path / "report"
    rc = main(
        [
            "evaluate",
            *map(str, tiny_ckpts),
            "--data",
            str(sim_root),
            "--split",
            "all",
            "--json",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["config"] for r in res] == ["gs6d-ere", "stereo5d-ere"]
    for r in res:
        assert JSON_KEYS <= set(r)
        assert 0.0 <= r["maa5"] <= r["maa10"] <= r["maa20"] <= 1.0
        assert 0.0 <= r["median"] <= 180.0 and r["t_mean_mm"] >= 0.0
    for name in ("table.md", "table.csv", "results.json", "per_scan.csv", "curves.png"):
        assert (out / name).is_file(), name
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "risk_coverage.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "results.json").read_text()) == res
    md = (out / "table.md").read_text()
    assert "| Id | Representation | Loss | Mean | Median | mAA(5°)" in md and "**" in md
    # the per-scan CSV holds the same errors the summary was made from
    rows = list(csv.DictReader(io.StringIO((out / "per_scan.csv").read_text())))
    assert len(rows) == 12
    errs = np.array([float(r["rot_err_deg"]) for r in rows if r["config"] == "gs6d-ere"])
    assert float(np.mean(errs)) == pytest.approx(res[0]["mean"], abs=1e-9)
    # every final pose has its confidence and verified flag; the table and JSON count them
    ver = np.array([int(r["verified"]) for r in rows if r["config"] == "gs6d-ere"])
    conf = np.array([float(r["confidence"]) for r in rows if r["config"] == "gs6d-ere"])
    assert np.all((conf >= 0) & (conf <= 1)) and set(ver) <= {0, 1}
    assert res[0]["verification"]["n_verified"] == int(ver.sum())
    assert res[0]["verification"]["verified_share"] == pytest.approx(ver.mean())
    assert "## Verification of the final poses" in md and "| 18 |" in md.split("Verification")[1]

    # the Markdown table goes to stdout without --json
    argv = ["evaluate", str(tiny_ckpts[0]), "--data", str(sim_root), "--split", "val"]
    assert main([*argv, "--out", str(tmp_path / "val")]) == 0
    text = capsys.readouterr().out
    assert "| 18 | GS 6D |" in text


def test_icp_reports_before_and_after(sim_root, tiny_ckpts, tmp_path):
    entries = select_entries(sim_root, "test", real_only=True)[:2]
    (ev,) = evaluate_checkpoints(tiny_ckpts[:1], entries, refine="icp", progress=False)
    d = ev.to_dict()
    assert d["refine"] == "icp" and JSON_KEYS - {"config"} <= set(d["icp"])
    assert 0.0 <= d["icp"]["accepted_rate"] <= 1.0
    for r in ev.results:
        assert r.icp_accepted is not None and r.icp_rot_err_deg is not None
        if not r.icp_accepted:  # rejected: the pose (and so the errors) are the network's
            assert r.icp_rot_err_deg == pytest.approx(r.rot_err_deg, abs=1e-9)
    md = markdown_report([ev])
    assert "## Network" in md and "## After ICP" in md
    paths = write_reports([ev], tmp_path / "icp")
    header = paths["csv"].read_text().splitlines()[0]
    assert header.startswith("stage,config,id,representation,loss,mean")
    assert len(paths["csv"].read_text().splitlines()) == 3  # network + icp rows


def test_cli_errors_are_one_line(tmp_path, sim_root, tiny_ckpts, capsys):
    rc = main(["evaluate", str(tiny_ckpts[0]), "--data", str(tmp_path / "missing")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and "not found" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err

    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(tiny_ckpts[0].read_bytes()[:5000])
    rc = main(["evaluate", str(bad), "--data", str(sim_root)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and "corrupt.pt" in err
    assert len(err.strip().splitlines()) == 1


def test_bad_scans_are_skipped_listed_and_left_out_of_the_numbers(
    sim_root, tiny_ckpts, tmp_path, capsys
):
    import shutil

    from binpose.scans import write_scan

    root = tmp_path / "root"
    shutil.copytree(sim_root, root)
    good = sorted(root.glob("*/scan_*.txt"))
    corrupt_exr = good[0].with_name(good[0].stem + "_positions.exr")
    corrupt_exr.write_bytes(corrupt_exr.read_bytes()[:300])  # a truncated EXR
    good[1].write_text("this is not a 4x4 matrix\n")  # a malformed annotation
    empty = read_scan(good[2])  # every pixel invalid: no pose can be estimated
    write_scan(good[2].parent, 2, np.zeros_like(empty.xyz), empty.intensity,
               empty.T_cam_bin, empty.corners, synthetic=empty.synthetic)  # fmt: skip
    bad = {good[0], good[1], good[2]}

    out = tmp_path / "report"
    argv = ["evaluate", str(tiny_ckpts[0]), "--data", str(root), "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "warning: skipped 3 of 6 scans" in captured.err and "Traceback" not in captured.err
    report = json.loads((out / "results.json").read_text())[0]
    assert sorted(k["path"] for k in report["skipped"]) == sorted(str(p) for p in bad)
    reasons = " ".join(k["reason"] for k in report["skipped"])
    assert "valid points" in reasons
    table = (out / "table.md").read_text()
    assert "3 scans (3 skipped, listed below)" in table and "## Skipped scans" in table
    assert all(f"`{p}`" in table for p in bad)

    # the numbers are those of the three good scans alone
    rest = [p for p in sorted(root.glob("*/scan_*.txt")) if p not in bad]
    alone = evaluate_checkpoints([tiny_ckpts[0]], rest, progress=False)[0]
    assert report["mean"] == pytest.approx(alone.summary()["mean"], abs=1e-9)
    assert [r["path"] for r in csv.DictReader(io.StringIO((out / "per_scan.csv").read_text()))] \
        == [str(p) for p in rest]  # fmt: skip

    # --strict stops at the first bad scan with a one-line error naming it
    assert main([*argv, "--strict", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(good[0].parent) in err
    assert len(err.strip().splitlines()) == 1

    # nothing usable at all is an error, not an empty table
    for p in rest:
        p.write_text("garbage\n")
    assert main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "none of the 6 scans" in err and len(err.strip().splitlines()) == 1


def test_risk_coverage_curve():
    from binpose.evaluation.plots import risk_coverage

    conf = np.array([0.9, 0.2, 0.8, 0.5])
    wrong = np.array([False, True, True, False])
    cov, risk = risk_coverage(conf, wrong)
    np.testing.assert_allclose(cov, [0.25, 0.5, 0.75, 1.0])
    # kept most confident first: 0.9 (ok), 0.8 (wrong), 0.5 (ok), 0.2 (wrong)
    np.testing.assert_allclose(risk, [0.0, 0.5, 1 / 3, 0.5])
