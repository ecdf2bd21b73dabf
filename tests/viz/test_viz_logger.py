"""PredictionLogger: thread-safe, non-blocking logging of served predictions to a .rrd."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from vizdata import Rrd, pose, scan_arrays

from binpose.scans import scan_from_arrays
from binpose.viz.logger import PredictionLogger


class FakePose:
    """The fields of binpose.predictor.Pose that the logger reads (no checkpoint needed)."""

    def __init__(self, T: np.ndarray, gate: threading.Event | None = None, started=None):
        self.R_cam_bin = T[:3, :3]
        self.t_cam_bin_mm = T[:3, 3]
        self.confidence = 0.75
        self.refined = False
        self.valid_pixel_fraction = 0.5
        self.timing_ms = {"inference": 3.0, "total": 4.0}
        self._gate, self._started = gate, started

    def to_dict(self):
        if self._started is not None:
            self._started.set()
        if self._gate is not None:
            assert self._gate.wait(10)
        return {"translation_mm": self.t_cam_bin_mm.tolist()}


def _scan(seed: int):
    T = pose(10.0 * seed)
    xyz, gray = scan_arrays(T, seed)
    return scan_from_arrays(xyz, gray, path=f"upload_{seed}.exr"), T


def test_logger_writes_from_other_threads(tmp_path: Path):
    out = tmp_path / "served.rrd"
    logger = PredictionLogger(out, max_points=100)
    poses = {}
    caller = threading.get_ident()
    worker_ids = set()

    def serve(k: int) -> None:
        worker_ids.add(threading.get_ident())
        scan, T = _scan(k)
        poses[k] = T
        assert logger.log(scan, FakePose(T), name=f"req{k}")

    threads = [threading.Thread(target=serve, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert caller not in worker_ids
    assert logger.flush(timeout=30)
    logger.close()
    assert (logger.logged, logger.dropped, logger.failed) == (6, 0, 0)

    rrd = Rrd(out)
    trans = rrd.steps("/world/prediction", "Transform3D:translation", timeline="request")
    assert sorted(trans) == list(range(6))  # one step per request
    logged_t = sorted(tuple(np.round(v[0], 3)) for v in trans.values())
    assert logged_t == sorted(tuple(np.round(T[:3, 3], 3)) for T in poses.values())
    points = rrd.steps("/world/scan", "Points3D:positions", timeline="request")
    assert all(len(p) == 100 for p in points.values())
    assert len(rrd.steps("/stats/confidence", "Scalars:scalars", timeline="request")) == 6
    texts = rrd.steps("/pose", "TextDocument:text", timeline="request")
    assert any("req3" in t[0] for t in texts.values())


def test_log_never_blocks_and_counts_drops(tmp_path: Path):
    gate, started = threading.Event(), threading.Event()
    logger = PredictionLogger(tmp_path / "slow.rrd", queue_size=1, max_points=50)
    scan, T = _scan(1)
    assert logger.log(scan, FakePose(T, gate, started))  # the worker takes it and blocks
    assert started.wait(10)
    assert logger.log(scan, FakePose(T))  # fills the queue (size 1)
    assert not logger.log(scan, FakePose(T))  # full: dropped at once, not blocking
    assert logger.dropped == 1
    gate.set()
    logger.close()
    assert (logger.logged, logger.dropped) == (2, 1)
    assert not logger.log(scan, FakePose(T))  # closed: dropped
    steps = Rrd(tmp_path / "slow.rrd").steps(
        "/world/prediction", "Transform3D:translation", timeline="request"
    )
    assert sorted(steps) == [0, 1]


def test_a_bad_item_does_not_stop_the_logger(tmp_path: Path):
    import rerun as rr

    rr.set_strict_mode(False)  # as in the service: the logger itself must catch it
    with PredictionLogger(tmp_path / "bad.rrd") as logger:
        scan, T = _scan(2)
        bad = FakePose(T)
        bad.R_cam_bin = np.zeros(5)  # not a (3, 3) rotation
        logger.log(scan, bad)
        logger.log(scan, FakePose(T))
        assert logger.flush(timeout=30)
    assert (logger.logged, logger.failed) == (1, 1)
    assert "(3, 3)" in logger.last_error
    trans = Rrd(tmp_path / "bad.rrd").steps(
        "/world/prediction", "Transform3D:translation", timeline="request"
    )
    assert sorted(trans) == [1]  # nothing of the bad item was logged


def test_logger_rejects_bad_arguments(tmp_path: Path):
    with pytest.raises(ValueError, match="queue_size"):
        PredictionLogger(tmp_path / "x.rrd", queue_size=0)
    with pytest.raises(ValueError, match="bounds_mm"):
        PredictionLogger(tmp_path / "x.rrd", bounds_mm=np.zeros(4))
