"""Helpers of the service tests: tiny bin scans, multipart bodies, a real uvicorn process.

Scans: a pinhole camera looks at an open rectangular bin (600 x 400 mm opening, 100 mm
deep) standing on a floor plane, posed by ``T_cam_bin``; every pixel ray is intersected
analytically with the floor, so the scan has an orientation cue the network sees. Units:
mm, camera frame (x right, y down, z forward).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from testkit import bin_pose

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable


def render_scan(T: np.ndarray, width: int = 32, height: int = 24, seed: int = 0):
    """(H, W, 3) float32 points (mm, 0 = invalid) and (H, W) gray in [0, 1] of the bin.

    The bin frame's z = 0 is the rim plane; inside the 600 x 400 mm opening the rays hit
    the bottom at z = -100 mm; beyond 900 x 700 mm nothing is measured (invalid).
    """
    rng = np.random.default_rng(seed)
    f = 1.1 * width
    u, v = np.meshgrid(np.arange(width) - (width - 1) / 2, np.arange(height) - (height - 1) / 2)
    d = np.stack([u / f, v / f, np.ones_like(u)], axis=-1)  # (H, W, 3) rays, z = 1
    R, t = T[:3, :3], T[:3, 3]
    n = R[:, 2]

    def hit(z_local: float) -> tuple[np.ndarray, np.ndarray]:
        s = (n @ t + z_local) / (d @ n)  # ray depth where it meets the plane z = z_local
        p = d * s[..., None]
        q = (p - t) @ R  # bin-frame coordinates
        return p, q

    p_rim, q_rim = hit(0.0)
    p_bot, q_bot = hit(-100.0)
    inside = (np.abs(q_bot[..., 0]) < 300) & (np.abs(q_bot[..., 1]) < 200)
    xyz = np.where(inside[..., None], p_bot, p_rim)
    gray = np.where(inside, 0.35, 0.75) + 0.1 * np.sin(q_rim[..., 0] / 40.0)
    far = (np.abs(q_rim[..., 0]) > 900) | (np.abs(q_rim[..., 1]) > 700)
    xyz = (xyz + rng.normal(scale=0.3, size=xyz.shape)).astype(np.float32)
    xyz[far] = 0.0
    xyz[:1, :3] = 0.0  # a few unmeasured pixels, as a scanner gives
    return xyz, np.clip(gray, 0.0, 1.0).astype(np.float32)


def write_scans(root: Path, n: int, width: int = 32, height: int = 24) -> list[Path]:
    """``n`` scans of differently posed bins in ``root/scene``, written by binpose's writer;
    returns their annotation paths."""
    from binpose.scans import write_scan

    paths = []
    for i in range(n):
        T = bin_pose(yaw_deg=i * 360.0 / n + 7.0, tilt_deg=5.0 + (i % 5) * 4.0)
        xyz, gray = render_scan(T, width, height, seed=i)
        paths.append(write_scan(root / "scene", i, xyz, gray, T_cam_bin=T))
    return paths


def scan_upload(annotation: Path) -> dict[str, tuple[str, bytes]]:
    """The multipart files of a written scan: its positions EXR and intensity PNG."""
    stem = annotation.with_suffix("").name
    exr = annotation.parent / f"{stem}_positions.exr"
    png = annotation.parent / f"{stem}_intensitymap.png"
    return {
        "positions": (exr.name, exr.read_bytes()),
        "intensity": (png.name, png.read_bytes()),
    }


def multipart(parts: dict[str, tuple[str | None, bytes]]) -> tuple[bytes, str]:
    """Encode a multipart/form-data body by hand: ``(body, content_type)``.

    ``parts``: field -> (filename or None for a text field, bytes).
    """
    boundary = uuid.uuid4().hex
    chunks = []
    for name, (filename, data) in parts.items():
        disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
        head = f"--{boundary}\r\nContent-Disposition: {disp}\r\n"
        if filename:
            head += "Content-Type: application/octet-stream\r\n"
        chunks += [head.encode() + b"\r\n", data, b"\r\n"]
    chunks.append(f"--{boundary}--\r\n".encode())
    return b"".join(chunks), f"multipart/form-data; boundary={boundary}"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def same_pose(a: dict, b: dict, atol: float = 1e-5) -> bool:
    """Two pose answers agree (rotation, quaternion, translation, T, symmetric equivalent)."""
    keys = ("rotation_matrix", "quaternion_xyzw", "T_cam_bin", "symmetric_equivalent")
    ok = all(np.allclose(a[k], b[k], atol=atol) for k in keys)
    return ok and bool(np.allclose(a["translation_mm"], b["translation_mm"], atol=1e-3))


@dataclass
class Server:
    """A real ``binpose serve`` process on 127.0.0.1 (see :func:`serve`)."""

    proc: subprocess.Popen
    port: int
    log_path: Path
    readyz_log: list[tuple[int, str]] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


def wait_ready(server: Server, timeout: float = 90.0) -> None:
    """Poll /readyz until 200 (every 20 ms until the port answers, then every 200 ms),
    recording every answer in ``readyz_log``."""
    import httpx

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.proc.poll() is not None:
            raise RuntimeError(f"server exited with {server.proc.returncode}:\n{server.log()}")
        try:
            r = httpx.get(f"{server.url}/readyz", timeout=5.0)
        except httpx.TransportError:
            time.sleep(0.02)
            continue
        server.readyz_log.append((r.status_code, r.json().get("status", "")))
        if r.status_code == 200:
            return
        time.sleep(0.2)  # answered: poll gently, not to slow the loading thread down
    raise TimeoutError(f"server not ready after {timeout} s:\n{server.log()}")


@contextlib.contextmanager
def serve(
    args: list[str], env: dict[str, str], log_path: Path, cwd: Path | None = None
) -> Iterator[Server]:
    """Start ``args`` (a ``binpose serve`` command line) with ``env``; stop it by its PID.

    On exit the process gets SIGTERM (uvicorn's graceful shutdown: the lifespan closes the
    pool and the rerun logger, then uvicorn re-raises the signal, so the status is -15) and
    must end within 30 s.
    """
    port = int(env["BINPOSE_PORT"])
    full_env = {**os.environ, **env}
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            args, env=full_env, stdout=log, stderr=subprocess.STDOUT, cwd=cwd or REPO
        )
    server = Server(proc, port, log_path)
    try:
        yield server
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
                raise RuntimeError(f"server ignored SIGTERM:\n{server.log()}") from None


def server_env(checkpoint: Path, **extra: str) -> dict[str, str]:
    """The environment of a test server: its checkpoint, a free port, one torch thread."""
    env = {
        "BINPOSE_CHECKPOINT": str(checkpoint),
        "BINPOSE_HOST": "127.0.0.1",
        "BINPOSE_PORT": str(free_port()),
        "BINPOSE_TORCH_THREADS": "1",
        "BINPOSE_LOG_LEVEL": "info",
    }
    env.update(extra)
    return env


def stopped_gracefully(server: Server) -> bool:
    """The process ended after uvicorn's graceful shutdown (lifespan shutdown complete)."""
    return server.proc.returncode in (0, -15) and "Application shutdown complete" in server.log()


def post_predict(client, files, params=None) -> tuple[int, dict]:
    r = client.post("/predict", files=files, params=params)
    try:
        body = r.json()
    except json.JSONDecodeError:
        body = {"raw": r.text}
    return r.status_code, body
