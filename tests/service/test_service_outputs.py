"""The service's answers in the robot's frame (``BINPOSE_EXTRINSIC``, ``BINPOSE_UNITS``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_client_ready
from fastapi.testclient import TestClient
from pydantic import ValidationError
from svc_helpers import post_predict, scan_upload

from service.app import create_app
from service.settings import Settings


def test_answers_name_their_frame_and_give_the_robot_frame(
    checkpoint: Path, scans: list[Path], tmp_path: Path
):
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # camera optical -> a ROS body frame
    T[:3, 3] = [0.2, 0.0, 1.5]
    ext = tmp_path / "base.json"
    ext.write_text(json.dumps({"T_base_cam": T.tolist(), "units": "m", "frame": "base_link"}))
    settings = Settings(checkpoint=checkpoint, torch_threads=1, refine="none", extrinsic=ext,
                        units="m")  # fmt: skip
    with TestClient(create_app(settings)) as c:
        wait_client_ready(c)
        status, body = post_predict(c, scan_upload(scans[0]))
    assert status == 200, body
    assert body["frame"] == "camera" and body["units"] == "mm"
    out = body["output"]
    assert out["frame"] == "base_link" and out["units"] == "m"
    want = T[:3, :3] @ np.array(body["translation_mm"]) / 1000.0 + T[:3, 3]
    np.testing.assert_allclose(out["translation"], want, atol=1e-9)
    np.testing.assert_allclose(
        out["rotation_matrix"], T[:3, :3] @ np.array(body["rotation_matrix"])
    )


def test_without_an_extrinsic_there_is_no_output_block(client, scans: list[Path]):
    status, body = post_predict(client, scan_upload(scans[1]))
    assert status == 200 and body["output"] is None and body["frame"] == "camera"


def test_a_bad_extrinsic_fails_at_start_up(tmp_path: Path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3")
    with pytest.raises(ValidationError, match="16 numbers"):
        Settings(extrinsic=bad)
    with pytest.raises(ValidationError, match="not found"):
        Settings(extrinsic=tmp_path / "missing.json")
