"""ONNX export and use: ``binpose export CK --onnx OUT``, then the .onnx wherever a .pt goes.

The exported model must give the checkpoint's poses (within 0.1 degree, symmetry-aware,
and 1 mm) on simulated scans, carry the checkpoint's descriptions in its metadata, be
served, predicted, evaluated and viewed with, and refuse foreign, truncated and corrupt
files with one line naming the file.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch
from testkit import save_tiny_checkpoint, simulate_root

from binpose.checkpoint import load_checkpoint
from binpose.cli import main
from binpose.errors import BinposeError, CheckpointError
from binpose.metrics import rotation_error_deg
from binpose.model.onnx_export import export_onnx
from binpose.model.onnx_model import (
    FORMAT,
    INPUT_NAME,
    METADATA_KEYS,
    OnnxCheckpoint,
    OnnxNetwork,
    load_onnx_checkpoint,
)
from binpose.predictor import Predictor
from binpose.scans import read_scan

MAX_ROT_DEG = 0.1
MAX_T_MM = 1.0


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """One simulated real-like scene, 3 scans at 258 x 193 (the pretrained model's scans)."""
    return simulate_root(tmp_path_factory.mktemp("onnx_sim") / "sim", 1, 3, (258, 193), seed=7).root


@pytest.fixture(scope="module")
def scans(root):
    return [read_scan(p) for p in sorted(root.glob("*/scan_*.txt"))]


@pytest.fixture(scope="module")
def tiny_pt(tmp_path_factory) -> Path:
    """An untrained (seeded) GS 6D network, NaN in its metrics (JSON must carry it)."""
    return save_tiny_checkpoint(
        tmp_path_factory.mktemp("onnx_ck") / "best.pt",
        18,
        metrics={"best_epoch": 2, "val": {"rot_err_mean_deg": float("nan"), "maa10": 0.25}},
        meta={"bin_box_mm": [[-300, 300], [-200, 200], [-42, 68]], "args": {"epochs": 2}},
    )


@pytest.fixture(scope="module")
def tiny_onnx(tiny_pt) -> Path:
    out = tiny_pt.with_suffix(".onnx")
    export_onnx(tiny_pt, out)
    return out


@pytest.fixture(scope="module")
def pretrained_onnx(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("onnx_pre") / "pretrained.onnx"
    export_onnx("pretrained", out)
    return out


def _pose_differences(a: Predictor, b: Predictor, scans) -> tuple[np.ndarray, np.ndarray]:
    """Per scan: rotation difference (degrees, symmetry-aware) and translation difference
    (mm) of the network poses of ``a`` and ``b``, one scan at a time and as one batch."""
    rot, t = [], []
    for pa, pb in [
        *((a.predict(s, refine="none"), b.predict(s, refine="none")) for s in scans),
        *zip(a.predict_batch(scans, "none"), b.predict_batch(scans, "none"), strict=True),
    ]:
        rot.append(float(rotation_error_deg(pb.R_cam_bin, pa.R_cam_bin, a.symmetry)))
        t.append(float(np.linalg.norm(pb.t_cam_bin_mm - pa.t_cam_bin_mm)))
    return np.array(rot), np.array(t)


def _assert_one_line_error(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err


# -- metadata ------------------------------------------------------------------------------


def test_metadata_round_trip(tiny_pt, tiny_onnx):
    import onnx

    from binpose import __version__

    pt, ox = load_checkpoint(tiny_pt), load_onnx_checkpoint(tiny_onnx)
    assert isinstance(ox, OnnxCheckpoint) and ox.path == tiny_onnx
    assert ox.config == pt.config and ox.config_dict == pt.config_dict
    assert ox.input_spec == pt.input_spec and ox.input_spec.to_dict() == pt.input_spec.to_dict()
    assert ox.symmetry.to_dict() == pt.symmetry.to_dict()
    assert ox.model_kwargs == pt.model_kwargs
    assert ox.fingerprint == pt.fingerprint
    # NaN survives (JSON's NaN), everything else is equal
    assert json.dumps(ox.metrics) == json.dumps(pt.metrics) and np.isnan(
        ox.metrics["val"]["rot_err_mean_deg"]
    )
    assert ox.meta == pt.meta and ox.meta["bin_box_mm"] == [[-300, 300], [-200, 200], [-42, 68]]
    assert ox.binpose_version == __version__
    assert ox.export["source"] == str(tiny_pt) and ox.export["check"]["ok"] is True
    assert ox.optimizer_state is None and ox.epoch is None
    with pytest.raises(CheckpointError, match="no torch weights"):
        _ = ox.state_dict

    proto = onnx.load(tiny_onnx)
    props = {p.key: p.value for p in proto.metadata_props}
    assert props["binpose.format"] == FORMAT == "binpose-onnx/1"
    assert {f"binpose.{k}" for k in METADATA_KEYS} <= set(props)
    assert json.loads(props["binpose.config"]) == {
        "id": 18, "name": "gs6d-ere", "representation": "gs6d", "loss_label": "e_RE", "dim": 6,
        "bin_decode": "soft",
    }  # fmt: skip
    assert json.loads(props["binpose.input_spec"]) == pt.data["input_spec"]
    (inp,) = proto.graph.input
    dims = inp.type.tensor_type.shape.dim
    assert inp.name == INPUT_NAME and dims[0].dim_param and not dims[0].dim_value
    assert [d.dim_value for d in dims[1:]] == [4, 24, 32]
    assert [o.name for o in proto.graph.output] == ["rotation", "translation"]


def test_network_matches_torch_for_any_batch_size(tiny_pt, tiny_onnx):
    torch_net = load_checkpoint(tiny_pt).build_model()
    onnx_net = load_onnx_checkpoint(tiny_onnx).build_model()
    assert isinstance(onnx_net, OnnxNetwork) and onnx_net.eval() is onnx_net
    for n in (1, 5):
        x = torch.randn(n, 4, 24, 32, generator=torch.Generator().manual_seed(n))
        with torch.inference_mode():
            ref, got = torch_net(x), onnx_net(x)
        assert set(got) == {"rotation", "translation"}
        assert got["rotation"].shape == (n, 6) and got["translation"].shape == (n, 3)
        torch.testing.assert_close(got["rotation"], ref["rotation"], atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(got["translation"], ref["translation"], atol=1e-2, rtol=1e-5)
    with pytest.raises(ValueError, match=r"expected input \(N, 4, 24, 32\), got \(1, 3, 24, 32\)"):
        onnx_net(torch.zeros(1, 3, 24, 32))


# -- poses ---------------------------------------------------------------------------------


def test_tiny_onnx_poses_equal_the_checkpoints(tiny_pt, tiny_onnx, scans):
    a, b = Predictor.from_checkpoint(tiny_pt), Predictor.from_checkpoint(tiny_onnx)
    assert isinstance(b.checkpoint, OnnxCheckpoint)
    rot, t = _pose_differences(a, b, scans)
    print(f"tiny gs6d-ere: max rotation {rot.max():.2e} deg, max translation {t.max():.2e} mm")
    assert rot.max() < MAX_ROT_DEG and t.max() < MAX_T_MM, (rot, t)
    # the checkpoint's box and the shipped calibration are found as for the .pt
    np.testing.assert_array_equal(b.bin_box_mm, a.bin_box_mm)
    assert b.calibration is not None and a.calibration is not None
    assert b.calibration.source == a.calibration.source


def test_pretrained_onnx_poses_equal_the_shipped_models(pretrained_onnx, scans):
    from binpose.refine.confidence import DEFAULT_CALIBRATION_PATH

    a = Predictor.from_checkpoint("pretrained")
    b = Predictor.from_checkpoint(pretrained_onnx)
    assert b.checkpoint.fingerprint == a.checkpoint.fingerprint
    assert b.config.name == "binsym9d-l2" and b.input_spec == a.input_spec
    rot, t = _pose_differences(a, b, scans)
    print(f"pretrained: max rotation {rot.max():.2e} deg, max translation {t.max():.2e} mm")
    assert rot.max() < MAX_ROT_DEG and t.max() < MAX_T_MM, (rot, t)
    # an exported pretrained model keeps a calibration (binpose's default one)
    assert b.calibration is not None and b.calibration.source == str(DEFAULT_CALIBRATION_PATH)
    # refined and verified like the shipped model
    pa, pb = a.predict(scans[0], refine="icp"), b.predict(scans[0], refine="icp")
    assert float(rotation_error_deg(pb.R_cam_bin, pa.R_cam_bin, a.symmetry)) < MAX_ROT_DEG
    assert np.linalg.norm(pb.t_cam_bin_mm - pa.t_cam_bin_mm) < MAX_T_MM
    assert pb.verified == pa.verified and pb.confidence == pytest.approx(pa.confidence, abs=0.01)


def test_one_onnx_predictor_serves_several_threads(tiny_onnx, scans):
    p = Predictor.from_checkpoint(tiny_onnx)
    work = [scans[i % len(scans)] for i in range(12)]
    sequential = [p.predict(s).R_cam_bin for s in work]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(lambda s: p.predict(s).R_cam_bin, work))
    for r_seq, r_par in zip(sequential, parallel, strict=True):
        np.testing.assert_allclose(r_par, r_seq, atol=1e-6)


def test_onnx_model_refuses_a_gpu_device(tiny_onnx):
    with pytest.raises(BinposeError, match=r"runs on the CPU .* not on 'cuda'"):
        Predictor.from_checkpoint(tiny_onnx, device="cuda")


# -- the command line ----------------------------------------------------------------------


def test_export_then_predict_evaluate_and_view_cli(tiny_pt, root, tmp_path, capsys):
    out = tmp_path / "model.onnx"
    assert main(["export", str(tiny_pt), "--onnx", str(out)]) == 0
    text = capsys.readouterr().out
    assert "max |onnxruntime - torch| rotation" in text and str(out) in text, text
    assert [p.name for p in tmp_path.iterdir()] == ["model.onnx"]  # no temporary left

    scan = sorted(root.glob("*/scan_*.txt"))[0]
    argv = [str(scan), "--refine", "none", "--json", "--no-write"]
    assert main(["predict", str(out), *argv]) == 0
    (got,) = json.loads(capsys.readouterr().out)
    assert main(["predict", str(tiny_pt), *argv]) == 0
    (want,) = json.loads(capsys.readouterr().out)
    R_got, R_want = np.array(got["rotation_matrix"]), np.array(want["rotation_matrix"])
    sym = load_checkpoint(tiny_pt).symmetry
    assert float(rotation_error_deg(R_got, R_want, symmetries=sym)) < MAX_ROT_DEG
    assert np.linalg.norm(np.subtract(got["translation_mm"], want["translation_mm"])) < MAX_T_MM
    assert got["config"] == want["config"] == "gs6d-ere"

    report = tmp_path / "eval"
    argv = ["--data", str(root), "--split", "all", "--json", "--no-progress", "--out", str(report)]
    assert main(["evaluate", str(out), str(tiny_pt), *argv]) == 0
    res_onnx, res_pt = json.loads(capsys.readouterr().out)
    assert res_onnx["checkpoint"] == str(out) and res_pt["checkpoint"] == str(tiny_pt)
    assert res_onnx["mean"] == pytest.approx(res_pt["mean"], abs=MAX_ROT_DEG)

    rrd = tmp_path / "review.rrd"
    assert (
        main(["view", str(root), "--checkpoint", str(out), "--out", str(rrd), "--no-progress"]) == 0
    )
    assert rrd.stat().st_size > 0


def test_export_refusals_are_one_line_and_write_nothing(tiny_pt, tiny_onnx, tmp_path, capsys):
    assert main(["export", str(tiny_pt), "--onnx", str(tmp_path / "m.pt")]) == 2
    _assert_one_line_error(capsys, "must end in .onnx")
    assert main(["export", str(tiny_onnx), "--onnx", str(tmp_path / "m.onnx")]) == 2
    _assert_one_line_error(capsys, "already an ONNX model")
    assert main(["export", str(tmp_path / "none.pt"), "--onnx", str(tmp_path / "m.onnx")]) == 2
    _assert_one_line_error(capsys, "none.pt", "no such checkpoint")
    assert list(tmp_path.iterdir()) == []


def test_export_refuses_when_onnxruntime_and_torch_differ(tiny_pt, tmp_path, capsys, monkeypatch):
    """A 1 mm translation offset (relative 8e-4 of 1.2 m) is beyond the 1e-4 tolerance."""
    real_call = OnnxNetwork.__call__

    def off_by_a_mm(self, x):
        out = real_call(self, x)
        return {**out, "translation": out["translation"] + 1.0}

    monkeypatch.setattr(OnnxNetwork, "__call__", off_by_a_mm)
    out = tmp_path / "m.onnx"
    assert main(["export", str(tiny_pt), "--onnx", str(out)]) == 2
    _assert_one_line_error(capsys, "m.onnx", "not written", "'translation'", "tolerance")
    assert list(tmp_path.iterdir()) == []


# -- files that are not binpose ONNX models ------------------------------------------------


def test_foreign_onnx_is_refused_in_one_line(root, tmp_path, capsys):
    foreign = tmp_path / "foreign.onnx"
    torch.onnx.export(torch.nn.Linear(4, 2).eval(), (torch.zeros(1, 4),), foreign, dynamo=True)
    with pytest.raises(CheckpointError, match=r"foreign\.onnx: not a binpose ONNX model"):
        load_onnx_checkpoint(foreign)
    scan = sorted(root.glob("*/scan_*.txt"))[0]
    assert main(["predict", str(foreign), str(scan), "--no-write"]) == 2
    _assert_one_line_error(capsys, str(foreign), "not a binpose ONNX model")


def test_truncated_empty_and_corrupt_files_are_refused(tiny_pt, tiny_onnx, root, tmp_path, capsys):
    data = tiny_onnx.read_bytes()
    n = len(data)
    bad = tmp_path / "bad.onnx"
    for cut in (0, 1, 100, n // 3, n // 2, n - 200, n - 1):
        bad.write_bytes(data[:cut])
        with pytest.raises(CheckpointError) as exc:
            load_onnx_checkpoint(bad)
        msg = str(exc.value)
        assert msg.startswith(f"{bad}: ") and "\n" not in msg, (cut, msg)
    flipped = bytearray(data)
    flipped[n // 2] ^= 0xFF  # inside the weights: parses, but the graph fingerprint differs
    bad.write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_onnx_checkpoint(bad)
    bad.write_bytes(tiny_pt.read_bytes())  # a torch file under an .onnx name
    with pytest.raises(CheckpointError, match=r"bad\.onnx: "):
        load_onnx_checkpoint(bad)
    with pytest.raises(CheckpointError, match="no such ONNX model file"):
        load_onnx_checkpoint(tmp_path / "missing.onnx")

    bad.write_bytes(data[: n // 2])
    scan = sorted(root.glob("*/scan_*.txt"))[0]
    assert main(["predict", str(bad), str(scan), "--no-write"]) == 2
    _assert_one_line_error(capsys, str(bad), "truncated")


# -- the service ---------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:Using `httpx` with `starlette.testclient`")
def test_service_serves_an_onnx_model(tiny_pt, tiny_onnx, root):
    import time

    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    pt = load_checkpoint(tiny_pt)
    settings = Settings(checkpoint=tiny_onnx, torch_threads=1, refine="none")
    scan_txt = sorted(root.glob("*/scan_*.txt"))[0]
    stem = scan_txt.with_suffix("").name
    files = {
        "positions": ("p.exr", (scan_txt.parent / f"{stem}_positions.exr").read_bytes()),
        "intensity": ("i.png", (scan_txt.parent / f"{stem}_intensitymap.png").read_bytes()),
    }
    with TestClient(create_app(settings)) as client:
        deadline = time.monotonic() + 60
        while client.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, client.get("/readyz").json()
            time.sleep(0.02)
        info = client.get("/model").json()
        r = client.post("/predict", files=files)
    assert info["checkpoint"] == str(tiny_onnx) and info["pretrained"] is False
    assert info["fingerprint"] == pt.fingerprint and info["config"] == pt.config_dict
    assert info["input_spec"] == pt.input_spec.to_dict() and info["model_kwargs"] == pt.model_kwargs
    assert info["meta"]["args"] == {"epochs": 2} and info["metrics"]["best_epoch"] == 2
    assert r.status_code == 200, r.text
    served = r.json()
    want = Predictor.from_checkpoint(tiny_pt).predict(read_scan(scan_txt), refine="none")
    R = np.array(served["rotation_matrix"])
    assert float(rotation_error_deg(R, want.R_cam_bin, pt.symmetry)) < MAX_ROT_DEG
    assert np.linalg.norm(np.subtract(served["translation_mm"], want.t_cam_bin_mm)) < MAX_T_MM
