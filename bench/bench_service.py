"""The service's own overhead and its throughput: ``POST /predict`` over loopback against
the in-process work it wraps, measured in the same run.

    .venv/bin/python bench/bench_service.py [--checkpoint CKPT] [--requests 40]
        [--big-requests 12] [--sizes 516x386,2064x1544] [--torch-threads 1]
        [--clients 4,8] [--throughput-requests 20] [--no-onnx]

For each scan size, the scans are simulated by ``data_tools.simulator`` and written in the
dataset's real format (positions EXR + intensity PNG). Each timed round does, in turn:

- **baseline (in process)**: decode the same files' bytes (held in memory) with binpose's
  decoders (``decode_positions_exr``, ``decode_intensity_png``, ``scan_from_arrays``) and
  run the Predictor once (preprocess + one network forward + rotation decoding + the
  pose's verification, ``refine="none"``) — what the service has to do anyway;
- **service**: ``POST /predict`` of the same two files to a real ``binpose serve``
  process on 127.0.0.1 (a keep-alive ``httpx`` client), until its JSON answer is parsed;
  the server runs with ``BINPOSE_REFINE=none`` so that it does the baseline's work.

The rounds interleave the two, so slow phases of a shared machine hit both alike. The
ratio p50(service) / p50(baseline) is the service's own overhead (HTTP, multipart
parsing, spooling, queueing, JSON); the goal is <= 1.15. Both sides use the same torch
thread count (``--torch-threads``) and the same checkpoint (default: an untrained
gs6d-ere ResNet18 at the training default input of 256 x 192, XYZ + intensity: the same
compute as a trained one).

ONNX (unless ``--no-onnx``): the checkpoint is exported with ``binpose export --onnx``
and the same two sides run with the ``.onnx`` (onnxruntime, as many intra-op threads as
torch's) beside torch's, every round doing torch's pair then ONNX's on the same scan.
Its row adds ``vs torch``: p50(ONNX baseline) / p50(torch baseline) of the same rounds,
and the in-process network forward alone (``forward``, batch 1, interleaved likewise).

Throughput: ``--clients`` concurrent clients (threads, one keep-alive connection each)
post 516 x 386 scans; answers per second over the wall time, against the sequential
in-process rate. The server runs with ``--max-concurrency 2`` (the default) and a queue
that holds every client; its peak resident memory (VmHWM) is reported too.

Two other questions, each its own run:

    .venv/bin/python bench/bench_service.py --refine-cost [--baseline-rev REV]
        [--requests 40] [--clients 8] [--throughput-requests 6]
    .venv/bin/python bench/bench_service.py --profile [--requests 12]

- ``--refine-cost``: what a refined and verified answer (the service's default) costs
  against the network's answer (``?refine=none``: preprocessing, one forward pass and the
  pose's verification) on the same server, the two interleaved request by request, with
  the shipped model on exact grey-box scans (``--bin grey_box``); whether the same request
  gives the same pose bits; the throughput of concurrent clients; ``binpose evaluate
  --refine icp`` per scan on the same scans. ``--baseline-rev`` serves a commit's code
  (a git worktree, the same model file) in the same rounds: today's figures, this run.
- ``--profile``: where one refined request's time goes, stage by stage, in process.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import httpx

REPO = Path(__file__).resolve().parents[1]


def parse_size(text: str) -> tuple[int, int]:
    w, _, h = text.lower().partition("x")
    return int(w), int(h)


def make_checkpoint(path: Path) -> Path:
    """An untrained gs6d-ere ResNet18 (256 x 192, xyzi) saved with binpose's own saver."""
    import torch

    from binpose.checkpoint import save_checkpoint
    from binpose.data import InputSpec
    from binpose.model import build_model
    from binpose.rotations import get_config
    from binpose.symmetry import BIN_SYMMETRY

    torch.manual_seed(0)
    cfg = get_config("gs6d-ere")
    model = build_model(cfg, in_channels=4, t_mean=[0.0, 0.0, 1500.0], t_std=[200.0, 200.0, 300.0])
    spec = InputSpec(256, 192, "xyzi", mean=(0.0, 0.0, 1500.0, 0.4), std=(300.0, 250.0, 300.0, 0.2))
    return save_checkpoint(
        path, model, config=cfg, input_spec=spec, symmetry=BIN_SYMMETRY, metrics={}, meta={}
    )


