"""Simulated roots, read back through binpose.scans as a user's real data would be."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from binpose._deps import import_open3d
from binpose.cli import main as cli
from binpose.errors import BinposeError, DataRootError
from binpose.metrics import rotation_error_deg
from binpose.scans import discover, read_scan
from binpose.scans.stl import read_stl_bounds
from data_tools.simulator import make_bin_mesh, simulate_dataset


def _surface_share(scan, mesh_scene, tol_mm: float = 3.0, box_margin: float = 5.0):
    """Share of the valid points inside the bin's box (by the annotated pose) that lie on
    the bin mesh's surface within ``tol_mm``, and how many points were inside the box."""
    o3d = import_open3d()
    T = scan.T_cam_bin
    pts = scan.xyz[scan.valid].astype(np.float64)
    p_bin = (pts - T[:3, 3]) @ T[:3, :3]  # R^T (p - t): camera -> bin frame
    lo, hi = mesh_scene["bounds"]
    inside = np.all((p_bin >= lo - box_margin) & (p_bin <= hi + box_margin), axis=1)
    if inside.sum() == 0:
        return 0.0, 0
    d = (
        mesh_scene["scene"]
        .compute_distance(o3d.core.Tensor(p_bin[inside].astype(np.float32)))
        .numpy()
    )
    return float((d < tol_mm).mean()), int(inside.sum())


def _mesh_scene(spec):
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(make_bin_mesh(spec).to_open3d()))
    return {"scene": scene, "bounds": spec.bounds}


def test_layout_is_the_bin_dataset_format(sim_root):
    root, summary = sim_root
    assert summary.scans == 12 and summary.synthetic_scans == 4 and summary.real_scans == 8
    for s in summary.scenes:
        names = {p.name for p in s.dir.iterdir()}
        assert "bin.stl" in names
        assert ("synthetic" in names) == s.synthetic
        for j in range(4):
            assert f"scan_{j:03d}_positions.exr" in names
            tex = f"scan_{j:03d}_colors.png" if s.synthetic else f"scan_{j:03d}_intensitymap.png"
            other = f"scan_{j:03d}_intensitymap.png" if s.synthetic else f"scan_{j:03d}_colors.png"
            assert tex in names and other not in names
        assert not [n for n in names if n.startswith(".")]  # no temp files left behind
        lo, hi = read_stl_bounds(s.dir / "bin.stl")
        np.testing.assert_allclose(lo, s.bin.bounds[0], atol=1e-3)
        np.testing.assert_allclose(hi, s.bin.bounds[1], atol=1e-3)
    assert [p.is_dir() for p in root.iterdir()] == [True] * 3  # nothing but scene folders


def test_left_handed_and_bad_shares_appear_as_asked(sim_root):
    root, summary = sim_root
    assert len(summary.bad) == round(0.25 * 8) == 2
    assert len(summary.left_handed) == round(0.4 * 8) == 3
    assert not set(summary.bad) & set(summary.left_handed)
    assert all(p.name.endswith("_bad.txt") for p in summary.bad)
    found = discover(root)
    skipped = {s.path for s in found.skipped}
    assert skipped == set(summary.bad)
    assert len(found.entries) == 10
    for p in summary.left_handed:
        scan = read_scan(p)
        assert np.linalg.det(scan.T_cam_bin_original[:3, :3]) == pytest.approx(-1.0)
        assert scan.det_fixed and np.linalg.det(scan.T_cam_bin[:3, :3]) == pytest.approx(1.0)
    synthetic_paths = [p for s in summary.scenes if s.synthetic for p in s.scans]
    for p in synthetic_paths:
        scan = read_scan(p)
        assert scan.synthetic and scan.corners is None and not scan.det_fixed
        assert scan.intensity_path.name.endswith("_colors.png")


