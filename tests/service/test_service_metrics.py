"""``GET /metrics`` of a real server, parsed by prometheus-client's own parser."""

from __future__ import annotations

import httpx
from conftest import PYTHON
from prometheus_client.parser import text_string_to_metric_families
from svc_helpers import multipart, scan_upload, serve, server_env, wait_ready


def _samples(url: str) -> dict[tuple[str, tuple], float]:
    r = httpx.get(f"{url}/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    out = {}
    for family in text_string_to_metric_families(r.text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def test_metrics_count_what_was_sent(server, scans):
    before = _samples(server.url)
    n = 3
    for k in range(n):
        body, ctype = multipart({f: (f"{f}.bin", v[1]) for f, v in scan_upload(scans[k]).items()})
        r = httpx.post(f"{server.url}/predict", content=body, timeout=60,
                       headers={"content-type": ctype})  # fmt: skip
        assert r.status_code == 200
    bad = httpx.post(f"{server.url}/predict", files={"scan": ("x.npy", b"junk")}, timeout=30)
    assert bad.status_code in (415, 422)
    after = _samples(server.url)

    def delta(name, **labels):
        key = (name, tuple(sorted(labels.items())))
        return after.get(key, 0.0) - before.get(key, 0.0)

    assert delta("binpose_requests_total", route="/predict", status="200") == n
    assert delta("binpose_requests_total", route="/predict", status=str(bad.status_code)) == 1
    poses = delta("binpose_poses_total", verified="true") + delta(
        "binpose_poses_total", verified="false"
    )
    assert poses == n
    assert delta("binpose_confidence_count") == n
    for stage in ("decode", "preprocess", "inference"):
        assert delta("binpose_stage_seconds_count", stage=stage) == n
    for stage in ("icp", "verify"):  # this server does not refine (BINPOSE_REFINE=none)
        assert delta("binpose_stage_seconds_count", stage=stage) == 0
    assert delta("binpose_request_seconds_count", route="/predict") == n + 1
    assert after[("binpose_queue_depth", ())] == 0
    info = [k for k in after if k[0] == "binpose_model_info"]
    assert len(info) == 1 and dict(info[0][1])["fingerprint"]


def test_metrics_sum_over_workers(checkpoint, scans, tmp_path):
    """--workers 2: each worker its own process; /metrics (any worker) sums them all."""
    env = server_env(checkpoint, BINPOSE_WORKERS="2", BINPOSE_REFINE="none")
    with serve([PYTHON, "-m", "binpose", "serve"], env, tmp_path / "server.log") as srv:
        wait_ready(srv)  # 200 only once both workers are warm
        assert all(s == 503 for s, _ in srv.readyz_log[:-1])
        n = 6
        for k in range(n):
            files = {f: (f"{f}.bin", v[1]) for f, v in scan_upload(scans[k % len(scans)]).items()}
            assert httpx.post(f"{srv.url}/predict", files=files, timeout=60).status_code == 200
        got = _samples(srv.url)
        assert got[("binpose_requests_total", (("route", "/predict"), ("status", "200")))] == n
        info = [k for k in got if k[0] == "binpose_model_info"]
        assert info and all(dict(k[1])["fingerprint"] for k in info)
