"""Outputs for a robot cell: BOP's metrics and results file, robot-frame poses, --out."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from testkit import save_tiny_checkpoint, simulate_root

from binpose.bop import BOP_HEADER, models_info
from binpose.cli import main
from binpose.errors import BinposeError
from binpose.frames import OutputFrame, load_extrinsic
from binpose.metrics import add_s_mm, ar_mssd, model_diameter_mm, mssd_mm
from binpose.refine import box_bin_model, sample_bin_model
from binpose.symmetry import BIN_SYMMETRY

MODEL = box_bin_model()  # 600 x 400 x 110 mm


def _rz(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_bop_metrics_on_known_poses():
    pts, _ = sample_bin_model(MODEL, 3000)
    v = np.unique(MODEL.vertices, axis=0)
    R, t = _rz(20.0), np.array([10.0, -5.0, 1200.0])
    assert add_s_mm(R, t, R, t, pts) == 0.0 and mssd_mm(R, t, R, t, v, BIN_SYMMETRY) == 0.0
    # the symmetric twin is the same pose: MSSD 0 with the symmetry, not without
    twin = R @ BIN_SYMMETRY.elements[1]
    assert mssd_mm(twin, t, R, t, v, BIN_SYMMETRY) == pytest.approx(0.0, abs=1e-9)
    assert mssd_mm(twin, t, R, t, v) > 500.0
    surface = (MODEL.vertices, MODEL.triangles)
    assert add_s_mm(twin, t, R, t, pts, surface) < 1e-3  # ADD-S is symmetry-blind
    assert 4.0 < add_s_mm(twin, t, R, t, pts) < 15.0  # vertex sets: the sampling gap shows
    # a 10 mm shift: MSSD exactly 10, ADD-S at most 10
    s = t + np.array([0.0, 0.0, 10.0])
    assert mssd_mm(R, s, R, t, v, BIN_SYMMETRY) == pytest.approx(10.0)
    assert 0.0 < add_s_mm(R, s, R, t, pts, surface) <= 10.0 + 1e-4
    # diameter of a 600 x 400 x 110 box: its space diagonal
    assert model_diameter_mm(v) == pytest.approx(np.sqrt(600**2 + 400**2 + 110**2))
    # AR_MSSD: an error of 0.12 d is under 8 of the 10 thresholds (0.15 .. 0.5)
    assert ar_mssd(np.array([0.12]), 1.0) == pytest.approx(0.8)


def test_models_info_has_the_bins_symmetry():
    info = models_info(MODEL, BIN_SYMMETRY)["1"]
    assert info["size_x"] == 600 and info["size_y"] == 400 and info["min_z"] == -42
    (S,) = info["symmetries_discrete"]
    np.testing.assert_allclose(np.array(S).reshape(4, 4), np.diag([-1.0, -1.0, 1.0, 1.0]))


def test_extrinsic_files_and_units(tmp_path):
    T = np.eye(4)
    T[:3, :3] = _rz(90.0)
    T[:3, 3] = [100.0, 200.0, 300.0]
    (tmp_path / "e.txt").write_text(" ".join(map(str, T.reshape(-1))))
    Tm = T.copy()
    Tm[:3, 3] /= 1000.0
    (tmp_path / "e.json").write_text(
        json.dumps({"T_base_cam": Tm.tolist(), "units": "m", "frame": "base_link"})
    )
    a, b = load_extrinsic(tmp_path / "e.txt"), load_extrinsic(tmp_path / "e.json", "m")
    assert a.name == "robot_base" and b.name == "base_link" and b.units == "m"
    np.testing.assert_allclose(a.T_out_cam, b.T_out_cam)  # both in mm inside
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 1000.0]
    out = b.pose_dict(pose)
    np.testing.assert_allclose(out["translation"], [0.1, 0.2, 1.3])  # metres
    assert out["frame"] == "base_link" and out["units"] == "m"
    assert OutputFrame().is_camera and not b.is_camera
    bad = T.copy()
    bad[:3, :3] *= 2.0
    (tmp_path / "bad.txt").write_text(" ".join(map(str, bad.reshape(-1))))
    (tmp_path / "short.txt").write_text("1 2 3")
    for name, needle in (("bad.txt", "not a proper rotation"), ("short.txt", "16 numbers"),
                         ("missing.txt", "not found")):  # fmt: skip
        with pytest.raises(BinposeError, match=needle) as info:
            load_extrinsic(tmp_path / name)
        assert name in str(info.value)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    root = tmp_path_factory.mktemp("out") / "sim"
    simulate_root(root, 2, 2, (129, 97), seed=3)
    ckpt = save_tiny_checkpoint(tmp_path_factory.mktemp("ck") / "best.pt", 18)
    return root, ckpt


def test_predict_out_bop_and_robot_frame(sim, tmp_path, capsys):
    root, ckpt = sim
    scans = sorted(root.glob("*/scan_*.txt"))
    ext = tmp_path / "cell.json"
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.0]  # metres
    ext.write_text(json.dumps({"T_base_cam": T.tolist(), "units": "m", "frame": "base_link"}))
    out, bop = tmp_path / "out", tmp_path / "bop" / "binpose_bins-test.csv"
    argv = ["predict", str(ckpt), *map(str, scans), "--refine", "none", "--json"]
    argv += ["--out", str(out), "--bop-csv", str(bop), "--extrinsic", str(ext), "--units", "m"]
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert not list(root.glob("*/prediction_*"))  # nothing beside the read-only scans
    for r, s in zip(res, scans, strict=True):
        assert r["frame"] == "camera" and r["units"] == "mm"
        assert r["output"]["frame"] == "base_link" and r["output"]["units"] == "m"
        t = np.array(r["translation_mm"]) / 1000.0 + [0.5, 0.0, 0.0]
        np.testing.assert_allclose(r["output"]["translation"], t, atol=1e-9)
        assert r["prediction_path"] == str(out / s.parent.name / f"prediction_{s.name}")
    assert json.loads((out / "predictions.json").read_text()) == res
    rows = list(csv.reader(bop.read_text().splitlines()))
    assert ",".join(rows[0]) == BOP_HEADER and len(rows) == 1 + len(scans)
    ids = json.loads((bop.parent / "binpose_bins-test_scenes.json").read_text())
    scenes = ids["scenes"]
    assert sorted(scenes.values()) == sorted({str(s.parent) for s in scans})
    for row, r, s in zip(rows[1:], res, scans, strict=True):
        scene_id, im_id, obj_id, score = int(row[0]), int(row[1]), int(row[2]), float(row[3])
        assert scenes[str(scene_id)] == str(s.parent) and im_id == int(s.stem.split("_")[1])
        assert ids["images"][str(scene_id)][str(im_id)] == s.name
        assert obj_id == scene_id + 1  # each scene its own bin.stl: its own object
        assert score == pytest.approx(r["confidence"], abs=1e-6)
        R = np.array(row[4].split(), dtype=float).reshape(3, 3)
        np.testing.assert_allclose(R, r["rotation_matrix"], atol=1e-8)
        np.testing.assert_allclose(np.array(row[5].split(), float), r["translation_mm"], atol=1e-5)
        assert float(row[6]) > 0
    info = json.loads((bop.parent / "models_info.json").read_text())
    assert info["1"]["symmetries_discrete"] and info["1"]["diameter"] > 500


def test_evaluate_reports_bop_metrics_and_poses_in_the_robot_frame(sim, tmp_path, capsys):
    root, ckpt = sim
    ext = tmp_path / "T.txt"
    ext.write_text("1 0 0 10  0 1 0 20  0 0 1 30  0 0 0 1")
    out = tmp_path / "eval"
    argv = ["evaluate", str(ckpt), "--data", str(root), "--split", "all", "--json", "--out"]
    argv += [str(out), "--extrinsic", str(ext), "--bop-csv", str(tmp_path / "r.csv")]
    assert main(argv) == 0
    (res,) = json.loads(capsys.readouterr().out)
    bop = res["bop"]
    assert {"add_s_mean_mm", "mssd_mean_mm", "ar_mssd", "add_s_lt10pct"} <= set(bop)
    assert 0.0 <= bop["ar_mssd"] <= 1.0 and bop["mssd_mean_mm"] >= bop["add_s_mean_mm"] > 0
    rows = list(csv.DictReader((out / "per_scan.csv").read_text().splitlines()))
    assert np.mean([float(r["mssd_mm"]) for r in rows]) == pytest.approx(bop["mssd_mean_mm"])
    cell = rows[0]["pose_out"].split()
    assert cell[:2] == ["robot_base", "mm"] and len(cell) == 18
    assert "## BOP pose errors" in (out / "table.md").read_text()
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 1 + len(rows)


def test_predict_takes_a_folder_of_any_scan_files(sim, tmp_path, capsys):
    """A folder of .npy and .ply files (a PLY without its size needs --size)."""
    from binpose.scans import read_scan

    root, ckpt = sim
    scan = read_scan(sorted(root.glob("*/scan_000.txt"))[0])
    folder = tmp_path / "sdk"
    folder.mkdir()
    np.save(folder / "frame_a.npy", np.dstack([scan.xyz, scan.intensity]))
    h, w = scan.valid.shape
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {h * w}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property float intensity\nend_header\n")  # fmt: skip
    body = np.dstack([scan.xyz, scan.intensity]).astype("<f4").tobytes()
    (folder / "frame_b.ply").write_bytes(header.encode() + body)
    argv = ["predict", str(ckpt), str(folder), "--refine", "none", "--json", "--no-write"]
    assert main(argv) == 0  # one bad file of two: skipped with a warning, the other done
    captured = capsys.readouterr()
    assert [r["path"] for r in json.loads(captured.out)] == [str(folder / "frame_a.npy")]
    warning = [line for line in captured.err.splitlines() if "frame_b.ply" in line]
    assert len(warning) == 1 and "--size" in warning[0]
    assert main([*argv[:2], str(folder / "frame_b.ply"), *argv[3:]]) == 2  # alone: an error
    err = capsys.readouterr().err
    assert "frame_b.ply" in err and "--size" in err and len(err.strip().splitlines()) == 1
    assert main([*argv, "--size", f"{w}x{h}"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["path"] for r in res] == [str(folder / "frame_a.npy"), str(folder / "frame_b.ply")]
    np.testing.assert_allclose(res[0]["rotation_matrix"], res[1]["rotation_matrix"], atol=1e-6)


def test_bop_image_ids_never_collide(tmp_path):
    from types import SimpleNamespace

    from binpose.bop import BinBopWriter

    pose = SimpleNamespace(
        confidence=0.9, R_cam_bin=np.eye(3), t_cam_bin_mm=np.zeros(3), timing_ms={"total": 5.0}
    )
    w = BinBopWriter(tmp_path / "r.csv")
    for name in ("scan_000.ply", "a.ply", "scan_001.ply", "b.npy"):
        w.add(tmp_path / "scene" / name, pose, MODEL, BIN_SYMMETRY)
    w.write()
    rows = [line.split(",") for line in (tmp_path / "r.csv").read_text().splitlines()[1:]]
    assert [int(r[1]) for r in rows] == [0, 2, 1, 3]  # unnumbered files after the numbers
    images = json.loads((tmp_path / "r_scenes.json").read_text())["images"]["0"]
    assert images == {"0": "scan_000.ply", "2": "a.ply", "1": "scan_001.ply", "3": "b.npy"}
    w.add(tmp_path / "scene" / "scan_001.npy", pose, MODEL, BIN_SYMMETRY)
    with pytest.raises(BinposeError, match="share the image id 1"):
        w.write()


def test_a_pose_without_a_confidence_scores_zero_in_bop(tmp_path):
    from types import SimpleNamespace

    from binpose.bop import BinBopWriter

    pose = SimpleNamespace(
        confidence=None, R_cam_bin=np.eye(3), t_cam_bin_mm=np.zeros(3), timing_ms={"total": 5.0}
    )
    w = BinBopWriter(tmp_path / "r.csv")
    w.add(tmp_path / "scene" / "scan_000.ply", pose, MODEL, BIN_SYMMETRY)
    w.write()
    (row,) = [line.split(",") for line in (tmp_path / "r.csv").read_text().splitlines()[1:]]
    assert float(row[3]) == 0.0  # scene_id, im_id, obj_id, score, ...


def test_evaluate_and_calibrate_take_the_working_range(sim, tmp_path, capsys):
    root, ckpt = sim
    argv = ["evaluate", str(ckpt), "--data", str(root), "--split", "all", "--out", str(tmp_path)]
    assert main([*argv, "--z-range", "100", "200"]) == 2  # every point outside: none usable
    err = capsys.readouterr().err
    assert "outside the working range z 100..200 mm" in err
    assert main([*argv, "--z-range", "300", "3000", "--json"]) == 0
    (res,) = json.loads(capsys.readouterr().out)
    assert res["n"] == 4 and not res["skipped"]
    assert main(["calibrate", str(ckpt), "--data", str(root), "--z-range", "9", "3"]) == 2
    assert "--z-range" in capsys.readouterr().err


def _bop_toolkit_mssd(R_e, t_e, R_g, t_g, pts, syms):
    """bop_toolkit_lib.pose_error.mssd, written out: the maximum vertex distance, the
    minimum over the symmetry transformations (identity included, as its
    misc.get_symmetry_transformations gives them) applied to the ground truth."""
    est = pts @ R_e.T + t_e.reshape(1, 3)
    errs = []
    for S in syms:
        R_s, t_s = R_g @ S[:3, :3], R_g @ S[:3, 3] + t_g
        errs.append(np.linalg.norm(est - (pts @ R_s.T + t_s.reshape(1, 3)), axis=1).max())
    return min(errs)


def test_each_bin_is_one_bop_object_and_mssd_matches_the_toolkits(sim, tmp_path, capsys):
    """Two scenes with different bin.stl: two objects, each with its models_info entry;
    MSSD per scan on the scene's own mesh equals the toolkit's definition to 1e-4 mm."""
    from binpose.scans import read_scan
    from binpose.scans.stl import read_stl_vertices

    root, ckpt = sim
    out, bop = tmp_path / "eval", tmp_path / "r.csv"
    argv = ["evaluate", str(ckpt), "--data", str(root), "--split", "all", "--json"]
    assert main([*argv, "--out", str(out), "--bop-csv", str(bop)]) == 0
    capsys.readouterr()
    info = json.loads((tmp_path / "models_info.json").read_text())
    scenes = json.loads((tmp_path / "r_scenes.json").read_text())
    rows = list(csv.reader(bop.read_text().splitlines()))[1:]
    per_scan = list(csv.DictReader((out / "per_scan.csv").read_text().splitlines()))
    assert sorted(info) == ["1", "2"] and sorted(scenes["objects"]) == ["1", "2"]
    by_scene: dict[str, set[int]] = {}
    for row, rec in zip(rows, per_scan, strict=True):
        scene = scenes["scenes"][row[0]]
        obj = int(row[2])
        by_scene.setdefault(scene, set()).add(obj)
        mesh = read_stl_vertices(f"{scene}/bin.stl").astype(np.float64)
        lo, hi = mesh.min(axis=0), mesh.max(axis=0)
        entry = info[str(obj)]
        np.testing.assert_allclose([entry["min_x"], entry["size_x"]], [lo[0], hi[0] - lo[0]])
        syms = [np.eye(4)] + [np.array(s).reshape(4, 4) for s in entry["symmetries_discrete"]]
        R_e = np.array(row[4].split(), dtype=float).reshape(3, 3)
        t_e = np.array(row[5].split(), dtype=float)
        T_g = read_scan(rec["path"]).T_cam_bin
        want = _bop_toolkit_mssd(R_e, t_e, T_g[:3, :3], T_g[:3, 3], np.unique(mesh, axis=0), syms)
        assert float(rec["mssd_mm"]) == pytest.approx(want, abs=1e-4)
    assert sorted(len(v) for v in by_scene.values()) == [1, 1]  # one object per scene
    assert len(set().union(*by_scene.values())) == 2  # and a different one each