def simulate(
    root: Path, width: int, height: int, n: int, bin_class: str | None = None
) -> list[dict[str, bytes]]:
    """``n`` simulated scans at ``width`` x ``height``: each as {positions, intensity} bytes
    (of one scene; with ``bin_class``, a bin of exactly that catalogue class)."""
    from data_tools.simulator import simulate_dataset

    out = root / f"sim_{width}x{height}"
    exact = {} if bin_class is None else {"bin_classes": [bin_class], "size_jitter": 0.0}
    simulate_dataset(
        out, scenes=1, scans_per_scene=n, width=width, height=height, seed=1,
        synthetic_share=0.0, bad_share=0.0, progress=False, **exact,
    )  # fmt: skip
    scans = []
    for exr in sorted(out.glob("*/scan_*_positions.exr")):
        png = exr.with_name(exr.name.replace("_positions.exr", "_intensitymap.png"))
        scans.append({"positions": exr.read_bytes(), "intensity": png.read_bytes()})
    return scans


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def export_onnx_model(checkpoint: Path, out: Path) -> Path:
    """The checkpoint exported by ``binpose export`` (checked against torch)."""
    from binpose.model.onnx_export import export_onnx

    check = export_onnx(checkpoint, out).export["check"]
    diffs = ", ".join(f"{k} {v:.2g}" for k, v in check["max_abs_diff"].items())
    print(f"exported {out.name}: max |onnxruntime - torch| {diffs}")
    return out


def start_server(
    checkpoint: Path,
    threads: int,
    log: Path,
    refine: str = "none",
    repo: Path = REPO,
    bin_name: str | None = None,
) -> tuple[subprocess.Popen, str]:
    """A ``binpose serve`` of ``repo``'s code (another checkout: a baseline) on a free
    port, once ``/readyz`` answers 200; ``refine`` is its default refinement (the
    overhead baseline's work is ``none``; the service's own default is ``icp``) and
    ``bin_name`` its default catalogue bin (``binpose serve --bin``)."""
    import httpx

    port = free_port()
    env = {
        **os.environ,
        "BINPOSE_CHECKPOINT": str(checkpoint),
        "BINPOSE_PORT": str(port),
        "BINPOSE_TORCH_THREADS": str(threads),
        "BINPOSE_MAX_QUEUE": "64",
        "BINPOSE_REFINE": refine,
        "BINPOSE_LOG_LEVEL": "warning",
        "PYTHONPATH": str(repo),
    }
    if bin_name is not None:
        env["BINPOSE_BIN"] = bin_name
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "binpose", "serve"], env=env, stdout=fh, stderr=fh, cwd=repo
        )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {log.read_text()[-2000:]}")
        try:
            if httpx.get(f"{url}/readyz", timeout=5).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise TimeoutError("server not ready")


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def latency(backends: dict, scans, rounds: int) -> dict[str, dict[str, list[float]]]:
    """Interleaved rounds: per backend (``{name: (predictor, url)}``, in order) baseline
    (in process) then service, all on the same scan; plus each predictor's bare network
    forward (batch 1) on that scan's input."""
    import contextlib

    import httpx
    import torch

    from binpose.data import prepare_input
    from binpose.scans import decode_intensity_png, decode_positions_exr, scan_from_arrays

    def baseline(predictor, s: dict[str, bytes]) -> None:
        xyz, _ = decode_positions_exr(s["positions"])
        gray = decode_intensity_png(s["intensity"])
        predictor.predict(scan_from_arrays(xyz, gray))

    def forward_ms(predictor, x) -> float:
        """Wall time (ms) of the predictor's network on x, (1, C, H, W) float32 input."""
        with torch.inference_mode():
            t0 = time.perf_counter()
            predictor.model(x)
            return (time.perf_counter() - t0) * 1e3

    keys = ("baseline", "service", "server_total", "receive", "forward")
    out: dict[str, dict[str, list[float]]] = {n: {k: [] for k in keys} for n in backends}
    with contextlib.ExitStack() as stack:
        clients = {
            name: stack.enter_context(httpx.Client(base_url=url, timeout=120))
            for name, (_, url) in backends.items()
        }

        def service(name: str, s: dict[str, bytes]) -> dict:
            files = {
                "positions": ("scan_positions.exr", s["positions"]),
                "intensity": ("scan_intensitymap.png", s["intensity"]),
            }
            r = clients[name].post("/predict", files=files)
            r.raise_for_status()
            return r.json()

        inputs = []
        for s in scans:  # warm-up of every path; the network inputs of the scans
            for name, (predictor, _) in backends.items():
                baseline(predictor, s)
                service(name, s)
            xyz, _ = decode_positions_exr(s["positions"])
            scan = scan_from_arrays(xyz, decode_intensity_png(s["intensity"]))
            spec = next(iter(backends.values()))[0].input_spec
            inputs.append(torch.as_tensor(prepare_input(scan, spec))[None])
        for i in range(rounds):
            s = scans[i % len(scans)]
            for name, (predictor, _) in backends.items():
                res = out[name]
                t0 = time.perf_counter()
                baseline(predictor, s)
                res["baseline"].append((time.perf_counter() - t0) * 1e3)
                t0 = time.perf_counter()
                answer = service(name, s)
                res["service"].append((time.perf_counter() - t0) * 1e3)
                res["server_total"].append(answer["timing_ms"]["total"])
                res["receive"].append(answer["timing_ms"]["receive"])
                res["forward"].append(forward_ms(predictor, inputs[i % len(inputs)]))
    return out