def test_read_scan_returns_the_true_pose(sim_root):
    _, summary = sim_root
    for s in summary.scenes:
        for path, T_true in zip(s.scans, s.poses, strict=True):
            scan = read_scan(path)
            if path in summary.bad:
                err = rotation_error_deg(scan.T_cam_bin[:3, :3], T_true[:3, :3])
                assert err >= 15.0 - 1e-6  # deliberately wrong
                continue
            np.testing.assert_allclose(scan.T_cam_bin, T_true, atol=1e-9)
            if not s.synthetic:
                # the corners are the bin box's corners under the pose
                lo, hi = s.bin.bounds
                c_bin = (scan.corners - T_true[:3, 3]) @ T_true[:3, :3]
                np.testing.assert_allclose(c_bin.min(axis=0), lo, atol=1e-6)
                np.testing.assert_allclose(c_bin.max(axis=0), hi, atol=1e-6)


def test_scans_look_like_the_reference_data(sim_root):
    _, summary = sim_root
    shares = []
    for s in summary.scenes:
        for path, T in zip(s.scans, s.poses, strict=True):
            scan = read_scan(path)
            assert scan.xyz.shape == (120, 160, 3) and scan.xyz.dtype == np.float32
            z = scan.xyz[..., 2][scan.valid]
            assert z.min() >= 458.0 and z.max() <= 2118.0  # the working range
            assert np.all(scan.xyz[~scan.valid] == 0.0)  # invalid = (0, 0, 0)
            assert 800.0 <= np.linalg.norm(T[:3, 3]) <= 1800.0  # bins 800..1800 mm away
            assert -1.0 <= T[2, 2] <= -0.5  # the bin faces the scanner
            assert scan.intensity is not None and 0.0 <= scan.intensity.min()
            assert scan.intensity.max() <= 1.0 and scan.intensity[scan.valid].mean() > 0.02
            shares.append(scan.valid_fraction)
    shares = np.array(shares)
    assert np.all((shares > 0.15) & (shares < 0.995))  # never empty, never perfect
    assert 0.3 < shares.mean() < 0.95


def test_annotated_pose_agrees_with_the_points(sim_root):
    """Points near the bin, mapped into the bin frame by the annotation, lie on the bin
    mesh; a _bad annotation, mapped the same way, does not fit."""
    _, summary = sim_root
    good, bad = [], []
    for s in summary.scenes:
        mesh_scene = _mesh_scene(s.bin)
        for path in s.scans:
            share, n = _surface_share(read_scan(path), mesh_scene)
            (bad if path in summary.bad else good).append((share, n))
    assert all(n > 100 for _, n in good)
    assert min(sh for sh, _ in good) > 0.6
    assert np.median([sh for sh, _ in good]) > 0.85
    assert max(sh for sh, _ in bad) < 0.5


