"""Fixtures of the service tests: real checkpoints, real scan files, apps and servers.

The checkpoints are real (untrained, 32 x 24 input) ResNet18 networks saved with binpose's
own ``save_checkpoint``; their poses are arbitrary but deterministic, which is all the
service tests need: the service must give exactly the Predictor's answer for a scan.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # svc_helpers

from svc_helpers import (
    PYTHON,
    Server,
    serve,
    server_env,
    stopped_gracefully,
    wait_ready,
    write_scans,
)
from testkit import one_torch_thread, save_tiny_checkpoint

N_SCANS = 25


def pytest_configure(config: pytest.Config) -> None:
    # Starlette's TestClient recommends httpx2; the pinned dev tools use httpx.
    config.addinivalue_line("filterwarnings", "ignore:Using `httpx` with `starlette.testclient`")


def _save_checkpoint(path: Path, config_id: int, channels: str = "xyzi") -> Path:
    return save_tiny_checkpoint(
        path,
        config_id,
        seed=config_id,
        channels=channels,
        mean=(0.0, 0.0, 1200.0, 0.5),
        std=(200.0, 150.0, 300.0, 0.25),
        t_std=(100.0, 100.0, 100.0),
        metrics={"best_epoch": 3, "val": {"rot_err_mean_deg": 12.5, "maa10": 0.4}},
        meta={"args": {"epochs": 3, "note": "service test"}},
    )


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """gs6d-ere (config 18), XYZ + intensity input."""
    return _save_checkpoint(tmp_path_factory.mktemp("ckpt") / "gs6d-ere" / "best.pt", 18)


@pytest.fixture(scope="session")
def checkpoint_confidence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A head with a confidence (config 23: sym10d, Bingham-style), XYZ input only."""
    return _save_checkpoint(tmp_path_factory.mktemp("ckpt_conf") / "best.pt", 23, "xyz")


@pytest.fixture(scope="session")
def scans(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """25 real-format scans (32 x 24) of differently posed bins; annotation paths."""
    return write_scans(tmp_path_factory.mktemp("scans"), N_SCANS)


@pytest.fixture(scope="session")
def predictor(checkpoint: Path):
    from binpose.predictor import Predictor

    with one_torch_thread():
        return Predictor.from_checkpoint(checkpoint)


@pytest.fixture(scope="session")
def expected(predictor, scans: list[Path]) -> dict[Path, dict]:
    """The in-process Predictor's answer for each scan file (read with read_scan)."""
    from binpose.scans import read_scan

    with one_torch_thread():  # session fixtures run before the autouse one
        return {p: predictor.predict(read_scan(p)).to_dict() for p in scans}


def wait_client_ready(client, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = client.get("/readyz")
        if r.status_code == 200:
            return
        assert r.status_code == 503, r.text
        if r.json()["status"] == "failed":
            raise AssertionError(r.json())
        time.sleep(0.02)
    raise TimeoutError("app not ready")


@pytest.fixture(scope="module")
def client(checkpoint: Path):
    """A TestClient of the app (lifespan run, model loaded and warm)."""
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    # refine none: these tests are about the service's plumbing (the refinement has its own)
    settings = Settings(
        checkpoint=checkpoint, torch_threads=1, max_upload_bytes=1024 * 1024, refine="none"
    )
    with TestClient(create_app(settings)) as c:
        wait_client_ready(c)
        yield c


@pytest.fixture(scope="session")
def server(checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A real ``binpose serve`` process (uvicorn) on a free port of 127.0.0.1.

    Upload limit 1 MiB (so 413 is cheap to provoke), 2 inference slots, a queue that holds
    the 8 concurrent clients of the load test. ``server.readyz_log`` holds every /readyz
    answer from the first one the server gave.
    """
    env = server_env(
        checkpoint,
        BINPOSE_MAX_UPLOAD_BYTES=str(1024 * 1024),
        BINPOSE_MAX_CONCURRENCY="2",
        BINPOSE_MAX_QUEUE="32",
        BINPOSE_REFINE="none",
    )
    log = tmp_path_factory.mktemp("server") / "server.log"
    with serve([PYTHON, "-m", "binpose", "serve"], env, log) as srv:
        wait_ready(srv)
        yield srv
    assert stopped_gracefully(srv), srv.log()[-3000:]
    assert "Traceback" not in srv.log(), srv.log()[-3000:]