def throughput(url: str, scans, clients: int, per_client: int) -> tuple[float, int]:
    """(answers per second over the wall time, failures) for ``clients`` at once."""
    import httpx

    barrier = threading.Barrier(clients + 1)

    def run(k: int) -> int:
        bad = 0
        with httpx.Client(base_url=url, timeout=300) as client:
            barrier.wait()
            for j in range(per_client):
                s = scans[(j + k) % len(scans)]
                files = {
                    "positions": ("p.exr", s["positions"]),
                    "intensity": ("i.png", s["intensity"]),
                }
                bad += client.post("/predict", files=files).status_code != 200
        return bad

    with ThreadPoolExecutor(clients) as pool:
        futures = [pool.submit(run, k) for k in range(clients)]
        barrier.wait()
        t0 = time.perf_counter()
        failures = sum(f.result() for f in futures)
        wall = time.perf_counter() - t0
    return clients * per_client / wall, failures


def profile(args: argparse.Namespace, work: Path) -> None:
    """``--profile``: where one refined request's time goes, in process, stage by stage
    (the Predictor's own timers, and wrappers around each ICP start, each verification
    and the fill level); median ms over ``--requests`` rounds of the simulated scans.
    Prints Markdown."""
    import json
    from collections import defaultdict

    import binpose.bins.fill as fill_module
    from binpose.bins.catalogue import resolve_bin
    from binpose.predictor import Predictor
    from binpose.pretrained import resolve_checkpoint
    from binpose.refine import icp, verify
    from binpose.scans import decode_intensity_png, decode_positions_exr, scan_from_arrays

    w, h = parse_size(args.sizes.split(",")[0])
    scans = simulate(work, w, h, n=args.scans, bin_class="grey_box")
    predictor = Predictor.from_checkpoint(
        resolve_checkpoint(args.checkpoint or "pretrained"), refine="icp"
    )
    predictor.set_defaults(bin_model=resolve_bin("grey_box").model())
    calls: dict[str, list[float]] = defaultdict(list)

    def timed(name: str, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                calls[name].append((time.perf_counter() - t0) * 1e3)

        return wrapper

    patches = [
        (icp.IcpProblem, "run", "ICP start"),
        (icp.IcpProblem, "__init__", "ICP set-up (crop, voxel pyramid, model samples)"),
        (verify.PoseVerifier, "_verify_one", "verification cast (one pose, one twin)"),
        (verify.PoseVerifier, "__init__", "verifier set-up (rays, pinhole, weak returns)"),
        (fill_module, "fill_level", "fill level"),
    ]
    originals = [(obj, attr, getattr(obj, attr)) for obj, attr, _ in patches]
    for obj, attr, name in patches:
        setattr(obj, attr, timed(name, getattr(obj, attr)))
    rows: dict[str, list[float]] = defaultdict(list)
    counts: dict[str, list[int]] = defaultdict(list)
    try:
        for s in scans:  # warm-up
            predictor.predict(scan_from_arrays(*decode_positions_exr(s["positions"])[:1],
                                               decode_intensity_png(s["intensity"])))  # fmt: skip
        for i in range(args.requests):
            s = scans[i % len(scans)]
            calls.clear()
            t0 = time.perf_counter()
            xyz, _ = decode_positions_exr(s["positions"])
            scan = scan_from_arrays(xyz, decode_intensity_png(s["intensity"]))
            t1 = time.perf_counter()
            pose = predictor.predict(scan)
            t2 = time.perf_counter()
            json.dumps(pose.to_dict())
            t3 = time.perf_counter()
            tm = pose.timing_ms
            rows["decode (EXR + PNG)"].append((t1 - t0) * 1e3)
            rows["preprocess (normals, resize)"].append(tm["preprocess"])
            rows["network"].append(tm["inference"])
            for name, values in calls.items():
                rows[name].append(sum(values))
                counts[name].append(len(values))
            known = sum(sum(v) for v in calls.values())  # all inside the refine timer
            rows["selection and the rest of refinement"].append(tm["refine"] - known)
            rows["response (Pose.to_dict + JSON)"].append((t3 - t2) * 1e3)
            rows["total"].append((t3 - t0) * 1e3)
    finally:
        for obj, attr, fn in originals:
            setattr(obj, attr, fn)
    print(f"\n## Where one refined request's time goes, {w}x{h}, in process\n")
    print(
        f"{len(scans)} simulated grey-box scans, bin grey_box, {args.requests} rounds, "
        f"torch threads {args.torch_threads}; median ms per request (calls per request).\n"
    )
    print("| stage | ms | calls |")
    print("|---|---:|---:|")
    for name, values in rows.items():
        n = f"{statistics.median(counts[name]):.0f}" if name in counts else ""
        print(f"| {name} | {statistics.median(values):.1f} | {n} |")


def _post(client: httpx.Client, scan: dict[str, bytes], refine: str | None) -> dict:
    """``POST /predict`` of one scan (``?refine=`` when given); the JSON answer."""
    files = {
        "positions": ("scan_positions.exr", scan["positions"]),
        "intensity": ("scan_intensitymap.png", scan["intensity"]),
    }
    r = client.post("/predict", params={"refine": refine} if refine else None, files=files)
    r.raise_for_status()
    return r.json()


def _interleaved_rounds(
    urls: dict[str, str], scans: list[dict[str, bytes]], modes: dict[str, str | None], rounds: int
) -> tuple[dict, dict, dict, dict]:
    """``rounds`` rounds over the scans, each server and each answer mode in turn:
    ``(latency ms per (server, mode), server stages per server, verified flags per
    server, whether every refined answer had its scan's first pose bits)``."""
    import httpx

    lat = {(n, m): [] for n in urls for m in modes}
    stages: dict[str, dict[str, list[float]]] = {n: {} for n in urls}
    verified = {n: [] for n in urls}
    same = {n: True for n in urls}
    with contextlib.ExitStack() as stack:
        clients = {
            n: stack.enter_context(httpx.Client(base_url=u, timeout=300)) for n, u in urls.items()
        }
        first = {}
        for n, c in clients.items():  # warm-up; the first answers, to check determinism
            first[n] = [_post(c, s, None)["T_cam_bin"] for s in scans]
            for s in scans:
                _post(c, s, "none")
        for i in range(rounds):
            s = scans[i % len(scans)]
            for n, c in clients.items():
                for m, refine in modes.items():
                    t0 = time.perf_counter()
                    answer = _post(c, s, refine)
                    lat[(n, m)].append((time.perf_counter() - t0) * 1e3)
                    if refine is None:
                        verified[n].append(bool(answer["verified"]))
                        same[n] &= answer["T_cam_bin"] == first[n][i % len(scans)]
                        tm = answer["timing_ms"]
                        for key in ("decode", "preprocess", "inference", "refine", "verify"):
                            if key in tm:
                                stages[n].setdefault(key, []).append(float(tm[key]))
    return lat, stages, verified, same


def refine_cost(args: argparse.Namespace, work: Path, procs: list[subprocess.Popen]) -> None:
    """``--refine-cost``: what a refined and verified answer costs against the network's
    answer (``?refine=none``: preprocessing, one forward pass and the pose's
    verification) on the same server in the same run, sequential and with concurrent
    clients; with ``--baseline-rev``, also a server of that commit's code (a git
    worktree, the same model file) in the same rounds, so that "today's" figures come
    from this run too. Prints Markdown."""
    from binpose.pretrained import resolve_checkpoint

    ckpt = Path(resolve_checkpoint(args.checkpoint or "pretrained")).resolve()
    w, h = parse_size(args.sizes.split(",")[0])
    scans = simulate(work, w, h, n=args.scans, bin_class="grey_box")
    trees = {"this tree": REPO}
    if args.baseline_rev:
        tree = work / "baseline"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(tree), args.baseline_rev],
            cwd=REPO, check=True, capture_output=True,
        )  # fmt: skip
        trees[f"baseline {args.baseline_rev}"] = tree
    urls = {}
    for k, (name, tree) in enumerate(trees.items()):
        proc, urls[name] = start_server(
            ckpt, args.torch_threads, work / f"server_{k}.log", "icp", tree, "grey_box"
        )
        procs.append(proc)

    modes = {"network (?refine=none)": "none", "refined + verified (default)": None}
    lat, stages, verified, same = _interleaved_rounds(urls, scans, modes, args.requests)
    print(f"\n## A refined and verified answer against the network's, {w}x{h}\n")
    print(
        f"{len(scans)} simulated scans of the grey box (exact size; the servers run with "
        "`--bin grey_box`), "
        f"{args.requests} interleaved rounds; model {ckpt.name}; client wall time per "
        "request (ms).\n"
    )
    print("| server | answer | p50 | p95 | ratio p50 | ratio p95 | verified | same pose bits |")
    print("|---|---|---:|---:|---:|---:|---:|---|")
    for n in urls:
        net = lat[(n, "network (?refine=none)")]
        for m in modes:
            v = lat[(n, m)]
            refined = modes[m] is None
            print(
                f"| {n} | {m} | {pct(v, 50):.0f} | {pct(v, 95):.0f} | "
                f"{pct(v, 50) / pct(net, 50):.2f} | {pct(v, 95) / pct(net, 95):.2f} | "
                + (
                    f"{np.mean(verified[n]):.0%} | {'yes' if same[n] else 'NO'} |"
                    if refined
                    else "| |"
                )
            )
    print("\nServer stages of the refined answer, median ms (`timing_ms`):\n")
    keys = sorted({k for st in stages.values() for k in st})
    print("| server | " + " | ".join(keys) + " |")
    print("|---|" + "---:|" * len(keys))
    for n, st in stages.items():
        cells = [f"{statistics.median(st[k]):.0f}" if k in st else "" for k in keys]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print(
        f"\n## Throughput, refined and verified, {args.throughput_requests} requests per client\n"
    )
    print("| server | clients | answers/s | x first server |")
    print("|---|---:|---:|---:|")
    rates = {}
    for n, u in urls.items():
        for clients_n in (int(c) for c in args.clients.split(",")):
            rate, failures = throughput(u, scans, clients_n, args.throughput_requests)
            rates[(n, clients_n)] = rate
            ref = rates[(next(iter(urls)), clients_n)]
            print(
                f"| {n} | {clients_n} | {rate:.2f} | {rate / ref:.2f} |"
                + (f" ({failures} failed)" if failures else "")
            )
    simulate(work / "evaluate", w, h, n=3 * args.scans, bin_class="grey_box")
    evaluate_per_scan(work / "evaluate" / f"sim_{w}x{h}", work / "evaluate" / "out", lat)
    if args.baseline_rev:
        subprocess.run(
            ["git", "worktree", "remove", "--force", str(work / "baseline")],
            cwd=REPO, check=False, capture_output=True,
        )  # fmt: skip


