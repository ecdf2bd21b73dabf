"""``binpose data check``: every problem kind found and named, through the real CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scans_helpers import scan_arrays, transform, write_scene
from testkit import GREY_BOX, corners_for, write_binary_stl

from binpose._deps import import_cv2
from binpose.cli import main
from binpose.scans import check_roots, write_scan
from binpose.scans.stl import read_stl_bounds


def _run_json(capsys, *args):
    code = main(["data", "check", *map(str, args), "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_clean_root_is_usable(tmp_path, capsys):
    root = tmp_path / "TRAIN"
    write_scene(root / "GrayBox", 6, seed=1)
    write_binary_stl(root / "GrayBox" / "bin.stl", *GREY_BOX)
    write_scene(root / "dataset0", 4, seed=2, synthetic=True)
    write_scan(root / "GrayBox", 9, *scan_arrays(0), transform(0), suffix="_bad")
    # left-handed annotation whose corners were computed with the original transform
    T = transform(7)
    T[:3, 1] *= -1
    write_scan(root / "GrayBox", 6, *scan_arrays(7), T, corners_for(T))
    test = tmp_path / "TEST"
    write_scene(test / "TestGold", 3, seed=3)

    code, rep = _run_json(capsys, root, "--test-root", test)
    assert code == 0, rep["problems"]
    assert rep["usable"] is True and rep["problems"] == []
    assert rep["scans"] == 14 and rep["real"] == 10 and rep["synthetic"] == 4
    assert rep["det_fixed"] == 1 and rep["det_fixed_paths"][0].endswith("GrayBox/scan_006.txt")
    assert rep["skipped"] == [
        {"path": str(root / "GrayBox" / "scan_009_bad.txt"),
         "reason": "annotation marked as failed (name contains 'bad')"}
    ]  # fmt: skip
    # order: GrayBox 0..6 (orders 0..6), dataset0 0..3 (orders 7..10): val = {0, 5, 10}
    assert rep["splits"] == {"train": 8, "val": 3, "test": 3}
    assert rep["splits_real_only"] == {"train": 5, "val": 2, "test": 3}
    scenes = {s["scene"]: s for s in rep["scenes"]}
    assert scenes["GrayBox"]["scans"] == 7 and scenes["dataset0"]["synthetic"] is True

    code, rep = _run_json(capsys, root, "--test-root", test, "--real-only")
    assert code == 0 and rep["splits"] == {"train": 5, "val": 2, "test": 3}

    assert main(["data", "check", str(root), "--test-root", str(test)]) == 0
    text = capsys.readouterr().out
    assert "TRAIN/GrayBox" in text and "synthetic" in text
    assert "splits (all data): train 8, val 3, test 3" in text
    assert "scan_009_bad.txt: annotation marked as failed" in text
    assert "OK: no problems found" in text


def _broken_root(tmp_path):
    """One scene per problem kind; returns (root, {kind: (file, message fragment)})."""
    root = tmp_path / "TRAIN"
    cv2 = import_cv2()
    expect = {}

    def scene(name, **kw):
        return write_scene(root / name, 1, seed=len(expect) + 10, **kw)[0]

    txt = scene("missing_exr")
    (txt.parent / "scan_000_positions.exr").unlink()
    expect["missing"] = (txt.parent / "scan_000_positions.exr", "positions EXR not found")

    txt = scene("truncated_exr")
    exr = txt.parent / "scan_000_positions.exr"
    exr.write_bytes(exr.read_bytes()[:-200])
    expect["truncated"] = (exr, "truncated or corrupt")

    txt = scene("one_channel")
    exr = txt.parent / "scan_000_positions.exr"
    cv2.imwrite(str(exr), np.ones((6, 8), np.float32))
    expect["channels"] = (exr, "must have 3 channels")

    txt = scene("count")
    txt.write_text("1 0 0 0 0 1 0 0 0 0 1 0 1 2 3\n")
    expect["count"] = (txt, "line 1: expected 16 numbers")

    txt = scene("nonfinite")
    txt.write_text("1 0 0 0 0 1 0 0 0 0 1 0 1 nan 3 1\n")
    expect["nonfinite"] = (txt, "non-finite")

    txt = scene("not_orthonormal")
    T = transform(3)
    T[:3, :3] *= 1.05
    write_scan(txt.parent, 0, *scan_arrays(3), T)
    expect["ortho"] = (txt, "not orthonormal")

    txt = scene("corners_vs_stl")
    write_binary_stl(txt.parent / "bin.stl", *GREY_BOX)
    T = transform(4)
    c = corners_for(T)
    c[2] += (0.0, 30.0, 0.0)
    write_scan(txt.parent, 0, *scan_arrays(4), T, c)
    expect["corners_stl"] = (txt, "bounding box of bin.stl")

    txt = scene("corners_not_a_box")
    T = transform(5)
    c = corners_for(T)
    c[5] += T[:3, :3] @ np.array([20.0, 0.0, 0.0])
    write_scan(txt.parent, 0, *scan_arrays(5), T, c)
    expect["corners_box"] = (txt, "the corner on line 8")

    txt = scene("corners_shifted")
    T = transform(6)
    T2 = T.copy()
    T2[:3, 3] += (800.0, 0.0, 0.0)  # corners from another translation
    write_scan(txt.parent, 0, *scan_arrays(6), T, corners_for(T2))
    expect["corners_origin"] = (txt, "does not contain the bin frame's origin")

    txt = scene("all_invalid")
    write_scan(txt.parent, 0, np.zeros((6, 8, 3), np.float32), None, transform(7))
    (txt.parent / "scan_000_intensitymap.png").unlink()
    expect["invalid"] = (txt.parent / "scan_000_positions.exr", "all pixels invalid")

    txt = scene("intensity_size")
    cv2.imwrite(str(txt.parent / "scan_000_intensitymap.png"), np.zeros((3, 4), np.uint8))
    expect["intensity"] = (txt.parent / "scan_000_intensitymap.png", "4x3 but the positions")

    txt = scene("bad_mesh")
    (txt.parent / "bin.stl").write_bytes(b"\x00" * 10)
    expect["mesh"] = (txt.parent / "bin.stl", "not a readable STL")
    return root, expect


def test_every_problem_kind_is_found_with_its_file(tmp_path, capsys):
    root, expect = _broken_root(tmp_path)
    code, rep = _run_json(capsys, root)
    assert code == 1 and rep["usable"] is False
    problems = rep["problems"]
    for kind, (path, fragment) in expect.items():
        hits = [p for p in problems if p["path"] == str(path) and fragment in p["message"]]
        assert len(hits) == 1, (kind, path, fragment, problems)
    assert len(problems) == len(expect)  # nothing else, nothing twice
    line_of = {p["path"]: p["line"] for p in problems}
    assert line_of[str(expect["count"][0])] == 1
    assert line_of[str(expect["corners_box"][0])] == 3
    assert all(set(p) >= {"path", "message"} for p in problems)
    for key in ("scans", "skipped", "det_fixed", "real", "synthetic", "problems", "splits"):
        assert key in rep
    assert set(rep["splits"]) == {"train", "val", "test"}

    assert main(["data", "check", str(root)]) == 1
    text = capsys.readouterr().out
    for path, fragment in expect.values():
        assert str(path) in text and fragment in text
    assert f"NOT USABLE: {len(expect)} problem(s) found" in text
    assert "Traceback" not in text


def test_empty_and_missing_roots(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code, rep = _run_json(capsys, tmp_path / "empty")
    assert code == 1 and "no annotated scans found" in rep["problems"][0]["message"]
    assert main(["data", "check", str(tmp_path / "missing")]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == f"error: {tmp_path / 'missing'}: dataset root not found"
    with pytest.raises(SystemExit) as exc:
        main(["data", "check"])
    assert exc.value.code == 2


def test_check_roots_api_matches_cli(tmp_path):
    root, expect = _broken_root(tmp_path)
    report = check_roots(root)
    assert not report.usable and len(report.problems) == len(expect)
    assert report.to_dict()["scans"] == report.scans == len(expect)


def test_stl_bounds_binary_and_ascii(tmp_path):
    lo, hi = np.array([-234.0, -182.0, -93.0]), np.array([236.0, 182.0, 77.0])
    write_binary_stl(tmp_path / "b.stl", lo, hi)
    got = read_stl_bounds(tmp_path / "b.stl")
    np.testing.assert_allclose(got[0], lo) and np.testing.assert_allclose(got[1], hi)
    ascii_stl = "solid box\n facet normal 0 0 1\n  outer loop\n"
    ascii_stl += "   vertex -1 -2 -3\n   vertex 4.5 5e1 6\n   vertex 0 0 0\n"
    ascii_stl += "  endloop\n endfacet\nendsolid box\n"
    (tmp_path / "a.stl").write_text(ascii_stl)
    lo2, hi2 = read_stl_bounds(tmp_path / "a.stl")
    np.testing.assert_array_equal(lo2, [-1, -2, -3])
    np.testing.assert_array_equal(hi2, [4.5, 50, 6])
