"""The app in-process (``with TestClient(app)``): health, readiness, /model, /predict.

Every pose the service answers is compared with the in-process Predictor on the same
scan: the service must add nothing and lose nothing.
"""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_client_ready
from fastapi.testclient import TestClient
from svc_helpers import bin_pose, post_predict, render_scan, same_pose, scan_upload

from service.app import create_app
from service.settings import Settings


def test_healthz_readyz_and_model(client, checkpoint: Path):
    from binpose.checkpoint import load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    assert client.get("/healthz").json() == {"status": "ok", "model": "ready"}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json()["fingerprint"] == ckpt.fingerprint
    info = client.get("/model").json()
    assert info["fingerprint"] == ckpt.fingerprint
    assert info["checkpoint"] == str(checkpoint) and info["pretrained"] is False
    assert info["config"]["name"] == "gs6d-ere" and info["config"]["id"] == 18
    assert info["representation"]["name"] == "gs6d" and info["representation"]["dim"] == 6
    assert info["input_spec"] == ckpt.input_spec.to_dict()
    assert info["metrics"] == ckpt.metrics
    assert info["meta"]["args"] == {"epochs": 3, "note": "service test"}
    assert info["symmetry"] == ckpt.symmetry.to_dict()
    assert info["limits"]["max_upload_bytes"] == 1024 * 1024
    assert info["warmup_ms"] > 0


def test_no_checkpoint_serves_the_shipped_pretrained_model():
    from binpose.checkpoint import load_checkpoint
    from binpose.pretrained import pretrained_path

    shipped = load_checkpoint(pretrained_path())
    with TestClient(create_app(Settings(checkpoint=None))) as c:
        wait_client_ready(c)
        info = c.get("/model").json()
    assert info["pretrained"] is True and info["fingerprint"] == shipped.fingerprint
    assert info["checkpoint"] == str(pretrained_path())


def test_readyz_503_until_loaded_and_warm(checkpoint: Path):
    """While the model loads, /healthz is 200, /readyz and /predict are 503 + Retry-After."""
    from binpose.predictor import Predictor

    release = threading.Event()
    warmed = []

    def slow_factory():
        release.wait(30)
        p = Predictor.from_checkpoint(checkpoint)
        predict = p.predict
        p.predict = lambda scan, refine=None, **kw: (
            warmed.append(scan.width) or predict(scan, refine, **kw)
        )
        return p

    app = create_app(
        Settings(checkpoint=checkpoint, torch_threads=1), predictor_factory=slow_factory
    )
    xyz, gray = render_scan(bin_pose(30))
    buf = io.BytesIO()
    np.save(buf, np.dstack([xyz, gray]))
    with TestClient(app) as c:
        r = c.get("/readyz")
        assert r.status_code == 503
        assert r.json()["status"] == "loading"
        assert int(r.headers["Retry-After"]) >= 1
        assert c.get("/healthz").json() == {"status": "ok", "model": "loading"}
        r = c.post("/predict", files={"scan": ("s.npy", buf.getvalue())})
        assert r.status_code == 503 and "loading" in r.json()["detail"]
        assert "Retry-After" in r.headers
        assert c.get("/model").status_code == 503
        release.set()
        wait_client_ready(c)
        assert warmed == [64], "one warm-up inference (at twice the input size) before ready"
        r = c.post("/predict", files={"scan": ("s.npy", buf.getvalue())})
        assert r.status_code == 200


def test_failed_load_is_reported(tmp_path: Path):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with TestClient(create_app(Settings(checkpoint=bad))) as c:
        deadline = time.monotonic() + 30
        while c.get("/readyz").json()["status"] == "loading" and time.monotonic() < deadline:
            time.sleep(0.02)
        r = c.get("/readyz")
        assert r.status_code == 503 and r.json()["status"] == "failed"
        assert "broken.pt" in r.json()["detail"]
        assert c.get("/healthz").status_code == 503
        r = c.post("/predict", files={"positions": ("p.exr", b"x")})
        assert r.status_code == 503 and "could not be loaded" in r.json()["detail"]


