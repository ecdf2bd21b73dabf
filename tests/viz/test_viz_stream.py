"""Streaming to a live viewer (--connect, PredictionLogger on an address): a real rerun
gRPC server on 127.0.0.1 (``rerun --port P --save FILE``: headless, saves what it receives)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from vizdata import ReviewData, Rrd, pose, scan_arrays

from binpose.scans import scan_from_arrays
from binpose.viz.logger import PredictionLogger
from binpose.viz.pipeline import ViewOptions, run_view


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def receiver(tmp_path: Path):
    """A rerun gRPC server saving everything it receives to ``received.rrd``."""
    port = _free_port()
    saved = tmp_path / "received.rrd"
    log = open(tmp_path / "rerun.log", "w+")
    env = dict(os.environ, CI="1", HOME=str(tmp_path), XDG_CONFIG_HOME=str(tmp_path / "cfg"))
    exe = Path(sys.executable).with_name("rerun")
    proc = subprocess.Popen(
        [str(exe), "--port", str(port), "--save", str(saved)], stdout=log, stderr=log, env=env
    )
    try:
        deadline = time.monotonic() + 30
        while "Listening for gRPC" not in (tmp_path / "rerun.log").read_text():
            assert proc.poll() is None and time.monotonic() < deadline, (
                tmp_path / "rerun.log"
            ).read_text()
            time.sleep(0.05)
        yield f"127.0.0.1:{port}", saved, proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        log.close()


def _stop(proc: subprocess.Popen, saved: Path) -> None:
    """Wait until the saved file stops growing (the server wrote what it got), then stop."""
    deadline, last, stable_since = time.monotonic() + 20, -1, time.monotonic()
    while time.monotonic() < deadline:
        size = saved.stat().st_size if saved.exists() else -1
        if size != last:
            last, stable_since = size, time.monotonic()
        elif size > 0 and time.monotonic() - stable_since > 0.5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # "Abort with Ctrl-C": closes the saved file
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        # seen in fresh clean-clone runs: the server ignored SIGINT; what it received is
        # on disk already (the file stopped growing above), so stop it the hard way
        proc.kill()
        proc.wait(20)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the server's streamed file
def test_view_and_logger_stream_to_a_viewer(review_data: ReviewData, tmp_path, receiver):
    address, saved, proc = receiver
    opts = ViewOptions(out=None, connect=address, report=tmp_path / "r.rrd", progress=False)
    result = run_view(review_data.paths[:3], [], opts)
    assert result.recording is None and (tmp_path / "r.md").is_file()
    xyz, gray = scan_arrays(pose(5.0), 0)

    class P:
        R_cam_bin, t_cam_bin_mm = pose(5.0)[:3, :3], pose(5.0)[:3, 3]

    with PredictionLogger(address) as logger:
        assert logger.path is None  # an address, not a file
        assert logger.log(scan_from_arrays(xyz, gray), P())
        assert logger.flush(timeout=30)
    _stop(proc, saved)
    rrd = Rrd(saved)
    apps = {r.application_id for r in rrd.recordings}
    assert apps == {"binpose_view", "binpose_serve"}
    assert len(rrd.steps("/info", "TextDocument:text")) == 3
    assert len(rrd.steps("/world/prediction", "Transform3D:translation", "request")) == 1
