"""Discovery of dataset roots, the papers' split rule, and the index JSON."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from scans_helpers import scan_arrays, transform, write_scene

from binpose.cli import main
from binpose.errors import DataRootError
from binpose.scans import (
    discover,
    make_splits,
    read_index,
    read_scan,
    split_of,
    write_index,
    write_prediction,
    write_scan,
)


def test_split_rule_on_a_known_list():
    assert [split_of(i) for i in range(11)] == [
        "val", "train", "train", "train", "train",
        "val", "train", "train", "train", "train", "val",
    ]  # fmt: skip


def test_discovery_skips_with_reasons_and_sorts(tmp_path):
    root = tmp_path / "TRAIN"
    scene = root / "GrayBox"
    xyz, gray = scan_arrays(0)
    for i in (10, 2, 0):  # numeric order, not listing order: 0, 2, 10
        write_scan(scene, i, xyz, gray, transform(i))
    write_scan(scene, 3, xyz, gray, transform(3), suffix="_bad")
    write_scan(scene, 4, xyz, gray, transform(4), suffix="_badish")
    write_scan(scene, 5, xyz, gray, transform(5), suffix="_catastrophic")
    write_prediction(scene / "scan_000.txt", transform(0))
    (scene / "scan_000_icp.txt").write_text("x")
    (scene / "scan_000_refined.txt").write_text("x")
    (scene / "bin_lines.txt").write_text("0 0 0 1 1 1\n")
    write_scan(scene, 7, xyz)  # positions without any annotation
    (root / "scan_099.txt").write_text("misplaced")
    (root / ".hidden").mkdir()
    write_scan(root / "empty_scene", 0, xyz)

    d = discover(root)
    assert [e.txt_path.name for e in d.entries] == ["scan_000.txt", "scan_002.txt", "scan_010.txt"]
    assert [e.order for e in d.entries] == [0, 1, 2]
    assert d.scenes == ["GrayBox", "empty_scene"]
    assert d.scene_counts() == {"GrayBox": 3, "empty_scene": 0}
    reasons = {s.path.name: s.reason for s in d.skipped}
    assert "name contains 'bad'" in reasons["scan_003_bad.txt"]
    assert "name contains 'bad'" in reasons["scan_004_badish.txt"]
    assert "name contains 'catas'" in reasons["scan_005_catastrophic.txt"]
    assert "method output" in reasons["prediction_scan_000.txt"]
    assert "'icp'" in reasons["scan_000_icp.txt"]
    assert "'refined'" in reasons["scan_000_refined.txt"]
    assert "not an annotation file name" in reasons["bin_lines.txt"]
    assert "without annotation" in reasons["scan_007_positions.exr"]
    assert "directly in the root" in reasons["scan_099.txt"]
    assert "scan_003_positions.exr" not in reasons  # it belongs to the _bad annotation
    e = d.entries[0]
    assert e.positions_path == scene / "scan_000_positions.exr"
    assert e.intensity_path == scene / "scan_000_intensitymap.png"
    np.testing.assert_array_equal(e.read().T_cam_bin, transform(0))


def test_discover_missing_root(tmp_path):
    with pytest.raises(DataRootError, match="not found"):
        discover(tmp_path / "nope")
    (tmp_path / "file").write_text("")
    with pytest.raises(DataRootError, match="not a folder"):
        discover(tmp_path / "file")


def _mixed_root(tmp_path):
    root = tmp_path / "TRAIN"
    write_scene(root / "A_real", 3, seed=1)  # orders 0, 1, 2
    write_scene(root / "B_synth", 3, seed=2, synthetic=True)  # orders 3, 4, 5
    write_scene(root / "C_real", 4, seed=3)  # orders 6 .. 9
    test = tmp_path / "TEST"
    write_scene(test / "T_real", 2, seed=4)
    write_scene(test / "T_synth", 1, seed=5, synthetic=True)
    return root, test


def test_splits_real_only_filters_then_splits(tmp_path):
    root, test = _mixed_root(tmp_path)
    s = make_splits(root, [test])
    assert s.sizes() == {"train": 8, "val": 2, "test": 3}
    assert [(e.scene, e.order) for e in s.val] == [("A_real", 0), ("B_synth", 5)]
    assert all(e.split == "val" for e in s.val) and all(e.split == "test" for e in s.test)

    r = make_splits(root, [test], real_only=True)
    # The synthetic scenes are dropped first; the index then counts the 7 real scans
    # (A_real 0..2 are positions 0..2, C_real 6..9 are 3..6): positions 0 and 5 validate.
    assert [(e.scene, e.order) for e in r.val] == [("A_real", 0), ("C_real", 8)]
    assert r.sizes() == {"train": 5, "val": 2, "test": 2}
    assert not any(e.synthetic for e in r.train + r.val + r.test)


def test_splits_real_only_when_synthetic_scenes_sort_first(tmp_path):
    root = tmp_path / "TRAIN"
    write_scene(root / "A_synth", 3, seed=1, synthetic=True)  # orders 0, 1, 2
    write_scene(root / "B_real", 6, seed=2)  # orders 3 .. 8
    r = make_splits(root, real_only=True)
    # filter, then split: B_real's scans are positions 0..5, so orders 3 and 8 validate
    # (splitting first would validate only order 5, the one real multiple of 5)
    assert [(e.scene, e.order) for e in r.val] == [("B_real", 3), ("B_real", 8)]
    assert [e.order for e in r.train] == [4, 5, 6, 7]
    s = make_splits(root)
    assert [e.order for e in s.val] == [0, 5]


def test_two_training_roots_restart_the_index(tmp_path):
    write_scene(tmp_path / "R1" / "s", 6, seed=1)
    write_scene(tmp_path / "R2" / "s", 2, seed=2)
    s = make_splits([tmp_path / "R1", tmp_path / "R2"])
    assert [(e.root.name, e.order) for e in s.val] == [("R1", 0), ("R1", 5), ("R2", 0)]
    with pytest.raises(DataRootError, match="both"):
        make_splits(tmp_path / "R1", tmp_path / "R1")


def test_index_round_trip_and_reference_fields(tmp_path):
    root, test = _mixed_root(tmp_path)
    (root / "A_real" / "scan_001.txt").write_text(
        "1 0 0 0 0 1 0 0 0 0 -1 0 5 6 700 1\n\n"  # left-handed, no corners
    )
    out = tmp_path / "idx" / "index.json"
    write_index(out, make_splits(root, [test]))
    raw = json.loads(out.read_text())
    assert len(raw) == 13
    first = raw[0]
    for key in (
        "dir",
        "exr_positions_path",
        "exr_normals_path",
        "txt_path",
        "corners",
        "orig_transform",
        "proper_transform",
        "intensity_path",
        "synthetic",
        "split",
    ):
        assert key in first  # fmt: skip
    assert first["dir"] == "../TRAIN/A_real"
    assert first["txt_path"] == "../TRAIN/A_real/scan_000.txt"
    assert first["split"] == "val" and first["synthetic"] is False
    assert np.array(first["corners"]).shape == (8, 3)
    np.testing.assert_array_equal(first["proper_transform"], transform(100))
    left = raw[1]
    assert left["corners"] == []
    assert left["orig_transform"][2][2] == -1.0 and left["proper_transform"][1][1] == -1.0
    # Paths resolve the way the reference loader resolves them (join with the index folder).
    for e in raw:
        assert os.path.isfile(os.path.join(os.path.dirname(out), e["exr_positions_path"]))
    assert [e["split"] for e in raw[-3:]] == ["test"] * 3

    entries = read_index(out)
    assert [e.split for e in entries] == [e["split"] for e in raw]
    assert entries[0].txt_path.resolve() == (root / "A_real" / "scan_000.txt").resolve()
    assert entries[3].synthetic
    scan = read_scan(entries[1].txt_path)
    assert scan.det_fixed


def test_read_index_rejects_bad_files(tmp_path):
    with pytest.raises(DataRootError, match="not found"):
        read_index(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(DataRootError, match="not a readable index"):
        read_index(tmp_path / "bad.json")
    (tmp_path / "dict.json").write_text("{}")
    with pytest.raises(DataRootError, match="JSON list"):
        read_index(tmp_path / "dict.json")
    (tmp_path / "nopath.json").write_text("[{}]")
    with pytest.raises(DataRootError, match="entry 0"):
        read_index(tmp_path / "nopath.json")


def test_cli_index(tmp_path, capsys):
    root, test = _mixed_root(tmp_path)
    out = tmp_path / "index.json"
    assert main(["data", "index", str(root), "--test-root", str(test), "--real-only",
                 "--out", str(out)]) == 0  # fmt: skip
    assert "wrote 9 entries (train 5, val 2, test 2, real only)" in capsys.readouterr().out
    assert len(json.loads(out.read_text())) == 9
    assert main(["data", "index", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert "dataset root not found" in capsys.readouterr().err
    (root / "A_real" / "scan_000.txt").write_text("1 2 3\n")
    assert main(["data", "index", str(root), "--out", str(tmp_path / "i2.json")]) == 2
    assert "expected 16 numbers" in capsys.readouterr().err
    assert not (tmp_path / "i2.json").exists()