def test_predict_exr_png_equals_predictor(client, scans: list[Path], expected: dict):
    for path in scans[:6]:
        status, body = post_predict(client, scan_upload(path))
        assert status == 200, body
        assert same_pose(body, expected[path]), path
        assert body["input_size"] == {"width": 32, "height": 24}
        assert body["representation"] == "gs6d"
        assert body["model"]["config"] == "gs6d-ere"
        assert body["model"]["metrics"]["val"]["maa10"] == 0.4
        assert body["valid_pixel_fraction"] == pytest.approx(expected[path]["valid_pixel_fraction"])
        assert body["refine"] == "none" and body["refined"] is False
        assert set(body["timing_ms"]) == {
            "receive",
            "queue",
            "decode",
            "preprocess",
            "inference",
            "refine",
            "verify",
            "total",
        }
        assert 0 < body["timing_ms"]["verify"] <= body["timing_ms"]["refine"]
        assert body["timing_ms"]["total"] >= body["timing_ms"]["inference"] > 0
        R = np.array(body["rotation_matrix"])
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        assert np.allclose(body["symmetric_equivalent"], R @ np.diag([-1.0, -1.0, 1.0]))


def test_predict_positions_only_for_xyz_model(checkpoint_confidence: Path, scans: list[Path]):
    """A head with a confidence (sym10d) answers it; an XYZ-only model needs no intensity."""
    from binpose.predictor import Predictor
    from binpose.scans import read_scan

    pred = Predictor.from_checkpoint(checkpoint_confidence)
    settings = Settings(checkpoint=checkpoint_confidence, torch_threads=1, refine="none")
    with TestClient(create_app(settings)) as c:
        wait_client_ready(c)
        for path in scans[:3]:
            files = {"positions": scan_upload(path)["positions"]}
            status, body = post_predict(c, files)
            assert status == 200, body
            want = pred.predict(read_scan(path)).to_dict()
            assert same_pose(body, want)
            assert body["representation"] == "sym10d"
            assert isinstance(body["head_confidence"], float)  # the eigenvalue gap
            assert body["head_confidence"] == pytest.approx(want["head_confidence"], abs=1e-6)
            assert 0.0 <= body["confidence"] <= 1.0
            assert body["confidence"] == pytest.approx(want["confidence"], abs=1e-6)
            assert body["verified"] == want["verified"]


@pytest.mark.parametrize("layout", ["npy4", "npy3", "npz1", "npz_xyz_intensity"])
def test_predict_arrays_equal_predictor(client, predictor, layout: str):
    from binpose.scans import scan_from_arrays

    xyz, gray = render_scan(bin_pose(140, tilt_deg=20), seed=3)
    buf = io.BytesIO()
    if layout == "npy4":
        np.save(buf, np.dstack([xyz, gray]).astype(np.float32))
    elif layout == "npy3":
        np.save(buf, xyz)
    elif layout == "npz1":
        np.savez_compressed(buf, anything=np.dstack([xyz, gray]))
    else:
        np.savez(buf, xyz=xyz, intensity=gray)
    status, body = post_predict(client, {"scan": ("scan.bin", buf.getvalue())})
    if layout == "npy3":  # the checkpoint takes XYZ + intensity: 422 naming it
        assert status == 422 and body["field"] == "scan", body
        assert "intensity" in body["detail"]
        return
    assert status == 200, body
    want = predictor.predict(scan_from_arrays(xyz, gray)).to_dict()
    assert same_pose(body, want)


def test_refine_icp_query(client, predictor, scans: list[Path]):
    from binpose.scans import read_scan

    status, body = post_predict(client, scan_upload(scans[4]), params={"refine": "icp"})
    assert status == 200, body
    want = predictor.predict(read_scan(scans[4]), refine="icp").to_dict()
    assert body["refine"] == "icp"
    assert body["refinement"] is not None
    assert body["refined"] == want["refined"]
    # the refinement is deterministic (its ICP is numpy + scipy, the voxel grid open3d's
    # single-threaded one): the service and the Predictor give the same pose
    assert same_pose(body, want), (body["T_cam_bin"], want["T_cam_bin"])
    assert body["timing_ms"]["refine"] > 0
    assert np.allclose(body["network"]["rotation_matrix"], want["network"]["rotation_matrix"])


