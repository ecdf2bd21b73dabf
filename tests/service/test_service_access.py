"""Access control, request ids and JSON logs of a real ``binpose serve`` (uvicorn)."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest
from conftest import PYTHON
from svc_helpers import multipart, scan_upload, serve, server_env, stopped_gracefully, wait_ready

TOKEN = "s3cret-token-0123456789"


@pytest.fixture(scope="module")
def guarded(checkpoint: Path, tmp_path_factory):
    """A server whose token comes from a file (a Docker secret)."""
    folder = tmp_path_factory.mktemp("guarded")
    secret = folder / "token"
    secret.write_text(TOKEN + "\n")
    env = server_env(checkpoint, BINPOSE_API_TOKEN_FILE=str(secret), BINPOSE_REFINE="none")
    with serve([PYTHON, "-m", "binpose", "serve"], env, folder / "server.log") as srv:
        wait_ready(srv)  # /readyz needs no token
        yield srv
    assert stopped_gracefully(srv), srv.log()[-3000:]


def _post(srv, scan: Path, headers: dict[str, str]) -> httpx.Response:
    body, ctype = multipart({k: (f"{k}.bin", v[1]) for k, v in scan_upload(scan).items()})
    return httpx.post(f"{srv.url}/predict", content=body,
                      headers={"content-type": ctype, **headers}, timeout=60)  # fmt: skip


def test_a_token_guards_every_route_but_the_probes(guarded, scans):
    for path in ("/healthz", "/readyz"):
        assert httpx.get(f"{guarded.url}{path}").status_code == 200
    for path in ("/model", "/bins", "/docs", "/openapi.json"):
        r = httpx.get(f"{guarded.url}{path}")
        assert r.status_code == 401 and r.headers["www-authenticate"] == 'Bearer realm="binpose"'
        r = httpx.get(f"{guarded.url}{path}", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200, path
    assert httpx.post(f"{guarded.url}/model/reload").status_code == 401  # token-protected
    r = _post(guarded, scans[0], {"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and 'error="invalid_token"' in r.headers["www-authenticate"]
    assert TOKEN not in r.text and "wrong" not in r.text
    r = _post(guarded, scans[0], {"Authorization": f"Basic {TOKEN}"})
    assert r.status_code == 401 and 'error="invalid_request"' in r.headers["www-authenticate"]
    r = _post(guarded, scans[0], {"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 200, r.text
    # a hostile upload with the token is still a clean 4xx
    body, ctype = multipart({"scan": ("x.npy", b"\x93NUMPY garbage")})
    r = httpx.post(f"{guarded.url}/predict", content=body, timeout=30,
                   headers={"content-type": ctype, "Authorization": f"Bearer {TOKEN}"})  # fmt: skip
    assert 400 <= r.status_code < 500, r.text


def test_request_ids_are_echoed_or_made_and_logged_once_as_json(guarded, scans):
    auth = {"Authorization": f"Bearer {TOKEN}"}
    r = _post(guarded, scans[1], {**auth, "X-Request-ID": "robot-cycle-42"})
    assert r.status_code == 200 and r.headers["x-request-id"] == "robot-cycle-42"
    made = httpx.get(f"{guarded.url}/model", headers=auth).headers["x-request-id"]
    assert len(made) == 32 and made != "robot-cycle-42"
    bad = httpx.get(f"{guarded.url}/model", headers={**auth, "X-Request-ID": "no spaces!"})
    assert bad.headers["x-request-id"] != "no spaces!"  # an unusable id is replaced
    denied = httpx.get(f"{guarded.url}/model").headers["x-request-id"]  # 401s carry one too
    log = guarded.log()
    assert TOKEN not in log
    lines = [json.loads(line) for line in log.splitlines() if line.startswith("{")]
    assert len(lines) == len(log.strip().splitlines())  # every line is JSON
    access = [rec for rec in lines if rec.get("logger") == "service.access"]
    ours = [rec for rec in access if rec["request_id"] == "robot-cycle-42"]
    assert len(ours) == 1
    rec = ours[0]
    assert rec["route"] == "/predict" and rec["status"] == 200 and rec["method"] == "POST"
    assert isinstance(rec["verified"], bool) and "inference" in rec["timing_ms"]
    assert sum(rec["request_id"] == made for rec in access) == 1
    assert [rec["status"] for rec in access if rec["request_id"] == denied] == [401]
