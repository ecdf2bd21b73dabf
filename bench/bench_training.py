"""binpose training throughput: the full pipeline against the bare model, bf16 against fp32.

    .venv/bin/python bench/bench_training.py [--sizes 128x96,256x192] [--batch-size 16]
        [--steps 12] [--repeats 3] [--workers 0,1] [--accuracy] [--accuracy-epochs 8]

1. **Pipeline / bare ratio** (goal >= 0.9: data loading is never the bottleneck). The
   pipeline is exactly what ``binpose train`` runs per step: ``BinScanDataset`` over the
   in-memory cache of resized scans (augmentation on: rigid motion, depth noise, dropout,
   intensity gain; then normalisation), the DataLoader (``--workers``), and
   ``binpose.training.loop.train_epoch`` (forward, rotation + translation loss, backward,
   Adam step, training-error bookkeeping). The bare baseline is forward + the same loss +
   backward + Adam step on one batch tensor already in memory, same shape, same model.
   Images/s after ``--warmup`` steps; the two are measured alternately, ``--repeats``
   times, best of each (robust to other load on a shared machine).
2. **bf16 against fp32** (the bare loop): autocast bf16, with and without channels-last.
3. ``--accuracy``: the same small training run (``binpose train`` code path, head 18,
   simulated data) in fp32 and in bf16; validation errors of the best epoch.

Data: scans of the project's scanner simulator (``data_tools.simulator``), 516 x 386,
cached at each size as in training. XYZ + intensity input (4 channels), layer3 trunk.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from binpose.training.loop import FitSettings, train_epoch


def parse_sizes(text: str) -> list[tuple[int, int]]:
    out = []
    for part in text.split(","):
        w, h = part.lower().split("x")
        out.append((int(w), int(h)))
    return out


def simulate(root: Path, scenes: int, scans: int, width: int, height: int, seed: int) -> Path:
    from data_tools.simulator.dataset import simulate_dataset

    simulate_dataset(
        root,
        scenes=scenes,
        scans_per_scene=scans,
        width=width,
        height=height,
        seed=seed,
        progress=False,
    )
    return root


class _Timed:
    """Iterate a loader; note the time when batch ``warmup`` is requested."""

    def __init__(self, loader, warmup: int) -> None:
        self.loader, self.warmup, self.t0 = loader, warmup, None
        self.cpu0 = None

    def __len__(self) -> int:  # train_epoch sizes its learning-rate schedule by it
        return len(self.loader)

    def __iter__(self):
        for i, b in enumerate(self.loader):
            if i == self.warmup:
                self.t0, self.cpu0 = time.perf_counter(), time.process_time()
            yield b


def _model(cfg, data):
    from binpose.model import build_model

    torch.manual_seed(0)
    return build_model(cfg, data.spec.num_channels, t_mean=data.t_mean, t_std=data.t_std)


def bare_rate(model, cfg, batch, settings, warmup, steps) -> tuple[float, float]:
    """Images/s (wall, CPU) of forward + loss + backward + Adam step on in-memory tensors."""
    from binpose.training.loop import autocast_context

    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()
    x, R, t = batch["input"], batch["R"], batch["t"]
    if settings.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    t0 = cpu0 = 0.0
    for i in range(warmup + steps):
        if i == warmup:
            t0, cpu0 = time.perf_counter(), time.process_time()
        with autocast_context(settings.device, settings.precision):
            out = model(x)
        loss = cfg.loss(out["rotation"].float(), R)
        loss = loss + torch.nn.functional.l1_loss(
            model.translation_mm_to_normalized(out["translation"]),
            model.translation_mm_to_normalized(t),
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    n = steps * x.shape[0]
    return n / (time.perf_counter() - t0), n / (time.process_time() - cpu0)


def pipeline_rate(model, cfg, ds, settings, warmup, steps) -> tuple[float, float]:
    """Images/s (wall, main-process CPU) of the real training step over the real loader."""
    from torch.utils.data import DataLoader, RandomSampler, Subset

    from binpose.symmetry import BIN_SYMMETRY

    need = (warmup + steps) * settings.batch_size
    idx = [i % len(ds) for i in range(need)]
    loader = DataLoader(
        Subset(ds, idx),
        batch_size=settings.batch_size,
        sampler=RandomSampler(range(need), generator=torch.Generator().manual_seed(0)),
        num_workers=settings.workers,
    )
    timed = _Timed(loader, warmup)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    train_epoch(model, timed, opt, cfg, BIN_SYMMETRY, settings)
    n = steps * settings.batch_size
    return n / (time.perf_counter() - timed.t0), n / (time.process_time() - timed.cpu0)


def throughput(args, root: Path) -> list[dict]:
    from binpose.data import AugmentConfig
    from binpose.rotations import get_config
    from binpose.training.data_setup import prepare_training_data

    cfg = get_config(18)
    rows = []
    for w, h in parse_sizes(args.sizes):
        data = prepare_training_data([root], width=w, height=h, channels="xyzi", progress=False)
        train_ds, _ = data.datasets(AugmentConfig(), seed=0)
        batch = next(iter(torch.utils.data.DataLoader(train_ds, batch_size=args.batch_size)))
        model = _model(cfg, data)
        # bare: fp32, bf16, each +- channels_last
        bare = {}
        for prec in ("fp32", "bf16"):
            for cl in (False, True):
                s = FitSettings(
                    epochs=1,
                    batch_size=args.batch_size,
                    precision=prec,
                    channels_last=cl,
                    progress=False,
                )
                m = model.to(memory_format=torch.channels_last if cl else torch.contiguous_format)
                runs = [
                    bare_rate(m, cfg, batch, s, args.warmup, args.steps)
                    for _ in range(args.repeats)
                ]
                bare[(prec, cl)] = max(r[0] for r in runs)
                bare[(prec, cl, "cpu")] = max(r[1] for r in runs)
        model = model.to(memory_format=torch.contiguous_format)
        for workers in [int(k) for k in args.workers.split(",")]:
            s = FitSettings(epochs=1, batch_size=args.batch_size, workers=workers, progress=False)
            b_wall, p_wall, b_cpu, p_cpu = [], [], [], []
            for _ in range(args.repeats):  # alternate: both see the same machine load
                bw, bc = bare_rate(model, cfg, batch, s, args.warmup, args.steps)
                pw, pc = pipeline_rate(model, cfg, train_ds, s, args.warmup, args.steps)
                b_wall.append(bw)
                p_wall.append(pw)
                b_cpu.append(bc)
                p_cpu.append(pc)
            row = {
                "size": f"{w}x{h}",
                "batch": args.batch_size,
                "workers": workers,
                "bare_img_s": max(b_wall),
                "pipeline_img_s": max(p_wall),
                "ratio_wall": max(p_wall) / max(b_wall),
                "ratio_wall_median": statistics.median(
                    p / b for p, b in zip(p_wall, b_wall, strict=True)
                ),
                "ratio_cpu": max(p_cpu) / max(b_cpu) if workers == 0 else None,
                "bare_fp32": bare[("fp32", False)],
                "bare_fp32_cl": bare[("fp32", True)],
                "bare_bf16": bare[("bf16", False)],
                "bare_bf16_cl": bare[("bf16", True)],
                "cpu_bare_fp32": bare[("fp32", False, "cpu")],
                "cpu_bare_fp32_cl": bare[("fp32", True, "cpu")],
                "cpu_bare_bf16": bare[("bf16", False, "cpu")],
                "cpu_bare_bf16_cl": bare[("bf16", True, "cpu")],
                "bare_img_cpu_s": max(b_cpu),
                "pipeline_img_cpu_s": max(p_cpu),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def accuracy(args, root: Path, out: Path) -> list[dict]:
    """fp32 vs bf16 (+ channels-last): the ``binpose train`` code path, same data and seeds."""
    from binpose.training.runs import TrainOptions, train_runs

    rows = []
    for prec in ("fp32", "bf16"):
        t0 = time.perf_counter()
        res = train_runs(
            TrainOptions(
                train_roots=[str(root)],
                out=str(out / prec),
                heads=["18"],
                epochs=args.accuracy_epochs,
                width=128,
                height=96,
                batch_size=16,
                precision=prec,
                device="cpu",
                progress=False,
                seed=0,
                seeds=args.accuracy_seeds,
            ),
            log=lambda _m: None,
        )
        for r in res:
            rows.append(
                {
                    "precision": prec,
                    "seed": r["seed"],
                    "best_epoch": r["best_epoch"],
                    **{k: r["best_val"][k] for k in ("mean", "median", "maa10", "t_mean_mm")},
                    "seconds": r["seconds"],
                }
            )
            print(json.dumps(rows[-1]), flush=True)
        print(f"# {prec}: {time.perf_counter() - t0:.0f} s", flush=True)
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="128x96,256x192")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--steps", type=int, default=12)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--workers", default="0,1", help="comma-separated DataLoader worker counts")
    p.add_argument("--scans", type=int, default=16, help="simulated scans (4 per scene)")
    p.add_argument("--accuracy", action="store_true", help="also the fp32/bf16 accuracy run")
    p.add_argument("--accuracy-epochs", type=int, default=15)
    p.add_argument("--accuracy-scenes", type=int, default=6)
    p.add_argument("--accuracy-seeds", type=int, default=2)
    p.add_argument("--no-throughput", action="store_true")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"load average {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.no_throughput:
            root = simulate(tmp / "sim", max(1, args.scans // 4), 4, 516, 386, seed=11)
            rows = throughput(args, root)
            print(
                "\n| size | batch | workers | bare img/s | pipeline img/s | ratio (wall, best) "
                "| ratio (median) | ratio (CPU time) |"
            )
            print("|---|---|---|---|---|---|---|---|")
            for r in rows:
                cpu = "-" if r["ratio_cpu"] is None else f"{r['ratio_cpu']:.2f}"
                print(
                    f"| {r['size']} | {r['batch']} | {r['workers']} | {r['bare_img_s']:.1f} | "
                    f"{r['pipeline_img_s']:.1f} | {r['ratio_wall']:.2f} | "
                    f"{r['ratio_wall_median']:.2f} | {cpu} |"
                )
            print(
                "\n| size | timing | fp32 img/s | fp32 channels-last | bf16 | bf16 channels-last |"
            )
            print("|---|---|---|---|---|---|")
            seen = set()
            for r in rows:
                if r["size"] in seen:
                    continue
                seen.add(r["size"])
                for label, pre in (("wall", ""), ("CPU", "cpu_")):
                    f = r[f"{pre}bare_fp32"]
                    cells = [f"{f:.1f}"]
                    for key in ("bare_fp32_cl", "bare_bf16", "bare_bf16_cl"):
                        v = r[f"{pre}{key}"]
                        cells.append(f"{v:.1f} ({v / f:.2f}x)")
                    print(f"| {r['size']} | {label} | " + " | ".join(cells) + " |")
        if args.accuracy:
            root = simulate(tmp / "acc", args.accuracy_scenes, 12, 258, 193, seed=5)
            rows = accuracy(args, root, tmp / "runs")
            print(
                "\n| precision | seed | best epoch | val mean ° | median ° | mAA@10 "
                "| t mean mm | s |"
            )
            print("|---|---|---|---|---|---|---|---|")
            for r in rows:
                print(
                    f"| {r['precision']} | {r['seed']} | {r['best_epoch']} | {r['mean']:.2f} | "
                    f"{r['median']:.2f} | {r['maa10']:.3f} | {r['t_mean_mm']:.1f} | "
                    f"{r['seconds']:.0f} |"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
