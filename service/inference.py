"""Bounded concurrency for the CPU/GPU-bound work of a request, off the event loop.

:class:`InferenceRunner` admits at most ``max_concurrency`` jobs at once into its own
thread pool (of that many threads) and lets at most ``max_queue`` more wait for a slot, in
arrival order; a job arriving when both are full is refused with :class:`QueueFull`, which
the route answers as 503 with a ``Retry-After`` estimated from the recent job times.

Why a dedicated pool rather than FastAPI's ``def``-route thread pool: the queue must be
counted to refuse the overflow (a 40-thread pool would simply block threads), the number
of big decoded scans in memory at once must be bounded (the decoding runs inside the slot
too), and the event loop, which streams the uploads of other clients in, never waits on a
job. Counters are touched only on the event loop, so they need no lock.

Memory bound: at most ``max_concurrency`` scans are decoded and in the network at once;
waiting requests hold only their uploads, which Starlette spools to temporary files
beyond 1 MiB, and the number of open connections is capped by uvicorn
(``max_connections``).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

from service.metrics import METRICS

__all__ = ["InferenceRunner", "QueueFull"]

T = TypeVar("T")


class QueueFull(Exception):
    """Every slot is busy and the queue is full; retry after ``retry_after_s`` seconds."""

    def __init__(self, retry_after_s: int, running: int, waiting: int) -> None:
        super().__init__(
            f"server busy: {running} inferences running and {waiting} waiting; retry in "
            f"{retry_after_s} s"
        )
        self.retry_after_s = retry_after_s
        self.running = running
        self.waiting = waiting


class InferenceRunner:
    """Run blocking jobs with bounded concurrency and a bounded queue.

    Create it inside the running event loop (the app's lifespan) and :meth:`close` it on
    shutdown.

    Args:
        max_concurrency: jobs running at once (>= 1), also the pool's thread count.
        max_queue: jobs waiting for a slot (>= 0); one more is refused with QueueFull.
    """

    def __init__(self, max_concurrency: int, max_queue: int) -> None:
        if max_concurrency < 1 or max_queue < 0:
            raise ValueError(
                f"max_concurrency must be >= 1 and max_queue >= 0, got {max_concurrency}, "
                f"{max_queue}"
            )
        self.max_concurrency = int(max_concurrency)
        self.max_queue = int(max_queue)
        self._slots = asyncio.Semaphore(self.max_concurrency)
        self._pool = ThreadPoolExecutor(self.max_concurrency, thread_name_prefix="binpose-infer")
        self.running = 0
        self.waiting = 0
        self.completed = 0
        self.rejected = 0
        self._job_s: float | None = None  # exponential moving average of a job's seconds

    # -- admission ----------------------------------------------------------------------
    @property
    def full(self) -> bool:
        """True when a new job would be refused."""
        return self.running + self.waiting >= self.max_concurrency + self.max_queue

    def retry_after_s(self) -> int:
        """Seconds after which a refused client may expect a free place (1..60)."""
        job = self._job_s if self._job_s is not None else 1.0
        ahead = self.running + self.waiting + 1
        return int(min(60, max(1, math.ceil(job * ahead / self.max_concurrency))))

    def check_admission(self) -> None:
        """Raise :class:`QueueFull` when a job arriving now would be refused."""
        if self.full:
            self.rejected += 1
            METRICS.rejected.labels("busy").inc()
            raise QueueFull(self.retry_after_s(), self.running, self.waiting)

    # -- running ------------------------------------------------------------------------
    async def run(self, fn: Callable[[], T]) -> tuple[T, float]:
        """Run ``fn()`` in the pool once a slot is free.

        Returns:
            ``(fn's result, milliseconds spent waiting for the slot)``.

        Raises:
            QueueFull: when no slot is free and the queue is full (nothing is run).
            Exception: whatever ``fn`` raises.
        """
        self.check_admission()
        t_wait = time.perf_counter()
        self.waiting += 1
        METRICS.queue_depth.inc()
        try:
            await self._slots.acquire()
        except BaseException:
            METRICS.queue_depth.dec()
            raise
        finally:
            self.waiting -= 1
        queue_ms = (time.perf_counter() - t_wait) * 1e3
        self.running += 1
        released = False

        def release(_: Any = None) -> None:
            nonlocal released
            if not released:
                released = True
                self.running -= 1
                METRICS.queue_depth.dec()
                self._slots.release()

        t0 = time.perf_counter()
        future = asyncio.get_running_loop().run_in_executor(self._pool, fn)
        try:
            result = await asyncio.shield(future)
        except asyncio.CancelledError:
            # The thread cannot be stopped: keep its slot until it really ends, so the
            # bound on concurrent jobs (and on their memory) holds.
            def release_when_done(f: asyncio.Future[T]) -> None:
                if not f.cancelled():
                    f.exception()  # retrieved, so asyncio does not warn about it
                release()

            future.add_done_callback(release_when_done)
            raise
        except BaseException:
            release()
            raise
        elapsed = time.perf_counter() - t0
        self._job_s = elapsed if self._job_s is None else 0.8 * self._job_s + 0.2 * elapsed
        self.completed += 1
        release()
        return result, queue_ms

    def stats(self) -> dict[str, Any]:
        """Counters for ``GET /model``: limits, running, waiting, completed, rejected."""
        return {
            "max_concurrency": self.max_concurrency,
            "max_queue": self.max_queue,
            "running": self.running,
            "waiting": self.waiting,
            "completed": self.completed,
            "rejected": self.rejected,
            "mean_job_ms": None if self._job_s is None else round(self._job_s * 1e3, 3),
        }

    def close(self) -> None:
        """Wait for running jobs and stop the pool's threads."""
        self._pool.shutdown(wait=True, cancel_futures=True)
