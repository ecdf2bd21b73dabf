"""Clean restarts of a real server: SIGTERM with requests in flight, and POST /model/reload."""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from pathlib import Path

import httpx
from conftest import PYTHON, _save_checkpoint
from svc_helpers import scan_upload, serve, server_env, wait_ready


def _files(scan: Path) -> dict:
    return {f: (f"{f}.bin", v[1]) for f, v in scan_upload(scan).items()}


def test_sigterm_finishes_the_requests_in_flight(checkpoint, scans, tmp_path):
    env = server_env(checkpoint, BINPOSE_REFINE="icp", BINPOSE_MAX_CONCURRENCY="1",
                     BINPOSE_MAX_QUEUE="8")  # fmt: skip
    with serve([PYTHON, "-m", "binpose", "serve"], env, tmp_path / "server.log") as srv:
        wait_ready(srv)
        answers: list[int] = []

        def post(k: int) -> None:
            r = httpx.post(f"{srv.url}/predict", files=_files(scans[k]), timeout=120)
            answers.append(r.status_code)

        threads = [threading.Thread(target=post, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # all four inside the server: one running, 3 queued
            text = httpx.get(f"{srv.url}/metrics").text
            depth = [ln for ln in text.splitlines() if ln.startswith("binpose_queue_depth ")]
            if depth and float(depth[0].split()[1]) >= 3:
                break
            time.sleep(0.01)
        os.kill(srv.proc.pid, signal.SIGTERM)
        r = httpx.get(f"{srv.url}/readyz", timeout=5)  # within drain_delay_s: still answering
        assert r.status_code == 503 and r.json()["status"] == "draining", r.text
        for t in threads:
            t.join(timeout=120)
        srv.proc.wait(timeout=60)
    assert answers == [200, 200, 200, 200], answers
    log = srv.log()
    assert srv.proc.returncode == 0 and "draining" in log and "Traceback" not in log


def test_reload_swaps_a_good_model_and_keeps_the_old_one_for_a_bad_file(scans, tmp_path):
    served = tmp_path / "model.pt"
    shutil.copy(_save_checkpoint(tmp_path / "a" / "best.pt", 18), served)
    other = _save_checkpoint(tmp_path / "b" / "best.pt", 11)
    env = server_env(served, BINPOSE_REFINE="none")
    with serve([PYTHON, "-m", "binpose", "serve"], env, tmp_path / "server.log") as srv:
        wait_ready(srv)
        first = httpx.get(f"{srv.url}/model").json()["fingerprint"]
        tmp = served.with_suffix(".new")
        shutil.copy(other, tmp)
        os.replace(tmp, served)  # the model file replaced on disk: nothing changes by itself
        assert httpx.get(f"{srv.url}/model").json()["fingerprint"] == first
        r = httpx.post(f"{srv.url}/model/reload", timeout=120)
        assert r.status_code == 200, r.text
        second = r.json()["fingerprint"]
        assert second != first and httpx.get(f"{srv.url}/model").json()["fingerprint"] == second
        served.write_bytes(b"not a checkpoint")
        r = httpx.post(f"{srv.url}/model/reload", timeout=120)
        assert r.status_code == 422 and "reload:" in r.json()["detail"], r.text
        assert httpx.get(f"{srv.url}/model").json()["fingerprint"] == second  # still serving
        assert (
            httpx.post(f"{srv.url}/predict", files=_files(scans[0]), timeout=60).status_code == 200
        )
