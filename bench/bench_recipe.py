"""Training-recipe benchmark: what makes the bin network learn on 2 CPU cores.

One factor at a time against a base recipe, each row trained with ``binpose train``'s
library call and scored on a **held-out** simulated root (another seed, a bin class absent
from training, a noisier scanner, another distance range; see docs/bench/recipe.md):

- dataset size: 500 / 2,000 / 10,000 scans at the same number of training samples;
- input size: 128x96 vs 256x192 (at about the same CPU time);
- input channels: xyz, xyzi, xyzin (+ surface normals from the organised cloud);
- symmetry handling: canonical labels (the bin paper), the loss minimised over the
  symmetry group, and the continuous pose-class head 24 (binsym9d: z and x x^T);
- the learning-rate schedule: cosine with warm-up vs constant (the paper).

Every row is resumable (a finished row's ``row.json`` is kept; an interrupted one continues
from its ``last.pt``). Usage (the figures of docs/bench/recipe.md)::

    .venv/bin/python bench/bench_recipe.py --train data/recipe/train \\
        --test data/recipe/test --out bench_out/recipe --samples 32000

Prints the table (Markdown) and writes OUT/recipe.md and OUT/recipe.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

BASE: dict[str, Any] = {
    "scans": 2000,
    "width": 128,
    "height": 96,
    "channels": "xyzi",
    "head": "18",
    "symmetry_loss": "canonical",
    "schedule": "cosine",
    "budget": 1.0,
}

ROWS: dict[str, dict[str, Any]] = {
    "base": {},
    "data-500": {"scans": 500},
    "data-10k": {"scans": 10000},
    "input-256x192": {"width": 256, "height": 192, "budget": 0.3},
    "channels-xyz": {"channels": "xyz"},
    "channels-xyzin": {"channels": "xyzin"},
    "symmetry-min-loss": {"symmetry_loss": "min"},
    "symmetry-binsym9d": {"head": "24"},
    "schedule-constant": {"schedule": "constant"},
}
"""Each row changes the base recipe in the named factor only. ``budget`` scales the number
of training samples (256x192 costs about 3.3x the CPU time per sample of 128x96, so 0.3
keeps the CPU time about equal)."""


def subset_root(train: Path, scans: int, out: Path) -> tuple[Path, int]:
    """A root of symlinks to the first scene folders of ``train`` holding about ``scans``."""
    scenes = sorted(p for p in train.iterdir() if p.is_dir())
    per = [sum(1 for _ in p.glob("scan_*_positions.exr")) for p in scenes]
    chosen, total = [], 0
    for p, n in zip(scenes, per, strict=True):
        if total >= scans:
            break
        chosen.append(p)
        total += n
    root = out / "roots" / f"scans{scans}"
    root.mkdir(parents=True, exist_ok=True)
    for p in chosen:
        link = root / p.name
        if not link.exists():
            link.symlink_to(p.resolve(), target_is_directory=True)
    return root, total


def run_row(name: str, cfg: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """Train one row and score its best.pt on the held-out root (network alone)."""
    from binpose.evaluation import evaluate_checkpoints, select_entries
    from binpose.scans.splits import make_splits
    from binpose.training.runs import TrainOptions, resolve_heads, train_runs

    row_dir = args.out / name
    done = row_dir / "row.json"
    if done.exists():
        return json.loads(done.read_text())
    root, n_scans = subset_root(args.train, cfg["scans"], args.out)
    n_train = len(make_splits([root]).train)
    samples = int(args.samples * cfg["budget"])
    epochs = max(1, math.ceil(samples / n_train))
    opts = TrainOptions(
        train_roots=[str(root)],
        out=str(row_dir),
        heads=[cfg["head"]],
        epochs=epochs,
        width=cfg["width"],
        height=cfg["height"],
        channels=cfg["channels"],
        schedule=cfg["schedule"],
        warmup_epochs=0.05 * epochs,
        symmetry_loss=cfg["symmetry_loss"],
        seed=args.seed,
        resume=True,
        progress=sys.stderr.isatty(),
    )
    print(f"== {name}: {n_scans} scans ({n_train} training), {epochs} epochs", flush=True)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    rows = train_runs(opts, log=lambda m: print(f"   {m}", flush=True))
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    best = Path(rows[0]["best_path"])
    entries = select_entries(args.test, "test")
    ev = evaluate_checkpoints([best], entries, refine="none", progress=False, skip_bad=True)[0]
    test = ev.summary()
    cfg_obj = resolve_heads([cfg["head"]])[0]
    result = {
        "row": name,
        **cfg,
        "head_name": cfg_obj.name,
        "n_scans": n_scans,
        "n_train": n_train,
        "epochs": epochs,
        "samples": epochs * n_train,
        "best_epoch": rows[0]["best_epoch"],
        "val": rows[0]["best_val"],
        "test": test,
        "n_test": len(ev.results),
        "cpu_min": cpu_s / 60.0,
        "wall_min": wall_s / 60.0,
        "checkpoint": str(best),
    }
    from binpose.io_utils import atomic_write_text

    atomic_write_text(done, json.dumps(result, indent=2, default=float) + "\n")
    return result


def table(results: list[dict[str, Any]]) -> str:
    head = (
        "| row | scans (train) | input | channels | symmetry | head | schedule | epochs "
        "| test mean ° | test median ° | test mAA(5/10/20) | test t mean mm | val mean ° "
        "| CPU min | wall min |"
    )
    lines = [head, "|" + "---|" * 15]
    for r in results:
        t = r["test"]
        sym = "pose class (24)" if r["head"] == "24" else r["symmetry_loss"]
        lines.append(
            f"| {r['row']} | {r['n_scans']} ({r['n_train']}) | {r['width']}x{r['height']} "
            f"| {r['channels']} | {sym} | {r['head_name']} | {r['schedule']} | {r['epochs']} "
            f"| {t['mean']:.2f} | {t['median']:.2f} "
            f"| {t['maa5']:.2f}/{t['maa10']:.2f}/{t['maa20']:.2f} | {t['t_mean_mm']:.1f} "
            f"| {r['val']['mean']:.2f} | {r['cpu_min']:.1f} | {r['wall_min']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--train", type=Path, required=True, help="the simulated training root")
    ap.add_argument("--test", type=Path, required=True, help="the held-out simulated root")
    ap.add_argument("--out", type=Path, default=Path("bench_out/recipe"))
    ap.add_argument(
        "--samples", type=int, default=32000, help="training samples per row (x its budget)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for name in args.rows:
        results.append(run_row(name, {**BASE, **ROWS[name]}, args))
        md = table(results)
        from binpose.io_utils import atomic_write_text

        atomic_write_text(args.out / "recipe.md", md + "\n")
        atomic_write_text(args.out / "recipe.json", json.dumps(results, indent=2) + "\n")
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
