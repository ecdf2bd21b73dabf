"""Cost of ``binpose view``: seconds to write a rerun recording of 50 scans at 516x386.

    .venv/bin/python bench/bench_viz.py [--scans 50] [--size 516x386] [--repeats 3]
        [--max-points 50000] [--data ROOT] [--no-checkpoint]

Data: a root simulated with ``data_tools.simulator.simulate_dataset`` (bin.stl per scene,
a third synthetic, left-handed annotations) unless ``--data`` names one; prediction files
``prediction_scan_NNN.txt`` (the annotation moved by a few degrees and mm) are written
beside the scans. Measured, each the best of ``--repeats`` passes, methods interleaved
within a pass (so a change of machine load affects the baseline and the others alike):

- baseline: ``read_scan`` of every scan (what any viewer must do at least);
- view: :func:`binpose.viz.pipeline.run_view` without predictions (read, check, log);
- view + files: with the prediction files (read them, symmetry-aware errors, log them);
- logging only: the same as view + files on scans already in memory (no reading);
- view + checkpoint: with an untrained ResNet18 checkpoint (128x96 input) run through the
  Predictor on one torch thread, i.e. inference included (skip with ``--no-checkpoint``).

Also: the request-path cost of :meth:`binpose.viz.logger.PredictionLogger.log` (the
service's ``--rerun``), against the time the background thread needs per item.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def simulate(root: Path, n: int, width: int, height: int) -> list[Path]:
    from data_tools.simulator import simulate_dataset

    scenes = max(1, round(n / 10))
    per_scene = -(-n // scenes)
    simulate_dataset(
        root, scenes=scenes, scans_per_scene=per_scene, width=width, height=height, seed=0,
        bad_share=0.0, progress=False,
    )  # fmt: skip
    return scan_paths(root)[:n]


def scan_paths(root: Path) -> list[Path]:
    from binpose.scans.discovery import discover

    return [e.txt_path for e in discover(root).entries]


def write_predictions(paths: list[Path]) -> None:
    from binpose.scans import read_annotation, write_prediction

    rng = np.random.default_rng(0)
    for p in paths:
        T = read_annotation(p).T_cam_bin.copy()
        a = np.radians(rng.uniform(1.0, 8.0))
        c, s = np.cos(a), np.sin(a)
        T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        T[:3, 3] += rng.normal(scale=10.0, size=3)
        write_prediction(p, T)


def tiny_checkpoint(folder: Path) -> Path:
    import torch

    from binpose.checkpoint import save_checkpoint
    from binpose.data import InputSpec
    from binpose.model import build_model
    from binpose.rotations import get_config
    from binpose.symmetry import BIN_SYMMETRY

    torch.manual_seed(0)
    cfg = get_config(18)
    model = build_model(cfg, 4, t_mean=[0.0, 0.0, 1200.0], t_std=[100.0] * 3)
    spec = InputSpec(128, 96, "xyzi", mean=(0, 0, 1200, 0.5), std=(200, 150, 300, 0.25))
    path = folder / "untrained" / "best.pt"
    save_checkpoint(path, model, config=cfg, input_spec=spec, symmetry=BIN_SYMMETRY,
                    metrics={}, meta={})  # fmt: skip
    return path


def best_seconds(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def logger_cost(paths: list[Path], max_points: int) -> tuple[float, float]:
    """(mean µs per ``log()`` call, mean ms per item in the background thread)."""
    from binpose.scans import read_scan
    from binpose.viz.logger import PredictionLogger

    class P:  # the fields of binpose.predictor.Pose the logger reads
        def __init__(self, T):
            self.R_cam_bin, self.t_cam_bin_mm = T[:3, :3], T[:3, 3]
            self.confidence, self.refined, self.valid_pixel_fraction = None, False, 0.5
            self.timing_ms = {"total": 5.0}

    scans = [read_scan(p) for p in paths]
    with tempfile.TemporaryDirectory() as tmp:
        logger = PredictionLogger(Path(tmp) / "served.rrd", max_points=max_points,
                                  queue_size=len(scans) + 1)  # fmt: skip
        t0 = time.perf_counter()
        calls = []
        for s in scans:
            c0 = time.perf_counter()
            logger.log(s, P(s.T_cam_bin))
            calls.append(time.perf_counter() - c0)
        logger.flush()
        total = time.perf_counter() - t0
        logger.close()
    return 1e6 * float(np.mean(calls)), 1e3 * total / len(scans)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scans", type=int, default=50, help="scans (default 50)")
    ap.add_argument("--size", default="516x386", help="scan size WxH (default 516x386)")
    ap.add_argument("--repeats", type=int, default=3, help="passes; best kept (default 3)")
    ap.add_argument("--max-points", type=int, default=50_000, help="point budget (default 50000)")
    ap.add_argument("--data", type=Path, default=None, help="use this root instead of simulating")
    ap.add_argument("--no-checkpoint", action="store_true", help="skip the checkpoint variant")
    args = ap.parse_args()

    import rerun as rr

    from binpose.scans import read_scan
    from binpose.viz.pipeline import ViewOptions, run_view
    from binpose.viz.sources import CheckpointSource, PredictionFileSource

    w, h = (int(s) for s in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if args.data is not None:
            paths = scan_paths(args.data)[: args.scans]
        else:
            paths = simulate(tmp / "sim", args.scans, w, h)
        write_predictions(paths)
        first = read_scan(paths[0])
        valid = np.mean([read_scan(p).valid_fraction for p in paths])
        out = tmp / "bench.rrd"

        def view(sources) -> Callable[[], object]:
            opts = ViewOptions(out=out, max_points=args.max_points, progress=False)
            return lambda: run_view(paths, sources, opts)

        in_memory = [read_scan(p) for p in paths]
        fns: dict[str, Callable[[], object]] = {
            "read_scan only (baseline)": lambda: [read_scan(p) for p in paths],
            "view, no predictions": view([]),
            "view + prediction files": view([PredictionFileSource()]),
            "logging only (scans in memory, + files)": lambda: run_view(
                in_memory,
                [PredictionFileSource()],
                ViewOptions(out=out, max_points=args.max_points, progress=False),
            ),
        }
        if not args.no_checkpoint:
            import torch

            torch.set_num_threads(1)  # stable on a shared machine (2 threads spin badly)
            src = CheckpointSource.from_checkpoint(tiny_checkpoint(tmp), "untrained")
            fns["view + checkpoint (ResNet18, 128x96, 1 thread)"] = view([src])
        for fn in fns.values():  # warm-up: imports, page cache, first forward pass
            fn()
        sizes = {}
        best = best_seconds(fns, args.repeats)
        for name in fns:  # recording sizes, one more run each
            if not name.startswith("read"):
                fns[name]()
                sizes[name] = out.stat().st_size / 1e6
        log_us, log_item_ms = logger_cost(paths[:20], 20_000)

    base = best["read_scan only (baseline)"]
    print(
        f"# viz benchmark: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"rerun-sdk {rr.__version__}, {len(paths)} scans {first.width}x{first.height} "
        f"({100 * valid:.0f} % valid), --max-points {args.max_points}, best of {args.repeats}"
    )
    print(f"| what | seconds ({len(paths)} scans) | ms / scan | vs baseline | .rrd MB |")
    print("|---|---|---|---|---|")
    for name, secs in best.items():
        mb = f"{sizes[name]:.1f}" if name in sizes else ""
        print(
            f"| {name} | {secs:.2f} | {1e3 * secs / len(paths):.1f} | {secs / base:.2f}x | {mb} |"
        )
    print(
        f"\nPredictionLogger (20 scans, 20000 points): log() on the request path "
        f"{log_us:.0f} µs per call; background thread {log_item_ms:.1f} ms per item."
    )


if __name__ == "__main__":
    main()
