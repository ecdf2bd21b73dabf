"""The pieces on their own: the bounded runner, the body-size middleware, the sniffing."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from service.decode import sniff
from service.inference import InferenceRunner, QueueFull
from service.limits import BodySizeLimitMiddleware, BodyTooLarge, body_limit_detail, format_bytes


def _wait(cond, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError
        time.sleep(0.002)


def test_runner_bounds_concurrency_and_queue():
    """2 slots + 1 waiting: the 4th job is refused, none runs beyond 2 at once, all finish."""

    async def main():
        runner = InferenceRunner(max_concurrency=2, max_queue=1)
        gate = threading.Event()
        lock = threading.Lock()
        active, peak = [0], [0]

        def job(i):
            def fn():
                with lock:
                    active[0] += 1
                    peak[0] = max(peak[0], active[0])
                gate.wait(10)
                with lock:
                    active[0] -= 1
                return i

            return fn

        tasks = [asyncio.create_task(runner.run(job(i))) for i in range(3)]
        while runner.running + runner.waiting < 3:
            await asyncio.sleep(0.001)
        assert (runner.running, runner.waiting) == (2, 1)
        assert runner.full
        with pytest.raises(QueueFull) as info:
            await runner.run(job(99))
        assert 1 <= info.value.retry_after_s <= 60
        assert "2 inferences running and 1 waiting" in str(info.value)
        gate.set()
        results = await asyncio.gather(*tasks)
        assert [r for r, _ in results] == [0, 1, 2]
        assert results[2][1] > 0  # the third waited for a slot
        assert peak[0] == 2
        assert runner.stats()["completed"] == 3 and runner.stats()["rejected"] == 1
        assert (runner.running, runner.waiting) == (0, 0)
        runner.close()

    asyncio.run(main())


def test_runner_keeps_the_slot_of_a_cancelled_job_until_its_thread_ends():
    async def main():
        runner = InferenceRunner(max_concurrency=1, max_queue=0)
        gate = threading.Event()
        task = asyncio.create_task(runner.run(lambda: gate.wait(10)))
        while runner.running < 1:
            await asyncio.sleep(0.001)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert runner.running == 1  # the thread still runs: the bound holds
        with pytest.raises(QueueFull):
            await runner.run(lambda: None)
        gate.set()
        while runner.running:
            await asyncio.sleep(0.001)
        result, _ = await runner.run(lambda: 42)
        assert result == 42
        runner.close()

    asyncio.run(main())


def test_runner_passes_exceptions_and_frees_the_slot():
    async def main():
        runner = InferenceRunner(max_concurrency=1, max_queue=0)

        def boom():
            raise ValueError("bad scan")

        with pytest.raises(ValueError, match="bad scan"):
            await runner.run(boom)
        assert runner.running == 0
        assert (await runner.run(lambda: "ok"))[0] == "ok"
        runner.close()

    asyncio.run(main())


def test_runner_rejects_bad_limits():
    with pytest.raises(ValueError, match="max_concurrency"):
        InferenceRunner(0, 1)


def _asgi_call(app, headers, chunks):
    """Drive an ASGI app with a request body in ``chunks``; returns the sent messages."""
    sent = []
    messages = [
        {"type": "http.request", "body": c, "more_body": i < len(chunks) - 1}
        for i, c in enumerate(chunks)
    ]

    async def receive():
        return messages.pop(0) if messages else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/", "headers": headers}
    asyncio.run(app(scope, receive, send))
    return sent


def test_body_limit_middleware():
    read = []

    async def app(scope, receive, send):
        while True:
            m = await receive()
            read.append(len(m.get("body", b"")))
            if not m.get("more_body"):
                break
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    mw = BodySizeLimitMiddleware(app, max_bytes=100)
    # within the limit: passes through
    sent = _asgi_call(mw, [(b"content-length", b"100")], [b"x" * 60, b"x" * 40])
    assert sent[0]["status"] == 200 and read == [60, 40]
    # declared too large: answered before the app runs
    read.clear()
    sent = _asgi_call(mw, [(b"content-length", b"101")], [b"x" * 101])
    assert sent[0]["status"] == 413 and read == []
    assert dict(sent[0]["headers"])[b"connection"] == b"close"
    assert b"upload limit of 100 bytes" in sent[1]["body"]
    # no Content-Length: counted while reading; the crossing read raises, the rest unread
    read.clear()
    with pytest.raises(BodyTooLarge):
        _asgi_call(mw, [], [b"x" * 60, b"x" * 60, b"x" * 60])
    assert read == [60]
    with pytest.raises(ValueError):
        BodySizeLimitMiddleware(app, 0)


def test_format_bytes_and_detail():
    assert format_bytes(256 * 1024 * 1024) == "256 MiB"
    assert format_bytes(1536) == "1.5 KiB"
    assert format_bytes(10) == "10 bytes"
    assert "BINPOSE_MAX_UPLOAD_BYTES" in body_limit_detail(1024)


@pytest.mark.parametrize(
    ("head", "kind"),
    [
        (b"\x76\x2f\x31\x01rest", "exr"),
        (b"\x89PNG\r\n\x1a\nrest", "png"),
        (b"\x93NUMPY\x01\x00", "npy"),
        (b"PK\x03\x04", "npz"),
        (b"\xff\xd8\xff\xe0", "jpeg"),
        (b"hello", None),
    ],
)
def test_sniff(head: bytes, kind):
    assert sniff(head)[0] == kind