def test_data_check_finds_no_problem(sim_root, capsys):
    root, summary = sim_root
    assert cli(["data", "check", str(root), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["problems"] == []
    assert report["scans"] == 10
    assert report["det_fixed"] == len(summary.left_handed)
    assert report["synthetic"] == 4 and report["real"] == 6
    assert len(report["skipped"]) == len(summary.bad)


def test_same_seed_same_arrays_other_seed_other_arrays(tmp_path, sim_root, sim_args):
    _, summary = sim_root
    again = simulate_dataset(tmp_path / "again", **sim_args)
    for s1, s2 in zip(summary.scenes, again.scenes, strict=True):
        assert s1.dir.name == s2.dir.name and s1.bin == s2.bin
        for p1, p2 in zip(s1.scans, s2.scans, strict=True):
            a, b = read_scan(p1), read_scan(p2)
            assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.intensity, b.intensity)
            assert p1.read_bytes() == p2.read_bytes()  # the annotation text too
    other = simulate_dataset(tmp_path / "other", **{**sim_args, "seed": 12, "scenes": 1})
    a = read_scan(summary.scenes[0].scans[0])
    b = read_scan(other.scenes[0].scans[0])
    assert not np.array_equal(a.xyz, b.xyz)


def test_scene_content_does_not_depend_on_the_number_of_scenes(tmp_path, sim_root, sim_args):
    _, summary = sim_root
    one = simulate_dataset(tmp_path / "one", **{**sim_args, "scenes": 1})
    a = read_scan(summary.scenes[0].scans[1])
    b = read_scan(one.scenes[0].scans[1])
    assert np.array_equal(a.xyz, b.xyz)


def test_tiny_dataset_for_other_tests(tmp_path):
    summary = simulate_dataset(
        tmp_path / "tiny", scenes=2, scans_per_scene=3, width=64, height=48, progress=False
    )
    assert summary.scans == 6
    for s in summary.scenes:
        for p in s.scans:
            scan = read_scan(p)
            assert scan.xyz.shape == (48, 64, 3) and scan.valid.any()


def test_bad_arguments_and_roots_are_refused(tmp_path):
    with pytest.raises(BinposeError, match="bad_share"):
        simulate_dataset(tmp_path / "a", scenes=1, scans_per_scene=1, bad_share=1.5)
    with pytest.raises(BinposeError, match="scans_per_scene"):
        simulate_dataset(tmp_path / "a", scenes=1, scans_per_scene=0)
    with pytest.raises(BinposeError, match="max_tilt_deg"):
        simulate_dataset(tmp_path / "a", scenes=1, scans_per_scene=1, max_tilt_deg=75.0)
    with pytest.raises(BinposeError, match="seed"):
        simulate_dataset(tmp_path / "a", scenes=1, scans_per_scene=1, seed=-1)
    with pytest.raises(BinposeError, match="unknown bin class"):
        simulate_dataset(tmp_path / "a", scenes=1, scans_per_scene=1, bin_classes=["teapot"])
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(DataRootError, match="not empty"):
        simulate_dataset(busy, scenes=1, scans_per_scene=1, width=32, height=24, progress=False)
    assert not any(p.is_dir() for p in busy.iterdir())  # nothing written


def test_overwrite_replaces_only_the_simulators_scenes(tmp_path):
    root = tmp_path / "root"
    kw = dict(scans_per_scene=2, width=32, height=24, progress=False)
    simulate_dataset(root, scenes=2, **kw)
    (root / "notes.txt").write_text("mine")
    simulate_dataset(root, scenes=1, overwrite=True, **kw)
    assert sorted(p.name for p in root.iterdir()) == ["notes.txt", "sim000_grey_box"]


def test_cli_simulate_then_check(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["data", "simulate", "--out", str(out), "--scenes", "2", "--scans-per-scene", "2"]
    args += ["--width", "64", "--height", "48", "--quiet", "--bin-class", "carton"]
    args += ["--synthetic-share", "0", "--left-handed-share", "0.5", "--bad-share", "0"]
    assert cli(args) == 0
    text = capsys.readouterr().out
    assert "wrote 4 scans" in text and "2 left-handed" in text
    assert sorted(p.name for p in out.iterdir()) == ["sim000_carton", "sim001_carton"]
    assert cli(["data", "check", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["det_fixed"] == 2 and report["problems"] == []
    # a second run into the same folder is refused with a clear message, exit 2
    assert cli(args) == 2
    assert "not empty" in capsys.readouterr().err
    assert cli([*args, "--overwrite", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scans"] == 4
    assert cli(["data", "simulate", "--out", str(tmp_path / "x"), "--bad-share", "2"]) == 2
    assert "bad_share" in capsys.readouterr().err


def test_help_names_the_defaults(capsys):
    with pytest.raises(SystemExit):
        cli(["data", "simulate", "--help"])
    text = capsys.readouterr().out
    for needle in ("default: 6", "default: 12", "default: 516", "default: 386", "--no-clutter"):
        assert needle in text


def test_paths_in_summary_exist(sim_root):
    _, summary = sim_root
    d = summary.to_dict()
    assert d["scans"] == 12 and len(d["scenes"]) == 3
    assert all(Path(p).is_file() for p in d["left_handed"] + d["bad"])
    json.dumps(d)  # JSON-able
