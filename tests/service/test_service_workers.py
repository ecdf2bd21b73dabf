"""Readiness over several worker processes: the ready markers of ``service.workers``."""

from __future__ import annotations

import subprocess
import sys

from service import workers


def test_no_folder_means_one_worker(monkeypatch):
    monkeypatch.delenv(workers.READY_DIR_ENV, raising=False)
    workers.mark_ready()
    workers.mark_gone()
    assert workers.ready_workers() is None


def test_markers_count_live_processes_only(monkeypatch, tmp_path):
    folder = tmp_path / "ready"
    monkeypatch.setenv(workers.READY_DIR_ENV, str(folder))
    assert workers.ready_workers() == 0  # no worker has written yet (folder absent)
    workers.mark_ready()
    assert workers.ready_workers() == 1
    workers.mark_ready()  # twice: still one worker
    assert workers.ready_workers() == 1
    # a worker that was killed without removing its marker: its PID is gone
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    (folder / dead.stdout.strip()).write_text("x")
    (folder / ".123.tmp").write_text("x")  # a half-written marker is never counted
    assert workers.ready_workers() == 1
    workers.mark_gone()
    assert workers.ready_workers() == 0
