"""Soak run of ``binpose serve``: clients for minutes, a reload and a restart in the middle.

    .venv/bin/python bench/bench_soak.py                       # 8 clients, 10 minutes

A real server (``python -m binpose serve``, the shipped model, ``--refine icp``, 2
inference slots, a queue of 16) on a free port of 127.0.0.1; ``--clients`` threads post
258 x 193 scans (held-out scans simulated once under ``--data``) back to back, each
request with its own ``X-Request-ID``. A third of the way in, ``POST /model/reload``; at
half-time the server gets SIGTERM, and once it has exited a new one starts on the same
port (connections refused while it is down are counted apart: they are not answers).

Measured (issue 27's targets): answers other than 200 / 503 (target 0); the growth of the
server's resident memory after a warm-up (``--warmup`` seconds of each process's life:
its largest RSS minus its RSS at the end of the warm-up; target <= 50 MB); every request
id that got an answer found exactly once in the servers' JSON access logs. Writes
``--out`` (Markdown) and a JSON beside it.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def scans(data: Path, n: int) -> list[dict[str, bytes]]:
    """``n`` uploads (positions EXR + intensity PNG) of held-out scans, simulated once."""
    from data_tools.simulator import ScannerModel, simulate_dataset
    from data_tools.simulator.presets import PRESETS

    root = data / "soak"
    if not (root / ".simulated").is_file():
        settings = dict(PRESETS["held-out"])
        noise = settings.pop("noise_scale", 1.0)
        simulate_dataset(root, scenes=4, scans_per_scene=4, width=258, height=193, seed=9700,
                         scanner=ScannerModel().with_noise_scale(noise), overwrite=True,
                         progress=False, **settings)  # fmt: skip
        (root / ".simulated").touch()
    out = []
    for txt in [p for p in sorted(root.glob("*/scan_*.txt")) if "_bad" not in p.name][:n]:
        stem = txt.name.removesuffix(".txt")
        out.append(
            {
                "positions": (txt.parent / f"{stem}_positions.exr").read_bytes(),
                "intensity": (txt.parent / f"{stem}_intensitymap.png").read_bytes(),
            }
        )
    return out


class Server:
    def __init__(self, port: int, log: Path) -> None:
        env = {**os.environ, "BINPOSE_PORT": str(port), "BINPOSE_HOST": "127.0.0.1",
               "BINPOSE_REFINE": "icp", "BINPOSE_MAX_CONCURRENCY": "2",
               "BINPOSE_MAX_QUEUE": "16", "BINPOSE_LOG_LEVEL": "info"}  # fmt: skip
        self.log = log
        with open(log, "wb") as f:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "binpose", "serve"], env=env, cwd=REPO, stdout=f,
                stderr=subprocess.STDOUT,
            )  # fmt: skip
        self.started = time.monotonic()
        self.rss: list[tuple[float, float]] = []

    def wait_ready(self, url: str, timeout: float = 180.0) -> None:
        import httpx

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {self.log.read_text()[-2000:]}")
            try:
                if httpx.get(f"{url}/readyz", timeout=5).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise TimeoutError("server not ready")

    def sample(self) -> None:
        value = rss_mb(self.proc.pid)
        if value is not None:
            self.rss.append((time.monotonic() - self.started, value))

    def growth_mb(self, warmup_s: float) -> float | None:
        after = [v for t, v in self.rss if t >= warmup_s]
        return (max(after) - after[0]) if len(after) >= 2 else None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=90)
        return int(self.proc.returncode)


def _parser() -> argparse.ArgumentParser:
    """The command line of :func:`main`."""
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=60.0, help="seconds of each server's life")
    ap.add_argument("--data", type=Path, default=Path("data/bench"))
    ap.add_argument("--out", type=Path, default=Path("docs/bench/soak.md"))
    ap.add_argument("--logs", type=Path, default=Path("logs/soak"), help="the servers' logs")
    return ap


def main(argv: list[str] | None = None) -> int:
    import httpx

    args = _parser().parse_args(argv)

    uploads = scans(args.data, 16)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    args.logs.mkdir(parents=True, exist_ok=True)
    logs = [args.logs / "server1.log", args.logs / "server2.log"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    servers = [Server(port, logs[0])]
    servers[0].wait_ready(url)
    total_s = args.minutes * 60.0
    t_start = time.monotonic()
    stop = threading.Event()
    lock = threading.Lock()
    statuses: collections.Counter[int] = collections.Counter()
    refused = 0
    answered_ids: list[str] = []
    events: list[str] = []

    def client(k: int) -> None:
        nonlocal refused
        i = 0
        with httpx.Client(timeout=120) as c:
            while not stop.is_set():
                rid = f"soak-{k}-{i}"
                i += 1
                files = {f: (f"{f}.bin", b) for f, b in uploads[(k + i) % len(uploads)].items()}
                try:
                    r = c.post(f"{url}/predict", files=files, headers={"X-Request-ID": rid})
                except httpx.TransportError:
                    with lock:
                        refused += 1
                    time.sleep(0.2)
                    continue
                with lock:
                    statuses[r.status_code] += 1
                    answered_ids.append(rid)
                if r.status_code == 503:
                    time.sleep(float(r.headers.get("Retry-After", "1")))

    threads = [threading.Thread(target=client, args=(k,), daemon=True) for k in range(args.clients)]
    for t in threads:
        t.start()
    reloaded = restarted = False
    while (now := time.monotonic() - t_start) < total_s:
        servers[-1].sample()
        if not reloaded and now >= total_s / 3:
            r = httpx.post(f"{url}/model/reload", timeout=300)
            events.append(f"{now:.0f} s: POST /model/reload -> {r.status_code}")
            reloaded = True
        if not restarted and now >= total_s / 2:
            code = servers[-1].stop()
            events.append(f"{now:.0f} s: SIGTERM -> exit {code}")
            servers.append(Server(port, logs[1]))
            servers[-1].wait_ready(url)
            events.append(f"{time.monotonic() - t_start:.0f} s: restarted, ready")
            restarted = True
        time.sleep(2.0)
    stop.set()
    for t in threads:
        t.join(timeout=180)
    codes = [s.stop() for s in servers]

    seen: collections.Counter[str] = collections.Counter()
    for log in logs[: len(servers)]:
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("{"):
                rec = json.loads(line)
                if rec.get("logger") == "service.access" and rec.get("route") == "/predict":
                    seen[rec["request_id"]] += 1
    once = sum(seen[r] == 1 for r in answered_ids)
    other = {k: v for k, v in statuses.items() if k not in (200, 503)}
    growth = [s.growth_mb(args.warmup) for s in servers]
    result = {
        "clients": args.clients,
        "minutes": args.minutes,
        "answers": dict(statuses),
        "other_than_200_503": sum(other.values()),
        "refused_connections": refused,
        "rss_growth_mb": growth,
        "rss_mb": [[round(v, 1) for _, v in s.rss] for s in servers],
        "ids_answered": len(answered_ids),
        "ids_logged_once": once,
        "events": events,
        "exit_codes": codes,
        "throughput_rps": statuses[200] / total_s,
    }
    print(json.dumps({k: v for k, v in result.items() if k != "rss_mb"}, indent=1))
    write(args, result)
    return 0


def write(args: argparse.Namespace, r: dict) -> None:
    growth = ", ".join("n/a" if g is None else f"{g:.1f} MB" for g in r["rss_growth_mb"])
    lines = [
        "# Soak run of `binpose serve` (`bench/bench_soak.py`)",
        "",
        "Command (from the repository root):",
        "",
        f"    .venv/bin/python bench/bench_soak.py --clients {args.clients} --minutes "
        f"{args.minutes:g}",
        "",
        "The shipped model, `--refine icp`, 2 inference slots, queue 16, 258x193 held-out "
        "scans; the module docstring says what is done.",
        "",
        "| measure | value | target |",
        "|---|---:|---:|",
        f"| answers | {sum(r['answers'].values())} ({r['answers']}) | |",
        f"| answers other than 200 / 503 | {r['other_than_200_503']} | 0 |",
        f"| connections refused while restarting | {r['refused_connections']} | |",
        f"| RSS growth after warm-up, per server process | {growth} | <= 50 MB |",
        f"| request ids answered / found once in the logs | {r['ids_answered']} / "
        f"{r['ids_logged_once']} | all |",
        f"| throughput (200s per second) | {r['throughput_rps']:.2f} | |",
        f"| exit codes | {r['exit_codes']} | |",
        "",
        "Events: " + "; ".join(r["events"]) + ".",
        "",
    ]
    args.out.write_text("\n".join(lines))
    args.out.with_suffix(".json").write_text(json.dumps(r, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