def test_openapi_documents_the_api(client):
    schema = client.get("/openapi.json").json()
    op = schema["paths"]["/predict"]["post"]
    body = op["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert set(body["properties"]) == {"positions", "intensity", "scan"}
    assert all(p["format"] == "binary" for p in body["properties"].values())
    assert {"200", "400", "413", "415", "422", "503"} <= set(op["responses"])
    assert op["parameters"][0]["name"] == "refine"
    fields = schema["components"]["schemas"]["PredictResponse"]["properties"]
    for name in (
        "rotation_matrix", "quaternion_xyzw", "translation_mm", "T_cam_bin",
        "symmetric_equivalent", "representation", "model", "valid_pixel_fraction",
        "input_size", "timing_ms", "confidence",
    ):  # fmt: skip
        assert (name in fields and fields[name].get("description")) or name in (
            "input_size",
            "model",
            "timing_ms",
        ), name
    for path in ("/healthz", "/readyz", "/model"):
        assert "get" in schema["paths"][path]
    assert client.get("/docs").status_code == 200


def test_queue_full_answers_503_with_retry_after(checkpoint: Path, scans: list[Path]):
    """One slot, no queue: while the slot is held, /predict is refused with Retry-After."""
    settings = Settings(checkpoint=checkpoint, torch_threads=1, max_concurrency=1, max_queue=0)
    hold = threading.Event()
    with TestClient(create_app(settings)) as c:
        wait_client_ready(c)
        runner = c.app.state.service.runner
        job = c.portal.start_task_soon(runner.run, lambda: hold.wait(30))
        deadline = time.monotonic() + 10
        while runner.running < 1 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert runner.running == 1
        r = c.post("/predict", files=scan_upload(scans[0]))
        assert r.status_code == 503, r.text
        assert "busy" in r.json()["detail"]
        assert 1 <= int(r.headers["Retry-After"]) <= 60
        assert runner.rejected == 1
        hold.set()
        job.result(10)
        r = c.post("/predict", files=scan_upload(scans[0]))
        assert r.status_code == 200, r.text


def test_rerun_logger_records_served_predictions(checkpoint: Path, scans: list[Path], tmp_path):
    """``--rerun FILE.rrd``: each answer is logged (scan + pose) and readable by rerun."""
    from rerun.chunk import RrdReader

    out = tmp_path / "served.rrd"
    answers = []
    with TestClient(
        create_app(Settings(checkpoint=checkpoint, torch_threads=1, rerun=str(out)))
    ) as c:
        wait_client_ready(c)
        for path in scans[:3]:
            status, body = post_predict(c, scan_upload(path))
            assert status == 200
            answers.append(body)
    # the lifespan closed the logger: the file is complete
    reader = RrdReader(out)
    chunks = [ch for rec in reader.recordings() for ch in reader.stream(store=rec)]
    entities = {ch.entity_path for ch in chunks}
    assert "/world/prediction" in entities
    steps = set()
    mats = {}
    for ch in chunks:
        if ch.entity_path != "/world/prediction" or "request" not in ch.timeline_names:
            continue
        rb = ch.to_record_batch()
        if "Transform3D:mat3x3" not in rb.schema.names:
            continue
        for t, m in zip(
            rb.column("request").to_pylist(),
            rb.column("Transform3D:mat3x3").to_pylist(),
            strict=True,
        ):
            if m is not None:
                steps.add(int(t))
                mats[int(t)] = np.array(m[0] if isinstance(m[0], list) else m).reshape(3, 3).T
    assert steps == {0, 1, 2}
    for i, body in enumerate(answers):
        assert np.allclose(mats[i], body["rotation_matrix"], atol=1e-5)


def test_icp_as_the_server_default(checkpoint: Path, scans: list[Path]):
    """ICP is the default: the warm-up runs it too, and requests default to it."""
    assert Settings().refine == "icp"
    settings = Settings(checkpoint=checkpoint, torch_threads=1)
    with TestClient(create_app(settings)) as c:
        wait_client_ready(c)
        assert c.get("/model").json()["refine_default"] == "icp"
        status, body = post_predict(c, scan_upload(scans[2]))
        assert status == 200 and body["refine"] == "icp" and body["refinement"] is not None
        status, body = post_predict(c, scan_upload(scans[2]), params={"refine": "none"})
        assert status == 200 and body["refine"] == "none" and body["refinement"] is None


def test_each_inference_slot_gets_its_share_of_icp_threads(checkpoint):
    """torch's threads and the refinement's ICP starts side by side come from one budget
    per inference slot, so two slots on two cores do not fight over them."""
    from binpose.refine import select

    before = select.ICP_THREADS
    try:
        select.set_icp_threads(4)
        settings = Settings(checkpoint=checkpoint, torch_threads=1, refine="none")
        with TestClient(create_app(settings)) as c:
            wait_client_ready(c)
            assert select.ICP_THREADS == 1
    finally:
        select.ICP_THREADS = before
