"""The Predictor (one path: prepare_input -> forward -> decode) and ``binpose predict``."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import torch
from testkit import save_tiny_checkpoint, simulate_root

from binpose.cli import main
from binpose.errors import CheckpointError, ScanFormatError
from binpose.predictor import MIN_VALID_POINTS, Predictor
from binpose.scans import read_annotation, read_scan
from binpose.scans.types import Scan


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """One real-like scene, 2 scans at 129 x 97 (bin.stl beside them), seed 31."""
    return simulate_root(tmp_path_factory.mktemp("pred") / "sim", 1, 2, (129, 97), seed=31).root


@pytest.fixture(scope="module")
def ckpt_path(tmp_path_factory):
    """An untrained (seeded) GS 6D network saved with the checkpoint API."""
    return save_tiny_checkpoint(
        tmp_path_factory.mktemp("ck") / "best.pt",
        18,
        meta={"bin_box_mm": [[-300, 300], [-200, 200], [-42, 68]]},
    )


def _scans(root):
    return [read_scan(p) for p in sorted(root.glob("*/scan_*.txt"))]


def test_predictor_is_prepare_input_forward_decode(root, ckpt_path):
    from binpose.checkpoint import load_checkpoint
    from binpose.data import prepare_input

    scan = _scans(root)[0]
    pose = Predictor.from_checkpoint(ckpt_path).predict(scan)

    ckpt = load_checkpoint(ckpt_path)
    model = ckpt.build_model()
    x = torch.as_tensor(prepare_input(scan, ckpt.input_spec))[None]
    with torch.no_grad():
        out = model(x)
    R = ckpt.config.representation.decode(out["rotation"])[0].double().numpy()
    t = out["translation"][0].double().numpy()
    np.testing.assert_allclose(pose.R_cam_bin, R, atol=1e-6)
    np.testing.assert_allclose(pose.t_cam_bin_mm, t, atol=1e-3)
    assert not pose.refined and pose.refinement is None
    np.testing.assert_array_equal(pose.R_network, pose.R_cam_bin)


def test_pose_fields(root, ckpt_path):
    from scipy.spatial.transform import Rotation

    pose = Predictor.from_checkpoint(ckpt_path).predict(_scans(root)[0])
    R = pose.R_cam_bin
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
    q_ref = Rotation.from_matrix(R).as_quat()  # scipy: (x, y, z, w)
    q_ref = q_ref if q_ref[3] >= 0 else -q_ref
    np.testing.assert_allclose(pose.quaternion_xyzw, q_ref, atol=1e-9)
    np.testing.assert_allclose(pose.symmetric_equivalent, R @ np.diag([-1.0, -1.0, 1.0]))
    np.testing.assert_allclose(pose.T_cam_bin[:3, :3], R)
    np.testing.assert_allclose(pose.T_cam_bin[:3, 3], pose.t_cam_bin_mm)
    assert pose.head_confidence is None  # GS 6D has no confidence of its own
    assert 0.0 <= pose.confidence <= 1.0 and isinstance(pose.verified, bool)
    assert pose.verified == (
        pose.confidence >= Predictor.from_checkpoint(ckpt_path).calibration.threshold
    )
    assert pose.verification.model_pixels >= 0 and pose.verification.turn_margin is not None
    assert pose.dropped_pixels["total"] == 0
    assert set(pose.timing_ms) == {"preprocess", "inference", "refine", "verify", "total"}
    assert 0.0 < pose.valid_pixel_fraction <= 1.0
    d = json.loads(json.dumps(pose.to_dict()))
    assert {"rotation_matrix", "quaternion_xyzw", "translation_mm"} <= set(d)
    assert d["config"] == "gs6d-ere"


def test_batch_equals_single_and_threads_agree(root, ckpt_path):
    p = Predictor.from_checkpoint(ckpt_path)
    scans = _scans(root)
    single = [p.predict(s) for s in scans]
    batch = p.predict_batch(scans)
    for a, b in zip(single, batch, strict=True):
        np.testing.assert_allclose(a.R_cam_bin, b.R_cam_bin, atol=1e-5)
        np.testing.assert_allclose(a.t_cam_bin_mm, b.t_cam_bin_mm, atol=1e-3)
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(p.predict, scans * 4))
    for i, pose in enumerate(threaded):
        np.testing.assert_array_equal(pose.R_cam_bin, single[i % len(scans)].R_cam_bin)


def test_too_few_valid_points_is_a_scan_format_error(ckpt_path):
    xyz = np.zeros((97, 129, 3), np.float32)
    valid = np.zeros((97, 129), bool)
    valid[:5, :10] = True  # 50 points < 100
    xyz[valid] = [0.0, 0.0, 1000.0]
    scan = Scan(path="x/scan_000.txt", xyz=xyz, valid=valid, intensity=np.zeros((97, 129), "f4"))
    with pytest.raises(ScanFormatError, match=f"only 50 valid points.*{MIN_VALID_POINTS}"):
        Predictor.from_checkpoint(ckpt_path).predict(scan)


def test_icp_refinement_uses_the_scenes_bin_model(root, ckpt_path):
    p = Predictor.from_checkpoint(ckpt_path, refine="icp")
    scan = _scans(root)[0]
    model = p.bin_model_for(scan)
    assert model.source.endswith("bin.stl")
    # the untrained network's pose is poor: this checks the wiring (the algorithm itself
    # is tested in tests/refine), i.e. before/after kept apart and the decision honoured
    pose = p.predict(scan)
    plain = p.predict(scan, refine="none")
    np.testing.assert_array_equal(pose.R_network, plain.R_cam_bin)
    assert pose.refinement is not None and pose.timing_ms["refine"] > 0
    assert pose.refined == pose.refinement.refined
    if not pose.refined:
        np.testing.assert_array_equal(pose.R_cam_bin, pose.R_network)
    # without bin.stl the box from the checkpoint's meta is the fallback
    orphan = Scan(path="/nowhere/scan_000.txt", xyz=scan.xyz, valid=scan.valid)
    assert p.bin_model_for(orphan).source.startswith("box [[-300.0, 300.0]")


def test_predict_cli_writes_files_the_reader_parses_back(root, ckpt_path, capsys):
    scans = sorted(root.glob("*/scan_*.txt"))
    assert main(["predict", str(ckpt_path), *map(str, scans), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["path"] for r in res] == [str(s) for s in scans]
    for r, s in zip(res, scans, strict=True):
        assert {"path", "rotation_matrix", "quaternion_xyzw", "translation_mm"} <= set(r)
        written = s.parent / f"prediction_{s.name}"
        assert r["prediction_path"] == str(written) and written.is_file()
        T = read_annotation(written).T_cam_bin
        np.testing.assert_allclose(T[:3, :3], np.array(r["rotation_matrix"]), atol=1e-6)
        np.testing.assert_allclose(T[:3, 3], np.array(r["translation_mm"]), atol=1e-4)
        written.unlink()

    exr = scans[0].parent / "scan_000_positions.exr"
    assert main(["predict", str(ckpt_path), str(exr), "--no-write"]) == 0
    text = capsys.readouterr().out
    assert "quaternion (x y z w)" in text and "translation (mm)" in text
    assert ("NOT VERIFIED" in text) == ("not verified: " in text)  # with its reason
    for r in res:
        assert (r["unverified_reason"] is None) == bool(r["verified"])
    assert not list(root.glob("*/prediction_*"))


def test_predict_cli_errors_are_one_line(tmp_path, root, ckpt_path, capsys):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(ckpt_path.read_bytes()[:4000])
    with pytest.raises(CheckpointError):
        Predictor.from_checkpoint(bad)
    scan = next(root.glob("*/scan_000.txt"))
    for argv, needle in (
        (["predict", str(bad), str(scan)], "corrupt.pt"),
        (["predict", str(ckpt_path), str(tmp_path / "scan_000.txt")], "scan_000.txt"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and needle in err, err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_pretrained_refined_poses_are_verified_and_a_bare_floor_is_not(tmp_path):
    """The shipped model and calibration on a held-out-style scan, and on a scan of nothing."""
    from binpose.metrics import rotation_error_deg
    from data_tools.simulator import ScannerModel, simulate_dataset
    from data_tools.simulator.presets import PRESETS

    root = tmp_path / "held"
    settings = dict(PRESETS["held-out"])
    scanner = ScannerModel().with_noise_scale(settings.pop("noise_scale"))
    simulate_dataset(root, scenes=1, scans_per_scene=1, width=258, height=193, seed=4242,
                     progress=False, scanner=scanner, **settings)  # fmt: skip
    scan = _scans(root)[0]
    p = Predictor.from_checkpoint("pretrained", refine="icp")
    pose = p.predict(scan)
    err = float(rotation_error_deg(pose.R_cam_bin, scan.T_cam_bin[:3, :3], symmetries=p.symmetry))
    assert err < 2.0 and pose.verified and pose.confidence > 0.9, (err, pose.confidence)
    # a clear winner: the network's pose refined once, the other hypotheses not tried
    assert pose.refinement.chosen.source == "network+icp", pose.refinement.reason
    assert len(pose.refinement.candidates) == 2
    assert "stopped early" in pose.refinement.reason

    # a flat floor 1.2 m away: the network still answers, verification says no
    v, u = np.mgrid[0:193, 0:258].astype(np.float32)
    floor = np.stack([(u - 129) * 1200 / 300, (v - 96) * 1200 / 300, np.full_like(u, 1200)], -1)
    from binpose.scans import scan_from_arrays

    nothing = scan_from_arrays(floor, np.full((193, 258), 0.5, np.float32))
    for mode in ("none", "icp"):
        empty = p.predict(nothing, refine=mode)
        assert not empty.verified and empty.confidence < 0.5, (mode, empty.confidence)


def test_calibration_beside_the_checkpoint_is_used_and_a_broken_one_refused(tmp_path, ckpt_path):
    import shutil

    from binpose.refine.confidence import (
        DEFAULT_CALIBRATION_PATH,
        CalibrationError,
        calibration_path_for,
        load_calibration,
    )

    ck = tmp_path / "model.pt"
    shutil.copy(ckpt_path, ck)
    assert Predictor.from_checkpoint(ck).calibration.source == str(DEFAULT_CALIBRATION_PATH)
    own = calibration_path_for(ck)
    text = DEFAULT_CALIBRATION_PATH.read_text().replace('"threshold": 0.', '"threshold": 0.0')
    own.write_text(text)
    assert Predictor.from_checkpoint(ck).calibration.source == str(own)
    assert load_calibration(own).threshold < load_calibration(DEFAULT_CALIBRATION_PATH).threshold
    own.write_text("{}")
    with pytest.raises(CalibrationError, match=r"model\.calibration\.json"):
        Predictor.from_checkpoint(ck)


def test_predict_cli_refuses_impossible_points_in_one_line(tmp_path, ckpt_path, capsys):
    from binpose._deps import import_cv2
    from binpose.scans.exr import write_positions_exr

    v, u = np.mgrid[0:97, 0:129].astype(np.float32)
    plane = np.stack([u - 64, v - 48, np.full_like(u, 1000.0)], -1)
    exr = write_positions_exr(tmp_path / "scan_000_positions.exr", plane * 1e30)
    assert main(["predict", str(ckpt_path), str(exr), "--no-write"]) == 2
    err = capsys.readouterr().err
    assert "outside the working range z 458..2118 mm" in err and len(err.strip().splitlines()) == 1
    # the same points are fine for a scanner with a wider range
    far = write_positions_exr(tmp_path / "scan_001_positions.exr", plane * 3)
    gray = np.full((97, 129), 128, np.uint8)
    import_cv2().imwrite(str(tmp_path / "scan_001_intensitymap.png"), gray)
    assert main(["predict", str(ckpt_path), str(far), "--no-write", "--refine", "none"]) == 2
    capsys.readouterr()
    argv = ["predict", str(ckpt_path), str(far), "--no-write", "--refine", "none", "--json"]
    assert main([*argv, "--z-range", "400", "4000"]) == 0
    out = json.loads(capsys.readouterr().out)[0]
    assert out["dropped_pixels"]["total"] == 0 and out["dropped_pixels"]["working_range_mm"] == [
        400,
        4000,
    ]
    assert main([*argv, "--z-range", "4000", "400"]) == 2
    assert "--z-range" in capsys.readouterr().err


def test_inference_does_not_import_training(root):
    """The Predictor reads checkpoints through binpose.checkpoint (the core), not training."""
    import subprocess
    import sys

    scan = sorted(root.glob("*/scan_000.txt"))[0]
    code = (
        "import sys\n"
        "from binpose.predictor import Predictor\n"
        "from binpose.scans import read_scan\n"
        "p = Predictor.from_checkpoint('pretrained', refine='icp')\n"
        f"pose = p.predict(read_scan({str(scan)!r}))\n"
        "print(sorted(m for m in sys.modules if m.startswith('binpose.training')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_a_scan_without_intensity_goes_to_the_companion(root, ckpt_path, tmp_path):
    import dataclasses

    comp = save_tiny_checkpoint(
        tmp_path / "xyzn.pt",
        24,
        channels="xyzn",
        seed=3,
        mean=(0.0, 0.0, 1200.0, 0.0, 0.0, 0.0),
        std=(250.0, 200.0, 300.0, 1.0, 1.0, 1.0),
    )
    p = Predictor.from_checkpoint(ckpt_path, companion=comp)
    assert p.companion is not None and p.companion.input_spec.channels == "xyzn"
    with_i = _scans(root)[0]
    without = dataclasses.replace(with_i, intensity=None)
    both = p.predict_batch([with_i, without])
    assert both[0].config == p.config.name and both[1].config == p.companion.config.name
    assert p.answering(without) is p.companion and p.answering(with_i) is p
    alone = Predictor.from_checkpoint(ckpt_path, companion=False)
    with pytest.raises(ScanFormatError, match="intensity"):
        alone.predict(without)  # without a companion such a scan is refused, as before
    with pytest.raises(CheckpointError, match="must not need the intensity"):
        Predictor.from_checkpoint(ckpt_path, companion=ckpt_path)


def test_a_bin_model_given_is_the_one_aligned(root, ckpt_path):
    from binpose.refine.bin_model import box_bin_model

    scan = _scans(root)[0]
    p = Predictor.from_checkpoint(ckpt_path, calibration=False)
    own = p.predict(scan, refine="none")
    tiny = box_bin_model(np.array([[-50.0, 50.0], [-40.0, 40.0], [-10.0, 10.0]]))
    other = p.predict(scan, refine="none", bin_model=tiny)
    assert p.context_for(scan, tiny).model is tiny
    assert own.verification.model_pixels != other.verification.model_pixels