def evaluate_per_scan(root: Path, out: Path, lat: dict) -> None:
    """``binpose evaluate --refine icp --bin grey_box`` of this tree on ``root`` (three
    times as many scans of the same kind as the service got; a subprocess, torch's
    default threads): its per-scan work (``per_scan.csv``'s ``time_total_ms``: the
    Predictor's preprocessing, network and refinement; the first scan pays the
    refinement's one-time set-up) against the service's refined answer, client wall
    time."""
    import csv

    cmd = [
        sys.executable, "-m", "binpose", "evaluate", "pretrained", "--data", str(root),
        "--refine", "icp", "--bin", "grey_box", "--out", str(out), "--no-progress",
    ]  # fmt: skip
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    with open(out / "per_scan.csv", newline="") as fh:
        per_scan = [float(row["time_total_ms"]) for row in csv.DictReader(fh)]
    served = next(v for (n, m), v in lat.items() if n == "this tree" and "default" in m)
    print("\n## `binpose evaluate --refine icp` per scan against the service per request\n")
    print("| ms | p50 | mean | every scan |")
    print("|---|---:|---:|---|")
    later = per_scan[1:] or per_scan
    print(
        "| evaluate: the Predictor's work per scan after the first (per_scan.csv "
        f"time_total_ms) | {pct(later, 50):.0f} | {np.mean(later):.0f} | "
        + ", ".join(f"{v:.0f}" for v in per_scan)
        + " |"
    )
    print(
        f"| service: a refined answer, client wall time | {pct(served, 50):.0f} | "
        f"{np.mean(served):.0f} | |"
    )
    print(
        "\nThe first scan of a `binpose evaluate` run also pays the refinement's one-time "
        "set-up (the service pays it in its warm-up, before `/readyz` says ready)."
    )
    print(
        f"\n(`binpose evaluate` took {wall:.1f} s in all for the "
        f"{len(list(root.glob('*/scan_*.txt')))} scans, with loading the model and writing "
        "its reports.)"
    )


