"""Readiness over every worker process of ``binpose serve --workers N``.

Each uvicorn worker loads its own model, and the kernel hands a new connection to any
worker. A ``/readyz`` that spoke for one worker alone would tell a load balancer "ready"
while half the requests still met a loading worker's 503. So ``binpose serve`` sets
:data:`READY_DIR_ENV` to a fresh folder of the run; each worker writes a file named by its
PID there once its model is warm (:func:`mark_ready`) and removes it when it stops
(:func:`mark_gone`), and ``/readyz`` counts the files of live processes
(:func:`ready_workers`). A worker that died without cleaning up (killed) is not counted:
its PID no longer answers ``os.kill(pid, 0)``.

With one worker the variable is not set and every function here is a no-op.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["READY_DIR_ENV", "mark_gone", "mark_ready", "ready_workers"]

READY_DIR_ENV = "BINPOSE_READY_DIR"
"""The folder of ready markers (set by ``binpose serve`` when ``--workers`` > 1)."""


def _folder() -> Path | None:
    value = os.environ.get(READY_DIR_ENV)
    return Path(value) if value else None


def mark_ready() -> None:
    """Record that this process's model is loaded and warm (no-op without the folder)."""
    folder = _folder()
    if folder is None:
        return
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{os.getpid()}.tmp"
    tmp.write_text(str(os.getpid()))
    tmp.replace(folder / str(os.getpid()))  # atomic: a reader never sees half a marker


def mark_gone() -> None:
    """Remove this process's marker (at shutdown; no-op without the folder)."""
    folder = _folder()
    if folder is not None:
        (folder / str(os.getpid())).unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's (cannot happen for our own workers)
        return True
    return True


def ready_workers() -> int | None:
    """How many live worker processes have a warm model; None without the folder."""
    folder = _folder()
    if folder is None:
        return None
    if not folder.is_dir():
        return 0
    return sum(1 for f in folder.iterdir() if f.name.isdigit() and _alive(int(f.name)))
