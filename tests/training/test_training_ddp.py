"""Two-process DistributedDataParallel training on the CPU (gloo), started by torchrun."""

from __future__ import annotations

import os
import subprocess
import sys

from binpose.checkpoint import load_checkpoint
from binpose.training.metrics_log import read_metrics_csv


def test_torchrun_two_processes_on_the_cpu(tmp_path, tiny_root):
    out = tmp_path / "ddp"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nnodes",
        "1",
        "--nproc-per-node",
        "2",
        "-m",
        "binpose",
        "train",
        str(tiny_root),
        "--out",
        str(out),
        "--head",
        "18",
        "--epochs",
        "2",
        "--width",
        "32",
        "--height",
        "24",
        "--batch-size",
        "3",
        "--device",
        "cpu",
        "--no-progress",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    # only rank 0 logs and writes
    assert r.stdout.count("gs6d-ere epoch 2/2") == 1, r.stdout
    assert "2 processes (gloo)" in r.stdout
    run = out / "gs6d-ere"
    assert sorted(p.name for p in run.iterdir()) == [
        "best.pt",
        "curves.png",
        "last.pt",
        "metrics.csv",
    ]
    assert [row["epoch"] for row in read_metrics_csv(run / "metrics.csv")] == [1, 2]
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt.meta["world_size"] == 2
    hist = ckpt.metrics["history"]
    # 9 training scans sharded over 2 ranks (DistributedSampler pads to 10)
    assert [h["train_samples"] for h in hist] == [10, 10]
    # validation gathered from both ranks, padding removed: all 3 scans once
    assert ckpt.metrics["val"]["n"] == 3