def vm_hwm_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def _parser() -> argparse.ArgumentParser:
    """The command line of :func:`main`."""
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--checkpoint", type=Path, help="checkpoint (default: untrained 256x192 gs6d-ere)"
    )
    ap.add_argument(
        "--sizes", default="516x386,2064x1544", help="scan sizes (default: %(default)s)"
    )
    ap.add_argument("--scans", type=int, default=3, help="distinct scans per size (default: 3)")
    ap.add_argument("--requests", type=int, default=40, help="rounds at small sizes (default: 40)")
    ap.add_argument("--big-requests", type=int, default=12, help="rounds at >= 1 Mpx (default: 12)")
    ap.add_argument("--torch-threads", type=int, default=1, help="both sides (default: 1)")
    ap.add_argument("--clients", default="4,8", help="concurrent clients (default: %(default)s)")
    ap.add_argument("--throughput-requests", type=int, default=20, help="per client (default: 20)")
    ap.add_argument("--no-onnx", action="store_true", help="torch only (no exported .onnx row)")
    ap.add_argument(
        "--refine-cost",
        action="store_true",
        help="instead: a refined and verified answer against ?refine=none on the same "
        "server (model: --checkpoint, default the shipped one; size: the first of --sizes)",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="instead: one refined request's time, stage by stage, in process",
    )
    ap.add_argument(
        "--baseline-rev",
        default=None,
        help="with --refine-cost: also serve this commit's code (a git worktree) in the "
        "same rounds",
    )
    return ap


