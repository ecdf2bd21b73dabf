"""End to end against a real ``binpose serve`` (uvicorn) process on 127.0.0.1.

What only a real server shows: readiness while the model loads, the same pose as the
``binpose predict`` command for the same files, the upload limit enforced on a body that
is still streaming (chunked, no Content-Length), a slow or broken client that stalls no
one, and 8 concurrent clients all answered correctly.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from svc_helpers import PYTHON, REPO, multipart, same_pose, scan_upload

CLIENTS, PER_CLIENT = 8, 25


def _connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def _read_response(s: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """Read one HTTP/1.1 response with a Content-Length from a raw socket."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = s.recv(65536)
        if not chunk:
            raise ConnectionError(f"closed before the headers: {data!r}")
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {k.strip().lower(): v.strip() for k, v in (ln.split(":", 1) for ln in lines[1:])}
    n = int(headers.get("content-length", "0"))
    while len(rest) < n:
        chunk = s.recv(65536)
        if not chunk:
            break
        rest += chunk
    return status, headers, rest[:n]


def test_readyz_503_before_and_200_after_loading(server):
    log = server.readyz_log
    assert log[0] == (503, "loading"), log[:3]
    assert log[-1] == (200, "ready")
    first_ready = log.index((200, "ready"))
    assert all(entry == (503, "loading") for entry in log[:first_ready])
    r = httpx.get(f"{server.url}/healthz")
    assert r.status_code == 200 and r.json()["model"] == "ready"


def test_same_pose_as_binpose_predict(server, checkpoint: Path, scans: list[Path]):
    """``binpose predict --json`` on the files, and POST /predict of the same files."""
    cli = subprocess.run(
        [PYTHON, "-m", "binpose", "predict", str(checkpoint), *map(str, scans), "--json",
         "--no-write", "--refine", "none"],
        capture_output=True, text=True, cwd=REPO, timeout=120,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert cli.returncode == 0, cli.stderr
    answers = json.loads(cli.stdout)
    assert len(answers) == len(scans)
    with httpx.Client(base_url=server.url, timeout=30) as client:
        for path, want in zip(scans, answers, strict=True):
            r = client.post("/predict", files=scan_upload(path))
            assert r.status_code == 200, r.text
            assert same_pose(r.json(), want), path


@pytest.mark.parametrize(
    ("files", "status", "field"),
    [
        ({}, 422, "positions"),
        ({"positions": ("p.exr", b"not an exr")}, 415, "positions"),
        ({"scan": ("s.npy", b"\x93NUMPY\x01\x00garbage")}, 422, "scan"),
    ],
)
def test_bad_input_over_http(server, files, status: int, field: str):
    body, content_type = multipart(files)
    r = httpx.post(
        f"{server.url}/predict", content=body, headers={"Content-Type": content_type}, timeout=30
    )
    assert r.status_code == status, r.text
    assert r.json()["field"] == field


def test_413_on_declared_length_before_any_body(server):
    s = _connect(server.port)
    with s:
        s.sendall(
            b"POST /predict HTTP/1.1\r\nHost: t\r\nContent-Type: multipart/form-data; "
            b"boundary=B\r\nContent-Length: 10485760\r\n\r\n"
        )  # and not one byte of the 10 MiB body
        status, headers, body = _read_response(s)
    assert status == 413
    assert headers["connection"] == "close"
    assert "upload limit of 1 MiB" in json.loads(body)["detail"]


def test_413_while_a_chunked_body_streams(server):
    """No Content-Length: the server answers 413 once 1 MiB has arrived, although the
    client has not finished (it never sends the last chunk)."""
    body, content_type = multipart({"positions": ("p.exr", b"\0" * (4 * 1024 * 1024))})
    s = _connect(server.port)
    with s:
        s.sendall(
            f"POST /predict HTTP/1.1\r\nHost: t\r\nContent-Type: {content_type}\r\n"
            "Transfer-Encoding: chunked\r\n\r\n".encode()
        )
        sent = 0
        step = 64 * 1024
        try:
            while sent < 1536 * 1024:  # 1.5 MiB: past the limit, far from the end
                s.sendall(f"{step:x}\r\n".encode() + body[sent : sent + step] + b"\r\n")
                sent += step
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server may already have answered and closed
        status, _, answer = _read_response(s)
    assert status == 413
    assert sent < len(body)
    assert "upload limit" in json.loads(answer)["detail"]


def test_slow_and_broken_clients_stall_no_one(server, scans: list[Path], expected: dict):
    body, content_type = multipart(scan_upload(scans[1]))
    head = (
        f"POST /predict HTTP/1.1\r\nHost: t\r\nContent-Type: {content_type}\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    ).encode()
    slow, broken = _connect(server.port), _connect(server.port)
    try:
        slow.sendall(head + body[: len(body) // 2])  # half the body, then a pause
        broken.sendall(head + body[:100])  # a client that will vanish mid-upload
        with httpx.Client(base_url=server.url, timeout=20) as client:
            for path in scans[2:7]:  # others are answered meanwhile
                r = client.post("/predict", files=scan_upload(path))
                assert r.status_code == 200, r.text
                assert same_pose(r.json(), expected[path])
            broken.close()
            r = client.post("/predict", files=scan_upload(scans[7]))
            assert r.status_code == 200 and same_pose(r.json(), expected[scans[7]])
        for i in range(len(body) // 2, len(body), 512):  # the slow client finishes
            slow.sendall(body[i : i + 512])
        status, _, answer = _read_response(slow)
    finally:
        slow.close()
        broken.close()
    assert status == 200, answer
    assert same_pose(json.loads(answer), expected[scans[1]])


def test_8_concurrent_clients_25_scans_each(server, scans: list[Path], expected: dict):
    uploads = {p: scan_upload(p) for p in scans}
    barrier = threading.Barrier(CLIENTS)

    def client_run(k: int) -> list[str]:
        problems = []
        with httpx.Client(base_url=server.url, timeout=60) as client:
            barrier.wait()
            for j in range(PER_CLIENT):
                path = scans[(j + 3 * k) % len(scans)]
                r = client.post("/predict", files=uploads[path])
                if r.status_code != 200:
                    problems.append(f"client {k} scan {path.name}: {r.status_code} {r.text}")
                elif not same_pose(r.json(), expected[path]):
                    problems.append(f"client {k} scan {path.name}: wrong pose")
        return problems

    with ThreadPoolExecutor(CLIENTS) as pool:
        results = list(pool.map(client_run, range(CLIENTS)))
    problems = [p for r in results for p in r]
    assert problems == [], problems[:5]
    info = httpx.get(f"{server.url}/model").json()["limits"]
    assert info["completed"] >= CLIENTS * PER_CLIENT
    assert info["rejected"] == 0 and info["running"] == 0 and info["waiting"] == 0