def main() -> int:
    args = _parser().parse_args()
    if args.profile or args.refine_cost:
        return other_question(args)

    import torch

    from binpose.predictor import Predictor

    torch.set_num_threads(args.torch_threads)
    work = Path(tempfile.mkdtemp(prefix="bench_service_"))
    procs: list[subprocess.Popen] = []
    try:
        ckpt = args.checkpoint or make_checkpoint(work / "model.pt")
        sizes = [parse_size(s) for s in args.sizes.split(",")]
        t0 = time.perf_counter()
        data = {wh: simulate(work, *wh, n=args.scans) for wh in sizes}
        print(f"simulated {args.scans} scans per size in {time.perf_counter() - t0:.1f} s")
        models = {"torch": ckpt}
        if not args.no_onnx:
            models["onnx"] = export_onnx_model(ckpt, work / "model.onnx")
        backends = {}
        for name, model in models.items():
            proc, url = start_server(model, args.torch_threads, work / f"server_{name}.log")
            procs.append(proc)
            backends[name] = (Predictor.from_checkpoint(model), url)
        predictor = backends["torch"][0]
        spec = predictor.input_spec
        print(
            f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, load average "
            f"{os.getloadavg()[0]:.1f}; torch {torch.__version__}, {args.torch_threads} thread(s) "
            f"each side; model {predictor.config.name} at {spec.width}x{spec.height} "
            f"{spec.channels}"
        )
        print("\n## Latency of one request (ms), sequential\n")
        print(
            "| scan | model | upload (EXR + PNG) | baseline p50 | p95 | service p50 | p95 "
            "| ratio p50 | ratio p95 | server: receive p50 | server: work p50 | forward p50 "
            "| vs torch: baseline p50 | forward p50 |"
        )
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for (w, h), scans in data.items():
            rounds = args.requests if w * h < 1_000_000 else args.big_requests
            res = latency(backends, scans, rounds)
            mib = np.mean([len(s["positions"]) + len(s["intensity"]) for s in scans]) / 2**20
            ref = res["torch"]
            for name, r in res.items():
                b50, b95 = pct(r["baseline"], 50), pct(r["baseline"], 95)
                s50, s95 = pct(r["service"], 50), pct(r["service"], 95)
                f50 = pct(r["forward"], 50)
                print(
                    f"| {w}x{h} ({rounds} rounds) | {name} | {mib:.1f} MiB | {b50:.1f} | "
                    f"{b95:.1f} | {s50:.1f} | {s95:.1f} | {s50 / b50:.3f} | {s95 / b95:.3f} | "
                    f"{statistics.median(r['receive']):.1f} | "
                    f"{statistics.median(r['server_total']):.1f} | {f50:.1f} | "
                    f"{b50 / pct(ref['baseline'], 50):.3f} | {f50 / pct(ref['forward'], 50):.3f} |"
                )
        w, h = sizes[0]
        scans = data[sizes[0]]
        base = latency(backends, scans, 10)
        rates = {name: 1e3 / statistics.mean(r["baseline"]) for name, r in base.items()}
        seq_rate = rates["torch"]
        print(
            f"\n## Throughput at {w}x{h} (answers/s), {args.throughput_requests} requests per "
            "client\n"
        )
        print("| model | clients | answers/s | x torch in-process sequential | failures |")
        print("|---|---:|---:|---:|---:|")
        for name, (_, url) in backends.items():
            print(
                f"| {name} | in-process, 1 | {rates[name]:.1f} | {rates[name] / seq_rate:.2f} | 0 |"
            )
            for n in (int(c) for c in args.clients.split(",")):
                rate, failures = throughput(url, scans, n, args.throughput_requests)
                print(f"| {name} | {n} | {rate:.1f} | {rate / seq_rate:.2f} | {failures} |")
        for name, proc in zip(backends, procs, strict=True):
            hwm = vm_hwm_mib(proc.pid)
            if hwm is not None:
                print(f"\n{name} server peak resident memory (VmHWM): {hwm:.0f} MiB")
    finally:
        stop_servers(procs, work)
    return 0


def other_question(args: argparse.Namespace) -> int:
    """``--profile`` or ``--refine-cost`` (each in its own temporary folder)."""
    import torch

    torch.set_num_threads(args.torch_threads)
    work = Path(tempfile.mkdtemp(prefix="bench_service_"))
    procs: list[subprocess.Popen] = []
    try:
        if args.profile:
            profile(args, work)
        else:
            refine_cost(args, work, procs)
    finally:
        stop_servers(procs, work)
    return 0


def stop_servers(procs: list[subprocess.Popen], work: Path) -> None:
    """SIGTERM every server still running, wait for each, and remove the work folder."""
    for proc in procs:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
            proc.wait(timeout=60)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
